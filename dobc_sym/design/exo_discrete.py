"""Sampled-time updates of an exosystem observer (#22) and the stability region of each.

In ξ̂ form (ξ̂ = z + Kφ, ŵ = C ξ̂) the continuous observer of :mod:`.exo_gain` is

    dξ̂/dt = M ξ̂ + K (φ̇ − a),   M = A − K D(x) C,   a = L_(f+g1 u) φ,

(ż = A ξ̂ − K (D C ξ̂ + a) and ξ̂' = ż + K φ̇), and along the plant φ̇ − a = D C ξ, ξ̇ = A ξ when
w = C ξ is in the model class.  Between the samples x_k (``previous``) and x_(k+1), the input
u_k held, each method advances ξ̂_k = z_k + K φ(x_k) to ξ̂_(k+1) and z_(k+1) = ξ̂_(k+1) − K φ(x_(k+1));
D_k = D(x_k) and a_k = a(x_k, u_k) are held at the previous sample, Δφ = φ(x_(k+1)) − φ(x_k).

* ``lowpass`` (the default), the exact zero-order hold of the frozen observer:

      ξ̂_(k+1) = e^{M_k dt} ξ̂_k + Γ_M K (Δφ/dt − a_k),   Γ_M = ∫_0^dt e^{M_k τ} dτ,

  both from one exponential: [ξ̂_(k+1); 1] = e^G [ξ̂_k; 1] with the (S+1)×(S+1)
  G = [[M_k dt, K (Δφ − dt a_k)], [0, 0]] (e^G = [[e^{M dt}, ∫_0^1 e^{M dt s} ds·b], [0, 1]],
  and ∫_0^1 e^{M dt s} ds·K (Δφ − dt a) = Γ_M K (Δφ/dt − a): the (S+q) form [[M, K], [0, 0]]·dt
  of the same exponential applied to one column).  M depends on x, so e^G is computed at run time
  (:class:`~dobc_sym.design.discrete.Update`'s ``exponent``; the sampled simulation by
  scipy.linalg.expm, the C by scaling and squaring).  **Stable for every dt > 0**: the
  certificate Mᵀ P + P M ⪯ −2 λ0 P for every D of the certified range gives
  ‖e^{M dt}‖_P ≤ e^{−λ0 dt} for each frozen M_k, hence for any sequence of samples in the domain.
  With D and a constant over the sample the error obeys
  e_(k+1) = e^{M dt} e_k + (e^{A dt} − e^{M dt} − Γ_M K D C Γ_A/dt) ξ_k, the second term
  O(dt²) per sample (both are dt·K D C to first order): it agrees with the continuous observer
  to first order in dt, and a sinusoid of frequency ω leaves a residual O(ω dt) (the innovation
  is the mean of the disturbance over the sample, not its value); for a constant mode (A = 0)
  the second term is exactly zero (Γ_M K D C = I − e^{M dt}).
* ``euler``, the exosystem kept exact:

      ξ̂_(k+1) = e^{A dt} ξ̂_k + K (Δφ − dt a_k − D_k C Γ_A ξ̂_k),   Γ_A = ∫_0^dt e^{Aτ} dτ,

  (variation of constants on dξ̂/dt = A ξ̂ + K (φ̇ − a − D C ξ̂) with the gain's term taken to
  first order), e^{A dt} and Γ_A exact in dt (:func:`.exosystem.transition`: a rotation per
  harmonic mode, a polynomial in dt for a polynomial model).  With D, a constant over the sample
  the truth gives Δφ − dt a_k = D C Γ_A ξ_k, so e_(k+1) = (e^{A dt} − K D C Γ_A) e_k: an
  estimate in the class stays exact (no drift), and for order 1 (A = 0, C = 1, K = p0) this is
  today's forward Euler.  Its stability region is the certified limit of :func:`step_limit`.
* ``rk4``: the registry's tableau on ż with x linear between the samples and u held (the
  exosystem is not kept exact: a rotation is approximated by R(dt A), |R(jωdt)| < 1 for
  0 < ω dt < 2√2, so it does not drift outward; its error is second order in dt here, the
  samples giving x only at their ends); its limit is :func:`step_limit`'s P-norm bound.

The forward-Euler limit of the JSON's ``max_euler_step`` keeps its meaning (forward Euler on
ė = M e at constant n, min −2 Re μ/|μ|² over the poles μ); the ``euler`` update above has its own
certified limit, :func:`step_limit`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..errors import DerivationError, ModelError
from ..symbolic.graph import Graph, finish, substitute

#: dt* is taken this fraction below the bisection's value (the norms are floating point)
_MARGIN = 1e-6


@dataclass(frozen=True)
class Pieces:
    """The quantities every exosystem update reads, as sympy matrices (q rows for φ, a; q×q D),
    at the new sample x and (``_prev``) at x_k; ``xi_prev`` = z + K φ(x_k)."""

    prev: tuple
    dt: sp.Symbol
    A: sp.Matrix
    C: sp.Matrix
    K: sp.Matrix
    phi: sp.Matrix
    phi_prev: sp.Matrix
    D_prev: sp.Matrix
    a_prev: sp.Matrix
    xi_prev: sp.Matrix


def _column(value) -> sp.Matrix:
    """A design quantity (an expression, a tuple or a matrix) as a column."""
    if isinstance(value, sp.MatrixBase):
        return sp.Matrix(value).reshape(len(value), 1)
    return sp.Matrix(list(value) if isinstance(value, (tuple, list)) else [value])


def pieces(design, prev, dt, g: Graph) -> Pieces:
    """The :class:`Pieces` of ``design`` with x_k = ``prev``."""
    exo = design.exosystem
    at_prev = dict(zip(design.system.states, prev))
    back = lambda m: m.applyfunc(lambda e: substitute(e, at_prev, g))  # noqa: E731
    phi = _column(design.output_derivative)
    q = phi.rows
    D = sp.Matrix(design.n) if isinstance(design.n, sp.MatrixBase) else sp.Matrix([[design.n]])
    K = sp.Matrix(exo.K)
    phi_prev = back(phi)
    xi_prev = sp.Matrix(design.z_symbol).reshape(exo.exo.size, 1) + K * phi_prev
    return Pieces(tuple(prev), dt, sp.Matrix(exo.exo.A), sp.Matrix(exo.exo.C), K, phi, phi_prev,
                  back(D.reshape(q, q)), back(_column(design.drift_derivative)), xi_prev)


def transition_integral(exo, dt: sp.Symbol) -> sp.Matrix:
    """Γ_A = ∫_0^dt e^{Aτ} dτ exactly (entry by entry of :func:`.exosystem.transition`): for a
    rotation [[sin ωdt, 1 − cos ωdt], [cos ωdt − 1, sin ωdt]]/ω, for a polynomial model the
    series Σ dt^(k+1) A^k/(k+1)!; a DerivationError when sympy cannot integrate it."""
    from .exosystem import transition
    tau = sp.Dummy("tau", positive=True)
    got = sp.Matrix(transition(exo, tau)).applyfunc(
        lambda e: sp.simplify(sp.integrate(e, (tau, 0, dt))))
    if got.has(sp.Integral) or got.has(sp.Piecewise):
        raise DerivationError("the integral of e^{A dt} of the exosystem has no closed form")
    return got


def _exact_transition(design, dt):
    """(e^{A dt}, Γ_A) of ``design``'s exosystem; a ModelError naming the euler
    discretization when they have no closed form."""
    from .exosystem import transition
    try:
        exo = design.exosystem.exo
        return sp.Matrix(transition(exo, dt)), transition_integral(exo, dt)
    except DerivationError as exc:
        raise ModelError(f"the euler discretization of this exosystem observer needs e^(A dt) in "
                         f"closed form: {exc}; use lowpass or rk4") from None


def euler(design, prev: tuple, dt: sp.Symbol) -> tuple[tuple, tuple]:
    """(z_next, w_hat_next) of the ``euler`` update of the module docstring, exact in dt."""
    g = Graph()
    P = pieces(design, prev, dt, g)
    E, Gamma = _exact_transition(design, dt)
    innovation = P.phi - P.phi_prev - dt * P.a_prev - P.D_prev * P.C * Gamma * P.xi_prev
    xi_next = E * P.xi_prev + P.K * innovation
    z_next = tuple(finish(e, g) for e in xi_next - P.K * P.phi)
    w_hat_next = tuple(finish(e, g) for e in P.C * xi_next)
    return z_next, w_hat_next


def lowpass(design, prev: tuple, dt: sp.Symbol) -> tuple[sp.ImmutableMatrix, tuple]:
    """(G, ξ̂_k) of the ``lowpass`` update of the module docstring: a numeric caller forms
    [ξ̂_next; 1] = e^G [ξ̂_k; 1], then z_next = ξ̂_next − K φ(x)."""
    g = Graph()
    P = pieces(design, prev, dt, g)
    S = P.A.rows
    M = P.A - P.K * P.D_prev * P.C
    b = P.K * (P.phi - P.phi_prev - dt * P.a_prev)
    G = sp.zeros(S + 1, S + 1)
    G[:S, :S] = M * dt
    G[:S, S] = b
    done = lambda m: sp.ImmutableMatrix(m.applyfunc(lambda e: finish(e, g)))  # noqa: E731
    return done(G), tuple(done(P.xi_prev))


def lowpass_next(exponent: np.ndarray, xi_prev: np.ndarray) -> np.ndarray:
    """ξ̂_next of the low-pass from the numbers of G and ξ̂_k: e^G's first S rows on [ξ̂_k; 1]."""
    from scipy.linalg import expm
    S = xi_prev.size
    E = expm(exponent)
    return E[:S, :S] @ xi_prev + E[:S, S]


