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
  samples giving x only at their ends); its limit is :func:`step_limit`'s von Neumann bound,
  in a norm made for it (:func:`disc_limit`).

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
#: the euler walk stops when its next step is below this fraction of dt (it then creeps up on a
#: limit within about as much: the tail of the walk is geometric)
_WALK_END = 1e-4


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

class _PNorm:
    """The norm ‖v‖_P = ‖Lᵀ v‖₂ of P = L Lᵀ, its factor computed once (the walks below
    evaluate several norms in each candidate P); numpy alone, scipy's generalized eigh costing
    ~10× more per call."""

    def __init__(self, P: np.ndarray) -> None:
        self.P = P
        self.L = np.linalg.cholesky(P)

    def similar(self, X: np.ndarray) -> np.ndarray:
        """Lᵀ X L⁻ᵀ: X in coordinates where ‖·‖_P is the 2-norm."""
        return np.linalg.solve(self.L, (self.L.T @ X).T).T

    def of(self, X: np.ndarray) -> float:
        """‖X‖_P = max ‖X v‖_P/‖v‖_P = ‖Lᵀ X L⁻ᵀ‖₂, rounded up."""
        return float(np.linalg.svd(self.similar(X), compute_uv=False)[0]) * (1 + 1e-9)

    def log_norm(self, A: np.ndarray) -> float:
        """ν = ½ λ_max(AᵀP + PA, P) = the 2-log-norm of Lᵀ A L⁻ᵀ, rounded up: ‖e^{A s}‖_P ≤
        e^{ν s} for s ≥ 0 (0 for the rotations of a harmonic model in the certificate's P).
        An exosystem's A has its eigenvalues on the imaginary axis, so ν ≥ 0; the walk reads
        max(ν, 0) all the same, since ∫_0^h e^{ν s} ds ≤ h e^{νh} holds only for ν ≥ 0."""
        B = self.similar(A)
        top = 0.5 * float(np.linalg.eigvalsh(B + B.T)[-1])
        return top + 1e-9 * (abs(top) + float(np.linalg.norm(A, 2)))


def _p_norm(P: np.ndarray, X: np.ndarray) -> float:
    """‖X‖_P (:meth:`_PNorm.of`)."""
    return _PNorm(P).of(X)


def _floats(gain) -> tuple:
    """P, A, K and C of ``gain`` as float arrays."""
    return tuple(np.array(sp.Matrix(m).evalf(17), dtype=float)
                 for m in (gain.certificate.P, gain.exo.A, gain.K, gain.exo.C))


def _exact_ends(design) -> list[sp.Matrix] | None:
    """The D of the certified range at whose convex hull every D(x) of the domain lies, exact:
    the ends of a scalar n's range, the constant D of a vector model; None when a vector D
    depends on the state (its range is not a polytope of known vertices)."""
    gain = design.exosystem
    if gain.bounds is not None:
        sign = sp.Integer(gain.bounds.sign)
        return [sp.Matrix([[sign * v]]) for v in dict.fromkeys((gain.bounds.n0,
                                                                 gain.bounds.n_max))]
    if gain.constant:
        return [sp.Matrix(gain.nominal)]
    return None


def _ends(design) -> list[np.ndarray] | None:
    """:func:`_exact_ends` as float arrays."""
    ends = _exact_ends(design)
    return None if ends is None else [np.array(D.evalf(17), dtype=float) for D in ends]


def _spectral_radius(X: np.ndarray) -> float:
    return float(max(abs(np.linalg.eigvals(X))))


