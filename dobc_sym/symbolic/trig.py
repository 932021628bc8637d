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
    """One sum with its pairs c·X·sin(a)² + c·X·cos(a)² merged into c·X (again while a merge
    makes a new pair); anything else unchanged.  :func:`~.graph.finish` applies it to every
    sum, bottom-up.  One pass looks each term's partner up in a dict: linear in the terms."""
    if not total.is_Add:
        return total
    pending = dict.fromkeys(total.args)
    merged = []
    for term in total.args:
        if term not in pending:
            continue
        for rest, partner in _partners(term):
            if partner in pending and partner != term:
                del pending[term], pending[partner]
                merged.append(rest)
                break
    if not merged:
        return total
    return pythagorean(sp.Add(*pending, *merged))


def _partners(term: sp.Expr):
    """(c·X, c·X·cos(a)²) for each way of writing ``term`` as c·X·sin(a)²."""
    for base, power in term.as_powers_dict().items():
        if isinstance(base, sp.sin) and power.is_Integer and power >= 2:
            rest = term / base**2
            yield rest, rest * sp.cos(base.args[0])**2
