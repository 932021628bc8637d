"""Figures of a simulation: the paper's Fig. 3 (the load) with the estimate overlaid, and Fig. 4
(the output error with and without the observer); with a Monte-Carlo batch, the envelope of the
output error over the runs (min/max band and median) for each configuration.  matplotlib, no
display needed."""
from __future__ import annotations

import io

from .errors import ModelError


def figure_png(result, batch=None, *, dpi: int = 120) -> bytes:
    """The figure of ``result`` (a SimulationResult) as PNG bytes: two panels (a vector model:
    one per disturbance and one per output), and two more with the error envelopes of ``batch``
    (a BatchResult) when given."""
    try:  # deferred: matplotlib is optional (dobc-sym[plot]) and slow to import
        import matplotlib
    except ImportError:
        raise ModelError("--plot needs matplotlib: pip install 'dobc-sym[plot]'") from None

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    design = result.design
    if getattr(design.system, "is_vector", False):
        fig = _vector_figure(Figure, result, batch, dpi)
    else:
        fig = _scalar_figure(Figure, result, batch, dpi)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _scalar_figure(Figure, result, batch, dpi: int):
    """The paper's Fig. 3 (the load and its estimate) and Fig. 4 (the output errors)."""
    a, b = result.with_observer, result.without_observer
    design = result.design
    rows = 2 if batch is None else 4
    fig = Figure(figsize=(8, 3.25 * rows), dpi=dpi, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True)
    ax1, ax2 = axes[:2]
    w_name = design.system.disturbance.name
    ax1.plot(a.t, a.w, color="0.2", lw=2.0, label=f"{w_name} (true disturbance)")
    hat = "ŵ" if w_name == "w" else f"{w_name}_hat"        # the CSV's name for it
    ax1.plot(a.t, a.w_hat, color="tab:orange", lw=1.2, ls="--", label=f"{hat} (observer estimate)")
    ax1.set_ylabel(w_name)
    ax1.set_title(f"{design.name}: disturbance and its estimate (p0 = {float(design.p0):g})")
    ax1.legend(loc="best")
    ax1.grid(alpha=0.3)
    _errors(ax2, a.t, b.error, a.error)
    ax2.set_title("output error h(x) − reference, with and without the observer")
    axes[-1].set_xlabel("t")
    if batch is not None:
        _envelopes(axes[2:], batch)
    return fig


def _errors(ax, t, baseline, dobc) -> None:
    """The two errors differ by orders of magnitude: each gets its own axis, coloured like it."""
    ax.plot(t, baseline, color="tab:blue", lw=1.2, ls="--", label="baseline α alone (left axis)")
    ax.set_ylabel("error without observer", color="tab:blue")
    ax.tick_params(axis="y", colors="tab:blue")
    twin = ax.twinx()
    twin.plot(t, dobc, color="tab:red", lw=1.5, label="DOBC α + βŵ (right axis)")
    twin.set_ylabel("error with observer", color="tab:red")
    twin.tick_params(axis="y", colors="tab:red")
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="best")
    ax.grid(alpha=0.3)


def _vector_figure(Figure, result, batch, dpi: int):
    """A vector model (#14): one panel per disturbance (w_k and ŵ_k), one per output (its error
    with and without the observer), and the batch's envelopes of ‖h(x) − r‖₂."""
    from .design.signals import signals

    a, b = result.with_observer, result.without_observer
    design = result.design
    sig = signals(design)
    rows = 2 * sig.q + (0 if batch is None else 2)
    fig = Figure(figsize=(8, 2.6 * rows), dpi=dpi, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True)
    for k, w in enumerate(sig.disturbances):
        ax = axes[k]
        ax.plot(a.t, a.w[:, k], color="0.2", lw=2.0, label=f"{w.name} (true disturbance)")
        ax.plot(a.t, a.w_hat[:, k], color="tab:orange", lw=1.2, ls="--",
                label=f"{w.name}_hat (observer estimate)")
        ax.set_ylabel(w.name)
        ax.set_title(f"{design.name}: disturbance {w.name} and its estimate "
                     f"(lambda0 = {float(design.lambda0):.4g})")
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
    for j, h in enumerate(sig.h):
        ax = axes[sig.q + j]
        _errors(ax, a.t, b.error[:, j], a.error[:, j])
        ax.set_title(f"output {j + 1} ({h}): error h_{j + 1}(x) − reference, with and without "
                     "the observer")
    axes[-1].set_xlabel("t")
    if batch is not None:
        _envelopes(axes[2 * sig.q:], batch, "‖h(x) − r‖₂")
    return fig


def _envelopes(axes, batch, what: str = "error") -> None:
    """One panel per configuration: the min/max band and the median of the output error (a
    vector model's ``what``, its norm) over the runs that did not diverge."""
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
        ax.set_ylabel(what)
        ax.set_title(f"{label}: output error over {kept} of {runs} Monte-Carlo runs "
                     "(the others diverged)" if kept < runs else
                     f"{label}: output error over {runs} Monte-Carlo runs")
        ax.grid(alpha=0.3)
