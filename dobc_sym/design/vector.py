"""The vector observer (issue #14): q disturbances, m inputs, q outputs.

For ẋ = f(x) + g1(x)·u + g2(x)·w with u ∈ ℝ^m, w ∈ ℝ^q and y = h(x) ∈ ℝ^q:

* for each output j, ρ_j is the relative degree from the disturbances to h_j, the smallest k
  with L_(g2,c) L_f^(k−1) h_j ≢ 0 for some column c of g2, and φ_j = L_f^(ρ_j−1) h_j;
* the decoupling matrix D(x) (q×q) has D_jc = L_(g2,c) L_f^(ρ_j−1) h_j; the scalar n(x) of
  Assumption 1 is its 1×1 case;
* with a constant gain P0 (q×q), p(x) = P0·φ(x) and l(x) = ∂p/∂x = P0·∂φ/∂x (q×n):
      ż = −l g2 (z + p) − l (f + g1 u) = −P0 D(x) (z + p) − P0 L_(f+g1 u) φ,   ŵ = z + p,
  so the error e = w − ŵ obeys ė = ẇ − P0 D(x) e;
* convergence: λ0 ≤ min over the domain of λ_min(½(P0 D + (P0 D)ᵀ)) > 0 (certified by
  :func:`dobc_sym.symbolic.eigen.min_eigenvalue`, exact when D does not depend on the state)
  gives d‖e‖²/dt ≤ −2λ0‖e‖² + 2‖ẇ‖‖e‖, so ‖w − ŵ‖₂ ≤ wd/λ0 in steady state for ‖ẇ‖₂ ≤ wd;
* matching: G0(x) (m×q) with g1 G0 = g2 (eq. 11 with a matrix), β = −G0 (Theorem 3).

The per-output chains are the scalar design's :class:`~.observer.OutputChain` and
:func:`~.observer.column_degree` (its one-output, one-column case is ρ and n).
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import sympy as sp
from sympy import S
from sympy.core.evalf import PrecisionExhausted

from ..budget import limited, stage
from ..errors import DerivationError
from ..symbolic.expansion import bounded
from ..symbolic.graph import Graph, canonical, finish
from ..symbolic.lie import (Undecided, constant_value, exact_parameter_values, gradient,
                            is_identically_zero, lie_derivative, state_dependence)
from .common import Design
from .numbers import check_gain, require_double
from .vector_control import vector_controller
from .control import VectorMatching
from .observer import (OutputChain, RelativeDegree, column_degree, estimate_symbols,
                       gain_symbols, simplest, state_symbols)


@dataclass(frozen=True, eq=False)
class VectorDerivation(Design):
    """The design of a vector model; attribute names follow the JSON keys."""

    system: Any
    chains: tuple                       # one RelativeDegree per output (n: its row of D)
    n: sp.ImmutableMatrix               # D(x), q×q
    p0: sp.ImmutableMatrix              # P0's values
    p0_symbol: sp.ImmutableMatrix       # p0_11, p0_12, ...
    z_symbol: sp.ImmutableMatrix        # z_1, ..., z_q
    lambda0: sp.Expr                    # ≤ min λ_min(½(P0 D + (P0 D)ᵀ)) over the domain
    lambda0_method: str
    rate_max: sp.Expr                   # ≥ max ‖P0 D(x)‖₂ over the domain (the fastest rate)
    p: tuple                            # P0·φ
    l: sp.ImmutableMatrix               # ∂p/∂x, q×n
    z_dot: tuple
    w_hat: tuple
    matching: VectorMatching
    controller: Any                     # VectorController: α, β and u = α + β ŵ
    disturbance_rate: sp.Expr | None
    estimation_error_bound: sp.Expr | None   # wd/λ0
    warnings: tuple
    w_hat_symbol: sp.ImmutableMatrix = None   # w_hat_1, ..., w_hat_q (set in __post_init__)
    #: L_(f+g1 u) φ_j per output (ż = −P0 D (z + p) − P0·drift): what the sampled low-pass and
    #: the C read; derived with the design (computed here only for a cache written without it)
    drift_derivative: tuple = None

    def __post_init__(self):
        if self.w_hat_symbol is None:
            object.__setattr__(self, "w_hat_symbol", estimate_symbols(len(self.z_symbol)))
        if self.drift_derivative is None:
            object.__setattr__(self, "drift_derivative",
                               tuple(drift_derivatives(self.system, self.output_derivative,
                                                       Graph())))

    relative_degree = property(lambda self: [c.rho for c in self.chains])
    output_derivative = property(lambda self: [c.output_derivative for c in self.chains])
    matched = property(lambda self: self.matching.matched)
    matching_reason = property(lambda self: self.matching.reason)
    g0 = property(lambda self: self.matching.g0)
    beta = property(lambda self: self.controller.beta)                 # m×q
    beta_kind = property(lambda self: self.controller.beta_kind)
    beta_reason = property(lambda self: self.controller.beta_reason)
    alpha = property(lambda self: self.controller.alpha)               # m expressions
    control = property(lambda self: self.controller.control)           # u = α + β ŵ
    coefficients = property(lambda self: self.controller.coefficients)
    input_relative_degree = property(lambda self: self.controller.input_degrees)
    input_gain = property(lambda self: self.controller.decoupling)     # A(x)
    zero_dynamics = property(lambda self: self.controller.zero_dynamics)

    @property
    def observer(self) -> dict:
        return {"z_dot": list(self.z_dot), "w_hat": list(self.w_hat)}

    @property
    def param_symbols(self) -> tuple:
        """The parameter vector's symbols: the model's [parameters] in file order, then P0's
        entries row by row (p0_11, p0_12, ..., p0_qq)."""
        return (*self.system.parameters, *self.p0_symbol)

    def default_params(self) -> list[float]:
        """The parameter vector with the model's values and P0's (given or designed)."""
        values = exact_parameter_values(self.system)
        return ([float(v) for v in self.system.parameters.values()]
                + [float(v.xreplace(values)) for v in self.p0])

    def __repr__(self) -> str:
        return (f"VectorDerivation(name={self.name!r}, relative_degree={self.relative_degree}, "
                f"lambda0={float(self.lambda0):.6g}, matched={self.matched})")


def derive_vector(system, seconds: float) -> VectorDerivation:
    """The vector design (module docstring) for a validated vector ``system``."""
    graph = Graph()
    q = len(system.disturbances)
    columns = [list(system.g2[:, c]) for c in range(q)]
    labels = [f"g2_{c + 1}" for c in range(q)]
    chains = []
    # each output's L_f^k h_j, computed once: the controller reads the same chains
    outputs = [OutputChain(system, graph, h, f"h_{j + 1}") for j, h in enumerate(system.h)]
    with stage("the relative degrees from the disturbances (L_g2 L_f^k h_j)"):
        for j, h in enumerate(system.h):
            name = f"h_{j + 1}"
            rd = column_degree(system, graph, outputs[j], columns, labels)
            if rd is None:
                raise DerivationError(
                    f"no disturbance reaches {name} = {h}: L_g2 L_f^k {name} is identically "
                    f"zero for every k below {len(system.states)} (Assumption 1 fails)")
            row = tuple(simplest(finish(c, graph), graph, "D(x)") for c in rd.n)
            chains.append(RelativeDegree(rd.rho, tuple(finish(e, graph)
                                                       for e in rd.lie_derivatives), row))
    D = sp.ImmutableMatrix([list(c.n) for c in chains])
    warnings = list(system.warnings)
    P0 = system.p0 if system.p0 is not None else designed_gain(
        system, D, 1 if system.bandwidth is None else system.bandwidth)
    check_gain(P0, system, "given" if system.p0 is not None else "bandwidth·D(x̄)⁻¹")
    in_range = _in_range(P0, system)
    with stage("certifying the rate λ0 of P0·D(x) over the domain"), in_range:
        depends = gain_dependence(system, sp.ImmutableMatrix(P0 * D), graph)
        lam0, method = rate(system, D, P0, graph, seconds, depends)
    if system.error_bound is not None:   # P0 scaled by c > 0: P0·D depends on the same states
        P0, lam0, method = _scaled_for_bound(system, P0, lam0, method)
    with stage("bounding the fastest rate max ‖P0·D(x)‖₂ over the domain"), \
            _in_range(P0, system):
        nu = fastest_rate(system, D, P0, graph, seconds, depends)
    if system.bandwidth is not None and lam0 < system.bandwidth / 2:
        warnings.append(f"the certified rate lambda0 = {float(lam0):.6g} 1/s is below half the "
                        f"bandwidth {system.bandwidth} 1/s that designed P0 at the nominal point: "
                        "D(x) varies strongly over the domain")
    P0s, Zs = gain_symbols(q), state_symbols(q)
    with stage("the vector observer"):
        p, l, z_dot, w_hat, drift = _observer(system, chains, D, P0s, Zs, graph)
    match = vector_matching(system, graph)
    with stage("the controller (eq. 8)"):
        ctrl = vector_controller(system, graph, chains, outputs, match, estimate_symbols(q),
                                 seconds)
    warnings += ctrl.warnings
    wd = system.disturbance_rate
    return VectorDerivation(system, tuple(chains), D, P0, P0s, Zs, lam0, method, nu, p, l,
                            z_dot, w_hat, match, ctrl, wd, None if wd is None else wd / lam0,
                            tuple(warnings), drift_derivative=drift)


def _scaled_for_bound(system, P, lam1, method):
    """P0 = c·P for error_bound ε: λ_min(sym(c P D)) = c·λ_min(sym(P D)) ≥ c·λ1 for c > 0, so
    c = wd/(ε λ1) (rounded up) gives wd/λ0 ≤ ε.  P0 is kept exact (the rationals of P's binary
    entries times c), so the certificate of P holds for it exactly."""
    wd, eps = system.disturbance_rate, system.error_bound
    exact = sp.Rational(repr(float(wd))) / (sp.Rational(repr(float(eps))) * sp.Rational(lam1))
    require_double("the scale c = wd/(error_bound·lambda0) of P0", exact)
    c = sp.Rational(float(exact) * (1 + 1e-12))
    P0 = sp.ImmutableMatrix(P.applyfunc(lambda e: c * sp.Rational(e)))
    check_gain(P0, system, "scaled for error_bound")
    lam0 = sp.Float(float(c * sp.Rational(lam1)) * (1 - 1e-14), 15)
    return P0, lam0, (f"{method}; P0 = c·D(x̄)⁻¹ scaled by c = {float(c):.6g} so that "
                      f"wd/lambda0 <= error_bound = {float(eps):g}")


@contextmanager
def _in_range(P0, system):
    """The rate computations with P0 in the range of doubles but its products beyond it
    (P0 = 1e308·I): a one-line DerivationError naming P0 rather than mpmath's or Python's
    arithmetic error."""
    try:
        yield
    except (PrecisionExhausted, OverflowError, ZeroDivisionError) as exc:
        values = exact_parameter_values(system)
        largest = max((abs(float(e.xreplace(values))) for e in P0), default=0.0)
        raise DerivationError(f"P0 (entries up to {largest:.4g} in magnitude) is beyond the "
                              f"range where the rate of P0·D(x) can be computed in doubles "
                              f"({type(exc).__name__}): use a smaller gain or bandwidth") \
            from None


def nominal_point(system) -> dict:
    """x̄, where bandwidth or error_bound design P0: ``nominal``, else the domain's centre (0 for
    a state without a domain), exact."""
    if system.nominal is not None:
        return dict(zip(system.states, system.nominal))
    return {x: (sp.Rational(repr(system.domain[x][0])) + sp.Rational(repr(system.domain[x][1])))
            / 2 if x in system.domain else sp.Integer(0) for x in system.states}


def designed_gain(system, D: sp.ImmutableMatrix, lam=None) -> sp.ImmutableMatrix:
    """P0 = λ·D(x̄)⁻¹ for ``bandwidth`` λ (or ``lam``): P0·D(x̄) = λ·I, so the error decays at λ in every
    direction at the nominal point x̄ (``nominal``, default the domain's centre, 0 for a state
    without a domain); rate() then certifies what holds over the whole domain."""
    values = exact_parameter_values(system)
    at = nominal_point(system)
    with limited("designing P0 from the bandwidth"):
        Dbar = sp.Matrix(D.xreplace({**values, **at}))          # exact numbers
        scale = max((abs(float(e)) for e in Dbar), default=1.0) or 1.0
        if abs(float(Dbar.det())) <= 1e-12 * scale ** Dbar.rows:
            raise DerivationError("D(x) is singular at the nominal point "
                                  + ", ".join(f"{x} = {v}" for x, v in at.items())
                                  + ": bandwidth cannot design P0 = bandwidth·D⁻¹ there (give "
                                  "[observer] nominal = [...] elsewhere, or P0)")
        lam = system.bandwidth if lam is None else lam
        P0 = (lam * Dbar.inv()).applyfunc(lambda e: sp.Float(sp.N(e, 30), 15))
    return sp.ImmutableMatrix(P0)


def drift_derivatives(system, phi, graph: Graph) -> list:
    """L_(f+g1 u) φ_j for each output j: φ's rate along the plant without the disturbance."""
    drift = [fi + sum((system.g1[i, k] * u for k, u in enumerate(system.inputs)), S.Zero)
             for i, fi in enumerate(system.f)]
    return [lie_derivative(e, system.states, drift, graph) for e in phi]


