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


#: a term of an expansion counts once more per this many bits of its coefficient (1 kB, a
#: term's own size: the graph's unit); (x1 + x2)^n has coefficients of up to n bits
TERM_BITS = 8192

_CAP = MAX_TERMS + 1
_BITS_CAP = _CAP * TERM_BITS


def _multinomial(terms: int, k: int) -> int:
    """The number of monomials of (t_1 + … + t_terms)^k, C(terms + k − 1, k), saturated at
    MAX_TERMS + 1 (computed in logarithms first: k may have twelve digits)."""
    if terms <= 1 or k <= 1:
        return terms if k >= 1 else 1
    n, r = terms + k - 1, min(k, terms - 1)
    if math.lgamma(n + 1) - math.lgamma(r + 1) - math.lgamma(n - r + 1) > math.log(_CAP):
        return _CAP
    return min(math.comb(n, r), _CAP)


def _atom_bits(node: sp.Basic) -> int:
    """Bits of a number's exact value (numerator and denominator; a Float's mantissa)."""
    if node.is_Rational:
        return int(node.p).bit_length() + int(node.q).bit_length()
    if node.is_Float:
        return node._prec
    return 0


def _log2(n: int) -> int:
    return max(int(n) - 1, 0).bit_length()


def _combine(node: sp.Basic, args: list) -> tuple[int, int, int]:
    """(terms of the node's expansion at its own level, the bits of the sum of its coefficients'
    absolute values — a bound of every coefficient —, the size expanded inside the arguments of
    functions and non-integer powers below it), saturated.  That sum is at most the sum of a
    sum's, the product of a product's, and the k-th power of a k-th power's."""
    if not args:
        return 1, _atom_bits(node), 0
    inner = min(sum(i for _, _, i in args), _CAP)
    if node.is_Add:
        terms = min(sum(t for t, _, _ in args), _CAP)
        return terms, min(max(b for _, b, _ in args) + _log2(len(args)), _BITS_CAP), inner
    if node.is_Mul:
        product = 1
        for t, _, _ in args:
            product = min(product * t, _CAP)
        return product, min(sum(b for _, b, _ in args), _BITS_CAP), inner
    if node.is_Pow and node.exp.is_Integer:
        (t, b, _), k = args[0], abs(int(node.exp))
        return _multinomial(t, k), min(k * b, _BITS_CAP), inner
    return 1, 0, min(inner + sum(_size(t, b) for t, b, _ in args), _CAP)   # a function


def _size(terms: int, bits: int) -> int:
    """An expansion's size in terms of about 1 kB: a term counts once more per TERM_BITS of
    its coefficient (a 2^18-bit binomial coefficient weighs as much as 32 small terms)."""
    return min(terms * (1 + bits // TERM_BITS), _CAP)


def expanded_terms(exprs: Iterable[sp.Basic]) -> int:
    """An upper bound of the size of expanding every expression of ``exprs``, in terms of
    about 1 kB (a term with a coefficient of B bits counts 1 + B // TERM_BITS: the terms of
    (x1 + x2)^(2^18) are few enough, their binomial coefficients, 2^18 bits, are not),
    saturated at MAX_TERMS + 1; linear in the distinct nodes."""
    memo: dict = {}
    total = 0
    for e in exprs:
        if isinstance(e, sp.Basic):
            terms, bits, inner = fold(e, memo, _combine)
            total = min(total + _size(terms, bits) + inner, _CAP)
    return total


def require_expandable(exprs: Iterable[sp.Basic], what: str | None = None) -> None:
    """GraphTooLarge, naming the stage, when expanding ``exprs`` could give more than
    MAX_TERMS terms of about 1 kB (:func:`expanded_terms`)."""
    exprs = list(exprs)
    if expanded_terms(exprs) > MAX_TERMS:
        raise GraphTooLarge(
            f"{what or current_stage()}: multiplying the expressions out could give more than "
            f"{MAX_TERMS:,} terms of about 1 kB (a power of a sum with a large exponent?); the "
            "model is too large for an exact symbolic design")


def bounded(e: sp.Basic, what: str | None = None) -> sp.Basic:
    """``e``, after :func:`require_expandable`: wrap what goes into expand, cancel or factor."""
    require_expandable([e], what)
    return e
