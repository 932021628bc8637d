"""Figures of a simulation: the paper's Fig. 3 (the load) with the estimate overlaid, and Fig. 4
(the output error with and without the observer); with a Monte-Carlo batch, the envelope of the
output error over the runs (min/max band and median) for each configuration.  matplotlib, no
display needed."""
from __future__ import annotations

import io

from .errors import ModelError


def figure_png(result, batch=None, *, dpi: int = 120) -> bytes:
    """The figure of ``result`` (a SimulationResult) as PNG bytes: two panels, and two more with
    the error envelopes of ``batch`` (a BatchResult) when given."""
    try:  # deferred: matplotlib is optional (dobc-sym[plot]) and slow to import
        import matplotlib
    except ImportError:
        raise ModelError("--plot needs matplotlib: pip install 'dobc-sym[plot]'") from None

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    a, b = result.with_observer, result.without_observer
    design = result.design
    rows = 2 if batch is None else 4
    fig = Figure(figsize=(8, 3.25 * rows), dpi=dpi, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True)
    ax1, ax2 = axes[:2]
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
    axes[-1].set_xlabel("t")
    ax2.set_title("output error h(x) − reference, with and without the observer")
    lines = ax2.get_lines() + ax3.get_lines()
    ax2.legend(lines, [ln.get_label() for ln in lines], loc="best")
    ax2.grid(alpha=0.3)
    if batch is not None:
        _envelopes(axes[2:], batch)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _envelopes(axes, batch) -> None:
    """One panel per configuration: the min/max band and the median of the output error over
    the runs that did not diverge."""
    runs = batch.plant_params.shape[0]
    for ax, tag, colour, label in zip(axes, ("dobc", "baseline"), ("tab:red", "tab:blue"),
                                      ("DOBC α + βŵ", "baseline α alone")):
        env = batch.envelope[tag]
        kept = runs - int(batch.diverged[tag].sum())
        if "median" in env:
            ax.fill_between(env["t"], env["min"], env["max"], color=colour, alpha=0.25,
                            lw=0, label="min to max")
            ax.plot(env["t"], env["median"], color=colour, lw=1.3, label="median")
            ax.legend(loc="best")
        ax.set_ylabel("error")
        ax.set_title(f"{label}: output error over {kept} of {runs} Monte-Carlo runs "
                     "(the others diverged)" if kept < runs else
                     f"{label}: output error over {runs} Monte-Carlo runs")
        ax.grid(alpha=0.3)
