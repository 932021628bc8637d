"""The steps (sign, Heaviside) of a few expressions split into their cases over a box.

Over a box that the jump of sign(a) crosses, the enclosure of an expression holds the values of
both sides however small the box is, and the values of different entries that jump together
are enclosed as if they jumped apart: sym(P0 D) with D = diag(sign(x1) + 2, 1) and a full P0
has its diagonal and off-diagonal entries enclosed independently, so a bound built from the
enclosures stays below the least eigenvalue on every box across x1 = 0.

On a box each step's argument a is certified negative, zero or positive (its enclosure), or may
be any of them.  For every x of the box, each step takes the value of one case (sign(a) = −1,
0 or 1; Heaviside(a) = 0, its value at 0 or 1), so every expression equals, at x, the same
expression with every step replaced by the value of x's case.  A bound that holds over the whole
box for each case's expressions (free of steps: continuous, differentiable where the rest is)
therefore holds, as the least over the cases, for the expressions themselves; and as the box
shrinks onto the jump, each case's bound tends to its value there, so the least over the cases
tends to the least value near the jump.  Steps with one argument take one case together
(sign(x1) and Heaviside(x1)); steps of different arguments are split independently (which may
combine cases no point has: looser, never wrong).
"""
from __future__ import annotations

import itertools
from typing import Mapping, Sequence

import sympy as sp

from .. import functions
from .enclosure import Undefined, enclosure

#: at most this many combinations of cases on one box (3 ** 4): beyond, no split there
MAX_CASES = 81


class StepCases:
    """The cases of the steps of ``exprs`` and the expressions of each case."""

    def __init__(self, exprs: Sequence[sp.Expr]):
        self.exprs = list(exprs)
        self.arguments = functions.step_arguments(self.exprs)
        index = {a: k for k, a in enumerate(self.arguments)}
        self._steps = [(node, index[node.args[0]]) for node in dict.fromkeys(
            node for e in self.exprs for node in sp.preorder_traversal(e)
            if isinstance(node, functions.STEPS))]

    def cases(self, box: Mapping, fixed: Mapping) -> list[tuple] | None:
        """The combinations (−1, 0 or 1 for each argument's sign) possible over ``box``, or
        None where an argument is not enclosed or there are more than :data:`MAX_CASES`."""
        options = []
        for a in self.arguments:
            try:
                got = enclosure(a, {**fixed, **box}, precision=53)
            except (Undefined, ZeroDivisionError, ValueError, OverflowError):
                return None
            lo, hi = float(got.a), float(got.b)
            options.append([c for c, possible in ((-1, lo < 0), (0, lo <= 0 <= hi), (1, hi > 0))
                            if possible])
        count = 1
        for o in options:
            count *= len(o)
        return list(itertools.product(*options)) if count <= MAX_CASES else None

    def substituted(self, case: tuple) -> list[sp.Expr]:
        """The expressions with every step at its value in ``case``: sign(a) is the case,
        Heaviside(a, h) is Heaviside(case, h) (0, h or 1)."""
        at = {node: node.func(sp.Integer(case[k]), *node.args[1:]) for node, k in self._steps}
        return [e.xreplace(at) for e in self.exprs]


__all__ = ["MAX_CASES", "StepCases"]
