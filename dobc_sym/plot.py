"""Figures of a simulation: the paper's Fig. 3 (the load) with the estimate overlaid, and Fig. 4
(the output error with and without the observer); with a Monte-Carlo batch, the envelope of the
output error over the runs (min/max band and median) for each configuration.  matplotlib, no
display needed."""
from __future__ import annotations

import io

import numpy as np

from .design.signals import signals
from .errors import ModelError
from .ownership import FIGURE_SOFTWARE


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

    fig = _figure(Figure, result, batch, dpi)
    buf = io.BytesIO()
    # no matplotlib version (the bytes depend on the model and options only); dobc-sym's mark,
    # by which a later run knows it may replace the file (dobc_sym.ownership.refuse_unowned)
    fig.savefig(buf, format="png", metadata={"Software": FIGURE_SOFTWARE})
    return buf.getvalue()


def _figure(Figure, result, batch, dpi: int):
    """The paper's Fig. 3 and Fig. 4 for every shape: one panel per disturbance (w_k and its
    estimate), one per output (its error with and without the observer), and the batch's
    envelopes; the words come from :func:`_texts`."""
    a, b = result.with_observer, result.without_observer
    sig = signals(result.design)
    text = _texts(result.design, sig)
    w, w_hat, error = (v.reshape(v.shape[0], -1) for v in (a.w, a.w_hat, a.error))
    base_error = b.error.reshape(b.error.shape[0], -1)
    rows = 2 * sig.q + (0 if batch is None else 2)
    fig = Figure(figsize=(8, text["height"] * rows), dpi=dpi, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True)
    for k, (name, hat, title) in enumerate(text["disturbances"]):
        ax = axes[k]
        ax.plot(a.t, w[:, k], color="0.2", lw=2.0, label=f"{name} (true disturbance)")
        ax.plot(a.t, w_hat[:, k], color="tab:orange", lw=1.2, ls="--",
                label=f"{hat} (observer estimate)")
        ax.set_ylabel(name)
        ax.set_title(title)
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
    for j, title in enumerate(text["outputs"]):
        ax = axes[sig.q + j]
        others = _compared(result)
        _errors(ax, a.t, base_error[:, j], error[:, j], others)
        ax.set_title(title + "".join(f", under the {o[0]}" for o in others))
    axes[-1].set_xlabel("t")
    if batch is not None:
        _envelopes(axes[2 * sig.q:], batch, text["envelope"])
    return fig


def _texts(design, sig) -> dict:
    """The figure's words and panel height by shape: a scalar model's are the paper's (its
    estimate ŵ, the gain p0), a vector model's name each disturbance and output (its rate λ0,
    the envelope of ‖h(x) − r‖₂)."""
    if not sig.vector:
        (w,) = sig.disturbances
        hat = "ŵ" if w.name == "w" else f"{w.name}_hat"        # the CSV's name for it
        return {"height": 3.25, "envelope": "error",
                "disturbances": [(w.name, hat, f"{design.name}: disturbance and its estimate "
                                               f"(p0 = {float(design.p0):g})")],
                "outputs": ["output error h(x) − reference, with and without the observer"]}
    rate = f"lambda0 = {float(design.lambda0):.4g}"
    return {"height": 2.6, "envelope": "‖h(x) − r‖₂",
            "disturbances": [(w.name, f"{w.name}_hat", f"{design.name}: disturbance {w.name} "
                              f"and its estimate ({rate})") for w in sig.disturbances],
            "outputs": [f"output {j + 1} ({h}): error h_{j + 1}(x) − reference, with and "
                        "without the observer" for j, h in enumerate(sig.h)]}


def _compared(result) -> list:
    """(label, colour, error) of each law of the scenario's ``compare`` beyond α alone (a
    model with one output: :mod:`.sim.baselines`)."""
    from .sim.baselines import LABELS   # deferred: the simulation loads CasADi
    colours = {"pid": "tab:green", "ladrc": "tab:purple"}
    return [(LABELS[tag], colours[tag], c.run.error)
            for tag, c in (result.compared or {}).items()]


def _nearer_baseline(error, baseline, dobc) -> bool:
    """Whether ``error``'s peak is nearer (in ratio) the baseline's than the DOBC's: the axis
    it is drawn on, so that it is not flattened on an axis a hundred times its size."""
    e, b, d = (np.log(max(float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 0.0,
                          1e-300)) for v in (error, baseline, dobc))
    return abs(e - b) <= abs(e - d)


def _errors(ax, t, baseline, dobc, others=()) -> None:
    """The two errors differ by orders of magnitude: each gets its own axis, coloured like it;
    each of ``others`` (label, colour, error) goes on the axis nearer its size, so labelled."""
    ax.plot(t, baseline, color="tab:blue", lw=1.2, ls="--", label="baseline α alone (left axis)")
    twin = ax.twinx()
    for label, colour, error in others:
        left = _nearer_baseline(error, baseline, dobc)
        (ax if left else twin).plot(t, error, color=colour, lw=1.2, ls="-.",
                                    label=f"{label} ({'left' if left else 'right'} axis)")
    ax.set_ylabel("error without observer", color="tab:blue")
    ax.tick_params(axis="y", colors="tab:blue")
    twin.plot(t, dobc, color="tab:red", lw=1.5, label="DOBC α + βŵ (right axis)")
    twin.set_ylabel("error with observer", color="tab:red")
    twin.tick_params(axis="y", colors="tab:red")
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="best")
    ax.grid(alpha=0.3)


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
