"""Figures of a simulation: the paper's Fig. 3 (the load) with the estimate overlaid, and Fig. 4
(the output error with and without the observer); with a Monte-Carlo batch, the envelope of the
output error over the runs (min/max band and median) for each configuration.  matplotlib, no
display needed.

One axis per quantity (#24 item 6): a disturbance and its estimate share one, labelled with the
disturbance's name (model files carry no units; the time is in seconds); the two output errors
share one when their peaks are within :data:`SHARED_RATIO` of each other, else each gets its
own axis, the two zeros aligned so that neither curve looks lower than it is.
"""
from __future__ import annotations

import io

import numpy as np

from .design.signals import signals
from .errors import ModelError
from .ownership import FIGURE_SOFTWARE

#: the output errors share one axis when the larger peak is at most this times the smaller
SHARED_RATIO = 10.0
#: --plot's formats: the file ending -> matplotlib's format
FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}
TIME_LABEL = "t [s]"


def _matplotlib():
    try:  # deferred: matplotlib is optional (dobc-sym[plot]) and slow to import
        import matplotlib
    except ImportError:
        raise ModelError("plotting needs matplotlib: pip install 'dobc-sym[plot]'") from None
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    return matplotlib, Figure


def figure(result, batch=None, *, dpi: int = 120, noise_gain=None, response=None):
    """The figure of ``result`` (a SimulationResult) as a matplotlib ``Figure``: one panel per
    disturbance and one per output, and two more with the error envelopes of ``batch`` (a
    BatchResult) when given; below them, with ``noise_gain`` (the points of
    :func:`dobc_sym.reporting.noise_gain.sweep`), the noise on the estimate against the
    observer's rate, or with ``response`` (:func:`dobc_sym.reporting.exo_section.response_curve`)
    an exosystem observer's |S(jω)|.  ``result.plot()`` calls it."""
    _, Figure = _matplotlib()
    if noise_gain is None and response is None:
        return _figure(Figure, result, batch, dpi)
    names = [w.name for w in result.design.system.disturbances]
    if noise_gain is None:
        from .reporting.exo_section import draw_response
        return _figure(Figure, result, batch, dpi,
                       below=lambda ax: draw_response(ax, response, names))
    from .reporting import noise_gain as ng
    names = signals(result.design).named_estimates()
    return _figure(Figure, result, batch, dpi, below=lambda ax: ng.draw(ax, noise_gain, names))


