"""The windows a run is measured over, stated (#24 item 5): when the initial-condition transient
is over, and the figures of the output error and of the input over those windows.

The transient rule: the estimation error decays at least at the certified rate |p0|·n0 (λ0 for
a vector model), a real mode −rate; the baseline closed loop's modes are the poles of the plant
under α linearised at x0 (references and w at t = 0; a pole with Re ≥ 0 does not decay and is
listed, not counted).  The slowest of these modes, decay rate σ, repeated k times (the modes
within ``COINCIDE`` of it, the observer's included: a cascade of equal rates responds as
t^(k−1)·e^(−σt)), sets the default settle time: the 2 % settling time of that response, the s
with e^(−s)·Σ_(i<k) s^i/i! = ``SETTLED`` over σ (s = ln 50 = 3.91 for a single mode, 5.83 for
two, 7.52 for three).  Where some mode the output sees does not decay (a saturated input
at x0 linearises to poles at 0), or the loop has no linearisation at x0, that time accounts for
the others alone: the rule says so (``incomplete``) and the run warns (``SettleTimeWarning``),
since the figures after it may then hold the transient.  The steady-state error is the peak error over the last
``STEADY_FRACTION`` of the run (never before the settle time).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

SETTLED = 0.02           # the settling band: 2 % of the initial deviation
COINCIDE = 0.05          # modes within 5 % (of |λ| of the slowest) count as one repeated mode
#: the measures over t ≥ the settle time (None when the transient outlasts the run)
AFTER_SETTLE_STATS = ("peak_error_after_settle", "rms_error_after_settle", "iae_after_settle",
                      "ise_after_settle", "steady_state_error")
STEADY_FRACTION = 0.1
DECAYING = 1e-9          # a pole decays when Re < -DECAYING·(1 + |λ|)
SET_IT = "set the settle time with --settle-time SECONDS (settle_time= from Python)"


def settling_multiple(k: int, level: float = SETTLED) -> float:
    """The s > k − 1 where e^(−s)·Σ_(i<k) s^i/i! (decreasing there) falls to ``level``."""
    def tail(s):
        return math.exp(-s) * sum(s ** i / math.factorial(i) for i in range(k))
    lo, hi = float(k - 1), float(k - 1) + 1.0
    while tail(hi) > level:
        lo, hi = hi, 2 * hi
    for _ in range(100):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if tail(mid) > level else (lo, mid)
    return hi


def linearised(model, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, C) of the baseline closed loop x' = f + g1 α + g2 w, y = h linearised at
    (x0, t = 0) at the parameters ``p`` (plant's, then the design's): the Jacobians of its
    right-hand side and of the output by x (NaN or inf where not defined there)."""
    dae = model._daes["baseline"][0]
    jac = ca.Function("closed_loop_jacobian", [dae["t"], dae["x"], dae["p"]],
                      [ca.jacobian(dae["ode"], dae["x"]),
                       ca.jacobian(model.sx["y"], dae["x"])])
    a, c = (np.array(m)[:, :model.nx] for m in jac(0.0, model.initial_state(p), p))
    return a[:model.nx], c