def _common_norms(mats: list, given: list) -> list[np.ndarray]:
    """Candidates P for a norm in which every matrix of ``mats`` contracts at once: the
    ``given`` ones (the continuous certificate's P0 first, the previous point's), the solution
    of the discrete Lyapunov equation Xᵀ P X − P = −P0 of each X whose spectral radius is
    below 1 (‖X‖_P² = 1 − 1/λ_max(P, P0) < 1 for that X; with P0 on the right it stays as
    well conditioned as P0 for a step matrix near I + dt M, where −I made it as ill conditioned
    as 1/(1 − ρ(X)²)), and the sum of those, normalised.  Whichever is
    chosen, the caller evaluates every norm it relies on in that P: a candidate is a guess,
    never part of the proof.  Those not positive definite in double precision, or whose
    condition number passes 1e10, are dropped (their norms would not be reliable)."""
    from scipy.linalg import solve_discrete_lyapunov
    own = []
    for X in mats:
        if _spectral_radius(X) < 1:
            P = solve_discrete_lyapunov(X.T, given[0])
            own.append(0.5 * (P + P.T) / np.trace(P))
    out = [*given, *own, *([sum(own)] if len(own) > 1 else [])]
    return [P for P in out if np.all(np.isfinite(P)) and np.linalg.eigvalsh(P)[0] > 0
            and np.linalg.cond(P) < 1e10]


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

    def bound(self, dt: float) -> float:
        """√(1 − 2λ0 dt + μ² dt²) + r(dt), r(dt) = μ (e^{α dt} − 1 − α dt)/α."""
        a = self.alpha
        if a * dt > 700:
            return math.inf
        rest = self.mu * (math.expm1(a * dt) - a * dt) / a if a else 0.0
        return math.sqrt(max(1 - 2 * self.lam * dt + (self.mu * dt) ** 2, 0.0)) + rest

    def at(self, dt: float, previous: np.ndarray):
        """The terms of E at dt over the ends of D, and the candidate norm of
        :func:`_common_norms` in which they contract with the widest margin (1 − f)/g
        (f = max ‖E(dt)‖_P, g = max ‖M e^{A dt}‖_P): a :class:`_Stretch`, None when E contracts
        in none.  e^{A dt} and Γ_A from one e^{[[A, I], [0, 0]] dt}."""
        from scipy.linalg import expm
        S = len(self.A)
        big = np.zeros((2 * S, 2 * S))
        big[:S, :S], big[:S, S:] = self.A * dt, np.eye(S) * dt
        F = expm(big)
        errors = [F[:S, :S] - X @ F[:S, S:] for X in self.KDC]
        slopes = [M @ F[:S, :S] for M in self.M]
        best, margin = None, 0.0
        for P in _common_norms(errors, [self.P, previous]):
            norm = _PNorm(P)
            f = max(norm.of(E) for E in errors)
            if f < 1 and (1 - f) / max(norm.of(X) for X in slopes) > margin:
                best, margin = (norm, f), (1 - f) / max(norm.of(X) for X in slopes)
        if best is None:
            return None
        norm, f = best
        bend = max(norm.of(M @ self.A @ F[:S, :S]) for M in self.M)
        return _Stretch(norm, f, errors, slopes, bend, max(norm.log_norm(self.A), 0.0))


@dataclass(frozen=True)
class _Stretch:
    """E(dt + s) = E + s E' + R(s) at the ends of D, in one norm: E' = M e^{A dt} and
    R(s) = ∫_0^s (s − σ) M A e^{A (dt + σ)} dσ, so ‖R(s)‖_P ≤ (s²/2) c e^{ν s} with
    c = max ‖M A e^{A dt}‖_P (``bend``) and ν ≥ 0 the P-log-norm of A; ‖E + s E'‖_P is convex
    in s, so on [0, h] it is at most its larger value at the two ends.  Every term is affine
    in D: the maximum over the range is at its ends."""

    norm: _PNorm
    f: float
    errors: list
    slopes: list
    bend: float
    nu: float

    def holds(self, h: float) -> bool:
        """‖E(dt + s)‖_P < 1 for every s in [0, h] and every D of the range."""
        line = max(self.norm.of(E + h * X) for E, X in zip(self.errors, self.slopes))
        return max(self.f, line) + 0.5 * h * h * self.bend * math.exp(self.nu * h) < 1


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
    vertices.  (0, dt1) from the convex bound in the certificate's P, then walked on, each
    point in its own P (:meth:`_EulerNorms.at`: a norm in which E contracts at every end of D
    at once): from dt the stretch [dt, dt + h] is certified when ‖E‖_P < 1 on it by
    :meth:`_Stretch.holds` (E, its slope M e^{A dt} and the bound of its second derivative
    M A e^{A τ}, ν the P-log-norm of A), h doubled from the last step and halved until it
    holds, until it falls below :data:`_WALK_END` of dt.  The bounds are the local ones, at
    dt: the steps do not shrink with the frequency (the bound from 0, ‖M‖_P e^{‖A‖_P dt}, grew
    as e^{ω dt √κ(P)}: 150 s at ω = 50).  One P per stretch serves every D of the range (E is
    affine in D) and every sequence of samples."""
    ends = _ends(design)
    if ends is None:
        return None
    e = _EulerNorms(design, ends)
    dt = _first_crossing(e.bound)
    chosen, h = e.P, dt
    for _ in range(100000):
        stretch = e.at(dt, chosen)
        if stretch is None:
            break
        h *= 2
        while h >= _WALK_END * dt and not stretch.holds(h):
            h /= 2
        if h < _WALK_END * dt:
            break
        dt, chosen = dt + h, stretch.norm.P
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
      walked on with a second-order bound of E over each stretch (:class:`_Stretch`), each
      stretch in the norm of :func:`_common_norms` that contracts best there, not the
      continuous certificate's alone (#25 item 4: in it the walk stopped 2.8× below the truth
      on a cubic model, where E's spectral radius reaches 1 at 0.2251 s) (:func:`euler_limit`).
      Below the limit the error contracts, in one norm per stretch of dt, at every sample whose
      D lies in the certified range, whatever D the other samples hold (D frozen over the
      sample, as the euler update holds D(x_k); the norms in double precision, the limit taken
      1e-6 below); 0 when no limit is certified (a vector D(x) over the state: no dt is).
      For a constant D the truth is where E's spectral radius reaches 1, and the walk stops
      within about 1 % of it; for a varying n that point, at the worst frozen n, bounds the
      truth from above.
    * rk4: ``disc_radius``·h with h from :func:`disc_limit`: ‖I + h M‖_P < 1 in one P for every
      D of the range (affine in D: checked at its ends, in rationals), and von Neumann's
      inequality bounds ‖R(dt M)‖_P, dt ≤ r h, by max |R| ≤ 1 over the disc D(−r, r) (RK4's
      region holds it): every step a contraction in that one P, D frozen over the sample,
      whatever D the other samples hold; 0 when not certified.  h stays below the
      forward-Euler limit of every end (the poles' disc), so for real poles it comes within
      0.3 % (1.39 against 1.3926) and the conditioning of P of RK4's exact limit; for complex
      ones the disc is smaller than RK4's region.  (The certificate's P alone, 2λ0/μ², gave
      0.0296 s against the exact 0.9285 s on a triple pole −3: there the step's transient
      growth needs a P made for it.)
    """
    if method.name == "lowpass":
        return None, ("the exact zero-order hold of the frozen observer: "
                      "|e^(M dt)|_P <= e^(-lambda0 dt) for every dt")
    if method.name == "euler":
        limit = euler_limit(design)
        if limit is None:
            return 0.0, "no step of euler is certified when D depends on the state"
        return limit, ("|e^(A dt) - K D C Gamma_A|_P < 1 for every D of the certified range and "
                       "every smaller dt, in one P per stretch of dt")
    ends = _exact_ends(design)
    if ends is None or method.disc_radius is None:
        return 0.0, f"no step of {method.name} is certified when D depends on the state"
    h = disc_limit(design, ends)
    return (method.disc_radius * h * (1 - _MARGIN),
            f"r h, r = {method.disc_radius:g}: |I + h M|_P < 1 in one P for every D of the "
            "certified range (checked in rationals at its ends), so |R(dt M)|_P <= 1 for "
            "dt <= r h (von Neumann), D frozen over the sample")