def _observer(system, chains, D, P0s, Zs, graph):
    """p = P0 φ, l = P0 ∂φ/∂x, ż = −P0 D (z + p) − P0 L_(f+g1 u) φ, ŵ = z + p (l g2 = P0 D by
    the definition of D; l (f + g1 u) is one directional derivative per output), and the
    drift L_(f+g1 u) φ itself."""
    phi = sp.Matrix([c.output_derivative for c in chains])
    grads = sp.Matrix([list(gradient(e, system.states, graph)) for e in phi])
    l_drift = sp.Matrix(drift_derivatives(system, phi, graph))
    p = P0s * phi
    z_dot = -P0s * D * (Zs + p) - P0s * l_drift
    l = sp.ImmutableMatrix((P0s * grads).applyfunc(lambda e: finish(e, graph)))
    return (tuple(finish(e, graph) for e in p), l, tuple(finish(e, graph) for e in z_dot),
            tuple(finish(e, graph) for e in Zs + p), tuple(l_drift))


def gain_dependence(system, M: sp.ImmutableMatrix, graph: Graph) -> list:
    """The states P0·D (``M``) depends on at the parameter values, in the order found (the zero
    test of :func:`~dobc_sym.symbolic.lie.state_dependence` on every entry)."""
    depends = []
    for i, e in enumerate(M):
        for x in state_dependence(e, system, graph, f"(P0·D)[{i // M.cols}][{i % M.cols}]"):
            if x not in depends:
                depends.append(x)
    return depends