def output_modes(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The eigenvalues of A the output y = C x sees: those of A on the quotient by its
    unobservable subspace (the null space of [C; CA; ...], which A maps into itself), e.g.
    without the zero dynamics a passive joint leaves at 0."""
    n = a.shape[0]
    blocks, row = [], c
    for _ in range(n):
        blocks.append(row)
        row = row @ a
    obs = np.vstack(blocks)
    _, sv, vh = np.linalg.svd(obs)
    rank = int(np.sum(sv > max(obs.shape) * np.finfo(float).eps * 1e3 * (sv[0] if sv.size
                                                                        else 0.0)))
    basis = vh[:rank]                    # orthonormal rows spanning the observable part
    return np.linalg.eigvals(basis @ a @ basis.T) if rank else np.zeros(0, complex)


def _decays(poles: np.ndarray) -> np.ndarray:
    return poles.real < -DECAYING * (1 + np.abs(poles))


def incomplete(a: np.ndarray, c: np.ndarray) -> str | None:
    """Why the default settle time cannot account for every mode the output error sees (the
    linearisation (A, C) is not finite at x0, or some of those modes do not decay: a saturated
    input or a marginal loop; the figures after settle then may hold the transient), else
    None.  Modes the output does not see (zero dynamics) do not count."""
    if not (np.isfinite(a).all() and np.isfinite(c).all()):
        return ("the baseline loop's linearisation at x0 is not finite, so the settle time "
                "counts the observer's rate alone")
    seen = output_modes(a, c)
    stuck = sorted(seen[~_decays(seen)], key=lambda v: (v.real, v.imag))
    if not stuck:
        return None
    listed = ", ".join(f"{v.real:.3g}" + (f"{v.imag:+.3g}j" if v.imag else "") for v in stuck)
    many = len(stuck) > 1
    return (f"{len(stuck)} mode{'s' if many else ''} of the baseline loop linearised at x0 "
            f"that the output sees do{'' if many else 'es'} not decay (poles {listed}: a "
            "saturated input, a marginal or an unstable loop), so the settle time counts the "
            "decaying modes alone")


def transient(model, p: np.ndarray, observer_rate: float) -> dict:
    """The default settle time and where it comes from (the summary's ``settle_time_rule``;
    its ``incomplete``, only when the rule cannot account for every mode the output sees,
    says why: :func:`incomplete`)."""
    a, c = linearised(model, p)
    # not defined at x0: the observer's rate alone rules
    poles = np.linalg.eigvals(a) if np.isfinite(a).all() else np.zeros(0, complex)
    decaying = poles[_decays(poles)]
    modes = np.concatenate([decaying, [-float(observer_rate)]])
    slowest = modes[np.argmax(modes.real)]
    k = int(np.sum(np.abs(modes - slowest) <= COINCIDE * abs(slowest)))
    sigma = float(-slowest.real)
    out = {"settle_time": settling_multiple(k) / sigma,
           "rule": "the 2 % settling time of the slowest mode (decay rate sigma, repeated k "
                   "times): s/sigma with exp(-s)*sum(s^i/i!, i < k) = 0.02",
           "observer_rate": float(observer_rate),
           "slowest_rate": sigma, "slowest_multiplicity": k,
           "closed_loop_poles": [[float(v.real), float(v.imag)] for v in
                                 sorted(poles, key=lambda v: (v.real, v.imag))],
           "closed_loop_poles_at": "the baseline alpha alone, linearised at x0 and t = 0",
           "not_decaying": int(poles.size - decaying.size)}
    why = incomplete(a, c)
    if why is not None:
        out["incomplete"] = f"{why}: {SET_IT}"
    return out


def steady_start(grid: np.ndarray, settle_time: float) -> float:
    """Where the steady-state window starts: the last tenth of the run, not before settling."""
    return max(float(settle_time), float(grid[-1]) * (1.0 - STEADY_FRACTION))


def trapezoid_weights(grid: np.ndarray, start: float) -> np.ndarray:
    """The weights of the trapezoid rule over the samples at t ≥ ``start`` (0 before it)."""
    w = np.zeros(grid.size)
    idx = np.flatnonzero(grid >= start)
    if idx.size > 1:
        d = np.diff(grid[idx])
        w[idx] = np.r_[d, 0.0] / 2 + np.r_[0.0, d] / 2
    return w


def error_figures(ops, grid: np.ndarray, err, settle_time: float) -> list:
    """(IAE, ISE, the steady-state error) of the output error ``err`` (a row per output: its
    norm ‖e‖₂ per sample): ∫|e| dt and ∫e² dt over t ≥ ``settle_time`` (trapezoids), and the
    peak |e| over the steady window (:func:`steady_start`)."""
    norm = ops.colnorm(err)
    w = ops.row(trapezoid_weights(grid, settle_time))
    steady = ops.row((grid >= steady_start(grid, settle_time)).astype(float))
    return [ops.sum(norm * w), ops.sum(norm * norm * w), ops.max(norm * steady)]


def windows(t_final: float, settle_time: float, estimation_settle_time: float,
            grid: np.ndarray) -> dict:
    """Every figure's window [start, end] in seconds (None: no sample falls in it)."""
    end = float(t_final)
    after = [float(settle_time), end] if settle_time < end else None
    est = [float(estimation_settle_time), end] if estimation_settle_time <= end else None
    return {"peak_error": [0.0, end], "final_error": [end, end],
            "peak_error_after_settle": after, "rms_error_after_settle": after,
            "iae_after_settle": after, "ise_after_settle": after,
            "steady_state_error": after and [steady_start(grid, settle_time), end],
            "peak_estimation_error": est, "peak_input": [0.0, end]}


def peak_input(u: np.ndarray) -> list:
    """max_t |u_i| per input over the whole run (the start's kick included: what an actuator
    must deliver)."""
    u = u.reshape(u.shape[0], -1)
    return [float(v) for v in np.max(np.abs(u), axis=0)]
