"""What a run is measured by, one definition for a single simulation and a Monte-Carlo batch:
the output error (peak, peak and RMS after a settling time), the estimation error |w − ŵ|
against the bound (7), the largest |x_i| (divergence) and how far the states left the model's
[domain] box.  The reductions are one CasADi Function over a run's trajectory, so a batch
evaluates them inside its threaded map and a single run calls the same Function once.
"""
from __future__ import annotations

import functools
import warnings

import casadi as ca
import numpy as np

from ..errors import ModelError
from .metrics import error_figures

# a run diverged when its integration failed, a value is not finite, or some |x_i| grew beyond
# this many times its scale (:func:`nominal_scales`: :func:`divergence_scale`, the nominal peak
# or a floor, or :func:`problem_size` for a state a nominal run blew up)
DEFAULT_DIVERGENCE_FACTOR = 100.0
RELATIVE_FLOOR = 0.01          # a state without a [domain] is judged against at least this
                               # fraction of the largest nominal peak (:func:`divergence_scale`)
ENVELOPE_POINTS = 301          # samples of the error kept per run for the envelope (figure)
BOUND_TOLERANCE = 1e-6         # relative: the integration error allowed on the bound (7)

# the entries of the first output of :func:`reduce_fn`, in order
STATS = ("peak_error", "peak_error_after_settle", "rms_error_after_settle",
         "peak_estimation_error", "domain_excess", "iae_after_settle", "ise_after_settle",
         "steady_state_error")


class SimulationWarning(UserWarning):
    """Something about a simulated run the caller should see (it still returned)."""


class DivergenceWarning(SimulationWarning):
    """A closed loop diverged: a state grew far beyond what the nominal runs reach."""


class DomainWarning(SimulationWarning):
    """A run left the [domain] box over which n0 (and so the bound (7)) is certified."""


class SettleTimeWarning(SimulationWarning):
    """The default settle time could not account for every mode the output sees (some do not
    decay at x0): the figures after it may hold the transient (#31 item 2)."""


