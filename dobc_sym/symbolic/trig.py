"""The one trigonometric identity results are rewritten with: c·sin(a)² + c·cos(a)² = c.

A rotation R(ψ) in a model (a ship's kinematics, a planar vehicle) leaves sin(ψ)² + cos(ψ)² in
det R and so in every entry of R⁻¹ and of a computed-torque law built on it; sympy's ``cancel``
and ``factor`` do not see it.  The rewrite is exact and only ever removes terms: it fires on a
sum that holds both c·X·sin(a)² and c·X·cos(a)² (the same c·X), so an expression without that
pattern comes back unchanged, node for node.
"""
from __future__ import annotations

import sympy as sp


def pythagorean(total: sp.Expr) -> sp.Expr:
    """One sum with its pairs c·X·sin(a)² + c·X·cos(a)² merged into c·X (repeated until none is
    left); anything else unchanged.  :func:`~.graph.finish` applies it to every sum, bottom-up."""
    if not total.is_Add:
        return total
    terms = list(total.args)
    changed = True
    while changed:
        changed = False
        for i, term in enumerate(terms):
            merged = _partner(term, terms, i)
            if merged is not None:
                j, rest = merged
                terms = [t for k, t in enumerate(terms) if k not in (i, j)] + [rest]
                changed = True
                break
    return sp.Add(*terms) if changed or len(terms) != len(total.args) else total


def _partner(term: sp.Expr, terms: list, i: int):
    """(index of c·X·cos(a)², c·X) when ``term`` is c·X·sin(a)² and the partner is in ``terms``."""
    for base, power in term.as_powers_dict().items():
        if isinstance(base, sp.sin) and power.is_Integer and power >= 2:
            rest = term / base**2
            partner = rest * sp.cos(base.args[0])**2
            for j, other in enumerate(terms):
                if j != i and other == partner:
                    return j, rest
    return None
