"""Measurement noise (#24 item 3): what the observer and the controller read is x + n(t), the
true plant moves with x.  n_i is white Gaussian noise of the standard deviation the scenario
gives state i, band-limited by a zero-order hold at the sample period: a new value every
``period`` (the sampled run's dt; the continuous run's output dt, each value held from half a
period before its sample to half a period after, so every output sample reads its own value).
Each state draws from its own generator seeded (scenario.seed, i, TAG): adding noise on one
state never changes another's, nor the disturbance's noise (seeded by its own seed).  A Monte
Carlo run draws its own realisation, seeded (scenario.seed, i, TAG, RUN_TAG, its index): the
same seed gives the same runs on one core, many or Dask, in any order of completion.

What the noise costs is measured against the same run without it: the standard deviation of
ŵ − ŵ_clean and u − u_clean over the settled window.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .measure import quiet_numpy

TAG = 0x6E6F69             # the measurement noise's part of each generator's seed ("noi")
RUN_TAG = 0x72756E         # a Monte-Carlo run's part of it ("run"), before the run's index


def samples(scenario, count: int, states: int, run: int | None = None) -> np.ndarray:
    """(count, states) values of the noise, one row per sample (zeros on a state without, and
    everywhere without noise).  ``run`` (a Monte-Carlo run's index) draws that run's own
    realisation, seeded (scenario.seed, i, TAG, RUN_TAG, run): it depends on the seed and the
    index only, not on where or when the run is computed; None is the single run's."""
    std = np.asarray(scenario.noise or [0.0] * states, float)
    out = np.zeros((count, states))
    tail = [] if run is None else [RUN_TAG, int(run)]
    for i, s in enumerate(std):
        if s > 0:
            rng = np.random.default_rng([scenario.seed, i, TAG, *tail])
            out[:, i] = s * rng.standard_normal(count)
    return out


def held_integrator(name: str, dae: dict, nz: ca.SX, grid: np.ndarray, opts: dict,
                    values: np.ndarray | None) -> tuple[ca.Function, ca.Function]:
    """((x0, p) -> xf, the whole trajectory on ``grid`` as CasADi's integrator gives it; the
    one-interval step) for a loop whose measurement noise ``nz`` (a symbol of ``dae``) is held
    at ``values[k]`` over [t_k, t_(k+1)): one CVODES integration per interval (a jump restarts
    it), accumulated by a ``mapaccum`` (the batch maps it like an integrator).  ``values``
    None: the noise is a third input ``n`` (states × samples), a Monte-Carlo run's own."""
    t, tau, t0 = dae["t"], ca.SX.sym("tau"), ca.SX.sym("t0")
    step_dae = {"x": dae["x"], "p": ca.vertcat(dae["p"], nz, t0), "t": tau,
                "ode": ca.substitute(dae["ode"], t, t0 + tau)}
    step = ca.integrator(f"{name}_step", "cvodes", step_dae, 0.0, float(grid[1] - grid[0]),
                         opts)
    n = grid.size - 1
    x0, p = ca.MX.sym("x0", dae["x"].numel()), ca.MX.sym("p", dae["p"].numel())
    given = ca.MX.sym("n", nz.numel(), grid.size) if values is None else ca.DM(values.T)
    held = ca.vertcat(ca.repmat(p, 1, n), given[:, :-1], ca.DM(grid[:-1]).T)
    xf = step.mapaccum(f"{name}_held", n)(x0=x0, p=held)["xf"]
    if values is None:
        return ca.Function(name, [x0, p, given], [ca.horzcat(x0, xf)], ["x0", "p", "n"],
                           ["xf"]), step
    return ca.Function(name, [x0, p], [ca.horzcat(x0, xf)], ["x0", "p"], ["xf"]), step


def reached(step: ca.Function, x0: np.ndarray, p: np.ndarray, grid: np.ndarray,
            values: np.ndarray) -> np.ndarray:
    """A failed noisy run's trajectory: interval by interval up to the first one the
    integration does not complete, NaN after it."""
    out = np.full((x0.size, grid.size), np.nan)
    out[:, 0] = x0
    for k in range(grid.size - 1):
        try:
            out[:, k + 1] = step(x0=out[:, k], p=np.concatenate([p, values[k], [grid[k]]])
                                 )["xf"].full().ravel()
        except RuntimeError:
            break
    return out


@quiet_numpy
def figures(scenario, names, noisy: dict, clean: dict, settle: float, vector: bool) -> dict:
    """The summary's ``measurement_noise``: what was added, and per run the standard deviation
    of the noise on ŵ and on u (the run minus the same run without noise) over t ≥ ``settle``,
    None where either diverged."""
    out = {"std": dict(zip(names, map(float, scenario.noise))),
           "seed": scenario.seed, "hold_period": float(scenario.dt),
           "window": [float(settle), float(scenario.t_final)]}
    for tag, which in (("dobc", "with_observer"), ("baseline", "without_observer")):
        a, b = noisy[tag], clean[tag]
        after = a.t >= settle
        for key, signal in (("w_hat", "w_hat"), ("u", "u")):
            d = (getattr(a, signal) - getattr(b, signal)).reshape(a.t.size, -1)[after]
            # a diverged run's (NaN after its last sample) is null: JSON has no NaN
            std = [float(v) if np.isfinite(v) else None for v in np.std(d, axis=0)
                   ] if d.size else None
            out[f"{key}_std_{which}"] = std if vector or std is None else std[0]
    return out