def rate(system, D: sp.ImmutableMatrix, P0: sp.ImmutableMatrix, graph: Graph,
         seconds: float, depends: list | None = None) -> tuple[sp.Expr, str]:
    """λ0: exact when P0·D depends on no state (at the parameter values), else a certified
    lower bound of min λ_min(½(P0 D + (P0 D)ᵀ)) over the [domain] box.  ``depends``: the
    states of :func:`gain_dependence`, when known."""
    M = sp.ImmutableMatrix(P0 * D)
    what = "the symmetric part of P0·D(x)"
    if depends is None:
        depends = gain_dependence(system, M, graph)
    if not depends:
        values = exact_parameter_values(system)
        A = sp.Matrix(M.shape[0], M.shape[1], lambda i, j: constant_value(
            M[i, j], system, graph, "P0·D"))
        with limited("the eigenvalues of P0·D"):
            eigs = sp.Matrix((A + A.T) / 2).eigenvals()
            lam0 = min(eigs, key=lambda v: float(sp.re(v)))
        if not lam0 > 0:
            singular = sp.Matrix(D.xreplace(values)).det() == 0
            raise DerivationError(f"{what} has smallest eigenvalue {lam0}, not positive: the "
                                  "observer error does not converge"
                                  + ("; D is singular" if singular else ""))
        return lam0, "exact: P0·D does not depend on the state at the model's parameter values"
    missing = [s.name for s in depends if s not in system.domain]
    if missing:
        raise DerivationError(
            f"P0·D(x) depends on the state ({', '.join(s.name for s in depends)}): λ0 is "
            "certified over a box; add a [domain] table with "
            + ", ".join(f"{m} = [lower, upper]" for m in missing))
    box = {s: system.domain[s] for s in depends}
    from ..symbolic.eigen import min_eigenvalue  # deferred: numpy, which a scalar derive skips
    b = min_eigenvalue(M, box, dict(system.parameter_values), what=what, seconds=seconds,
                       singular=D)
    where = ", ".join(f"{s.name} in [{lo:g}, {hi:g}]" for s, (lo, hi) in box.items())
    return sp.Float(b.lower, 15), (f"certified by branch and bound (second-order Taylor bounds "
                                   f"and Weyl's inequality on interval enclosures) over {where} "
                                   f"({b.boxes} boxes)")