# -- the stability regions -------------------------------------------------------------------

def _p_norm(P: np.ndarray, X: np.ndarray) -> float:
    """‖X‖_P = max ‖X v‖_P/‖v‖_P = √λ_max(Xᵀ P X, P), rounded up."""
    from scipy.linalg import eigh
    top = float(eigh(X.T @ P @ X, P, eigvals_only=True)[-1])
    return math.sqrt(max(top, 0.0)) * (1 + 1e-9)


def _floats(gain) -> tuple:
    """P, A, K and C of ``gain`` as float arrays."""
    return tuple(np.array(sp.Matrix(m).evalf(17), dtype=float)
                 for m in (gain.certificate.P, gain.exo.A, gain.K, gain.exo.C))


def _ends(design) -> list[np.ndarray] | None:
    """The D of the certified range at whose convex hull every D(x) of the domain lies: the
    ends of a scalar n's range, the constant D of a vector model; None when a vector D depends
    on the state (its range is not a polytope of known vertices)."""
    gain = design.exosystem
    if gain.bounds is not None:
        lo, hi = (gain.bounds.sign * float(v) for v in (gain.bounds.n0, gain.bounds.n_max))
        return [np.array([[lo]]), np.array([[hi]])]
    if gain.constant:
        return [np.array(sp.Matrix(gain.nominal).evalf(17), dtype=float)]
    return None


