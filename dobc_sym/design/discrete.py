"""Sampled-time observer updates: the one registry of discretizations.

Between two measurements x_k (``previous``) and x_(k+1) (the new one), with the input u_k held
(zero-order hold), each method advances z_k to z_(k+1); ŵ_(k+1) = z_(k+1) + p(x_(k+1)).

* ``euler``: z_(k+1) = z_k + dt·ż(x_k, z_k, u_k) — faithful to (3), but with e = w − ŵ it gives
  e_(k+1) ≈ (1 − dt·p0·n) e_k: stable only for dt < 2/(|p0|·n_max).
* ``rk4``: classical Runge-Kutta on (3) with x interpolated linearly between the samples; its
  stability limit is larger but finite: on the real axis |1 − h + h²/2 − h³/6 + h⁴/24| < 1 for
  h = dt·|p0|·n < 2.785293…, tested as 2.785 (the value the generated C uses).
* ``lowpass``: stable for every dt > 0.  Along the plant, dŵ/dt = p0·n·(w − ŵ) (from 3 and 5),
  so ŵ is a first-order low-pass of w.  The samples give a model-inverse estimate of w over the
  interval, from φ = L_f^(ρ−1)h and dφ/dt = L_(f+g1u)φ + n·w:

      w̃ = [φ(x_(k+1)) − φ(x_k)] / (n̄·dt) − [D(x_k) + D(x_(k+1))] / (2 n̄),   D = L_(f+g1u)φ,

  n̄ = [n(x_k) + n(x_(k+1))]/2, and the low-pass with its exact pole a = exp(−p0·n̄·dt):

      ŵ_(k+1) = a·ŵ_k + (1 − a)·w̃.

  Error recursion: e_(k+1) = a·e_k + (w_(k+1) − w_k) + (1 − a)(w_k − w̃); |a| < 1 for every
  dt > 0 when sign(p0) = sign(n) (Remark 2).  For a ramp w = w0 + r·t, w̃ is the interval mean
  of w up to the quadrature error of D, so e → r·dt/(1 − a) − r·dt/2 → r/(p0·n), the continuous
  steady error (7), as dt → 0.

A vector design (#14: q disturbances, m inputs, ż = −P0 D(x) (z + p) − P0 L_(f+g1 u) φ,
ŵ = z + p) takes the same entries, each kind answering for both shapes:

* ``lowpass``, the backward-Euler low-pass.  Along the plant dφ/dt = L_(f+g1 u) φ + D(x) w, so
  with D̄ = (D(x_k) + D(x_(k+1)))/2, the trapezoid for the drift L (stored in the design) and
  M = P0·D̄

      (I + dt·M) ŵ_(k+1) = ŵ_k + P0·[φ(x_(k+1)) − φ(x_k) − dt (L(x_k) + L(x_(k+1)))/2],

  so nothing is inverted but I + dt·M.  For q = 1 this is the scalar low-pass with its pole
  exp(−q) replaced by 1/(1 + q); it contracts for every dt > 0 when λ0 > 0 (docs/vector.md):
  ‖(I + dt·M)⁻¹‖₂ ≤ 1/(1 + dt·λ0).
* ``euler``, ``rk4``: the same tableau on the vector ż.  Their step limit is
  ``disc_radius``·2λ0/ν² (λ0, ν the certified bounds of the design): for Euler (radius 1)
  ‖I − dt·M‖² ≤ 1 − 2 dt λ0 + dt² ν²; for a method whose stability region holds the disc
  D(−r, r), von Neumann's inequality applied to the contraction I − (dt/r)·M bounds its
  amplification by the maximum of |R| over that disc.  :meth:`Discretization.dt_limit` is the
  one rule for both shapes.

Each method is one :class:`Discretization` in :data:`DISCRETIZATIONS`: its sympy update (for the
Python simulation and the tests), its step limit, the state it keeps between samples, its docs
text and its ``kind``, which the C backend dispatches on (one C builder per kind; an explicit
Runge-Kutta method is data, its :class:`Tableau`).  Adding a method is one entry here.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Mapping

import sympy as sp

from ..errors import ModelError
from ..symbolic.graph import Graph, finish, substitute

#: the kinds of discretization: how the update is built (the C backend has one builder each)
RUNGE_KUTTA = "runge_kutta"
LOWPASS = "lowpass"


@dataclass(frozen=True)
class Tableau:
    """An explicit Runge-Kutta method on eq. (3), x linear between the samples, the input held.

    Stage i is evaluated at x(t_k + c_i·dt) with z + dt·Σ_j a[i][j]·k_j (``a[i]`` holds the i
    coefficients of the earlier stages); z_(k+1) = z + dt/``den``·Σ_i b_i·k_i.  The first stage
    must be at c = 0 (the C code keeps that rate from the previous sample).
    """

    c: tuple[Fraction, ...]
    a: tuple[tuple[Fraction, ...], ...]
    b: tuple[int, ...]
    den: int = 1

    @property
    def uses_new_sample(self) -> bool:
        """Whether a stage is evaluated at the new sample (c = 1)."""
        return any(c == 1 for c in self.c)


@dataclass(frozen=True)
class Discretization:
    """One way to advance the observer between two samples."""

    name: str
    kind: str                         # RUNGE_KUTTA or LOWPASS
    title: str                        # for comments and warnings: "forward Euler", "RK4", ...
    summary: str                      # one line for the docs of the update function
    step_limit: float | None          # stability limit of dt·|p0·n(x)|; None: stable for every dt
    state: tuple[str, ...]            # what the sampled observer keeps between samples
    tableau: Tableau | None = None    # for RUNGE_KUTTA
    #: r of the largest disc D(-r, r) inside the method's stability region (with a margin):
    #: the vector step limit is r·2λ0/ν² (:meth:`dt_limit`); None: stable for every dt
    disc_radius: float | None = None

    def update(self, design):
        """The sympy update of this method for ``design``: an :class:`Update`."""
        if getattr(design, "exosystem", None) is not None:       # #22: z of size S
            return _exosystem_update(design, self)
        return _UPDATES[self.kind, design.gain.scalar](design, self)

    def dt_limit(self, design) -> sp.Expr | None:
        """The largest dt for which this method contracts the observer error of ``design``,
        exact (None: stable for every dt): ``step_limit``/(|p0|·n_max) for a scalar design,
        ``disc_radius``·2λ0/ν² (ν = rate_max) for a vector one."""
        return design.gain.dt_limit(self)


_RATE_STATE = ("z", "rate_z", "rate_0", "rate_u", "lam", "u", "x")
_HALF = Fraction(1, 2)

#: name -> method, in the order of :data:`METHODS`
DISCRETIZATIONS: Mapping[str, Discretization] = {d.name: d for d in (
    Discretization("euler", RUNGE_KUTTA, "forward Euler",
                   "forward Euler with the previous sample's rate", 2.0, _RATE_STATE,
                   Tableau(c=(Fraction(0),), a=((),), b=(1,)), disc_radius=1.0),
    # the real-axis limit of classical RK4 is 2.785293...; the generated C tests against 2.785
    Discretization("rk4", RUNGE_KUTTA, "RK4", "classic RK4, x linear between the samples",
                   2.785, _RATE_STATE,
                   Tableau(c=(Fraction(0), _HALF, _HALF, Fraction(1)),
                           a=((), (_HALF,), (Fraction(0), _HALF),
                              (Fraction(0), Fraction(0), Fraction(1))),
                           b=(1, 2, 2, 1), den=6),
                   # the largest disc D(-r, r) in RK4's region has r = 1.3926467817 (it
                   # touches the real-axis limit -2.785293...); tested in tests/test_c.py
                   disc_radius=1.39),
    Discretization("lowpass", LOWPASS, "low-pass",
                   "the model-inverse estimate of w low-passed with the exact pole "
                   "exp(-p0 n dt), stable for every dt > 0", None,
                   ("w_hat", "phi", "n", "drift_0", "drift_u", "u")),
)}
#: the method a sampled observer uses unless told otherwise
DEFAULT = "lowpass"
METHODS = tuple(DISCRETIZATIONS)
#: the names as choices are offered: the default first
CHOICES = (DEFAULT, *(m for m in METHODS if m != DEFAULT))


def discretization(name: str) -> Discretization:
    """The registry entry of ``name``; a ModelError (no field: the caller knows where the name
    came from) for an unknown one."""
    try:
        return DISCRETIZATIONS[name]
    except (KeyError, TypeError):
        raise ModelError(f"unknown discretization {name!r} (known: {', '.join(METHODS)})") \
            from None


@dataclass(frozen=True)
class Update:
    """z_next and w_hat_next over the symbols: the states (the new sample), ``previous``
    (x_k), the design's z (z_k), its inputs (u_k), ``dt`` and the parameters with p0 (P0's
    entries): expressions for a scalar design, tuples of q for a vector one.  For the vector
    lowpass ``matrix`` (I + dt·M) and ``rhs`` give ŵ_next as the solution of
    matrix·ŵ_next = rhs (a numeric caller solves that; ``w_hat_next`` is the symbolic
    solution)."""

    method: str
    previous: tuple          # symbols of x_k, one per state
    dt: sp.Symbol
    z_next: sp.Expr | tuple
    w_hat_next: sp.Expr | tuple
    matrix: sp.ImmutableMatrix | None = None
    rhs: sp.ImmutableMatrix | None = None
    #: an exosystem observer's low-pass (#22, :mod:`.exo_discrete`): [ξ̂_next; 1] = e^G·[ξ̂_k; 1]
    #: with G = ``exponent`` ((S+1)×(S+1)) and ξ̂_k = ``xi`` (over z and x_k); z_next and
    #: w_hat_next are then None (z_next = ξ̂_next − K φ(x), computed by the numeric caller)
    exponent: sp.ImmutableMatrix | None = None
    xi: tuple | None = None


#: the update of a vector design before #21 (one type for every shape): kept one release
VectorUpdate = Update


def _frame(design) -> tuple:
    """(a graph, the symbols of x_k, one per state, and dt): what every update is built over,
    fresh for each update."""
    prev = tuple(sp.Dummy(f"{x.name}_prev", real=True) for x in design.system.states)
    return Graph(), prev, sp.Dummy("dt", positive=True)


def observer_update(design, method: str) -> Update:
    """The update of ``method`` (one of :data:`METHODS`) for ``design``."""
    return discretization(method).update(design)


def _interpolated(states, prev, c: Fraction) -> dict:
    """The substitution that evaluates an expression of x at x(t_k + c·dt), x linear."""
    if c == 0:
        return dict(zip(states, prev))
    if c == 1:
        return {}
    if c == _HALF:
        return {x: (xp + x) / 2 for x, xp in zip(states, prev)}
    r = sp.Rational(c.numerator, c.denominator)
    return {x: xp + r * (x - xp) for x, xp in zip(states, prev)}


def _stepped(design, method: Discretization, prev, dt, g: Graph) -> tuple:
    """z_(k+1) of the tableau of ``method`` on ż, one entry per disturbance (each stage a
    vector; the scalar design's z its one entry)."""
    states = design.system.states
    z, z_dot = design.internals[1], design.estimator.z_dot
    tab = method.tableau
    stages: list[list] = []
    for c, row in zip(tab.c, tab.a):
        z_arg = [zi + sum((dt * sp.Rational(a.numerator, a.denominator) * k[i]  # a stays off k
                           for a, k in zip(row, stages) if a), sp.S.Zero)
                 for i, zi in enumerate(z)]
        at = {**_interpolated(states, prev, c), **dict(zip(z, z_arg))}
        stages.append([substitute(e, at, g) for e in z_dot])
    return tuple(zi + dt / tab.den * sum(b * k[i] for b, k in zip(tab.b, stages))
                 for i, zi in enumerate(z))


def _runge_kutta(design, method: Discretization) -> Update:
    """The tableau of ``method`` on ż (each stage a q-vector; the scalar design's q = 1)."""
    g, prev, dt = _frame(design)
    return _finished(design, method, prev, dt, _stepped(design, method, prev, dt, g), g)


def _exosystem_update(design, method: Discretization) -> Update:
    """An exosystem observer's update (#22, :mod:`.exo_discrete`: each method's derivation and
    stability region): the low-pass as the exponent of its exact zero-order hold, euler with
    e^{A dt} exact, rk4 the tableau on its ż (z an S-vector, ŵ_next = C·(z_next + p))."""
    from . import exo_discrete
    g, prev, dt = _frame(design)
    if method.kind == LOWPASS:
        G, xi = exo_discrete.lowpass(design, prev, dt)
        return Update(method.name, prev, dt, None, None, exponent=G, xi=xi)
    if method.name == "euler":
        return Update(method.name, prev, dt, *exo_discrete.euler(design, prev, dt))
    z_next = tuple(finish(zi, g) for zi in _stepped(design, method, prev, dt, g))
    xi = sp.Matrix([zn + p for zn, p in zip(z_next, design.estimator.p)])
    w_hat_next = tuple(finish(e, g) for e in design.exosystem.exo.C * xi)
    return Update(method.name, prev, dt, z_next, w_hat_next)


def _lowpass(design, method: Discretization) -> Update:
    g, prev, dt = _frame(design)
    z = design.z_symbol
    at_prev = dict(zip(design.system.states, prev))
    phi, n, drift, p = (design.output_derivative, design.n, design.drift_derivative, design.p)
    n_bar = (substitute(n, at_prev, g) + n) / 2
    d_bar = (substitute(drift, at_prev, g) + drift) / 2
    w_tilde = (phi - substitute(phi, at_prev, g)) / (n_bar * dt) - d_bar / n_bar
    a = sp.exp(-design.p0_symbol * n_bar * dt)
    w_hat_prev = z + substitute(p, at_prev, g)
    w_hat_next = a * w_hat_prev + (1 - a) * w_tilde
    return _finished(design, method, prev, dt, (w_hat_next - p,), g)


def _finished(design, method: Discretization, prev, dt, z_next: tuple, g: Graph) -> Update:
    """The update of ``z_next`` (one entry per disturbance) with ŵ_next = z_next + p, each
    made canonical, as the design shows its shape (expressions for a scalar design)."""
    z_next = tuple(finish(zi, g) for zi in z_next)
    w_hat_next = tuple(finish(zn + p, g) for zn, p in zip(z_next, design.estimator.p))
    return Update(method.name, prev, dt, design.squeezed(z_next), design.squeezed(w_hat_next))


def _vector_lowpass(design, method: Discretization) -> Update:
    """The backward-Euler low-pass of the module docstring, over the design's stored drift."""
    g, prev, dt = _frame(design)
    at_prev = dict(zip(design.system.states, prev))
    q = len(design.z_symbol)
    P0 = sp.Matrix(design.p0_symbol)
    D = sp.Matrix(design.n)
    d_bar = (D.applyfunc(lambda e: substitute(e, at_prev, g)) + D) / 2
    phi, lie = design.output_derivative, design.drift_derivative
    innovation = sp.Matrix([phi[j] - substitute(phi[j], at_prev, g)
                            - dt * (substitute(lie[j], at_prev, g) + lie[j]) / 2
                            for j in range(q)])
    w_hat_prev = sp.Matrix([z + substitute(p, at_prev, g)
                            for z, p in zip(design.z_symbol, design.p)])
    A = sp.ImmutableMatrix(sp.eye(q) + dt * P0 * d_bar)
    rhs = sp.ImmutableMatrix(w_hat_prev + P0 * innovation)
    w_hat_next = tuple(A.LUsolve(rhs))
    z_next = tuple(w - p for w, p in zip(w_hat_next, design.p))
    return Update(method.name, prev, dt, z_next, w_hat_next, A, rhs)


def vector_step_limit(design, method: Discretization) -> float | None:
    """:meth:`Discretization.dt_limit` of a vector design as a float (what the C and the
    sampled simulation compare dt with)."""
    limit = method.dt_limit(design)
    return None if limit is None else float(limit)


#: each kind's sympy update by (kind, scalar): one Runge-Kutta stepper, the scalar exact pole
#: and the vector backward-Euler low-pass
_UPDATES = {(RUNGE_KUTTA, True): _runge_kutta, (RUNGE_KUTTA, False): _runge_kutta,
            (LOWPASS, True): _lowpass, (LOWPASS, False): _vector_lowpass}
