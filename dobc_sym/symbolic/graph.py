"""Shared expression graphs: sympy expressions walked and built as graphs, not trees.

Repeated Lie derivatives of a nonlinear output grow as trees (L_f^9 h of the chain benchmark has
about 10^6 operations as a tree) but stay small as graphs: the same subexpression object is
referred to from many places.  Everything here therefore works on sympy expressions *as graphs*:
results are memoised by node identity, so each distinct node is visited once, and large results
are built unevaluated (``evaluate=False``) so that sympy does not flatten and re-sort big sums.
Small results are made canonical again by :func:`finish` so that they read and compare as
ordinary sympy expressions.
"""
from __future__ import annotations

import struct
from hashlib import blake2b
from typing import Iterable, Mapping

import sympy as sp
from sympy import Add, Mul, S

from ..budget import current_stage
from ..errors import DerivationError
from .trig import pythagorean

#: results with at most this many operations (counted as a tree) are made canonical
CANONICAL_LIMIT = 3_000
#: a graph holds at most this many distinct operations (about 1 kB each): past it the work stops
#: with a clear error instead of exhausting the machine's memory
MAX_NODES = 2_000_000


class GraphTooLarge(DerivationError):
    """The expressions of a stage grew past :data:`MAX_NODES` distinct operations."""


def _stable(data: bytes) -> int:
    """A 64-bit number of ``data``, the same in every process and on every platform (``hash``
    of a string is salted per process, PYTHONHASHSEED, and that of a tuple depends on the
    platform's word size)."""
    return int.from_bytes(blake2b(data, digest_size=8).digest(), "big")


def _leaf_key(node: sp.Basic) -> int:
    """The structural key of an atom: its class and content (a Dummy by its name and
    assumptions, not by the process-wide counter that tells Dummies apart)."""
    content = ((node.name, *sorted(node.assumptions0.items())) if isinstance(node, sp.Dummy)
               else node._hashable_content())
    return _stable(f"{type(node).__module__}.{type(node).__qualname__}:{content!r}".encode())


#: class -> its stable number (for the keys of operations)
_CLASS_KEYS: dict[type, int] = {}


#: the packing of a two-argument operation's key (most operations): made once
_PAIR = struct.Struct(">3Q").pack


def _operation_key(cls: type, keys) -> int:
    """The structural key of an operation ``cls`` over arguments with keys ``keys`` (sorted
    for a sum or a product: ``a + b`` and ``b + a`` are one structure)."""
    code = _CLASS_KEYS.get(cls)
    if code is None:
        code = _CLASS_KEYS[cls] = _stable(f"{cls.__module__}.{cls.__qualname__}".encode())
    data = _PAIR(code, *keys) if len(keys) == 2 else struct.pack(f">{len(keys) + 1}Q", code,
                                                                     *keys)
    return _stable(data)


def structural_key(node: sp.Basic, args: list[int]) -> int:
    """:func:`fold`'s combine for structural keys: a number of a subexpression's structure only
    (equal for equal expressions whichever objects hold them, the same in every process), 64
    bits, so two distinct structures meet with odds of about n²/2⁶⁴."""
    if not node.args:
        return _leaf_key(node)
    return _operation_key(type(node), sorted(args) if (node.is_Add or node.is_Mul) else args)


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
    # a node on the stack comes with None (not yet visited) or its arguments (they are done):
    # ``node.args`` is read once per node, and the loop's names are locals (the hot loop of
    # every pass, #25 item 2)
    stack = [(root, None)]
    pop, push = stack.pop, stack.append
    while stack:
        node, args = pop()
        if id(node) in memo:
            continue
        if args is None:
            if shortcut is not None:
                quick = shortcut(node)
                if quick is not None:
                    memo[id(node)] = (quick, node)
                    continue
            args = node.args
            if args:
                push((node, args))
                for a in args:
                    if id(a) not in memo:
                        push((a, None))
                continue
        memo[id(node)] = (combine(node, [memo[id(a)][0] for a in args]), node)
    return memo[id(root)][0]