class _EulerNorms:
    """The P-norms of the euler error matrix E(dt) = e^{A dt} − K D C Γ_A over the ends of D,
    and of its derivative dE/dt = M e^{A dt} (M = A − K D C)."""

    def __init__(self, design, ends: list) -> None:
        gain = design.exosystem
        self.P, self.A, K, C = _floats(gain)
        self.lam = float(gain.lambda0)
        self.KDC = [K @ D @ C for D in ends]
        self.M = [self.A - X for X in self.KDC]
        self.mu = max(_p_norm(self.P, M) for M in self.M)
        self.alpha = _p_norm(self.P, self.A) if np.any(self.A) else 0.0
        self.nu = _log_norm(self.P, self.A)

    def bound(self, dt: float) -> float:
        """√(1 − 2λ0 dt + μ² dt²) + r(dt), r(dt) = μ (e^{α dt} − 1 − α dt)/α."""
        a = self.alpha
        if a * dt > 700:
            return math.inf
        rest = self.mu * (math.expm1(a * dt) - a * dt) / a if a else 0.0
        return math.sqrt(max(1 - 2 * self.lam * dt + (self.mu * dt) ** 2, 0.0)) + rest

    def at(self, dt: float) -> tuple[float, float]:
        """(max over the ends of ‖E(dt)‖_P, max of ‖M e^{A dt}‖_P), e^{A dt} and Γ_A from one
        e^{[[A, I], [0, 0]] dt}."""
        from scipy.linalg import expm
        S = len(self.A)
        big = np.zeros((2 * S, 2 * S))
        big[:S, :S], big[:S, S:] = self.A * dt, np.eye(S) * dt
        F = expm(big)
        return (max(_p_norm(self.P, F[:S, :S] - X @ F[:S, S:]) for X in self.KDC),
                max(_p_norm(self.P, M @ F[:S, :S]) for M in self.M))