def batch_figure(batch, design=None, *, dpi: int = 120):
    """The Monte-Carlo envelopes of ``batch`` alone (``BatchResult.plot()``); ``design`` names
    a vector model's error norm."""
    _, Figure = _matplotlib()
    fig = Figure(figsize=(8, 3.0 * 2), dpi=dpi, layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    what = "error" if design is None else _texts(design, signals(design))["envelope"]
    _envelopes(axes, batch, what)
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def to_bytes(fig, fmt: str = "png") -> bytes:
    """``fig`` as PNG, SVG or PDF bytes that depend on the figure only: no matplotlib version or
    date; dobc-sym's mark (:data:`~dobc_sym.ownership.FIGURE_SOFTWARE`) as the creator, by which
    a later run knows a PNG it may replace."""
    matplotlib, _ = _matplotlib()
    meta = {"png": {"Software": FIGURE_SOFTWARE},
            "svg": {"Creator": FIGURE_SOFTWARE, "Date": None},
            "pdf": {"Creator": FIGURE_SOFTWARE, "Producer": FIGURE_SOFTWARE,
                    "CreationDate": None}}
    if fmt not in meta:
        raise ModelError(f"unknown figure format {fmt!r} (known: png, svg, pdf)")
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": FIGURE_SOFTWARE}):
        fig.savefig(buf, format=fmt, metadata=meta[fmt])
    return buf.getvalue()


def figure_png(result, batch=None, *, dpi: int = 120, noise_gain=None, response=None) -> bytes:
    """The figure of ``result`` as PNG bytes (:func:`figure`, :func:`to_bytes`)."""
    return to_bytes(figure(result, batch, dpi=dpi, noise_gain=noise_gain, response=response),
                    "png")


def figure_format(name: str) -> str:
    """The format ``name`` ends with (.png, .svg or .pdf: png, svg, pdf), for --plot."""
    ending = "." + name.rsplit(".", 1)[-1].lower() if "." in name else ""
    if ending not in FORMATS:
        raise ModelError(f"--plot writes .png, .svg or .pdf, not {name!r}")
    return FORMATS[ending]


def figure_file(result, batch, name: str) -> bytes:
    """The figure in the format ``name`` ends with (.png, .svg or .pdf), for --plot."""
    return to_bytes(figure(result, batch), figure_format(name))


def _figure(Figure, result, batch, dpi: int, below=None):
    """The paper's Fig. 3 and Fig. 4 for every shape: one panel per disturbance (w_k and its
    estimate), one per output (its error with and without the observer), and the batch's
    envelopes; the words come from :func:`_texts`."""
    a, b = result.with_observer, result.without_observer
    sig = signals(result.design)
    text = _texts(result.design, sig)
    w, w_hat, error = (v.reshape(v.shape[0], -1) for v in (a.w, a.w_hat, a.error))
    base_error = b.error.reshape(b.error.shape[0], -1)
    rows = 2 * sig.q + (0 if batch is None else 2)
    extra = 0 if below is None else 1
    fig = Figure(figsize=(8, text["height"] * (rows + extra)), dpi=dpi, layout="constrained")
    if below is not None:     # a panel of its own x axis below the time panels, drawn by below
        top, bottom = fig.subfigures(2, 1, height_ratios=[rows, 1])
        axes = top.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
        below(bottom.subplots())
    else:
        axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    scale = max(_peak(w), _peak(w_hat)) or 1.0         # the disturbances' largest value
    for k, (name, hat, title) in enumerate(text["disturbances"]):
        ax = axes[k]
        ax.plot(a.t, w[:, k], color="0.2", lw=2.0, label=f"{name} (true disturbance)")
        ax.plot(a.t, w_hat[:, k], color="tab:orange", lw=1.2, ls="--",
                label=f"{hat} (observer estimate)")
        ax.set_ylabel(name)
        ax.set_title(title)
        ax.legend(loc="best", fontsize="small")
        ax.grid(alpha=0.3)
        if max(_peak(w[:, k]), _peak(w_hat[:, k])) < 1e-9 * scale:   # 0 and round-off
            ax.set_ylim(-0.05 * scale, 0.05 * scale)    # not magnified into a signal
    for j, (title, label) in enumerate(zip(text["outputs"], text["errors"])):
        ax = axes[sig.q + j]
        others = _compared(result)
        _errors(ax, a.t, base_error[:, j], error[:, j], label, others)
        ax.set_title(title + "".join(f", under the {o[0]}" for o in others))
    for ax in axes[:2 * sig.q]:
        ax.set_xlabel(TIME_LABEL)
        ax.label_outer()
    if batch is not None:
        _envelopes(axes[2 * sig.q:], batch, text["envelope"])
        axes[-1].set_xlabel(TIME_LABEL)
    return fig


def _texts(design, sig) -> dict:
    """The figure's words and panel height by shape: a scalar model's are the paper's (its
    estimate ŵ, the gain p0), a vector model's name each disturbance and output (its rate λ0,
    the envelope of ‖h(x) − r‖₂)."""
    errors = [f"{h} − reference" for h in sig.h]
    if not sig.vector:
        (w,) = sig.disturbances
        hat = "ŵ" if w.name == "w" else f"{w.name}_hat"        # the CSV's name for it
        gain = (f"p0 = {float(design.p0):g}" if design.exosystem is None else
                f"exosystem observer, lambda0 = {float(design.lambda0):.4g}")     # #22
        return {"height": 3.25, "envelope": "error", "errors": errors,
                "disturbances": [(w.name, hat, f"{design.name}: disturbance and its estimate "
                                               f"({gain})")],
                "outputs": ["output error h(x) − reference, with and without the observer"]}
    rate = f"lambda0 = {float(design.lambda0):.4g}"
    return {"height": 2.6, "envelope": "‖h(x) − r‖₂", "errors": errors,
            "disturbances": [(w.name, f"{w.name}_hat", f"{design.name}: disturbance {w.name} "
                              f"and its estimate ({rate})") for w in sig.disturbances],
            "outputs": [f"output {j + 1} ({h}): error h_{j + 1}(x) − reference, with and "
                        "without the observer" for j, h in enumerate(sig.h)]}


def _compared(result) -> list:
    """(label, colour, error) of each law of the scenario's ``compare`` beyond α alone (a
    model with one output: :mod:`.sim.baselines`)."""
    colours = {"pid": "tab:green", "ladrc": "tab:purple"}
    return [(c.label, colours[tag], c.run.error) for tag, c in (result.compared or {}).items()]


def _nearer_baseline(error, baseline, dobc) -> bool:
    """Whether ``error``'s peak is nearer (in ratio) the baseline's than the DOBC's: the axis
    it is drawn on, so that it is not flattened on an axis a hundred times its size."""
    e, b, d = (np.log(max(_peak(v), 1e-300)) for v in (error, baseline, dobc))
    return abs(e - b) <= abs(e - d)


def _peak(values) -> float:
    finite = np.abs(values[np.isfinite(values)])
    return float(finite.max()) if finite.size else 0.0


def _errors(ax, t, baseline, dobc, label: str, others=()) -> None:
    """The two errors on one axis when their peaks are within :data:`SHARED_RATIO`; else each
    on its own, coloured like it, with the two zeros at the same height (:func:`align_zeros`).
    Each of ``others`` (label, colour, error: the compared laws) goes on the axis whose
    curve's peak is nearer its own, so labelled."""
    lo, hi = sorted((_peak(baseline), _peak(dobc)))
    ax.grid(alpha=0.3)
    if hi <= SHARED_RATIO * lo or hi == 0:
        ax.plot(t, baseline, color="tab:blue", lw=1.2, ls="--", label="baseline α alone")
        for name, colour, error in others:
            ax.plot(t, error, color=colour, lw=1.2, ls="-.", label=name)
        ax.plot(t, dobc, color="tab:red", lw=1.5, label="DOBC α + βŵ")
        ax.set_ylabel(f"error {label}")
        ax.legend(loc="best", fontsize="small")
        return
    ax.plot(t, baseline, color="tab:blue", lw=1.2, ls="--", label="baseline α alone (left axis)")
    ax.set_ylabel(f"{label} without observer", color="tab:blue")
    ax.tick_params(axis="y", colors="tab:blue")
    twin = ax.twinx()
    for name, colour, error in others:
        left = _nearer_baseline(error, baseline, dobc)
        (ax if left else twin).plot(t, error, color=colour, lw=1.2, ls="-.",
                                    label=f"{name} ({'left' if left else 'right'} axis)")
    twin.plot(t, dobc, color="tab:red", lw=1.5, label="DOBC α + βŵ (right axis)")
    twin.set_ylabel(f"{label} with observer", color="tab:red")
    twin.tick_params(axis="y", colors="tab:red")
    align_zeros(ax, twin)
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="best", fontsize="small")


