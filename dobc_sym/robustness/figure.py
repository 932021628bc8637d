"""The figure of a robust analysis (#23 item 5): the output-error envelope of the sampled runs
that did not diverge with the worst run and the nominal one over it, the worst run's estimate
against its disturbance, and the peak error over the box (a map over two uncertain parameters,
the first two or those chosen; over the parameter itself for one).  matplotlib, no display needed."""
from __future__ import annotations

import numpy as np

from ..errors import ModelError


def figure_png(result, *, dpi: int = 120) -> bytes:
    """The figure of ``result`` (a :class:`~dobc_sym.robustness.RobustResult`) as PNG bytes."""
    return figure_file(result, "figure.png", dpi=dpi)


def figure_file(result, name: str, *, dpi: int = 120) -> bytes:
    """The figure of ``result`` in the format ``name`` ends with (.png, .svg or .pdf), for
    ``robust --plot``: the bytes of :func:`dobc_sym.plot.to_bytes` (no date, dobc-sym's mark)."""
    from ..plot import figure_format, to_bytes
    fmt = figure_format(name)
    try:
        import matplotlib
    except ImportError:
        raise ModelError("--plot needs matplotlib: pip install 'dobc-sym[plot]'") from None
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from ..sim.continuous import simulate

    sampled = result.sampled
    worst = sampled.worst()
    full = _full_row(result, worst)
    runs = {"nominal": simulate(result.design, result.scenario),
            "worst": simulate(result.design, result.scenario, plant_params=full)}
    fig = Figure(figsize=(8, 9), dpi=dpi, layout="constrained")
    axes = fig.subplots(3, 1)
    _envelope(axes[0], sampled, runs)
    _estimate(axes[1], runs["worst"], _label(sampled, worst))
    _map(fig, axes[2], sampled, result.map_names)
    return to_bytes(fig, fmt)


def _full_row(result, i: int) -> dict:
    return dict(zip(result.sampled.names, map(float, result.sampled.samples[i])))


def _label(sampled, i: int) -> str:
    values = ", ".join(f"{k} = {v:.4g}" for k, v in zip(sampled.names, sampled.samples[i]))
    return f"worst run ({values}{', diverged' if sampled.diverged[i] else ''})"


def _norm(v: np.ndarray) -> np.ndarray:
    """A scalar model's error as it is (the batch's envelope is signed), a vector one's norm
    (as the batch's envelope is)."""
    return v if v.ndim == 1 else np.sqrt(np.sum(np.square(v), axis=1))


def _envelope(ax, sampled, runs: dict) -> None:
    env = sampled.batch.envelope["dobc"]
    total = sampled.samples.shape[0]
    kept = total - int(sampled.diverged.sum())
    if "median" in env:
        ax.fill_between(env["t"], env["min"], env["max"], color="tab:red",
                        alpha=0.2, lw=0, label=f"{kept} of {total} runs (min to max)")
    worst = runs["worst"].with_observer
    ax.plot(worst.t, _norm(worst.error), color="tab:red", lw=1.2, label="worst run")
    nominal = runs["nominal"].with_observer
    ax.plot(nominal.t, _norm(nominal.error), color="0.2", lw=1.0, ls="--", label="nominal plant")
    if sampled.diverged.any():     # a diverged run would flatten the rest: its rise is cut
        top = max(np.nanmax(np.abs([env["min"], env["max"]])) if "max" in env else 0.0,
                  np.nanmax(np.abs(_norm(nominal.error))))
        if top > 0:
            ax.set_ylim(-2.0 * top if worst.error.ndim == 1 else 0.0, 2.0 * top)
    ax.set_title("output error with the observer over the parameter box")
    ax.set_xlabel("t")
    ax.set_ylabel("error" if worst.error.ndim == 1 else "‖error‖")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)


def _estimate(ax, run, label: str) -> None:
    a = run.with_observer
    w, w_hat = (v.reshape(v.shape[0], -1) for v in (a.w, a.w_hat))
    ax.plot(a.t, w[:, 0], color="0.2", lw=2.0, label="disturbance")
    ax.plot(a.t, w_hat[:, 0], color="tab:orange", lw=1.2, ls="--",
            label="estimate (the lumped disturbance)")
    ax.set_title(label)
    span = np.nanmax(np.abs(w[:, 0]))
    if np.nanmax(np.abs(w_hat[:, 0])) > 3.0 * span > 0:   # a diverged estimate: cut its rise
        ax.set_ylim(-1.5 * span, 3.0 * span)
    ax.set_xlabel("t")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)


def _map(fig, ax, sampled, names: tuple) -> None:
    peak = np.where(sampled.diverged, np.nan, sampled.peak)
    bad = sampled.diverged
    cols = [sampled.names.index(n) for n in names]
    x = sampled.samples[:, cols[0]]
    if len(cols) == 1:
        ax.plot(x[~bad], peak[~bad], "o", color="tab:red", ms=4, label="peak error")
        if bad.any():
            ax.plot(x[bad], np.zeros(int(bad.sum())), "x", color="k", ms=7, label="diverged")
        ax.set_xlabel(names[0])
        ax.set_ylabel("peak error")
        ax.legend(loc="best")
    else:
        y = sampled.samples[:, cols[1]]
        dots = ax.scatter(x[~bad], y[~bad], c=peak[~bad], cmap="viridis", s=30)
        fig.colorbar(dots, ax=ax, label="peak error")
        if bad.any():
            ax.plot(x[bad], y[bad], "x", color="tab:red", ms=8, label="diverged")
            ax.legend(loc="best")
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
    ax.set_title("peak output error over the box (corners and Latin-hypercube points)")
    ax.grid(alpha=0.3)


__all__ = ["figure_file", "figure_png"]