def _symbols(node: sp.Basic, args: list[frozenset]) -> frozenset:
    """:meth:`Graph.symbols`' combine: a node's set is one of its arguments' sets where that one
    holds the others (most nodes of a Lie derivative), not a new set (sets are never changed,
    so nodes may share one)."""
    if node.is_Symbol:
        return frozenset((node,))
    if not args:
        return _NO_SYMBOLS
    out = max(args, key=len)
    for a in args:
        if not a <= out:
            out = out | a
    return out


_NO_SYMBOLS: frozenset = frozenset()


class Graph:
    """Memoised structural facts about expression nodes (keyed by identity, nodes kept alive)."""

    def __init__(self) -> None:
        self._deps: dict[int, tuple[frozenset, sp.Basic]] = {}
        self._ops: dict[int, tuple[int, sp.Basic]] = {}
        self._nodes: dict[tuple, sp.Basic] = {}
        self._keys: dict[int, tuple[int, sp.Basic]] = {}
        self._numbers: dict[int, tuple[int, sp.Basic]] = {}
        self._structures: dict[tuple, int] = {}
        self._adopted: dict[sp.Basic, sp.Basic] = {}
        #: whether an entry of a vector may be nonzero (:func:`~.lie.moved_states`), by id
        self.nonzero: dict[int, tuple[bool, sp.Basic]] = {}

    def adopt(self, e: sp.Basic) -> sp.Basic:
        """The graph's own copy of a small expression built by sympy (a partial derivative, a
        power): equal expressions become one object, so what is built on them is shared too."""
        return self._adopted.setdefault(e, e)

    def number(self, e: sp.Basic) -> int:
        """A number for the structure of ``e``, exact: two subexpressions get one number if and
        only if they are equal (a sum's or a product's arguments in any order), whether or not
        sympy's cache made them one object.  What an algorithm that merges work per node keys
        on (:func:`~.adjoint.reverse_gradient`), so that its result has one structure."""
        hit = self._numbers.get(id(e))
        return hit[0] if hit is not None else fold(e, self._numbers, self._structure)

    def _structure(self, node: sp.Basic, args: list[int]) -> int:
        if not node.args:
            key = (type(node), node)
        else:
            key = (type(node), *(sorted(args) if (node.is_Add or node.is_Mul) else args))
        return self._structures.setdefault(key, len(self._structures))

    def node(self, cls, args: list) -> sp.Basic:
        """An unevaluated ``cls(*args)``, hash-consed: the same operation on the same argument
        objects gives the same object, so equal subgraphs stay shared.  Built with
        ``_from_args`` (no flattening, and no trip through sympy's cache, whose look-ups
        compare large equal-but-distinct graphs node by node as trees)."""
        # Add and Mul commute: their arguments in the order of their structure, so that the
        # order (what every printer and translator reads) depends on the expression only, not
        # on which equal subexpressions sympy's cache made one object (#21 item 7)
        known = self._keys      # id -> (structural key, node): :func:`structural_key` once a node
        if len(args) == 2:                  # most nodes: one comparison instead of a sort
            a, b = args
            hit = known.get(id(a))
            ka = hit[0] if hit is not None else fold(a, known, structural_key)
            hit = known.get(id(b))
            kb = hit[0] if hit is not None else fold(b, known, structural_key)
            if kb < ka:
                a, b, ka, kb = b, a, kb, ka
            args, keys = (a, b), (ka, kb)
            key = (cls, id(a), id(b))
        else:
            keys = [hit[0] if (hit := known.get(id(a))) is not None
                    else fold(a, known, structural_key) for a in args]
            order = sorted(range(len(args)), key=keys.__getitem__)
            args, keys = [args[k] for k in order], [keys[k] for k in order]
            key = (cls, *map(id, args))
        hit = self._nodes.get(key)
        if hit is None:
            if len(self._nodes) >= MAX_NODES:
                raise GraphTooLarge(
                    f"{current_stage()}: the expressions grew past {MAX_NODES:,} distinct "
                    "operations; the model is too large for an exact symbolic design (fewer "
                    "states, or a lower relative degree, keep it in bounds)")
            hit = self._nodes[key] = cls._from_args(args)
            known[id(hit)] = (_operation_key(cls, keys), hit)
        return hit

    def symbols(self, e: sp.Basic) -> frozenset:
        """The free symbols of ``e`` (linear in the number of distinct nodes)."""
        hit = self._deps.get(id(e))
        return hit[0] if hit is not None else fold(e, self._deps, _symbols)

    def tree_ops(self, e: sp.Basic) -> int:
        """Operations of ``e`` counted as a tree (what printing it would cost)."""
        def combine(node, args):
            if not node.args:
                return 0
            return (len(args) - 1 if (node.is_Add or node.is_Mul) else 1) + sum(args)
        return fold(e, self._ops, combine)


