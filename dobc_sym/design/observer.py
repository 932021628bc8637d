"""The nonlinear disturbance observer of Theorem 1 (Chen & Guo 2004, eqs. 3-7), for every shape.

For ẋ = f(x) + g1(x)·u + g2(x)·w with u ∈ ℝ^m, w ∈ ℝ^q and y = h(x) ∈ ℝ^q (the scalar model is
m = q = 1):

* for each output j, ρ_j is the relative degree from the disturbances to h_j, the smallest k
  with L_(g2,c) L_f^(k−1) h_j ≢ 0 for some column c of g2, and φ_j = L_f^(ρ_j−1) h_j;
* the decoupling matrix D(x) (q×q) has D_jc = L_(g2,c) L_f^(ρ_j−1) h_j; the scalar n(x) of
  Assumption 1 is its 1×1 case;
* with a constant gain P0 (q×q; p0 for a scalar model, :mod:`.gain`), p(x) = P0·φ(x) and
  l(x) = ∂p/∂x = P0·∂φ/∂x (q×n):
      ż = −l g2 (z + p) − l (f + g1 u) = −P0 D(x) (z + p) − P0 L_(f+g1 u) φ,   ŵ = z + p,
  so the error e = w − ŵ obeys ė = ẇ − P0 D(x) e.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy import S

from ..budget import limited, stage
from ..errors import DerivationError
from .. import functions
from ..functions import NoDerivative
from ..symbolic.certify import Vanishes, bound_abs
from ..symbolic.expansion import MAX_TERMS, expanded_terms
from ..symbolic.graph import Graph, add, finish, matmul, mul
from ..symbolic.internal import Internal, spoken
from ..symbolic.lie import (Undecided, constant_value, gradient, is_identically_zero,
                             lie_derivative, state_dependence)

#: the scalar design's own quantities: objects no model name can equal (:mod:`..symbolic.internal`)
P0 = Internal("p0", real=True)
Z = Internal("z", real=True)
W_HAT = Internal("w_hat", real=True)


@dataclass(frozen=True)
class RelativeDegree:
    rho: int
    lie_derivatives: tuple      # L_f^k h, k = 0..rho-1
    #: L_v L_f^(rho-1) h: for one vector v an expression (g2: n of Assumption 1); for the
    #: columns of g2 the output's row of D(x), a tuple (a design's chains hold rows)
    n: sp.Expr | tuple

    @property
    def output_derivative(self) -> sp.Expr:
        """L_f^(ρ−1) h."""
        return self.lie_derivatives[-1]


class OutputChain:
    """L_f^k h for k = 0, 1, ...: each computed once, when first asked for.  ``output`` is one
    of a vector model's outputs (default h itself), ``name`` how messages call it."""

    def __init__(self, system, graph: Graph, output: sp.Expr | None = None, name: str = "h"):
        self.system, self.graph, self.name = system, graph, name
        self._items = [system.h if output is None else output]

    def __getitem__(self, k: int) -> sp.Expr:
        s = self.system
        while len(self._items) <= k:
            with stage(f"computing L_f^{len(self._items)} {self.name}"):
                self._items.append(self.along(self._items[-1], s.f))
        return self._items[k]

    def along(self, phi: sp.Expr, vector, graph: Graph | None = None) -> sp.Expr:
        """L_vector phi for an entry phi of the chain; a step or kink it would differentiate
        (:class:`~dobc_sym.functions.NoDerivative`) is named as this chain's."""
        try:
            return lie_derivative(phi, self.system.states, vector, graph or self.graph)
        except NoDerivative as exc:
            raise exc.within(f"{self.name}'s chain") from None


def relative_degree(system, graph: Graph, chain: OutputChain, vector=None,
                    label: str = "g2") -> RelativeDegree | None:
    """ρ from the signal entering through ``vector`` (default g2, Assumption 1) to h:
    L_v L_f^k h ≡ 0 for k < ρ−1 and L_v L_f^(ρ−1) h ≢ 0.  None when every L_v L_f^k h,
    k < n, is identically zero (the signal never reaches h).  The one-column case of
    :func:`column_degree`."""
    got = column_degree(system, graph, chain, [system.g2 if vector is None else vector],
                        [label])
    return None if got is None else RelativeDegree(got.rho, got.lie_derivatives, got.n[0])


