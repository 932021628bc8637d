"""The gradient of one large expression by reverse mode on its shared graph (#25 item 2).

Forward mode (:func:`~.lie.directional_derivative`, once per state) costs n passes over the graph
and builds n derivative graphs: on the chain benchmark (ρ = n) the gradient l = ∂p/∂x was most
of the derivation and most of what was printed.  Reverse mode propagates one adjoint per node,
from the root to the leaves, once: its cost and the size of what it builds are linear in the
graph, as CasADi's ``gradient``.  It gives the same derivative, written differently (grouped by
the path from the root instead of from the leaf), so it is used only above the size at which
expressions are left as graphs anyway (:data:`~.graph.CANONICAL_LIMIT`): every smaller design
keeps the forward-mode expressions it always printed.
"""
from __future__ import annotations

from typing import Sequence

import sympy as sp
from sympy import Pow, S
from sympy.core.function import ArgumentIndexError

from .. import functions
from ..errors import DerivationError
from . import impulse
from .graph import Graph, add, mul


def _order(expr: sp.Basic, moved: frozenset, graph: Graph) -> list:
    """The nodes under ``expr`` that depend on a state of ``moved``, each after its arguments
    (post-order, once per distinct subexpression: equal ones are one node of the pass whether or
    not sympy's cache made them one object, so the gradient's structure depends on ``expr``
    only, #21 item 7)."""
    seen: set[int] = set()
    out: list = []
    stack = [(expr, False)]
    number, symbols = graph.number, graph.symbols
    while stack:
        node, ready = stack.pop()
        if ready:
            out.append(node)
            continue
        structure = number(node)
        if structure in seen or moved.isdisjoint(symbols(node)):
            continue
        seen.add(structure)
        stack.append((node, True))
        stack.extend((a, False) for a in reversed(node.args))
    return out


def _partials(e: sp.Basic, graph: Graph, moved: frozenset) -> list:
    """(argument, ∂e/∂argument) for each argument of ``e`` that depends on a moved state."""
    args = e.args
    live = [i for i, a in enumerate(args) if not moved.isdisjoint(graph.symbols(a))]
    if e.is_Add:
        return [(args[i], S.One) for i in live]
    if e.is_Mul:
        return [(args[i], mul(graph, list(args[:i] + args[i + 1:]))) for i in live]
    if e.is_Pow:
        base, ex = args
        out = []
        if not moved.isdisjoint(graph.symbols(base)):
            out.append((base, mul(graph, [ex, graph.adopt(Pow(base, ex - 1))])))
        if not moved.isdisjoint(graph.symbols(ex)):    # ∂(b**e)/∂e = b**e log b
            out.append((ex, mul(graph, [e, graph.adopt(sp.log(base))])))
        return out
    spec = functions.of(e)
    if spec is None:
        raise DerivationError(f"cannot differentiate {type(e).__name__} ({e})")
    return [(args[i], function_partial(spec, e, i, graph)) for i in live]


def function_partial(spec, e: sp.Basic, i: int, graph: Graph) -> sp.Expr:
    """∂e/∂(argument i) of a function of the table (``spec``), in closed form, as the graph's
    own node; a clear error where the table's rule gives none."""
    try:
        partial = spec.partial(e, i)
    except (ArgumentIndexError, NotImplementedError, TypeError, ValueError):
        raise DerivationError(f"cannot differentiate {type(e).__name__}") from None
    if partial.has(sp.Derivative, sp.Subs, sp.DiracDelta):
        raise DerivationError(f"cannot differentiate {e} in closed form")
    return graph.adopt(partial)


def reverse_gradient(expr: sp.Expr, states: Sequence[sp.Symbol], graph: Graph
                     ) -> tuple[sp.Expr, ...]:
    """∂expr/∂x, one entry per state, in one reverse pass over ``expr``'s graph."""
    moved = frozenset(states)
    contributions: dict[int, list] = {graph.number(expr): [S.One]}
    grad: dict[sp.Basic, sp.Expr] = {}
    for node in reversed(_order(expr, moved, graph)):
        bar = add(graph, contributions.pop(graph.number(node), []))
        if bar is S.Zero:
            continue
        if node.is_Symbol:
            grad[node] = bar
            continue
        for arg, partial in _partials(node, graph, moved):
            if isinstance(arg, functions.AbsSlope) and impulse.vanishes([bar, partial],
                                                                        arg.args[0], graph):
                continue                    # c·δ(a) with c = 0 at a = 0 (:mod:`.impulse`)
            contributions.setdefault(graph.number(arg), []).append(mul(graph, [bar, partial]))
    return tuple(grad.get(x, S.Zero) for x in states)
