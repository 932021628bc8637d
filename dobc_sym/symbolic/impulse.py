"""The Dirac impulses of the design's own step :class:`~dobc_sym.functions.AbsSlope`.

d|a| = sign(a)·da is continuous wherever a product keeps it so; differentiating sign(a) again
gives 2δ(a)·da, an impulse, and c·δ(a) = 0 exactly where c is continuous and zero at a = 0.
So d/dx (x·sign(x)) = sign(x) + x·2δ(x) = sign(x) (x·sign(x) is |x|), and x·|x|, quadratic
drag, has the second derivative 2 sign(x).  A derivative therefore carries the impulses it met
(:class:`Impulses`) upwards; a product whose other factors vanish where the impulse's argument
does (a^k or |a|^k with k > 0, every other factor bounded there) drops it, and one that
survives to the result is refused, naming the model's Abs
(:func:`~dobc_sym.functions.NoDerivative`).  A factor that may be unbounded at a = 0 (1/a,
log a, tan) is refused at once: a·(1/a)·δ(a) is not 0.  The rule is syntactic, so it may refuse
an impulse that cancels in a way it does not see, never keep one that does not.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy import S

from .. import functions
from .graph import Graph, add, mul

#: the table's functions that may be unbounded where their argument is finite
_POLES = (sp.tan, sp.log)


@dataclass(frozen=True)
class Impulses:
    """A derivative ``finite`` + Σ c_k·δ(a_k) with bounded c_k, of which only the steps
    sign(a_k) (:class:`~dobc_sym.functions.AbsSlope` nodes) are kept."""

    finite: sp.Expr
    steps: tuple


def refuse(step: sp.Basic) -> None:
    """Raise the table's NoDerivative of ``step``: the Abs whose second derivative it is."""
    functions.of(step).partial(step, 0)


def result(value):
    """A derivative's final value: its impulses refused, or the expression."""
    if isinstance(value, Impulses):
        if value.steps:
            refuse(value.steps[0])
        return value.finite
    return value


def scaled(cofactors: list, d, graph: Graph):
    """mul(cofactors + [d]), where ``d`` may carry impulses: each dropped where the cofactors
    vanish at its argument, refused where they may be unbounded there."""
    if not isinstance(d, Impulses):
        return mul(graph, [*cofactors, d])
    kept = []
    for step in d.steps:
        verdict = vanishes(cofactors, step.args[0], graph)
        if verdict is None:
            refuse(step)
        if not verdict:
            kept.append(step)
    finite = mul(graph, [*cofactors, d.finite])
    return Impulses(finite, tuple(kept)) if kept else finite


def total(terms: list, graph: Graph):
    """The sum of derivative terms, some of which may carry impulses."""
    steps = []
    for t in terms:
        for s in (t.steps if isinstance(t, Impulses) else ()):
            if s not in steps:
                steps.append(s)
    finite = add(graph, [t.finite if isinstance(t, Impulses) else t for t in terms])
    return Impulses(finite, tuple(steps)) if steps else finite


def step_derivative(e: sp.Basic, da, graph: Graph):
    """d sign(a) = 2δ(a)·da: an impulse (refused at once when ``da`` carries one itself)."""
    if da is S.Zero:
        return S.Zero
    if isinstance(da, Impulses):
        refuse(e)
    return Impulses(S.Zero, (e,))


def vanishes(factors: list, a: sp.Expr, graph: Graph) -> bool | None:
    """Whether the product of ``factors`` is continuous and 0 where ``a`` = 0: True when one
    factor is a^k or |a|^k (k > 0) and every other is bounded there; None when a factor may be
    unbounded there; False otherwise (bounded, not known to vanish)."""
    target, symbols = graph.number(a), graph.symbols(a)
    flat, stack = [], list(factors)
    while stack:
        f = stack.pop()
        if f.is_Mul:
            stack.extend(f.args)
        else:
            flat.append(f)
    zero = False
    for f in flat:
        if symbols.isdisjoint(graph.symbols(f)):
            continue
        base, k = (f.args if f.is_Pow else (f, S.One))
        if isinstance(base, sp.Abs):
            base = base.args[0]
        if k.is_Number and k > 0 and graph.number(base) == target:
            zero = True
        elif not _bounded(f, symbols, graph):
            return None
    return zero


def _bounded(e: sp.Expr, symbols: frozenset, graph: Graph) -> bool:
    """Whether ``e`` stays bounded on a bounded box: no power with a negative or symbolic
    exponent, and no tan or log, of an argument that moves with ``symbols``."""
    seen, stack = set(), [e]
    while stack:
        node = stack.pop()
        if id(node) in seen or symbols.isdisjoint(graph.symbols(node)):
            continue
        seen.add(id(node))
        if node.is_Pow and not (node.args[1].is_Number and node.args[1] >= 0):
            return False
        if isinstance(node, _POLES):
            return False
        stack.extend(node.args)
    return True