def align_zeros(*axes, margin: float = 0.05) -> None:
    """Set the y limits of ``axes`` so that y = 0 is at the same height on each: the share F of
    the height below zero is the largest any axis's data needs, and each axis spans its data
    within that split (plus ``margin``)."""
    spans = []
    for ax in axes:
        lo, hi = ax.dataLim.intervaly
        spans.append((max(0.0, -float(lo)), max(0.0, float(hi))))     # (below 0, above 0)
    shares = [n / (n + p) for n, p in spans if n + p > 0]
    share = max(shares) if shares else 0.5
    for ax, (n, p) in zip(axes, spans):
        if n + p == 0:
            n = p = 1.0
        if share <= 0:
            ax.set_ylim(0.0, p * (1 + margin))
        elif share >= 1:
            ax.set_ylim(-n * (1 + margin), 0.0)
        else:
            total = max(p / (1 - share), n / share) * (1 + margin)
            ax.set_ylim(-share * total, (1 - share) * total)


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
            ax.legend(loc="best", fontsize="small")
        ax.set_ylabel(what)
        ax.set_title(f"{label}: output error over {kept} of {runs} Monte-Carlo runs "
                     "(the others diverged)" if kept < runs else
                     f"{label}: output error over {runs} Monte-Carlo runs")
        ax.grid(alpha=0.3)