def quiet_numpy(fn):
    """``fn`` with numpy's overflow and invalid-value warnings off: a run that blew up holds
    inf and NaN, and says so itself (a :class:`DivergenceWarning`, its figures null), not as
    numpy's RuntimeWarnings with source lines (#31 item 3).  For what measures a run, never
    for what warns itself (the frame would move its ``stacklevel``)."""
    @functools.wraps(fn)
    def quiet(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore"):
            return fn(*args, **kwargs)
    return quiet


def check_settle_time(value, t_final: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"settle_time must be a number, not {type(value).__name__}")
    if not 0 <= value < t_final:
        raise ModelError(f"settle_time must be in [0, t_final = {t_final:g}), not {value}")
    return float(value)


def envelope_index(samples: int) -> np.ndarray:
    return np.unique(np.linspace(0, samples - 1, min(samples, ENVELOPE_POINTS)).round()
                     ).astype(int)


class _Ops:
    """The few array operations the measures need, for CasADi (a batch, inside its map) and
    for numpy (a single run, from its arrays): one definition of each measure serves both."""

    def __init__(self, max, abs, sqrt, sumsqr, maximum, row, rows, sum, colnorm):
        self.max, self.abs, self.sqrt, self.sumsqr, self.maximum, self.row = (
            max, abs, sqrt, sumsqr, maximum, row)
        self.rows = rows      # a row repeated k times (numpy broadcasts it instead)
        self.sum, self.colnorm = sum, colnorm     # colnorm: ‖column‖₂ per sample (a row)


CASADI = _Ops(ca.mmax, ca.fabs, ca.sqrt, ca.sumsqr, ca.fmax, lambda v: ca.DM(v).T,
              lambda v, k: ca.repmat(v, k, 1), ca.sum2, lambda v: ca.sqrt(ca.sum1(v ** 2)))
NUMPY = _Ops(np.max, np.abs, np.sqrt, lambda v: np.sum(np.square(v)), np.maximum,
             lambda v: v, lambda v, k: v, np.sum,
             lambda v: np.sqrt(np.sum(np.square(np.atleast_2d(v)), axis=0)))


@quiet_numpy
def measures(ops: _Ops, design, grid: np.ndarray, err, est, X, settle_time: float,
             estimation_settle_time: float) -> tuple[list, list]:
    """(the :data:`STATS`, max_t |x_i| per state) of one run: ``err`` = h(x) − reference and
    ``est`` = w − ŵ on ``grid``, ``X`` the states (nx × samples).  domain_excess is the largest
    distance outside the [domain] box (≤ 0 inside it; −1 when the model has no box).  For a
    vector model ``err`` has a row per output (the peaks are over all of them, the RMS, IAE,
    ISE and steady-state error are those of ‖err‖₂: :func:`.metrics.error_figures`) and
    ``est`` is ‖w − ŵ‖₂ per sample."""
    after = ops.row((grid >= settle_time).astype(float))
    outputs = err.shape[0] if len(err.shape) == 2 and err.shape[0] > 1 else 1
    if outputs > 1:
        after = ops.rows(after, outputs)
    settled = ops.row((grid >= estimation_settle_time).astype(float))
    count = max(1.0, float(np.sum(grid >= settle_time)))
    stats = [ops.max(ops.abs(err)), ops.max(ops.abs(err) * after),
             ops.sqrt(ops.sumsqr(err * after) / count), ops.max(ops.abs(est) * settled)]
    dom = design.system.domain
    excess = -1.0
    for i, s in enumerate(design.system.states):
        if s in dom:
            lo, hi = (float(v) for v in dom[s])
            excess = ops.maximum(excess, ops.max(ops.maximum(lo - X[i, :], X[i, :] - hi)))
    stats.append(excess)
    stats.extend(error_figures(ops, grid, err, settle_time))
    return stats, [ops.max(ops.abs(X[i, :])) for i in range(X.shape[0])]


EXPAND_SAMPLES = 20_000    # the measures of a run on a grid up to this long are one SX Function


def observed_map(model, per_run: bool = False) -> ca.Function:
    """h(x) and w_hat of ``model`` (a continuous._Model) over the output grid (X: nx×N,
    Z: 1×N, p shared; w_hat reads the measured states, the noise a constant, or with
    ``per_run`` a fourth input: nx×N, the run's own), for the batch's measures; built on
    first use."""
    key = ("observed", per_run)
    if key not in model._fns:
        N = model.grid.size
        mapped = model.observed.map(f"{model.design.name}_observed_map", "serial", N, [2], [])
        # one SX Function up to EXPAND_SAMPLES (a serial map's per-call cost is most of its
        # time); MX above (expanding a long grid costs more than it saves)
        sym = ca.SX if N <= EXPAND_SAMPLES else ca.MX
        X, Z, p = (sym.sym(k, *shape) for k, shape in
                   (("X", (model.nx, N)), ("Z", (model.sig.nz, N)), ("p", (model.n_params, 1))))
        noise_in = [sym.sym("n", model.nx, N)] if per_run else []
        noise_dm = noise_in[0] if per_run else ca.DM(model.noise_values.T)
        mapped = ca.Function(mapped.name(), [X, Z, p, *noise_in],
                             mapped(X, Z, p, noise_dm))
        model._fns[key] = mapped
    return model._fns[key]


def reduce_fn(model, settle_time: float, estimation_settle_time: float,
              per_run: bool = False) -> ca.Function:
    """(X: nx×N states, Z: nz×N observer state (q, or S of an exosystem observer: #22), p
    [, the run's measurement noise nx×N with ``per_run``]) -> (the :data:`STATS` of the run,
    its output error at :func:`envelope_index` (a column; a vector model's ‖h(x) − r‖₂ per
    sample), max_t |x_i| per state), in CasADi."""
    grid, nx = model.grid, model.nx
    X, Z = ca.MX.sym("X", nx, grid.size), ca.MX.sym("Z", model.sig.nz, grid.size)   # nz: #22
    p = ca.MX.sym("p", model.n_params)
    extra = [ca.MX.sym("n", nx, grid.size)] if per_run else []
    y_ref, w = (ca.DM(v) for v in model.signals())
    y, w_hat = observed_map(model, per_run)(X, Z, p, *extra)
    err = y - y_ref
    est = w - w_hat
    if model.sig.vector:
        est = ca.sqrt(ca.sum1(est ** 2))        # ‖w − ŵ‖₂ per sample
    stats, peaks = measures(CASADI, model.design, grid, err, est, X, settle_time,
                            estimation_settle_time)
    env = err[:, list(envelope_index(grid.size))]
    if model.sig.vector:
        env = ca.sqrt(ca.sum1(env ** 2))         # ‖h(x) − r‖₂ per sample
    env = env.T   # a column: a map stacks runs side by side
    return ca.Function(f"{model.design.name}_measure", [X, Z, p, *extra],
                       [ca.vertcat(*stats), env, ca.vertcat(*peaks)])


def divergence_scale(peaks: np.ndarray, design=None) -> np.ndarray:
    """Per state, the size its |x_i| is judged against (a run diverged above ``factor`` times
    it): the larger of its nominal peak (``peaks``: the nominal runs × states) and a floor from
    the state's own scale — the extent max(|lower|, |upper|) of its [domain] interval, or, for a
    state without one, :data:`RELATIVE_FLOOR` times the largest nominal peak of all states (1 if
    every state stays at 0), so that with the default factor 100 no state is said to diverge
    while it stays within the largest nominal peak.

    The floor keeps the test meaningful at any scale: a state that barely moves in the nominal
    run (the joint rates of an arm held at rest, peaks of 1e-9 rad/s) would otherwise make every
    perturbed run "diverge" at a fraction of a rad/s."""
    scale = np.max(np.atleast_2d(peaks), axis=0)
    top = float(scale.max()) if scale.size and np.isfinite(scale).all() else 0.0
    floor = np.full(scale.shape, RELATIVE_FLOOR * top if top > 0 else 1.0)
    system = getattr(design, "system", None)
    domain = getattr(system, "domain", None) or {}
    for i, x in enumerate(getattr(system, "states", ())):
        extent = max(abs(float(b)) for b in domain[x]) if x in domain else 0.0
        if np.isfinite(extent) and extent > 0:
            floor[i] = extent
    return np.where(np.isfinite(scale), np.maximum(scale, floor), floor)


def problem_size(design, x0, signals) -> float:
    """The size a state that a nominal run blew up is judged against (:func:`blown_up`; the
    nominal runs cannot be their own yardstick there): the largest of |x0_i|, the references'
    and the disturbance's magnitudes over the run (``signals``: y_ref(t) and w(t) on the output
    grid) and the extents max(|lower|, |upper|) of the [domain] intervals; 1 if all are 0."""
    domain = design.system.domain
    parts = [np.abs(np.asarray(x0, float)).ravel(),
             *(np.abs(np.asarray(v, float)).ravel() for v in signals),
             np.array([abs(float(b)) for bounds in domain.values() for b in bounds])]
    values = np.concatenate(parts)
    values = values[np.isfinite(values)]
    top = float(values.max()) if values.size else 0.0
    return top if top > 0 else 1.0


def blown_up(x: np.ndarray, size: float, factor: float) -> np.ndarray:
    """Per state of one run (``x``: samples × states), whether the run blew it up: at the run's
    end |x_i| is above ``factor`` times ``size`` (:func:`problem_size`) and above twice its
    largest value over the run's first half, far beyond anything the scenario or the model
    states and still growing.  x' = x/2 from x0 = 0.01 over 60 s ends at 1.07e11, e^15 times
    its first half; a stable loop is not blown up however large its states get on the way (a
    fast triple integrator's acceleration peaks at 144 and ends near 0; a slow loop that a
    disturbance of 1 holds at x1 = 125 ends where its first half did)."""
    x = np.abs(np.asarray(x, float))
    if x.shape[0] < 2:
        return np.zeros(x.shape[1:], bool)
    end, first = x[-1], np.max(x[:(x.shape[0] + 1) // 2], axis=0)
    with np.errstate(invalid="ignore"):
        return np.isfinite(end) & (end > factor * size) & (end > 2 * first)


def nominal_scales(runs: dict, peaks: np.ndarray, design, size: float, factor: float
                   ) -> tuple[dict, np.ndarray]:
    """The scales of the nominal runs (``runs``: tag -> their trajectories, samples × states;
    ``peaks``: their max_t |x_i|, one row each): (per nominal run, for every other run).  A
    state is judged against :func:`divergence_scale` of the nominal peaks, except a state a
    nominal run blew up (:func:`blown_up`): in that run, and in every other run (a perturbed
    plant's, a compared law's), it is judged against ``size``, since that run is no yardstick."""
    base = divergence_scale(peaks, design)
    blown = {tag: blown_up(x, size, factor) for tag, x in runs.items()}
    per_run = {tag: np.where(b, size, base) for tag, b in blown.items()}
    return per_run, np.where(np.any(list(blown.values()), axis=0), size, base)


def diverged(stats: np.ndarray, peaks: np.ndarray, scale: np.ndarray, factor: float
             ) -> np.ndarray:
    """Per run (rows of ``stats`` and ``peaks``): failed (non-finite), or some |x_i| above
    ``factor`` times its ``scale``."""
    stats, peaks = np.atleast_2d(stats), np.atleast_2d(peaks)
    bad = ~np.isfinite(stats).all(axis=1) | ~np.isfinite(peaks).all(axis=1)
    with np.errstate(invalid="ignore"):
        return bad | (peaks > factor * scale).any(axis=1)


def check_factor(value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 1:
        raise ModelError(f"divergence_factor must be a number above 1, not {value!r}")
    return float(value)


def warn_run(design, label: str, stats: np.ndarray, peaks: np.ndarray, scale: np.ndarray,
             factor: float, *, stacklevel: int = 3) -> tuple[bool, bool | None]:
    """Warn when one run diverged or left the domain; return (diverged, left_domain)."""
    names = [s.name for s in design.system.states]
    div = bool(diverged(stats, peaks, scale, factor)[0])
    if div and not np.isfinite(peaks).all():     # its integration failed, or a value is not finite
        warnings.warn(f"the closed loop {label} diverged: its integration failed or a value is "
                      "not finite (the run's samples after the last one reached are NaN)",
                      DivergenceWarning, stacklevel=stacklevel)
    elif div:
        i = int(np.argmax(peaks / scale))
        warnings.warn(f"the closed loop {label} diverged: |{names[i]}| reached {peaks[i]:.3g}, "
                      f"more than {factor:g} times its scale {scale[i]:.3g} (the nominal runs' "
                      "peak, or where a nominal run blew it up the largest of x0, the "
                      "references, the disturbance and the [domain] extents: see "
                      "nominal_scales)",
                      DivergenceWarning, stacklevel=stacklevel)
    if not design.system.domain:
        return div, None
    excess = float(stats[STATS.index("domain_excess")])
    left = not excess <= 0          # nan (a failed run) counts as having left
    if left and not div and domain_matters(design):
        warnings.warn(f"the run {label} left the [domain] box by {excess:.3g} (the design is "
                      "certified only inside it)", DomainWarning, stacklevel=stacklevel)
    return div, left


def domain_matters(design) -> bool:
    """Whether a certificate of the design holds only over the [domain] box: n(x) (n0, and so
    the bound (7)) or the input gain of the baseline depends on the state."""
    states = set(design.system.states)
    gains = [g for g in (design.n, getattr(design, "input_gain", None)) if g is not None]
    return any(getattr(g, "free_symbols", set()) & states for g in gains)
