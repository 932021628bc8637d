"""Lie derivatives (forward mode on the shared expression graph) and exact zero tests."""
from __future__ import annotations

import random
from typing import Callable, Sequence

import sympy as sp
from sympy import Pow, S

from ..budget import limited
from .. import functions
from ..errors import DerivationError
from .adjoint import function_partial, reverse_gradient
from . import impulse
from .enclosure import Undefined, enclosure, point_enclosure
from .expansion import MAX_TERMS, expanded_terms
from .graph import CANONICAL_LIMIT, Graph, add, canonical, fold, mul, substitute


def _admissible_point(symbols) -> dict | None:
    """Values for ``symbols`` that each symbol's assumptions admit (1/8, 5/8, 9/8, ...:
    distinct, positive, never an integer; a symbol declared what its value is not, an integer
    or a negative one, gives None), in the order of their names."""
    point = {}
    for k, s in enumerate(sorted(symbols, key=str)):
        value = sp.Rational(4 * k + 1, 8)
        if any(getattr(value, f"is_{fact}", None) is not holds
               for fact, holds in s.assumptions0.items()):
            return None
        point[s] = value
    return point


def moved_states(states: Sequence[sp.Symbol], vector: Sequence[sp.Expr], graph: Graph
                 ) -> frozenset:
    """The states whose entry of ``vector`` sympy does not know to be zero (``v.is_zero is not
    True``), each entry decided once per graph (:attr:`~.graph.Graph.nonzero`)."""
    known = graph.nonzero
    point = None
    moved = []
    for x, v in zip(states, vector):
        hit = known.get(id(v))
        if hit is None:
            if point is None and not v.is_Number:
                point = _admissible_point(frozenset().union(
                    *(graph.symbols(e) for e in vector))) or {}
            hit = known[id(v)] = (_not_known_zero(v, point), v)
        if hit[0]:
            moved.append(x)
    return frozenset(moved)


def _not_known_zero(v: sp.Expr, point: dict | None) -> bool:
    """``v.is_zero is not True``, decided first by a witness: an entry whose rigorous
    enclosure at ``point`` (values its symbols' assumptions admit) excludes 0 is not zero for
    every admissible value, so sympy's assumptions cannot call it zero.  Asking them costs
    10 ms on chain-12's −Σ x_i³ (8 % of its derivation, #25 item 2); they are asked only
    where the witness says nothing, so the answer is the same."""
    if v is S.Zero:
        return False
    if point and not v.is_Number:
        box = point_enclosure(v, point)
        if box is not None and not box[0] <= 0 <= box[1]:
            return True
    return v.is_zero is not True


def directional_derivative(expr: sp.Expr, states: Sequence[sp.Symbol], vector: Sequence[sp.Expr],
                           graph: Graph) -> sp.Expr:
    """L_v expr = (d expr/dx)·v, by forward-mode differentiation on the expression graph.

    ``vector`` has one entry per state; a node that depends on no state with a non-zero entry
    of ``vector`` contributes an exact zero, so structure (which states a term depends on) is used
    before any algebra.
    """
    moved = moved_states(states, vector, graph)
    if not moved:
        return S.Zero
    vmap = dict(zip(states, vector))

    def rule(e: sp.Basic, d: list) -> sp.Expr:
        """L_v e from the derivatives ``d`` of e's arguments (in their order)."""
        if e.is_Symbol:
            return vmap[e]
        if isinstance(e, functions.AbsSlope):
            return impulse.step_derivative(e, d[0], graph)
        if any(isinstance(da, impulse.Impulses) for da in d):
            return _carrying_impulses(e, d, moved, graph)
        if e.is_Add:
            return add(graph, d)
        if e.is_Mul:
            args = list(e.args)
            terms = []
            for j, da in enumerate(d):
                if da is not S.Zero:
                    terms.append(mul(graph, args[:j] + [da] + args[j + 1:]))
            return add(graph, terms)
        if e.is_Pow:
            base, ex = e.args
            if moved.isdisjoint(graph.symbols(ex)):
                return mul(graph, [ex, graph.adopt(Pow(base, ex - 1)), d[0]])
            # b**e = exp(e log b)
            return mul(graph, [e, add(graph, [mul(graph, [d[1], graph.adopt(sp.log(base))]),
                                                mul(graph, [ex, d[0],
                                                             graph.adopt(Pow(base, -1))])])])
        spec = functions.of(e)
        if spec is not None:
            terms = []
            for i, da in enumerate(d):
                if da is not S.Zero:
                    terms.append(mul(graph, [function_partial(spec, e, i, graph), da]))
            return add(graph, terms)
        raise DerivationError(f"cannot differentiate {type(e).__name__} ({e})")

    return impulse.result(fold(expr, {}, rule,
                               lambda e: S.Zero if moved.isdisjoint(graph.symbols(e)) else None))


