"""A bound on what sympy's expand, cancel and factor would build, checked before they run.

The expression graph's cap (:data:`~dobc_sym.symbolic.graph.MAX_NODES`, 2 million distinct
operations) bounds what dobc-sym builds itself; sympy's polynomial routines build their own
expressions, outside the graph.  A power of a sum is small as a tree but not once multiplied
out: ``[definitions]`` e_k = e_(k−1)², 40 deep, is (x1 + x2)^(2^39), three operations whose
expansion has 2^39 + 1 terms (issue 20, item 8: 8.9 GB before the machine gave out).  So every
stage that expands, cancels or factors first bounds the number of terms the expansion can have
(:func:`expanded_terms`, an upper bound: no cancellation is assumed) and stops with
:class:`~dobc_sym.symbolic.graph.GraphTooLarge` — the same cap, the same one-line error —
when it passes the cap.
"""
from __future__ import annotations

import math
from typing import Iterable

import sympy as sp

from ..budget import current_stage
from .graph import MAX_NODES, GraphTooLarge, fold

#: the most terms an expansion may have: the graph's cap, so one bound holds for every stage
MAX_TERMS = MAX_NODES


def _multinomial(terms: int, k: int) -> int:
    """The number of monomials of (t_1 + … + t_terms)^k, C(terms + k − 1, k), saturated at
    MAX_TERMS + 1 (computed in logarithms first: k may have twelve digits)."""
    if terms <= 1 or k <= 1:
        return terms if k >= 1 else 1
    n, r = terms + k - 1, min(k, terms - 1)
    if math.lgamma(n + 1) - math.lgamma(r + 1) - math.lgamma(n - r + 1) > math.log(MAX_TERMS + 1):
        return MAX_TERMS + 1
    return min(math.comb(n, r), MAX_TERMS + 1)


def _combine(node: sp.Basic, args: list) -> tuple[int, int]:
    """(terms of the node's expansion at its own level, terms expanded inside the arguments of
    functions and non-integer powers below it), both saturated at MAX_TERMS + 1."""
    cap = MAX_TERMS + 1
    if not args:
        return 1, 0
    inner = min(sum(i for _, i in args), cap)
    if node.is_Add:
        return min(sum(t for t, _ in args), cap), inner
    if node.is_Mul:
        product = 1
        for t, _ in args:
            product = min(product * t, cap)
        return product, inner
    if node.is_Pow and node.exp.is_Integer:
        return _multinomial(args[0][0], abs(int(node.exp))), inner
    return 1, min(inner + sum(t for t, _ in args), cap)   # a function: its arguments inside


def expanded_terms(exprs: Iterable[sp.Basic]) -> int:
    """An upper bound of the terms that expanding every expression of ``exprs`` gives
    (saturated at MAX_TERMS + 1); linear in the distinct nodes."""
    memo: dict = {}
    total = 0
    for e in exprs:
        if isinstance(e, sp.Basic):
            terms, inner = fold(e, memo, _combine)
            total = min(total + terms + inner, MAX_TERMS + 1)
    return total


def require_expandable(exprs: Iterable[sp.Basic], what: str | None = None) -> None:
    """GraphTooLarge, naming the stage, when expanding ``exprs`` could give more than
    MAX_TERMS terms."""
    exprs = list(exprs)
    if expanded_terms(exprs) > MAX_TERMS:
        raise GraphTooLarge(
            f"{what or current_stage()}: multiplying the expressions out could give more than "
            f"{MAX_TERMS:,} terms (a power of a sum with a large exponent?); the model is too "
            "large for an exact symbolic design")


def bounded(e: sp.Basic, what: str | None = None) -> sp.Basic:
    """``e``, after :func:`require_expandable`: wrap what goes into expand, cancel or factor."""
    require_expandable([e], what)
    return e