def column_degree(system, graph: Graph, chain: OutputChain, columns, labels,
                  what: str = "relative degree through") -> RelativeDegree | None:
    """ρ from the signals entering through ``columns`` to the chain's output: the smallest k
    with L_(v_c) L_f^(k−1) h ≢ 0 for some column v_c; ``n`` is then the row of those
    coefficients, one per column (the output's row of D(x)).  None when the signals never
    reach the output."""
    states = system.states
    for k in range(len(states)):
        phi = chain[k]
        row = []
        for vector, label in zip(columns, labels):
            c = chain.along(phi, vector, graph)
            name = f"L_{label} L_f^{k} {chain.name}" if k else f"L_{label} {chain.name}"
            try:
                zero = is_identically_zero(c, system, graph, name)
            except Undecided as exc:
                raise DerivationError(f"{what} {', '.join(labels)}: {exc}") from None
            row.append(S.Zero if zero else c)
        if any(c is not S.Zero for c in row):
            return RelativeDegree(k + 1, tuple(chain[i] for i in range(k + 1)), tuple(row))
        if not (graph.symbols(phi) & set(states)):
            break
    return None


def scalar_chain(system, graph: Graph, outputs) -> tuple:
    """ρ, L_f^k h and n of a scalar model (Assumption 1) as the one chain of every shape (n: its
    1-entry row of D), or the error of Assumption 1; n simplified when it depends on the state
    (it may be constant in disguise, sin² + cos²)."""
    rd = relative_degree(system, graph, outputs[0])
    if rd is None:
        raise DerivationError(
            f"the disturbance {system.disturbance} never reaches h: L_g2 L_f^k h is "
            f"identically zero for every k below {len(system.states)}, so the relative degree "
            f"from {system.disturbance} to h is not defined (Assumption 1 fails)")
    lie_derivatives = tuple(finish(e, graph) for e in rd.lie_derivatives)
    n = finish(rd.n, graph)
    if graph.symbols(n) & set(system.states):
        n = simplest(n, graph)
    return (RelativeDegree(rd.rho, lie_derivatives, (n,)),)


def output_chains(system, graph: Graph, outputs) -> tuple:
    """ρ_j, L_f^k h_j and the row of D(x) for each output of a vector model (``outputs``: their
    :class:`OutputChain`, shared with the controller)."""
    q = len(system.disturbances)
    columns = [list(system.g2[:, c]) for c in range(q)]
    labels = [f"g2_{c + 1}" for c in range(q)]
    chains = []
    for j, h in enumerate(system.h):
        rd = column_degree(system, graph, outputs[j], columns, labels)
        if rd is None:
            raise DerivationError(
                f"no disturbance reaches h_{j + 1} = {h}: L_g2 L_f^k h_{j + 1} is identically "
                f"zero for every k below {len(system.states)} (Assumption 1 fails)")
        row = tuple(simplest(finish(c, graph), graph, "D(x)", D_SIMPLIFY_OPS) for c in rd.n)
        chains.append(RelativeDegree(rd.rho, tuple(finish(e, graph)
                                                   for e in rd.lie_derivatives), row))
    return tuple(chains)


def state_box(system, depends, what: str, certified: str) -> dict:
    """The [domain] box of the states ``depends`` that ``what`` depends on (``certified`` is
    certified over it), or the error naming the states the model gives no bounds for."""
    missing = [s.name for s in depends if s not in system.domain]
    if missing:
        raise DerivationError(
            f"{what} depends on the state ({', '.join(s.name for s in depends)}): {certified} "
            "is certified over a box; add a [domain] table with "
            + ", ".join(f"{m} = [lower, upper]" for m in missing))
    return {s: system.domain[s] for s in depends}


@dataclass(frozen=True)
class NBounds:
    n0: sp.Expr         # min |n(x)| (exact) or a certified lower bound of it
    n_max: sp.Expr      # max |n(x)| (exact) or a certified upper bound of it
    sign: int
    certified: bool
    method: str