def _carrying_impulses(e: sp.Basic, d: list, moved: frozenset, graph: Graph):
    """:func:`directional_derivative`'s rule where an argument's derivative carries the
    impulse of a sign(a) that Abs's derivative made (:mod:`.impulse`): each term is the
    argument's derivative times its cofactors, which may drop the impulse."""
    args = list(e.args)
    if e.is_Add:
        return impulse.total(d, graph)
    if e.is_Mul:
        return impulse.total([impulse.scaled(args[:j] + args[j + 1:], da, graph)
                              for j, da in enumerate(d) if da is not S.Zero], graph)
    if e.is_Pow and moved.isdisjoint(graph.symbols(args[1])):
        return impulse.scaled([args[1], graph.adopt(Pow(args[0], args[1] - 1))], d[0], graph)
    spec = functions.of(e)
    if spec is None or e.is_Pow:            # an impulse in an exponent: nothing cancels it
        return impulse.result(next(da for da in d if isinstance(da, impulse.Impulses)))
    return impulse.total([impulse.scaled([function_partial(spec, e, i, graph)], da, graph)
                          for i, da in enumerate(d) if da is not S.Zero], graph)


def lie_derivative(expr: sp.Expr, states: Sequence[sp.Symbol], vector: Sequence[sp.Expr],
                   graph: Graph) -> sp.Expr:
    """L_v expr (the paper's Lie derivative, section 2)."""
    return directional_derivative(expr, states, vector, graph)


def gradient(expr: sp.Expr, states: Sequence[sp.Symbol], graph: Graph) -> tuple[sp.Expr, ...]:
    """∂expr/∂x as a row, one entry per state: by forward mode, once per state, for an
    expression small enough to be made canonical; by one reverse pass over a larger one's graph
    (:func:`~.adjoint.reverse_gradient`: linear in the graph, not n times it)."""
    if graph.tree_ops(expr) > CANONICAL_LIMIT:
        return reverse_gradient(expr, states, graph)
    out = []
    for i in range(len(states)):
        unit = [S.Zero] * len(states)
        unit[i] = S.One
        out.append(directional_derivative(expr, states, unit, graph))
    return tuple(out)


# --------------------------------------------------------------------------- zero tests

class Undecided(DerivationError):
    """Neither a numeric witness nor symbolic work settled whether an expression is zero."""


def sample_points(system, count: int, seed: int) -> list[dict]:
    """Random state values inside the domain box (where given), parameters at their values."""
    rng = random.Random(seed)
    points = []
    for _ in range(count):
        point = dict(system.parameter_values)
        for x in system.states:
            lo, hi = system.domain.get(x, (-2.0, 2.0))
            point[x] = lo + (hi - lo) * (0.05 + 0.9 * rng.random())
        points.append(point)
    return points


def is_identically_zero(expr: sp.Expr, system, graph: Graph, what: str,
                        simplify: Callable[[sp.Expr], sp.Expr] | None = None) -> bool:
    """Decide exactly whether ``expr`` (parameters at their values) is zero for all states.

    * structurally zero: True;
    * a rigorous interval enclosure at a random point that excludes 0: False (a witness);
    * otherwise symbolic simplification, with parameter values substituted exactly, must reach
      0, else :class:`Undecided` is raised rather than guessing.
    """
    if expr is S.Zero or (expr.is_Number and expr.is_zero):
        return True
    if not (graph.symbols(expr) & (set(system.states) | set(system.parameters))):
        # a constant with no free symbols: sympy decides
        value = canonical(expr)
        if value.is_zero is True:
            return True
        if value.is_zero is False:
            return False
    evaluated = 0
    for point in sample_points(system, 24, seed=20040901):
        box = point_enclosure(expr, point)
        if box is None:
            continue  # not defined at this point
        evaluated += 1
        if not (box[0] <= 0 <= box[1]):
            return False
        if evaluated >= 4:
            break
    # simplify multiplies out: only where the expansion is bounded (symbolic/expansion.py)
    if graph.tree_ops(expr) <= CANONICAL_LIMIT and expanded_terms([expr]) <= MAX_TERMS:
        values = exact_parameter_values(system)
        simp = simplify or sp.simplify
        with limited(f"proving {what} identically zero"):
            rebuilt = canonical(expr)
            for candidate in (rebuilt, rebuilt.xreplace(values)):
                if sp.expand(candidate).is_zero is True or simp(candidate).is_zero is True:
                    return True
    if not evaluated:
        raise Undecided(
            f"cannot decide whether {what} is identically zero: it is not defined at any of the "
            f"24 points sampled in the domain (at the model's parameter values) and does not "
            f"simplify to 0")
    raise Undecided(
        f"cannot decide whether {what} is identically zero: its interval enclosure contains 0 "
        f"at {evaluated} random point(s) and it does not simplify to 0")


