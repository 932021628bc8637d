"""The laws a DOBC is compared with in the same scenario (#24 item 7): ``[simulation] compare``.

``baseline`` is α alone (the run every simulation has); this module adds two laws a user would
pick instead, each tuned to the same closed-loop bandwidth as the design's baseline:

* ``pid``: integral action on the output error.  The design's baseline closes the output's chain
  y^(r) = … as s^r + c_(r−1) s^(r−1) + … + c0 (its coefficients, or for a given α those of its
  linearisation at the operating point); the PID places the poles of the linearised plant's
  chain y^(r) = a·(y, …, y^(r−1)) + b0·u with the PID at those r poles plus −ω_c for the
  integrator, ω_c = c0^(1/r) (the geometric mean of the poles' moduli: the same static
  stiffness).  r = 1: u = ū + kp·e + ki·∫e; r = 2: u = ū + kp·e + ki·∫e − kd·L_f h(x) (the
  derivative of the measured chain, not of the error: no derivative kick); r > 2 is refused.
* ``ladrc``: linear ADRC (Gao, ACC 2003): an extended state observer of order r + 1 with its
  poles all at −ω_o, u = (y_d^(r) + Σ k_i (y_d^(i) − ẑ_(i+1)) − ẑ_(r+1))/b0 with the
  controller's poles all at −ω_c; defaults ω_c = c0^(1/r), ω_o = 4·ω_c, b0 = L_g1 L_f^(r−1) h
  at the operating point.

The operating point is the controller's ``equilibrium`` (else the scenario's x0, which must then
be an equilibrium), with the input ū that holds it.  Each law's own state ξ obeys
ξ̇ = F ξ + G v (v its measured signals); the sampled simulation runs it by its exact
zero-order-hold discretization (ξ_(k+1) = Φ ξ_k + Γ v_k, [Φ Γ] from one matrix exponential),
never Euler.  Only models with one input and one output are compared (a vector model is
refused).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np
import sympy as sp

from ..casadi_design import clamp, plant_rhs
from ..codegen.casadi import Translator
from ..design.signals import signals
from ..errors import DerivationError, ModelError
from ..model.controller import derivative_name
from .measure import NUMPY, STATS, measures, warn_run
from .result import Run
from . import noise
from .scenario import T, LadrcOptions, nearest_derivative

#: the laws ``compare`` may name, with the words of the figure and the report
LABELS = {"baseline": "baseline α alone", "pid": "PID", "ladrc": "linear ADRC"}
EQUILIBRIUM_TOLERANCE = 1e-6   # |f + g1 ū| at the operating point, relative: a rounded x0 holds
OBSERVER_FACTOR = 4.0      # the default ω_o = OBSERVER_FACTOR·ω_c (Gao 2003: 3 to 5)
PID_RULE = ("the linearised plant's output chain y^(r) = a·(y, ..., y^(r-1)) + b0·u with the PID "
            "has its poles at the baseline's r poles and at -omega_c for the integrator, "
            "omega_c = c0^(1/r) (c0 the constant coefficient of the baseline's closed loop)")
LADRC_RULE = ("extended state observer of order r+1 with its poles at -observer_bandwidth, "
              "controller poles at -controller_bandwidth (default c0^(1/r)), default "
              f"observer_bandwidth = {OBSERVER_FACTOR:g}*controller_bandwidth, default b0 = "
              "L_g1 L_f^(r-1) h at the operating point (Gao 2003)")


def compared(scenario) -> tuple:
    """The laws the scenario compares beyond the DOBC and α alone (pid, ladrc), in order."""
    return tuple(k for k in scenario.compare if k != "baseline")


# --------------------------------------------------------------------------- the plant's chain

@dataclass(frozen=True)
class Operating:
    """What the laws are tuned from, at the operating point and the model's parameter values."""

    r: int                      # the input relative degree
    chain: tuple                # y, L_f h, ..., L_f^(r−1) h (sympy, over states and parameters)
    point: tuple                # the operating point x̄
    u_bar: float                # the input that holds it
    b0: float                   # L_g1 L_f^(r−1) h at x̄
    a: np.ndarray | None        # y^(r) ≈ a·(chain − chain(x̄)) + b0·(u − ū) near x̄ (a PID's)
    c: np.ndarray               # the baseline's closed loop: c0 .. c(r−1)

    @property
    def poles(self) -> np.ndarray:
        return np.roots([1.0, *self.c[::-1]])

    @property
    def bandwidth(self) -> float:
        """ω_c = c0^(1/r): (s + ω_c)^r has the baseline's constant coefficient."""
        return float(self.c[0]) ** (1.0 / self.r)


