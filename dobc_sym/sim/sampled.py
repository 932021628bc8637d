"""Sampled-time simulation: the observer discretized (lowpass, euler, rk4, …; see
:mod:`dobc_sym.design.discrete`) and run at a sample time, the plant exact between samples
under zero-order hold of the input.
"""
from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from ..casadi_design import plant_rhs, to_casadi
from ..codegen.casadi import Translator, bind_all
from ..design.discrete import discretization, observer_update, vector_step_limit
from ..errors import DerivationError, ModelError
from ..model.controller import clipped
from .continuous import Run, _Model
from . import noise
from .measure import SimulationWarning
from .scenario import DEFAULT_MAX_SAMPLES, T, Scenario, check_size, scenario_for


class EulerStepWarning(SimulationWarning):
    """A forward-Euler observer was asked for a sample time above its stability limit
    c/(|p0|·n_max) (c = 2, the euler entry's step limit in the registry)."""


def simulate_sampled(design, dt: float, method: str = "lowpass", scenario: Scenario | None = None,
                     *, feedback: bool = True, params=None,
                     max_samples: int = DEFAULT_MAX_SAMPLES, law: str | None = None,
                     **overrides) -> Run:
    """The observer run at sample time ``dt`` with ``method`` (see :mod:`dobc_sym.design.discrete`),
    the plant exact between samples under zero-order hold of u, the control computed at each
    sample: u_k = α(x_k, r_k) + β(x_k)·ŵ_k with ``feedback``, else α alone (the observer then
    runs open loop).  ``params`` replaces the design's parameter vector (p0 last).  A run of
    more than ``max_samples`` samples (at ``dt``, or at the scenario's output dt) is refused.
    ``law`` = "pid" or "ladrc" runs that compared law instead (:mod:`.baselines`: its state
    by its exact zero-order-hold discretization; ``method`` and ``feedback`` then unused)."""
    scenario = scenario_for(design, scenario, overrides)
    if not dt > 0:
        raise ModelError(f"dt must be positive, not {dt}")
    check_size(scenario, max_samples, dt=dt)
    check_size(scenario, max_samples)
    p = np.asarray(design.default_params() if params is None else params, dtype=float)
    if law is not None:
        return _compared(design, dt, law, scenario, p)
    return _loop(design, dt, method, scenario, feedback, p)


def _plant_step(model: _Model, dt: float, n_params: int) -> ca.Function:
    """The true plant over one sample interval, u held and w(t0 + tau): an integrator of x
    with p = [u, t0, the design's parameter vector] (the plant at its first entries)."""
    sys_, sig = model.design.system, model.sig
    xs, u = ca.SX.sym("x", len(sys_.states)), ca.SX.sym("u", sig.m)
    tau, t0, pc = ca.SX.sym("tau"), ca.SX.sym("t0"), ca.SX.sym("p", n_params)
    tp = Translator({**dict(zip(sys_.states, ca.vertsplit(xs))),
                     **dict(zip(sys_.parameters, ca.vertsplit(pc)[:model.n_par]))})
    dae = {"x": xs, "p": ca.vertcat(u, t0, pc), "t": tau,
           "ode": plant_rhs(tp, sys_, sig, u, model.w_fn(t0 + tau, pc))}
    return ca.integrator("plant_step", "cvodes", dae, 0.0, dt,
                         {"reltol": model.scenario.rtol, "abstol": model.scenario.atol,
                          "disable_internal_warnings": True, "show_eval_warnings": False})


def _compared(design, dt: float, tag: str, scenario: Scenario, p: np.ndarray) -> Run:
    """:func:`simulate_sampled` of the compared law ``tag`` (:func:`.baselines.sampled_run`)."""
    from .baselines import law_named, sampled_run
    model = _Model(design, scenario)      # checks the controller and x0
    law = law_named(design, scenario, tag)
    return sampled_run(model, law, dt, _plant_step(model, dt, p.size), p)