def fastest_rate(system, D: sp.ImmutableMatrix, P0: sp.ImmutableMatrix, graph: Graph,
                 seconds: float, depends: list | None = None) -> sp.Expr:
    """ν ≥ max over the domain of ‖P0 D(x)‖₂: exact (rounded up) when P0·D depends on no state,
    else certified by :func:`~dobc_sym.symbolic.eigen.max_norm` over the [domain] box."""
    M = sp.ImmutableMatrix(P0 * D)
    if depends is None:
        depends = gain_dependence(system, M, graph)
    values = dict(system.parameter_values)
    if not depends:
        import numpy as np
        A = np.array([[float(constant_value(M[i, j], system, graph, "P0·D"))
                       for j in range(M.cols)] for i in range(M.rows)])
        return sp.Float(float(np.linalg.norm(A, 2)) * (1 + 1e-12), 15)
    box = {s: system.domain[s] for s in depends}
    from ..symbolic.eigen import max_norm         # deferred: numpy (as min_eigenvalue)
    return sp.Float(max_norm(M, box, values, what="P0·D(x)", seconds=min(seconds, 30.0)), 15)


def vector_matching(system, graph: Graph) -> VectorMatching:
    """G0 (m×q) with g1·G0 = g2: G0 = g1_S⁻¹ g2_S on the first set S of m rows where g1 is
    non-singular (its determinant not identically zero, by the zero test), then every entry of
    g1·G0 − g2 checked with the zero test.  When g1's columns are dependent (no such S) the
    system is solved by Gauss-Jordan elimination with the free entries set to 0."""
    g1, g2 = sp.Matrix(system.g1), sp.Matrix(system.g2)
    if g1.rows != g2.rows or g1.cols == 0:
        return VectorMatching(False, None, "g1 has no columns")
    G0 = _square_solve(system, graph, g1, g2)
    if G0 is None:
        try:
            with limited("solving the matching condition g1·G0 = g2"):
                sol, free = g1.gauss_jordan_solve(g2)
                G0 = sol.xreplace({t: 0 for t in free})
        except ValueError:
            return VectorMatching(False, None, "g1·G0 = g2 has no solution: g2 is not in the "
                                               "span of g1's columns")
    with limited("solving the matching condition g1·G0 = g2"):
        G0 = G0.applyfunc(lambda e: sp.factor(sp.cancel(bounded(e))))
        residual = (g1 * G0 - g2).applyfunc(lambda e: canonical(sp.cancel(bounded(e))))
    for i in range(residual.rows):
        for j in range(residual.cols):
            try:
                zero = is_identically_zero(residual[i, j], system, graph,
                                           f"(g1·G0 − g2)[{i}][{j}]")
            except Undecided as exc:
                raise DerivationError(f"matching condition (11): {exc}") from None
            if not zero:
                return VectorMatching(False, None, f"g1·G0 = g2 has no solution: entry "
                                                   f"[{i}][{j}] leaves {residual[i, j]}")
    return VectorMatching(True, sp.ImmutableMatrix(G0), "G0 solves g1·G0 = g2 exactly")


def _square_solve(system, graph: Graph, g1: sp.Matrix, g2: sp.Matrix) -> sp.Matrix | None:
    """g1_S⁻¹ g2_S for the first m rows S (in order, rows of zeros skipped) where det g1_S is
    not identically zero; None when no set of rows is tried successfully (at most 200)."""
    import itertools
    m = g1.cols
    rows = [i for i in range(g1.rows) if any(e != 0 for e in g1.row(i))]
    for k, S in enumerate(itertools.combinations(rows, m)):
        if k >= 200:
            return None
        sub = g1.extract(list(S), list(range(m)))
        with limited("solving the matching condition g1·G0 = g2"):
            det = sp.cancel(bounded(sub.det(method="berkowitz")))
        try:
            if is_identically_zero(det, system, graph, "a determinant of g1's rows"):
                continue
        except Undecided:
            continue
        with limited("solving the matching condition g1·G0 = g2"):
            return sub.adjugate() * g2.extract(list(S), list(range(g2.cols))) / det
    return None
