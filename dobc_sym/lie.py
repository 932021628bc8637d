"""Lie derivatives on shared expression graphs, relative degree, and exact zero tests.

Repeated Lie derivatives of a nonlinear output grow as trees (L_f^9 h of the chain benchmark has
about 10^6 operations as a tree) but stay small as graphs: the same subexpression object is
referred to from many places.  Everything here therefore works on sympy expressions *as graphs*:
results are memoised by node identity, so each distinct node is visited once, and large results
are built unevaluated (``evaluate=False``) so that sympy does not flatten and re-sort big sums.
Small results are made canonical again by :func:`finish` so that they read and compare as
ordinary sympy expressions.
"""
from __future__ import annotations

import random
from typing import Callable, Iterable, Mapping, Sequence

import sympy as sp
from sympy import Add, Mul, Pow, S

from .errors import DerivationError

#: results with at most this many operations (counted as a tree) are made canonical
CANONICAL_LIMIT = 3_000


def fold(root: sp.Basic, memo: dict, combine, shortcut=None):
    """Post-order fold over the expression graph under ``root``, once per distinct node.

    ``combine(node, values_of_args)`` gives a node's value; ``shortcut(node)``, when given and
    not None, gives it without visiting the arguments.  ``memo`` maps id(node) to
    (value, node) (the node is kept so its id stays unique) and may be shared between calls.
    An explicit stack: deep graphs need no Python recursion.
    """
    hit = memo.get(id(root))
    if hit is not None:
        return hit[0]
    stack = [(root, False)]
    while stack:
        node, ready = stack.pop()
        if id(node) in memo:
            continue
        if not ready:
            quick = shortcut(node) if shortcut is not None else None
            if quick is not None:
                memo[id(node)] = (quick, node)
                continue
            if node.args:
                stack.append((node, True))
                stack.extend((a, False) for a in node.args if id(a) not in memo)
                continue
        memo[id(node)] = (combine(node, [memo[id(a)][0] for a in node.args]), node)
    return memo[id(root)][0]


class Graph:
    """Memoised structural facts about expression nodes (keyed by identity, nodes kept alive)."""

    def __init__(self) -> None:
        self._deps: dict[int, tuple[frozenset, sp.Basic]] = {}
        self._ops: dict[int, tuple[int, sp.Basic]] = {}
        self._nodes: dict[tuple, sp.Basic] = {}
        self._serial: dict[int, tuple[int, sp.Basic]] = {}
        self._adopted: dict[sp.Basic, sp.Basic] = {}

    def adopt(self, e: sp.Basic) -> sp.Basic:
        """The graph's own copy of a small expression built by sympy (a partial derivative, a
        power): equal expressions become one object, so what is built on them is shared too."""
        return self._adopted.setdefault(e, e)

    def serial(self, e: sp.Basic) -> int:
        """A number for each distinct node, in the (deterministic) order nodes are first seen."""
        hit = self._serial.get(id(e))
        if hit is None:
            hit = self._serial[id(e)] = (len(self._serial), e)
        return hit[0]

    def node(self, cls, args: list) -> sp.Basic:
        """An unevaluated ``cls(*args)``, hash-consed: the same operation on the same argument
        objects gives the same object, so equal subgraphs stay shared.  Built with
        ``_from_args`` (no flattening, and no trip through sympy's cache, whose look-ups
        compare large equal-but-distinct graphs node by node as trees)."""
        args = sorted(args, key=self.serial)  # Add and Mul commute: one order for one node
        key = (cls, *map(id, args))
        hit = self._nodes.get(key)
        if hit is None:
            hit = self._nodes[key] = cls._from_args(args)
        return hit

    def symbols(self, e: sp.Basic) -> frozenset:
        """The free symbols of ``e`` (linear in the number of distinct nodes)."""
        return fold(e, self._deps, lambda node, args: frozenset((node,)) if node.is_Symbol
                    else frozenset().union(*args))

    def tree_ops(self, e: sp.Basic) -> int:
        """Operations of ``e`` counted as a tree (what printing it would cost)."""
        def combine(node, args):
            if not node.args:
                return 0
            return (len(args) - 1 if (node.is_Add or node.is_Mul) else 1) + sum(args)
        return fold(e, self._ops, combine)


def distinct_ops(exprs: Iterable[sp.Basic]) -> int:
    """Operations counted once per distinct node (what a graph evaluation costs)."""
    seen: set[int] = set()
    keep = []
    total = 0
    stack = list(exprs)
    while stack:
        node = stack.pop()
        if id(node) in seen or not node.args:
            continue
        seen.add(id(node))
        keep.append(node)
        total += len(node.args) - 1 if (node.is_Add or node.is_Mul) else 1
        stack.extend(node.args)
    return total


def _add(graph: "Graph", terms: list) -> sp.Expr:
    terms = [t for t in terms if t is not S.Zero]
    if not terms:
        return S.Zero
    if len(terms) == 1:
        return terms[0]
    return graph.node(Add, terms)


def _mul(graph: "Graph", factors: list) -> sp.Expr:
    if any(f is S.Zero for f in factors):
        return S.Zero
    factors = [f for f in factors if f is not S.One]
    if not factors:
        return S.One
    if len(factors) == 1:
        return factors[0]
    return graph.node(Mul, factors)