def _step_warning(design, entry, dt: float, p: np.ndarray) -> None:
    """An EulerStepWarning when ``dt`` is at or past the step limit of ``entry`` on ``design``:
    a scalar observer's forward Euler c/(|p0|·n_max) (p0 the run's, the last of ``p``), a
    vector observer's certified ``disc_radius``·2λ0/ν², an exosystem observer's (#22)
    :func:`dobc_sym.design.exo_discrete.step_limit` (lowpass has none)."""
    if design.exosystem is not None:
        from ..design.exo_discrete import step_limit as exo_limit
        limit, why = exo_limit(design, entry)
        said = (lambda: f"{entry.title} on the exosystem observer is certified to contract only "
                        f"for dt < {limit:.6g} ({why})")
    elif design.gain.scalar:
        c = entry.step_limit if entry.name == "euler" else None
        limit = None if c is None else c / (abs(p[-1]) * float(design.n_max))
        said = (lambda: f"forward Euler on the observer is unstable for dt >= {c:g}/(|p0| n_max) "
                        f"= {limit:.6g}")
    else:
        limit = vector_step_limit(design, entry)
        said = (lambda: f"{entry.title} on the vector observer is certified to contract only for "
                        f"dt < {entry.disc_radius:g}·2·lambda0/nu^2 = {limit:.6g}")
    if limit is not None and dt >= limit:
        warnings.warn(f"{said()}; dt = {dt:g}", EulerStepWarning, stacklevel=4)