def _refuse(law: str, why: str) -> ModelError:
    """The one-line error of a law that cannot be tuned for this model."""
    return ModelError(f"compare: {law}: {why}", field="simulation.compare")


def operating(design, law: str, x0=None) -> Operating:
    """The plant's output chain and the baseline's closed loop at the operating point: the
    controller's ``equilibrium``, else ``x0`` (the scenario's start), else the origin — an
    equilibrium, with the input that holds it.  One input and one output only (the message
    says so for a vector model)."""
    sys_ = design.system
    if signals(design).vector:
        raise _refuse(law, "pid/ladrc need one input and one output (this model has "
                           f"{signals(design).m} inputs and {signals(design).q} outputs)")
    r, gain = design.input_relative_degree, design.input_gain
    if r is None or gain is None:
        raise _refuse(law, "the input does not reach the output h")
    if law == "pid" and r > 2:
        raise _refuse(law, f"the input relative degree is {r}: a PID needs 1 or 2 (use ladrc)")
    X, f, g1 = sp.Matrix(sys_.states), sp.Matrix(sys_.f), sp.Matrix(sys_.g1)
    lie = [sys_.h]
    for _ in range(r):
        lie.append((sp.Matrix([lie[-1]]).jacobian(X) * f)[0])
    point = tuple(sys_.equilibrium or (x0 if x0 is not None else [0] * len(sys_.states)))
    at = {**dict(sys_.parameter_values), **dict(zip(sys_.states, point))}
    f0, b = (np.array(v.xreplace(at), dtype=float).ravel() for v in (f, g1))
    u_bar = float(-(b @ f0) / (b @ b)) if b @ b > 0 else 0.0
    if not (np.isfinite(f0).all() and np.isfinite(b).all()) or np.abs(f0 + b * u_bar).max() > \
            EQUILIBRIUM_TOLERANCE * max(1.0, np.abs(f0).max()):
        raise _refuse(law, f"the operating point x = ({', '.join(f'{float(v):g}' for v in point)})"
                           " (the controller's equilibrium, else the scenario's x0) is not an "
                           "equilibrium: no input holds it; give [controller] equilibrium")
    b0 = float(gain.xreplace(at))
    if not (math.isfinite(b0) and b0 != 0):
        raise _refuse(law, f"the input gain L_g1 L_f^{r - 1} h is {b0:g} at the operating point")
    chain_rows = np.array(sp.Matrix(lie[:r]).jacobian(X).xreplace(at), dtype=float)
    a = None
    if law == "pid":          # the PID's gains need the plant's chain; the ADRC's only b0
        a = _on_chain(law, chain_rows, _gradient(lie[r] + gain * sp.Float(u_bar), X, at),
                      "the plant's y^(r)")
    return Operating(r, tuple(lie[:r]), tuple(float(v) for v in point), u_bar, b0, a,
                     _baseline_coefficients(design, law, lie, gain, X, at, chain_rows))


def _gradient(expr, X, at) -> np.ndarray:
    return np.array(sp.Matrix([expr]).jacobian(X).xreplace(at), dtype=float).ravel()


def _on_chain(law: str, rows: np.ndarray, grad: np.ndarray, what: str) -> np.ndarray:
    """The coefficients a with grad = a·rows (the gradient on the output chain's gradients),
    refused when the gradient has a part outside them (states the output chain does not see)."""
    a, *_ = np.linalg.lstsq(rows.T, grad, rcond=None)
    if np.abs(rows.T @ a - grad).max() > 1e-9 * max(1.0, np.abs(grad).max()):
        raise _refuse(law, f"{what} depends at the operating point on states outside the output "
                           "chain (h, L_f h, ...), the zero dynamics': it cannot be tuned on "
                           "the chain alone")
    return a


