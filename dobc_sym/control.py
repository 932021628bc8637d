"""The composite control law of the paper: matching (11), β = −g0 (Theorem 3), u = α + βŵ (8)."""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .errors import DerivationError
from .lie import Graph, Undecided, canonical, is_identically_zero
from .observer import W_HAT


@dataclass(frozen=True)
class Matching:
    matched: bool
    g0: sp.Expr | None
    reason: str


def matching(system, graph: Graph) -> Matching:
    """Solve g1(x)·g0(x) = g2(x) (eq. 11) for a scalar g0, exactly.

    g0 is g2_i/g1_i for the first entry i where g1 is not identically zero; the condition holds
    when g1_j·g0 − g2_j is identically zero for every j.
    """
    g1, g2 = system.g1, system.g2
    pivot = None
    for i, gi in enumerate(g1):
        try:
            if not is_identically_zero(gi, system, graph, f"g1[{i}]"):
                pivot = i
                break
        except Undecided as exc:
            raise DerivationError(f"matching condition (11): {exc}") from None
    if pivot is None:
        return Matching(False, None, "g1 is zero: the input does not enter the plant")
    g0 = sp.cancel(g2[pivot] / g1[pivot])
    for j in range(len(g1)):
        if j == pivot:
            continue
        residual = canonical(sp.cancel(g1[j] * g0 - g2[j]))
        try:
            zero = is_identically_zero(residual, system, graph, f"g1[{j}]·g0 − g2[{j}]")
        except Undecided as exc:
            raise DerivationError(f"matching condition (11): {exc}") from None
        if not zero:
            return Matching(False, None,
                            f"g1·g0 = g2 has no solution: with g0 = {g0} from entry {pivot}, "
                            f"entry {j} leaves {residual}")
    return Matching(True, g0, f"g0 = g2[{pivot}]/g1[{pivot}] solves g1·g0 = g2")


def composite_law(system, match: Matching) -> tuple[sp.Expr | None, sp.Expr | None]:
    """β = −g0 (Theorem 3) and u = α(x) + β(x)·ŵ (eq. 8), when the model gives α."""
    beta = -match.g0 if match.matched else None
    if system.alpha is None:
        return beta, None
    if not match.matched:
        raise DerivationError(
            f"the disturbance is not matched ({match.reason}); a hand-written alpha needs the "
            "matching condition g1·g0 = g2 (eq. 11) for beta = -g0; an unmatched disturbance "
            "needs a feedback-linearising baseline designed with it")
    return beta, system.alpha + beta * W_HAT
