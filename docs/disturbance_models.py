"""The README's figure of the disturbance models (#22): the load and its estimate by today's
bounded-rate observer (examples/duffing.toml, p0 = 5) and by the exosystem observer
(examples/duffing_harmonic.toml, examples/duffing_ramp.toml, poles at −5), on a sinusoid and on the Fig. 3 ramps.

    python docs/disturbance_models.py docs/disturbance_models.png
    (or: make docs/disturbance_models.png)
"""
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

import dobc_sym  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def runs(model: str, **scenario):
    """(today's run, the exosystem observer's run) on ``model``'s load, with the observer."""
    today = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    exo = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / f"{model}.toml"))
    return [dobc_sym.simulate(d, **scenario).with_observer for d in (today, exo)]


def main(out: str) -> None:
    fig = Figure(figsize=(8, 6.5), dpi=96, layout="constrained")
    panels = fig.subplots(2, 1)
    cases = (("duffing_harmonic", dict(t_final=6.0, disturbance="10*sin(2*t)"), False,
              "w = 10 sin 2t and its estimate: harmonic model at 2 rad/s"),
             ("duffing_ramp", {}, True,
              "the Fig. 3 load (4 N/s ramps): estimation error w − ŵ, ramp model (order 2)"))
    for ax, (model, scenario, error, title) in zip(panels, cases):
        today, exo = runs(model, **scenario)
        shown = (lambda run: run.w - run.w_hat) if error else (lambda run: run.w_hat)
        if not error:
            ax.plot(today.t, today.w, color="0.2", lw=2.0, label="w (true load)")
        ax.plot(today.t, shown(today), color="tab:blue", lw=1.2, ls="--",
                label="bounded-rate observer (p0 = 5)")
        ax.plot(exo.t, shown(exo), color="tab:orange", lw=1.2,
                label="exosystem observer (poles at −5)")
        ax.set_title(title)
        ax.set_ylabel("w − ŵ [N]" if error else "load [N]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
    panels[-1].set_xlabel("t [s]")
    fig.savefig(out, format="png", metadata={"Software": None})


if __name__ == "__main__":
    main(sys.argv[1])