def _loop(design, dt: float, method: str, scenario: Scenario, feedback: bool,
          p: np.ndarray) -> Run:
    """:func:`simulate_sampled`'s loop for every shape: z of size q (S for an exosystem design,
    #22), ŵ and w of size q, u of size m, the registry's update (a vector lowpass solves
    (I + dt·P0·D̄) ŵ_next = rhs at each sample, an exosystem lowpass forms e^G); a scalar
    design's run holds one number per sample (its q = m = 1 squeezed)."""
    upd = observer_update(design, method)      # first: a method not built is a one-line error
    _step_warning(design, discretization(method), dt, p)
    model = _Model(design, scenario)      # checks the controller and x0
    sys_, sig = design.system, model.sig
    nx, q, m, nz = len(sys_.states), sig.q, sig.m, sig.nz
    xs, xp = ca.SX.sym("x", nx), ca.SX.sym("x_prev", nx)
    z, u, h = ca.SX.sym("z", nz), ca.SX.sym("u", m), ca.SX.sym("dt")
    pc = ca.SX.sym("p", p.size)
    tr = Translator({**dict(zip(sys_.states, ca.vertsplit(xs))),
                     **dict(zip(upd.previous, ca.vertsplit(xp))),
                     **dict(zip(design.param_symbols, ca.vertsplit(pc))),
                     **dict(zip(sig.z, ca.vertsplit(z))), upd.dt: h})
    bind_all(tr, sig.inputs, u)
    if upd.exponent is not None:         # the exosystem's low-pass: e^G at each sample
        step = _exponential_step(design, upd, tr, [xp, xs, z, u, h, pc])
    elif upd.matrix is not None:         # lowpass: solve (I + dt M) w_hat_next = rhs
        A = ca.vertcat(*[ca.horzcat(*[tr(upd.matrix[i, j]) for j in range(q)])
                         for i in range(q)])
        w_next = ca.solve(A, tr.vector(tuple(upd.rhs), "the low-pass right-hand side"))
        z_next = w_next - tr.vector(tuple(design.p), "p")
        step = ca.Function("step", [xp, xs, z, u, h, pc], [z_next])
    else:
        z_next = upd.z_next if isinstance(upd.z_next, tuple) else (upd.z_next,)
        step = ca.Function("step", [xp, xs, z, u, h, pc], [tr.vector(z_next, "z_next")])
    fns = to_casadi(design, applied=False)    # the law as commanded: clamped below, after ff
    law, estimate = fns["control"], fns["disturbance_estimate"]
    n_par = model.n_par
    t0 = ca.SX.sym("t0")
    plant = _plant_step(model, dt, p.size)
    tr_ref = Translator({T: t0, **dict(zip(sys_.parameters, ca.vertsplit(pc)[:n_par]))})
    ref_fn = ca.Function("r", [t0, pc], [ca.vertcat(*[tr_ref(r) for r in scenario.references])
                                         if scenario.references else ca.SX(0, 1)])
    steps = max(1, int(round(scenario.t_final / dt)))
    ts = np.arange(steps + 1) * dt
    X, Z, WH = np.zeros((steps + 1, nx)), np.zeros((steps + 1, nz)), np.zeros((steps + 1, q))
    W, U = np.zeros((steps + 1, q)), np.zeros((steps + 1, m))
    x = np.asarray(scenario.x0, float)
    N = noise.samples(scenario, steps + 1, nx)     # what the observer and the law read: x + N
    zk = -np.array(model.p_fn(x + N[0], p, np.zeros(nx))).ravel()   # ŵ_0 = 0 (ξ̂_0 = 0)
    for k in range(steps + 1):
        X[k], Z[k] = x, zk
        xm = x + N[k]
        WH[k] = np.array(estimate(xm, zk, p)).ravel()
        W[k] = np.array(model.w_fn(ts[k], p)).ravel()
        r = np.array(ref_fn(ts[k], p)).ravel()
        U[k] = clipped(sys_, np.array(law(xm, WH[k] if feedback else np.zeros(q), r, p)).ravel()
                       + _ff(model, ts[k], xm, p))
        if k == steps:
            break
        try:
            x_new = plant(x0=x, p=np.concatenate([U[k], [ts[k]], p]))["xf"].full().ravel()
        except RuntimeError:
            raise DerivationError(f"the plant diverged at t = {ts[k]:g}") from None
        zk = np.array(step(xm, x_new + N[k + 1], zk, U[k], dt, p)).ravel()
        x = x_new
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(zk))):
            raise DerivationError(f"the sampled loop diverged at t = {ts[k + 1]:g}")
    P2 = np.concatenate([p[:n_par], p])
    out = model.outputs["dobc"].map(ts.size)(ts.reshape(1, -1), X.T, Z.T,
                                             np.tile(P2.reshape(-1, 1), (1, ts.size)), N.T)
    err = np.array(out[3]).T
    if design.exosystem is None and design.gain.scalar:    # one number per sample
        Z, W, WH, U, err = (a.ravel() for a in (Z, W, WH, U, err))
    return Run(t=ts, x=X, z=Z, w=W, w_hat=WH, u=U, error=err)


def _exponential_step(design, upd, tr, args):
    """The exosystem low-pass step (:mod:`dobc_sym.design.exo_discrete`): G, ξ̂_k and K φ(x)
    by CasADi, then ξ̂_next from e^G (scipy) and z_next = ξ̂_next − K φ(x); called as the
    CasADi step is, returning z_next."""
    from ..design.exo_discrete import lowpass_next
    S = len(upd.xi)
    G = ca.vertcat(*[tr(e) for e in upd.exponent])          # row by row
    parts = ca.Function("exo_lowpass", args, [G, tr.vector(upd.xi, "xi"),
                                              tr.vector(tuple(design.p), "p")])

    def step(*values):
        g, xi, px = (np.array(v).ravel() for v in parts(*values))
        return lowpass_next(g.reshape(S + 1, S + 1), xi) - px
    return step


def _ff(model: _Model, t: float, x: np.ndarray, p: np.ndarray):
    """What the reference derivatives the model does not list add to the law at (t, x)
    (:mod:`.references`), one per input (0 when none is missing)."""
    if model.feedforward is None:
        return 0.0
    return np.array(model.feedforward(t, x, p)).ravel()