def n_bounds(system, n: sp.Expr, graph: Graph, seconds: float = 60.0) -> NBounds:
    """n0 = min |n(x)|, n_max and the sign of n (Assumption 1, Remark 2).

    Exact when n does not depend on the state once parameter values are substituted; otherwise
    certified over the model's [domain] box by interval branch and bound (tight to 1 %).
    """
    shown = spoken(n, system) if graph.tree_ops(n) < 200 else "L_g2 L_f^(rho-1) h"
    depends = state_dependence(n, system, graph, "n")   # in the order of the states
    values = dict(system.parameter_values)
    if not depends:
        value = constant_value(n, system, graph, "n")
        if value.is_zero:
            raise DerivationError(f"n = {shown} is zero at the model's parameter values "
                                  "(Assumption 1 needs n(x) != 0)")
        sign = 1 if value > 0 else -1
        method = ("exact: n does not depend on the state" if not (graph.symbols(n) & set(system.states))
                  else "exact: n does not depend on the state at the model's parameter values")
        return NBounds(abs(value), abs(value), sign, True, method)
    box = state_box(system, depends, f"n(x) = {shown}", "n0 = min |n(x)|")
    try:
        b = bound_abs(n, box, values, what=f"n(x) = {shown}", seconds=seconds)
    except Vanishes as exc:
        raise DerivationError(f"{exc} (Assumption 1 needs n(x) != 0)") from None
    where = ", ".join(f"{s.name} in [{lo:g}, {hi:g}]" for s, (lo, hi) in box.items())
    return NBounds(sp.Float(b.lower, 15), sp.Float(b.upper, 15), b.sign, True,
                   f"certified by interval branch and bound over {where} ({b.boxes} boxes)")


def choose_p0(system, n0: sp.Expr, sign: int, n_max: sp.Expr) -> tuple[sp.Expr, str]:
    """The gain p0: given (checked against Remark 2), sign(n)·λ/n0 from a wanted rate λ (the
    error of eq. 10 decays at p0·n(x) ≥ λ), or sign(n)·wd/(ε·n0) from the bound (7)."""
    if system.p0 is not None:
        p0 = system.p0
        if (p0 > 0) != (sign > 0):
            need = "positive" if sign > 0 else "negative"
            raise DerivationError(
                f"p0 = {p0} has the wrong sign: n(x) is {need} so p0 must be {need} (Remark 2)")
        return p0, "given"
    if system.bandwidth is not None:
        lam = system.bandwidth
        p0 = sign * lam / n0
        return p0, (f"chosen from bandwidth = {lam}: the error of eq. (10) decays at least at "
                    f"|p0| n0 = {lam} 1/s over the domain, at most at |p0| n_max = "
                    f"{float(abs(p0) * n_max):.6g} 1/s")
    wd, eps = system.disturbance_rate, system.error_bound
    return sign * wd / (eps * n0), "chosen from disturbance_rate and error_bound (eq. 7)"


@dataclass(frozen=True)
class Observer:
    """The observer of every shape (q estimates; the scalar one's q = 1)."""

    p: tuple                    # P0·φ (eq. 6), q expressions
    l: sp.ImmutableMatrix       # ∂p/∂x (eq. 5), q×n
    z_dot: tuple                # eq. 3
    drift: tuple                # L_(f + g1 u) φ_j, so that ż = −P0 D (z + p) − P0·drift
    w_hat: tuple                # ŵ = z + p (eq. 3)


def drift_derivatives(system, phi, graph: Graph) -> list:
    """L_(f+g1 u) φ_j for each output j: φ's rate along the plant without the disturbance."""
    g1 = sp.Matrix(system.g1)                  # n×m (a scalar model's g1 its one column)
    drift = [fi + sum((g1[i, k] * u for k, u in enumerate(system.inputs)), S.Zero)
             for i, fi in enumerate(system.f)]
    return [lie_derivative(e, system.states, drift, graph) for e in phi]