def directional_derivative(expr: sp.Expr, states: Sequence[sp.Symbol], vector: Sequence[sp.Expr],
                           graph: Graph) -> sp.Expr:
    """L_v expr = (d expr/dx)·v, by forward-mode differentiation on the expression graph.

    ``vector`` has one entry per state; a node that depends on no state with a non-zero entry
    of ``vector`` contributes an exact zero, so structure (which states a term depends on) is used
    before any algebra.
    """
    moved = frozenset(x for x, v in zip(states, vector) if v.is_zero is not True)
    if not moved:
        return S.Zero
    vmap = dict(zip(states, vector))
    memo: dict[int, tuple[sp.Expr, sp.Basic]] = {}

    def rule(e: sp.Basic) -> sp.Expr:
        """L_v e from the memoised derivatives of e's arguments."""
        def d(a):
            return memo[id(a)][0]
        if e.is_Symbol:
            return vmap[e]
        if e.is_Add:
            return _add(graph, [d(a) for a in e.args])
        if e.is_Mul:
            args = list(e.args)
            terms = []
            for j, a in enumerate(args):
                da = d(a)
                if da is not S.Zero:
                    terms.append(_mul(graph, args[:j] + [da] + args[j + 1:]))
            return _add(graph, terms)
        if e.is_Pow:
            base, ex = e.args
            if not (graph.symbols(ex) & moved):
                return _mul(graph, [ex, graph.adopt(Pow(base, ex - 1)), d(base)])
            # b**e = exp(e log b)
            return _mul(graph, [e, _add(graph, [_mul(graph, [d(ex), graph.adopt(sp.log(base))]),
                                                _mul(graph, [ex, d(base),
                                                             graph.adopt(Pow(base, -1))])])])
        if isinstance(e, (sp.sign, sp.Heaviside)):
            return S.Zero  # piecewise constant: derivative zero wherever it is defined
        if isinstance(e, sp.Function):
            terms = []
            for i, a in enumerate(e.args):
                da = d(a)
                if da is not S.Zero:
                    try:
                        partial = e.fdiff(i + 1)
                    except Exception:  # sympy raises ArgumentIndexError or others
                        raise DerivationError(f"cannot differentiate {type(e).__name__}") from None
                    if partial.has(sp.Derivative, sp.Subs, sp.DiracDelta):
                        raise DerivationError(f"cannot differentiate {e} in closed form")
                    terms.append(_mul(graph, [graph.adopt(partial), da]))
            return _add(graph, terms)
        raise DerivationError(f"cannot differentiate {type(e).__name__} ({e})")

    return fold(expr, memo, lambda e, _args: rule(e),
                lambda e: S.Zero if not (graph.symbols(e) & moved) else None)


def lie_derivative(expr: sp.Expr, states: Sequence[sp.Symbol], vector: Sequence[sp.Expr],
                   graph: Graph) -> sp.Expr:
    """L_v expr (the paper's Lie derivative, section 2)."""
    return directional_derivative(expr, states, vector, graph)


def gradient(expr: sp.Expr, states: Sequence[sp.Symbol], graph: Graph) -> tuple[sp.Expr, ...]:
    """∂expr/∂x as a row, one entry per state."""
    out = []
    for i in range(len(states)):
        unit = [S.Zero] * len(states)
        unit[i] = S.One
        out.append(directional_derivative(expr, states, unit, graph))
    return tuple(out)


def canonical(expr: sp.Expr) -> sp.Expr:
    """Rebuild ``expr`` bottom-up with sympy's ordinary (evaluating) constructors."""
    return fold(expr, {}, lambda e, args: e.func(*args) if e.args else e)


def substitute(expr: sp.Expr, mapping: Mapping[sp.Basic, sp.Expr], graph: Graph) -> sp.Expr:
    """``expr`` with symbols replaced, rebuilt once per distinct node (sympy's own ``xreplace``
    walks a shared graph as a tree)."""
    keys = mapping.keys()

    def combine(e, args):
        if not e.args:
            return mapping.get(e, e)
        return graph.node(type(e), args) if (e.is_Add or e.is_Mul) else e.func(*args)

    return fold(expr, {}, combine, lambda e: e if not (graph.symbols(e) & keys) else None)


def finish(expr: sp.Expr, graph: Graph, limit: int = CANONICAL_LIMIT) -> sp.Expr:
    """Canonical form for a small result; a large one stays a shared graph."""
    if graph.tree_ops(expr) <= limit:
        return canonical(expr)
    return expr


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
    from .certify import point_enclosure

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
    for point in sample_points(system, 24, seed=20040901 + evaluated):
        box = point_enclosure(expr, point)
        if box is None:
            continue  # not defined at this point
        evaluated += 1
        if not (box[0] <= 0 <= box[1]):
            return False
        if evaluated >= 4:
            break
    if graph.tree_ops(expr) <= CANONICAL_LIMIT:
        from .budget import limited

        values = {s: sp.Rational(v) if v.is_Float else v
                  for s, v in system.parameter_values.items()}
        simp = simplify or sp.simplify
        with limited(f"proving {what} identically zero"):
            for candidate in (canonical(expr), canonical(expr).xreplace(values)):
                if sp.expand(candidate).is_zero is True or simp(candidate).is_zero is True:
                    return True
    raise Undecided(
        f"cannot decide whether {what} is identically zero: it is zero within rounding at "
        f"{evaluated} random point(s) but does not simplify to 0")