def disc_limit(design, ends: list) -> float:
    """The largest h found with ‖I + h M‖_P < 1 in one P for every D of ``ends``' convex
    hull (M = A − K D C), the P proved in rationals: a P found for h serves every smaller h
    (‖I + h M‖_P is convex in h, 1 at 0).  No h of the kind reaches the forward-Euler limit
    min −2 Re μ/|μ|² over the poles μ of any end (where I + h M leaves the unit disc); the
    search bisects below it over the candidate norms of :func:`_common_norms` (the continuous
    certificate's P, the discrete Lyapunov solution of each I + h M, their sum), so for a
    constant D it comes within the conditioning of that solution of the limit: for a constant
    D whose poles are real, of RK4's exact limit.  Never below 2λ0/μ², what the certificate's
    P gives."""
    from .exosystem import error_matrix
    gain = design.exosystem
    P0 = np.array(sp.Matrix(gain.certificate.P).evalf(17), dtype=float)
    exact = [error_matrix(gain.exo, sp.Matrix(gain.K), D) for D in ends]
    Ms = [np.array(M.evalf(17), dtype=float) for M in exact]
    I = np.eye(len(P0))
    ceiling = min(float(min(-2 * mu.real / abs(mu) ** 2 for mu in np.linalg.eigvals(M)))
                  for M in Ms)

    def norm_for(h: float) -> np.ndarray | None:
        steps = [I + h * M for M in Ms]
        return next((P for P in _common_norms(steps, [P0])
                     if max(_p_norm(P, T) for T in steps) < 1 - 1e-9), None)

    lo, hi, found = 0.0, ceiling, None
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        P = norm_for(mid)
        lo, hi, found = (mid, hi, P) if P is not None else (lo, mid, found)
    floor = 2 * float(gain.lambda0) / max(_p_norm(P0, M) for M in Ms) ** 2
    if found is not None and _contracts_exactly(found, lo, exact):
        return max(lo, floor)
    return floor


def _contracts_exactly(P: np.ndarray, h: float, exact: list) -> bool:
    """P − Tᵀ P T ≻ 0 for T = I + h M of each exact M, P and h as the rationals they round to:
    ‖I + h M‖_P < 1 proved, not computed."""
    from fractions import Fraction
    from .exosystem import _as_rational, positive_definite
    R = _as_rational(P)
    h_exact = sp.Rational(Fraction(h))
    for M in exact:
        T = sp.eye(M.rows) + h_exact * M
        if not positive_definite(R - T.T * R * T):
            return False
    return positive_definite(R)


__all__ = ["Pieces", "euler", "euler_limit", "lowpass", "lowpass_next", "pieces", "step_limit",
           "transition_integral"]
