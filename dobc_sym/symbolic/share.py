"""Common subexpressions of expressions read as one shared graph, in time linear in its size.

The design's quantities are graphs: L_f^(ρ−1)h of the chain benchmark has ~10^3 distinct nodes
but ~10^6 operations as a tree.  ``sympy.cse`` walks them as trees (and looks for common
sub-sums and sub-products on top), which took 17 of the 22 s of ``dobc-sym derive`` on chain-12
(issue #25 item 2).  Here every distinct node is visited once:

1. each node gets a *structural* number, the same for equal subexpressions whether or not they
   are one object (so what is shared never depends on sympy's cache or on object identity);
2. a node referred to from two places (two distinct parents, or a parent and a root, or two
   roots) is named, as is a node whose inline form would nest deeper than :data:`MAX_DEPTH`
   (so that the printer, which recurses, never meets a deep tree);
3. the named nodes are listed children first (each defined before it is used), every other
   node printed inline where it occurs, its arguments rebuilt unevaluated.

Printing the result costs one visit per distinct node: linear in the graph, not the tree.
"""
from __future__ import annotations

from typing import Iterable, Iterator

import sympy as sp
from sympy import Add, Mul

#: an inline (unnamed) subexpression at most this deep; a deeper one is named (sympy's printer
#: recurses a few frames per level, Python stops at 1000)
MAX_DEPTH = 60
#: the printer's order of terms and factors for expressions over named subexpressions: as they
#: stand (sympy's default sorts every sum's terms by a key it computes per term, which was 90 %
#: of printing chain-10)
ORDER = "none"


class _Numbering:
    """Structural numbers of the distinct subexpressions of some expressions."""

    def __init__(self) -> None:
        self.by_id: dict[int, tuple[int, sp.Basic]] = {}   # id(node) -> (number, node kept)
        self.by_key: dict[tuple, int] = {}
        self.nodes: list[sp.Basic] = []                     # number -> first node seen
        self.args: list[tuple[int, ...]] = []               # number -> its arguments' numbers
        self.uses: list[int] = []                           # number -> references to it

    def number(self, root: sp.Basic) -> int:
        """The number of ``root``, numbering every node under it once (an explicit stack)."""
        stack = [(root, False)]
        while stack:
            node, ready = stack.pop()
            if id(node) in self.by_id:
                continue
            if node.args and not ready:
                stack.append((node, True))
                stack.extend((a, False) for a in reversed(node.args) if id(a) not in self.by_id)
                continue
            self.by_id[id(node)] = (self._intern(node), node)
        return self.by_id[id(root)][0]

    def _intern(self, node: sp.Basic) -> int:
        args = tuple(self.by_id[id(a)][0] for a in node.args)
        key = (type(node), tuple(sorted(args)) if (node.is_Add or node.is_Mul) else args) \
            if node.args else (type(node), node)
        hit = self.by_key.get(key)
        if hit is None:
            hit = self.by_key[key] = len(self.nodes)
            self.nodes.append(node)
            self.args.append(args)
            self.uses.append(0)
            for a in args:          # a new distinct parent: one more reference to each argument
                self.uses[a] += 1
        return hit


def _rebuilt(node: sp.Basic, args: list) -> sp.Basic:
    """``node`` over the printed forms of its arguments: sums and products unevaluated (as the
    graph holds them, an inline sum within a sum spliced in, as a product within a product; a
    product's numbers first, a sum's last, the rest in the node's order: what :data:`ORDER`
    prints), any other operation through its constructor.  The node's order is one of its
    structure (sympy's canonical order, or :meth:`~.graph.Graph.node`'s by structural keys),
    never of which equal objects sympy's cache handed back (#21 item 7)."""
    if not (node.is_Add or node.is_Mul):
        return node.func(*args)
    cls = type(node)
    flat = [b for a in args for b in (a.args if isinstance(a, cls) else (a,))]
    numbers = [a for a in flat if a.is_Number]
    rest = [a for a in flat if not a.is_Number]
    return cls._from_args(numbers + rest if node.is_Mul else rest + numbers)


def common_subexpressions(exprs: Iterable[sp.Basic], symbols: Iterator[sp.Symbol]
                          ) -> tuple[list, list]:
    """(``exprs`` over named subexpressions, [(symbol, subexpression)] children first): each
    subexpression referred to from more than one place is named once by the next of
    ``symbols``; the rest is printed where it occurs.  Substituting the pairs back, last
    first, gives ``exprs``."""
    exprs = list(exprs)
    numbering = _Numbering()
    roots = [numbering.number(e) for e in exprs]
    for r in roots:
        numbering.uses[r] += 1
    shown: dict[int, tuple[sp.Basic, int]] = {}     # number -> (printed form, inline depth)
    pairs: list = []
    for r in roots:
        _show(r, numbering, shown, pairs, symbols)
    return [shown[r][0] for r in roots], pairs


def _show(root: int, numbering: _Numbering, shown: dict, pairs: list, symbols) -> None:
    """The printed form of node ``root`` and of everything under it, post-order."""
    stack = [(root, False)]
    while stack:
        k, ready = stack.pop()
        if k in shown:
            continue
        args = numbering.args[k]
        if args and not ready:
            stack.append((k, True))
            stack.extend((a, False) for a in reversed(args) if a not in shown)
            continue
        node = numbering.nodes[k]
        if not args:
            shown[k] = (node, 0)
            continue
        form = _rebuilt(node, [shown[a][0] for a in args])
        depth = 1 + max(shown[a][1] for a in args)
        if numbering.uses[k] > 1 or depth > MAX_DEPTH:
            symbol = next(symbols)
            pairs.append((symbol, form))
            form, depth = symbol, 0
        shown[k] = (form, depth)