def _baseline_coefficients(design, law, lie, gain, X, at, rows) -> np.ndarray:
    """c0..c(r−1) of the baseline's closed loop s^r + …: a feedback-linearising design's, else
    −(the linearisation of y^(r) = L_f^r h + b·α on the chain), the references at rest."""
    if design.coefficients is not None:
        values = dict(design.system.parameter_values)
        return np.array([float((sp.Integer(0) + c).xreplace(values))
                         for c in design.coefficients])
    refs = {s: sp.Integer(0) for s in design.system.references}
    if design.system.references:
        refs[design.system.references[0]] = lie[0].xreplace(at)
    c = -_on_chain(law, rows, _gradient(lie[-1] + gain * design.alpha.xreplace(refs), X, at),
                   "the baseline's closed loop y^(r)")
    if not np.all(np.roots([1.0, *c[::-1]]).real < 0):
        raise _refuse(law, "the baseline's closed loop is not stable at the operating point: "
                           "no bandwidth to tune to")
    return c


# --------------------------------------------------------------------------- the laws

@dataclass(frozen=True)
class Law:
    """One compared law: its state ξ̇ = F ξ + G v, v = ``measured(y, u, e)``; the input
    ``control(ξ, chain, refs)`` (``chain`` the output chain y, …, y^(r−1) of the state,
    ``refs`` y_d, …, y_d^(r)); ``start(chain at x0)`` its initial state; ``tuning`` the
    JSON's record."""

    tag: str
    chain: tuple
    F: np.ndarray
    G: np.ndarray
    measured: Callable
    control: Callable
    start: Callable
    tuning: dict


def polynomial(poles) -> np.ndarray:
    """The real coefficients [d0, …, d(k−1)] of the monic ∏(s − p)."""
    return np.real(np.poly(np.asarray(poles, dtype=complex)))[::-1][:-1]


def pid_gains(a, b0: float, poles) -> dict:
    """kp, ki (and kd for r = 2) placing ``poles`` for y^(r) = a·(y, …) + b0·u under
    u = kp·e + ki·∫e − kd·y':  r = 1: s² + (b0 kp − a0) s + b0 ki;
    r = 2: s³ + (b0 kd − a1) s² + (b0 kp − a0) s + b0 ki."""
    d = polynomial(poles)
    gains = {"kp": (d[1] + a[0]) / b0, "ki": d[0] / b0}
    if len(a) == 2:
        gains["kd"] = (d[2] + a[1]) / b0
    return {k: float(v) for k, v in gains.items()}


def pid(op: Operating) -> Law:
    """The PID of :data:`PID_RULE` (r = 1 or 2: :func:`operating` refuses more)."""
    poles = np.append(op.poles, -op.bandwidth)
    g = pid_gains(op.a, op.b0, poles)

    def control(xi, chain, refs):
        u = op.u_bar + g["kp"] * (refs[0] - chain[0]) + g["ki"] * xi[0]
        return u - g["kd"] * chain[1] if op.r == 2 else u

    tuning = {"rule": PID_RULE, **g, "poles": _pairs(poles), **_shared(op)}
    return Law("pid", op.chain, np.zeros((1, 1)), np.ones((1, 1)), lambda y, u, e: ca.vertcat(-e),
               control, lambda chain0: np.zeros(1), tuning)


def ladrc_gains(r: int, wc, wo) -> tuple[list, list]:
    """(k0..k(r−1): (s + ω_c)^r = s^r + k(r−1) s^(r−1) + … + k0; l1..l(r+1): the observer's,
    (s + ω_o)^(r+1) = s^(r+1) + l1 s^r + … + l(r+1)).  r = 2: k = [ω_c², 2ω_c],
    l = [3ω_o, 3ω_o², ω_o³]."""
    k = [math.comb(r, i) * wc ** (r - i) for i in range(r)]
    l = [math.comb(r + 1, i) * wo ** i for i in range(1, r + 2)]
    return k, l


def eso_matrices(r: int, l: list, b0) -> tuple[list, list]:
    """The extended state observer ẑ' = F ẑ + G [y, u] as nested lists (numbers or sympy):
    F = A − L C (A the (r+1)×(r+1) shift, C = e1ᵀ), G = [L, b0·e_r]."""
    n = r + 1
    F = [[(1 if j == i + 1 else 0) - (l[i] if j == 0 else 0) for j in range(n)]
         for i in range(n)]
    G = [[l[i], b0 if i == r - 1 else 0] for i in range(n)]
    return F, G