def _log_norm(P: np.ndarray, A: np.ndarray) -> float:
    """ν = ½ λ_max(AᵀP + PA, P), rounded up: ‖e^{A s}‖_P ≤ e^{ν s} for s ≥ 0 (0 for the
    rotations of a harmonic model, whatever P).  An exosystem's A has its eigenvalues on the
    imaginary axis, so ν ≥ 0; the walk reads max(ν, 0) all the same, since ∫_0^h e^{ν s} ds ≤
    h e^{νh} holds only for ν ≥ 0."""
    from scipy.linalg import eigh
    Q = A.T @ P + P @ A
    top = 0.5 * float(eigh(0.5 * (Q + Q.T), P, eigvals_only=True)[-1])
    return top + 1e-9 * (abs(top) + float(np.linalg.norm(A, 2)))


def _first_crossing(bound) -> float:
    """The end dt* of the interval (0, dt*) where the convex ``bound`` (1 at 0, decreasing
    there) is below 1, by bisection, less :data:`_MARGIN`."""
    hi = 1e-6
    while bound(hi) < 1 and hi < 1e6:
        hi *= 2
    lo = hi / 2 if bound(hi / 2) < 1 else 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if bound(mid) < 1:
            lo = mid
        else:
            hi = mid
    return lo * (1 - _MARGIN)


def euler_limit(design) -> float | None:
    """The certified euler limit of :func:`step_limit`, None when D's range has no known
    vertices.  (0, dt1) from the convex bound, then walked on: at dt with ‖E(dt)‖_P = f < 1
    and g = ‖M e^{A dt}‖_P, ‖E‖_P < 1 on [dt, dt + h] when f + h g e^{ν h} < 1 (‖dE/dτ‖_P =
    ‖M e^{A dt} e^{A (τ − dt)}‖_P ≤ g e^{ν (τ − dt)}, ν the P-log-norm of A), h = (1 − f)/(2 g)
    or less, until the step falls below 1e-6 of dt.  The slope is the local one, at dt: the
    steps do not shrink with the frequency (the bound from 0, ‖M‖_P e^{‖A‖_P dt}, grew as
    e^{ω dt √κ(P)}: 150 s at ω = 50)."""
    ends = _ends(design)
    if ends is None:
        return None
    e = _EulerNorms(design, ends)
    dt = _first_crossing(e.bound)
    for _ in range(100000):
        f, g = e.at(dt)
        if not f < 1:
            break
        h = (1 - f) / (2 * g)
        while h * g * math.exp(max(e.nu, 0.0) * h) >= 1 - f:   # growth over the step: shorten
            h /= 2
        if h < 1e-6 * dt:
            break
        dt += h
    return dt * (1 - _MARGIN)


def step_limit(design, method) -> tuple[float | None, str]:
    """(the largest certified dt of ``method`` on ``design``'s exosystem observer, or None for
    every dt; what it means), computed once per design and method: every stage that states it
    (derive's JSON and text, the report, the C, the sampled simulation) reads the design's
    :attr:`~.derivation.Derivation.step_limits` memo (the euler limit is a bisection and a
    norm walk, a few hundred exponentials of 2S×2S), which lives and dies with the design.
    """
    memo = design.step_limits
    if method not in memo:
        memo[method] = _certified_limit(design, method)
    return memo[method]


