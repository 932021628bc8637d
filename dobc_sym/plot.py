"""Figures of a simulation: the paper's Fig. 3 (the load) with the estimate overlaid, and Fig. 4
(the output error with and without the observer).  matplotlib, no display needed."""
from __future__ import annotations

import io


def figure_png(result, *, dpi: int = 120) -> bytes:
    """The two-panel figure of ``result`` (a SimulationResult) as PNG bytes."""
    try:
        import matplotlib
    except ImportError:
        from .errors import ModelError
        raise ModelError("--plot needs matplotlib: pip install 'dobc-sym[plot]'") from None

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    a, b = result.with_observer, result.without_observer
    design = result.design
    fig = Figure(figsize=(8, 6.5), dpi=dpi, layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    w_name = design.system.disturbance.name
    ax1.plot(a.t, a.w, color="0.2", lw=2.0, label=f"{w_name} (true disturbance)")
    ax1.plot(a.t, a.w_hat, color="tab:orange", lw=1.2, ls="--", label="ŵ (observer estimate)")
    ax1.set_ylabel(w_name)
    ax1.set_title(f"{design.name}: disturbance and its estimate (p0 = {float(design.p0):g})")
    ax1.legend(loc="best")
    ax1.grid(alpha=0.3)
    # the two errors differ by orders of magnitude: each gets its own axis, coloured like it
    ax2.plot(b.t, b.error, color="tab:blue", lw=1.2, ls="--", label="baseline α alone (left axis)")
    ax2.set_ylabel("error without observer", color="tab:blue")
    ax2.tick_params(axis="y", colors="tab:blue")
    ax3 = ax2.twinx()
    ax3.plot(a.t, a.error, color="tab:red", lw=1.5, label="DOBC α + βŵ (right axis)")
    ax3.set_ylabel("error with observer", color="tab:red")
    ax3.tick_params(axis="y", colors="tab:red")
    ax2.set_xlabel("t")
    ax2.set_title("output error h(x) − reference, with and without the observer")
    lines = ax2.get_lines() + ax3.get_lines()
    ax2.legend(lines, [ln.get_label() for ln in lines], loc="best")
    ax2.grid(alpha=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()