def ladrc(op: Operating, options: LadrcOptions) -> Law:
    """The linear ADRC of :data:`LADRC_RULE`, ``options`` replacing its defaults."""
    r = op.r
    wc = options.controller_bandwidth or op.bandwidth
    wo = options.observer_bandwidth or OBSERVER_FACTOR * wc
    b0 = options.b0 if options.b0 is not None else op.b0
    k, l = ladrc_gains(r, wc, wo)
    F, G = eso_matrices(r, l, b0)

    def control(z, chain, refs):
        u0 = refs[r] + sum(k[i] * (refs[i] - z[i]) for i in range(r))
        return (u0 - z[r]) / b0

    tuning = {"rule": LADRC_RULE, "controller_bandwidth": float(wc),
              "observer_bandwidth": float(wo), "b0": float(b0),
              "controller_gains": [float(v) for v in k], "observer_gains": [float(v) for v in l],
              **_shared(op)}
    return Law("ladrc", op.chain, np.array(F, dtype=float), np.array(G, dtype=float),
               lambda y, u, e: ca.vertcat(y, u), control,
               lambda chain0: np.append(chain0, -b0 * op.u_bar), tuning)


def _pairs(values) -> list:
    return [[float(np.real(v)), float(np.imag(v))] for v in values]


def _shared(op: Operating) -> dict:
    return {"input_relative_degree": op.r, "operating_point": [v + 0.0 for v in op.point],
            "operating_input": op.u_bar + 0.0, "plant_b0": op.b0,
            "baseline_poles": _pairs(op.poles)}


def laws(design, scenario) -> list[Law]:
    """The compared laws of ``scenario`` for ``design`` (refused with one line when one cannot
    be tuned)."""
    return [law_named(design, scenario, tag) for tag in compared(scenario)]