def exact_parameter_values(system) -> dict:
    """The parameter values as exact numbers (a Float becomes the rational it holds)."""
    return {s: sp.Rational(v) if v.is_Float else v for s, v in system.parameter_values.items()}


def state_dependence(expr: sp.Expr, system, graph: Graph, what: str) -> list:
    """The states ``expr`` depends on once the parameters take their values, decided by the zero
    test that decides ρ (structure, an interval witness, simplify) on each partial derivative:
    k − sin(x)² − cos(x)² + 1, or a·x + 1 with a = 0, depend on no state.  An undecided partial
    is a DerivationError, never a guess."""
    present = graph.symbols(expr)
    candidates = [x for x in system.states if x in present]
    if not candidates:
        return []
    e = substitute(expr, exact_parameter_values(system), graph)
    present = graph.symbols(e)
    jumping = _jumping_states(e, system)
    out = []
    for i, x in enumerate(system.states):
        if x not in candidates or x not in present:
            continue
        if x in jumping:                    # a zero partial would not make it constant
            out.append(x)
            continue
        unit = [S.Zero] * len(system.states)
        unit[i] = S.One
        try:
            partial = directional_derivative(e, system.states, unit, graph)
        except functions.NoDerivative:      # a step or kink in x: it depends on x (the
            out.append(x)                   # interval certificates need no derivative)
            continue
        try:
            if not is_identically_zero(partial, system, graph, f"d({what})/d{x}"):
                out.append(x)
        except Undecided as exc:
            raise DerivationError(f"cannot decide whether {what} depends on {x}: {exc}") from None
    return out


def _jumping_states(expr: sp.Expr, system) -> set:
    """The states of the table's functions in ``expr`` that may jump over the domain (atan2
    reaching its branch cut, by the enclosure of its arguments; any, where a state of them has
    no [domain] bounds): atan2(sin(x1), cos(x1)) − x1 has a zero derivative and is not
    constant on x1 ∈ [-4, 4]."""
    states = set(system.states)
    out = set()
    for node in sp.preorder_traversal(expr):
        spec = functions.of(node)
        moved = node.free_symbols & states if spec is not None and spec.cut else set()
        if not moved or moved <= out:
            continue
        box = {**system.parameter_values, **{x: system.domain[x] for x in moved
                                             if x in system.domain}}
        try:
            if not spec.cut(*(enclosure(a, box) for a in spec.operands(node))):
                continue
        except (Undefined, ZeroDivisionError, ValueError, OverflowError):
            pass                            # not enclosed: it may jump
        out |= moved
    return out


def constant_value(expr: sp.Expr, system, graph: Graph, what: str) -> sp.Expr:
    """The exact value of ``expr`` that :func:`state_dependence` found to depend on no state,
    at the model's parameter values."""
    e = canonical(substitute(expr, exact_parameter_values(system), graph))
    if e.free_symbols & set(system.states):
        with limited(f"simplifying {what}"):
            simpler = sp.simplify(e)
        if simpler.free_symbols & set(system.states):
            # constant but not simplified away: its value at any point is the value
            point = {x: sp.Rational(sum(system.domain.get(x, (0, 0))), 2) for x in system.states}
            simpler = sp.simplify(e.xreplace(point))
        e = simpler
    if not e.is_number:
        raise DerivationError(f"{what} = {expr} is not a number once parameter values are "
                              "substituted")
    return e