def _certified_limit(design, method) -> tuple[float | None, str]:
    """:func:`step_limit`'s computation, by method:

    * lowpass: None (‖e^{M dt}‖_P ≤ e^{−λ0 dt} for every dt).
    * euler: E = e^{A dt} − K D C Γ_A = I + dt M + Σ_(k≥2) dt^k/k! M A^(k−1) (A^k − K D C
      A^(k−1) = M A^(k−1)), so ‖E‖_P ≤ √(1 − 2 λ0 dt + μ² dt²) + r(dt) with μ = max ‖M‖_P
      over the ends of D (convex in D: ‖I + dt M‖_P² ≤ 1 + dt·max vᵀ(MᵀP + PM)v/vᵀPv +
      dt²‖M‖_P²), α = ‖A‖_P and r(dt) = Σ_(k≥2) dt^k/k! μ α^(k−1) = μ (e^{α dt} − 1 − α dt)/α.
      The bound is convex in dt, 1 at dt = 0 with slope −λ0: below 1 exactly on (0, dt1), found
      by bisection.  It is loose (the triangle inequality), so from dt1 on ‖E(dt)‖_P itself is
      evaluated at the ends of D (convex in D: the maximum over the range is at an end) and
      walked on with the local slope bound ‖dE/dτ‖_P ≤ ‖M e^{A dt}‖_P e^{ν (τ − dt)}
      (:func:`euler_limit`).
      Below the limit the error contracts in the P-norm at every sample whose D lies in the
      certified range (D frozen over the sample; the norms in double precision, the limit taken
      1e-6 below); 0 when no limit is certified (a vector D(x) over the state: no dt is).
    * rk4: ``disc_radius``·2λ0/μ² (μ = max ‖M‖_P over the ends of D): ‖I + (dt/r) M‖_P ≤ 1
      there, and von Neumann's inequality bounds ‖R(dt M)‖_P by max |R| ≤ 1 over the disc
      D(−r, r), D frozen over the sample: every step a P-norm contraction; 0 when not certified.
      (The poles' disc, dt·μ in D(−r, r) for every pole μ, is not used: it bounds only the
      spectral radius, and with repeated poles R(dt M)^k can grow by orders of magnitude first.)
    """
    if method.name == "lowpass":
        return None, ("the exact zero-order hold of the frozen observer: "
                      "|e^(M dt)|_P <= e^(-lambda0 dt) for every dt")
    if method.name == "euler":
        limit = euler_limit(design)
        if limit is None:
            return 0.0, "no step of euler is certified when D depends on the state"
        return limit, ("|e^(A dt) - K D C Gamma_A|_P < 1 for every D of the certified range and "
                       "every smaller dt")
    # not the poles' disc: dt·μ in D(−r, r) for every pole bounds only the spectral radius of
    # R(dt M), and M (repeated poles) is far from normal, so R^k may grow a great deal first;
    # the P-norm bound below makes every step a contraction
    ends = _ends(design)
    if ends is None or method.disc_radius is None:
        return 0.0, f"no step of {method.name} is certified when D depends on the state"
    gain = design.exosystem
    P, A, K, C = _floats(gain)
    mu = max(_p_norm(P, A - K @ D @ C) for D in ends)
    return (method.disc_radius * 2 * float(gain.lambda0) / mu ** 2 * (1 - _MARGIN),
            f"r 2 lambda0/mu^2, r = {method.disc_radius:g}: |I + (dt/r) M|_P <= 1 for every D "
            "of the certified range (D frozen over the sample), so |R(dt M)|_P <= 1 "
            "(von Neumann)")


__all__ = ["Pieces", "euler", "euler_limit", "lowpass", "lowpass_next", "pieces", "step_limit",
           "transition_integral"]