def zero_order_hold(F: np.ndarray, G: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Φ = e^(F dt), Γ = ∫_0^dt e^(F τ) dτ G: ξ' = F ξ + G v exactly, v held over the sample."""
    import scipy.linalg  # deferred: only a sampled comparison needs it

    n, m = G.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = F, G
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


# --------------------------------------------------------------------------- the loop in CasADi

class Loop:
    """A law closed around the true plant in CasADi, over the scenario of ``model`` (a
    :class:`~.continuous._Model`, whose symbols ``model.sx`` it shares): the input
    u(t, x, ξ, p, n), the law's signals v(t, x, u, p, n), the right-hand side of [x, ξ].  The
    law reads the measured state x + n (n the scenario's measurement noise, 0 without): its
    output chain and y = h(x + n); the error it is judged by is the true h(x) − y_d."""

    def __init__(self, model, law: Law):
        sys_, sig, sx = model.design.system, model.sig, model.sx
        t, x, p_ctrl, nz = sx["t"], sx["x"], sx["p_ctrl"], sx["nz"]
        self.law, self.xi = law, ca.SX.sym("xi", law.F.shape[0])
        measured = dict(zip(sys_.states, ca.vertsplit(x + nz if model.scenario.noise else x)))
        nominal = dict(zip(sys_.parameters, ca.vertsplit(p_ctrl)[:model.n_par]))
        tm = Translator({**measured, **nominal})
        chain = [tm(c, "the output chain") for c in law.chain]
        refs = [Translator({T: t, **nominal})(e, "simulation.references")
                for e in reference_chain(model.design, model.scenario, len(law.chain) + 1)]
        u = applied(sys_, law.control(ca.vertsplit(self.xi), chain, refs))
        y, u_in = tm(sys_.h, "h"), ca.SX.sym("u_in")
        e = y - sx["y_ref"]
        plant = Translator({**dict(zip(sys_.states, ca.vertsplit(x))),
                            **dict(zip(sys_.parameters, ca.vertsplit(sx["p_plant"])))})
        self.p = p = ca.vertcat(sx["p_plant"], p_ctrl)
        self.rhs = ca.vertcat(plant_rhs(plant, sys_, sig, u, sx["w"]),
                              ca.mtimes(ca.DM(law.F), self.xi)
                              + ca.mtimes(ca.DM(law.G), law.measured(y, u, e)))
        self.u_fn = ca.Function("u", [t, x, self.xi, p, nz], [u])
        self.v_fn = ca.Function("v", [t, x, u_in, p, nz], [law.measured(y, u_in, e)])
        self.chain_fn = ca.Function("chain", [x, p, nz], [ca.vertcat(*chain)])
        self.out_fn = ca.Function("out", [t, x, self.xi, p, nz],
                                  [sx["w"], u, sx["y"] - sx["y_ref"]])

    def start(self, x0: np.ndarray, p: np.ndarray, n0: np.ndarray) -> np.ndarray:
        """The law's initial state from the output chain it reads at x0 (noise ``n0``): ξ0 = 0
        for the PID (its ū holds the operating point); the ESO starts on the chain with its
        extended state at −b0·ū, the total disturbance while ū holds the operating point."""
        return self.law.start(np.array(self.chain_fn(x0, p, n0)).ravel())


def applied(system, u: ca.SX) -> ca.SX:
    """The input the actuator applies: ``u`` clamped to the model's limits ([controller]
    u_min/u_max, #24 item 4; none, or infinite, leaves it as it is), so that the plant and the
    ESO get the same u.  (The PID has no anti-windup: its integral keeps the error's.)"""
    return clamp(system, u)


def reference_chain(design, scenario, count: int) -> list:
    """y_d, y_d', …: ``count`` expressions of t for the tracked reference (the first; 0
    without one): a listed derivative (yd_dot, …) as the scenario gives it, else the exact
    time derivative of the nearest lower one (:func:`~.scenario.nearest_derivative`)."""
    names = [r.name for r in design.system.references]
    if not names:
        return [sp.Integer(0)] * count
    given = dict(zip(names, scenario.references))
    return [given[names[0]]] + [
        given[derivative_name(names[0], i)] if derivative_name(names[0], i) in given
        else nearest_derivative(names[0], i, given, "simulation.references")
        for i in range(1, count)]


def continuous_run(model, law: Law, p: np.ndarray) -> Run:
    """One closed loop of ``law`` over the model's grid (CVODES, the DOBC's tolerances; with
    measurement noise one integration per held interval, as the DOBC's); a run whose
    integration fails keeps its samples up to the failure, NaN after it."""
    sx, loop, grid, nx = model.sx, Loop(model, law), model.grid, model.nx
    dae = {"x": ca.vertcat(sx["x"], loop.xi), "p": loop.p, "t": sx["t"], "ode": loop.rhs}
    model._daes[law.tag] = (dae, sx["opts"])
    name, noisy = f"{model.design.name}_{law.tag}", model.noise_values
    if model.scenario.noise:
        integrate, model._fns[("step", law.tag)] = noise.held_integrator(
            name, dae, sx["nz"], grid, sx["opts"], noisy)
    else:
        integrate = ca.integrator(name, "cvodes", dae, float(grid[0]), grid, sx["opts"])
    x_start = np.asarray(model.scenario.x0, float)
    x0 = np.concatenate([x_start, loop.start(x_start, p, noisy[0])])
    try:
        traj = integrate(x0=x0, p=p)["xf"].full()
    except RuntimeError:
        traj = model.reached(law.tag, x0, p)
    w, u, e = (np.array(o).ravel() for o in loop.out_fn.map(grid.size)(
        grid.reshape(1, -1), traj[:nx], traj[nx:], p, noisy.T))
    return Run(t=grid, x=traj[:nx].T.copy(), z=traj[nx:].T.copy(), w=w,
               w_hat=np.full(grid.size, np.nan), u=u, error=e)


def compare_runs(model, laws: list, p: np.ndarray, settle: float, est_settle: float,
                 scale: np.ndarray, factor: float) -> dict:
    """{law: :class:`Compared`} of ``laws`` (:func:`laws`), each measured like the DOBC's runs
    (its divergence judged against the same scale, with the same warnings)."""
    design, out = model.design, {}
    for law in laws:
        run = continuous_run(model, law, p)
        stats, peaks = measures(NUMPY, design, run.t, run.error, np.zeros(run.t.size),
                                run.x.T, settle, est_settle)
        stats, peaks = np.array(stats, float), np.array(peaks, float)
        div, left = warn_run(design, f"under the {LABELS[law.tag]}", stats, peaks, scale,
                             factor, stacklevel=4)
        out[law.tag] = Compared(law.tag, run, law.tuning, measured(run, stats, settle, div,
                                                                    left))
    return out


def sampled_run(model, law: Law, dt: float, plant, p: np.ndarray) -> Run:
    """``law`` run at sample time ``dt``: u_k from ξ_k and x_k, held over the sample while
    ``plant`` (an integrator over one sample: x, p = [u, t0, the design's parameters]) moves
    the true plant, ξ_(k+1) = Φ ξ_k + Γ v_k (:func:`zero_order_hold`: exact, not Euler).
    ``p`` is the design's parameter vector (the plant's parameters first)."""
    loop = Loop(model, law)
    both = np.concatenate([p[:model.n_par], p])
    phi, gamma = zero_order_hold(law.F, law.G, dt)
    steps = max(1, int(round(model.scenario.t_final / dt)))
    ts = np.arange(steps + 1) * dt
    x = np.asarray(model.scenario.x0, float)
    N = noise.samples(model.scenario, steps + 1, x.size)   # the law reads x + N, as the DOBC
    xi = loop.start(x, both, N[0])
    X, XI, U = np.zeros((steps + 1, x.size)), np.zeros((steps + 1, xi.size)), np.zeros(steps + 1)
    for k in range(steps + 1):
        X[k], XI[k] = x, xi
        U[k] = float(loop.u_fn(ts[k], x, xi, both, N[k]))
        if k == steps:
            break
        v = np.array(loop.v_fn(ts[k], x, U[k], both, N[k])).ravel()
        try:
            x = plant(x0=x, p=np.concatenate([[U[k], ts[k]], p]))["xf"].full().ravel()
        except RuntimeError:
            raise DerivationError(f"the plant diverged at t = {ts[k]:g}") from None
        xi = phi @ xi + gamma @ v
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(xi))):
            raise DerivationError(f"the sampled loop diverged at t = {ts[k + 1]:g}")
    w, _, e = (np.array(o).ravel() for o in loop.out_fn.map(ts.size)(
        ts.reshape(1, -1), X.T, XI.T, np.tile(both.reshape(-1, 1), (1, ts.size)), N.T))
    return Run(t=ts, x=X, z=XI, w=w, w_hat=np.full(ts.size, np.nan), u=U, error=e)