def observer(system, chains, D, symbols, graph: Graph) -> Observer:
    """Theorem 1: p = P0 φ (6), l = P0 ∂φ/∂x (5), ż = −P0 D (z + p) − P0 L_(f+g1 u) φ,
    ŵ = z + p (3), and the drift L_(f+g1 u) φ itself (``symbols``: P0, z and ŵ).

    l·g2 is P0·D by the definition of D, and l·(f + g1 u) is P0 times the directional
    derivative of φ along f + g1 u: one forward pass on the graph per output, sharing its nodes
    with φ, rather than a sum over the n entries of the gradient.
    """
    P0s, Zs = sp.Matrix(symbols[0]), sp.Matrix(symbols[1])
    phi = sp.Matrix([c.output_derivative for c in chains])
    grads = sp.Matrix([list(gradient(e, system.states, graph)) for e in phi])
    l_drift = sp.Matrix(drift_derivatives(system, phi, graph))
    p = matmul(graph, P0s, phi)     # the products over the graph (matmul), in sympy's nesting
    w_hat = sp.ImmutableMatrix([add(graph, [z, e]) for z, e in zip(Zs, p)])
    rate = matmul(graph, matmul(graph, -P0s, D), w_hat)
    z_dot = [add(graph, [a, mul(graph, [S.NegativeOne, b])])
             for a, b in zip(rate, matmul(graph, P0s, l_drift))]
    l = sp.ImmutableMatrix(matmul(graph, P0s, grads).applyfunc(lambda e: finish(e, graph)))
    p, z_dot, drift, w_hat = (tuple(finish(e, graph) for e in v)
                              for v in (p, z_dot, l_drift, w_hat))
    return Observer(p, l, z_dot, drift, w_hat)


#: the largest entry of D(x) (tree operations) that is simplified: simplify takes 1.2–2 s on
#: each of the q² entries of a 3-link arm's M⁻¹ (120–150 operations) and more with each link;
#: a larger entry keeps the form the Lie derivatives produced (its zero tests and certificates
#: read the graph, not the printed form)
D_SIMPLIFY_OPS = 100


def simplest(e: sp.Expr, graph: Graph, what: str = "n(x)", limit: int = 400) -> sp.Expr:
    """``e`` simplified when it is small enough for sympy's simplify (at most ``limit`` tree
    operations) and that makes it shorter (simplify costs a noticeable fraction of a second:
    only where it can decide something), and only in the table's functions
    (:func:`~dobc_sym.functions.in_table`: never a Piecewise sympy made of sign(x)**2)."""
    if graph.tree_ops(e) > limit or expanded_terms([e]) > MAX_TERMS:
        return e    # simplify would multiply a power of a sum out (symbolic/expansion.py)
    with limited(f"simplifying {what}"):
        s = sp.simplify(e)
    return s if sp.count_ops(s) < sp.count_ops(e) and functions.in_table(s) else e


# the vector design's own quantities (#14), as the scalar one's are P0, Z and W_HAT

def gain_symbols(q: int) -> sp.ImmutableMatrix:
    """P0 in formulas: p0_11, p0_12, ... (row, column, from 1), as the scalar formulas use p0;
    like z_k and w_hat_k, :class:`~..symbolic.internal.Internal` symbols, never a model's.
    From q = 11 on the row and the column are parted by ``_`` (p0_1_11, p0_11_1), so that
    every entry has its own name: written together, P0[0][10] and P0[10][0] would both be
    p0_111, one symbol (equal Internals) for two entries.  Up to q = 10 the names written
    together are distinct (no index is 0) and stay what they were (C fields, CasADi
    parameters)."""
    sep = "" if q <= 10 else "_"
    return sp.ImmutableMatrix(q, q, lambda i, j: Internal(f"p0_{i + 1}{sep}{j + 1}", real=True))


def state_symbols(q: int) -> sp.ImmutableMatrix:
    """The observer's states z_1, ..., z_q."""
    return sp.ImmutableMatrix([Internal(f"z_{k + 1}", real=True) for k in range(q)])


def estimate_symbols(q: int) -> sp.ImmutableMatrix:
    """The estimate ŵ in the control law: w_hat_1, ..., w_hat_q (the scalar law uses w_hat)."""
    return sp.ImmutableMatrix([Internal(f"w_hat_{k + 1}", real=True) for k in range(q)])