def distinct_ops(exprs: Iterable[sp.Basic]) -> int:
    """Operations counted once per distinct node by structure (what a graph evaluation costs):
    two equal subexpressions count once whether or not sympy's cache made them one object, so
    the count depends on the expressions only, not on what the process derived before.  Each
    node gets a number from its operation and its arguments' numbers (hash-consing), linear in
    the distinct objects (never a comparison of trees)."""
    numbers: dict = {}
    total = 0

    def number(node: sp.Basic, args: list[int]) -> int:
        nonlocal total
        key = (type(node), node) if not node.args else (node.func, tuple(args))
        if key not in numbers:
            numbers[key] = len(numbers)
            if node.args:
                total += len(node.args) - 1 if (node.is_Add or node.is_Mul) else 1
        return numbers[key]

    memo: dict = {}
    for e in exprs:
        fold(e, memo, number)
    return total


def _gather(graph: "Graph", op, items: list, unit, absorbing=None) -> sp.Expr:
    """``op`` of ``items`` as one graph node, with the identity ``unit`` dropped, an
    ``absorbing`` element deciding the result, and zero or one item left needing no node."""
    kept = []
    for f in items:
        if f is absorbing:
            return absorbing
        if f is not unit:
            kept.append(f)
    if not kept:
        return unit
    if len(kept) == 1:
        return kept[0]
    return graph.node(op, kept)


def add(graph: "Graph", terms: list) -> sp.Expr:
    """The sum of ``terms`` as one graph node (zeros dropped)."""
    return _gather(graph, Add, terms, S.Zero)


def mul(graph: "Graph", factors: list) -> sp.Expr:
    """The product of ``factors`` as one graph node (ones dropped; a zero factor gives 0)."""
    return _gather(graph, Mul, factors, S.One, S.Zero)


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

    return fold(expr, {}, combine, lambda e: e if keys.isdisjoint(graph.symbols(e)) else None)


def finish(expr: sp.Expr, graph: Graph, limit: int = CANONICAL_LIMIT) -> sp.Expr:
    """Canonical form for a small result, with sin(a)² + cos(a)² = 1 applied where a sum holds
    the pair (:func:`~.trig.pythagorean`: a rotation's det R); a large one stays a shared
    graph."""
    if graph.tree_ops(expr) <= limit:
        return fold(expr, {}, lambda e, args: pythagorean(e.func(*args)) if e.args else e)
    return expr


def matmul(graph: Graph, A, B) -> sp.ImmutableMatrix:
    """The matrix product A·B over the graph, Σ_k a_ik·b_kj with :func:`add` and :func:`mul`.
    sympy's own product evaluates each entry, and its assumptions (is the product zero?) walk
    a large entry as a tree: 30 of 35 s of the chain-12 design (#25 item 2).  :func:`finish`
    makes a small result what sympy's product would have given."""
    return sp.ImmutableMatrix(A.rows, B.cols, lambda i, j: add(
        graph, [mul(graph, [A[i, k], B[k, j]]) for k in range(A.cols)]))