def law_named(design, scenario, tag: str) -> Law:
    """The compared law ``tag`` ("pid" or "ladrc") for ``design``, tuned as in :func:`laws`."""
    if tag not in ("pid", "ladrc"):
        raise ModelError(f"law must be 'pid' or 'ladrc', not {tag!r}")
    op = operating(design, tag, scenario.x0 or None)
    return pid(op) if tag == "pid" else ladrc(op, scenario.ladrc)


# --------------------------------------------------------------------------- the summary

@dataclass(frozen=True)
class Compared:
    """A compared law's run, how it was tuned and what it is measured by."""

    tag: str
    run: Run
    tuning: dict
    measures: dict

    @property
    def label(self) -> str:
        """The law's name in the figure, the report and the summary."""
        return LABELS[self.tag]

    def record(self) -> dict:
        """The summary's ``compare`` entry of this law: its label, tuning and measures."""
        return {"label": self.label, **self.tuning, **self.measures}


def measured(run: Run, stats, settle: float, diverged: bool, left: bool | None) -> dict:
    """The output error's figures of ``stats`` (the DOBC's :data:`~.measure.STATS`, over the
    same windows; those after the settle time None when it is past the run), the final error,
    the peak |u|, and whether the run diverged or left the [domain] box."""
    values = {k: v for k, v in zip(STATS, map(float, stats))
              if k not in ("peak_estimation_error", "domain_excess")}
    if not settle < run.t[-1]:
        values.update({k: None for k in values if k != "peak_error"})
    values.update(final_error=float(abs(run.error[-1])),
                  peak_input=float(np.max(np.abs(run.u))))
    out = {k: v if v is None or np.isfinite(v) else None for k, v in values.items()}
    return {**out, "diverged": bool(diverged), "left_domain": left}


__all__ = ["Compared", "LABELS", "Law", "Loop", "Operating", "compare_runs", "compared",
           "continuous_run", "eso_matrices", "ladrc", "ladrc_gains", "law_named", "laws",
           "operating", "pid", "pid_gains", "polynomial", "reference_chain", "sampled_run",
           "zero_order_hold"]
