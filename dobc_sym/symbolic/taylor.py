"""The second-order bound of a symmetric matrix function over a box (:mod:`.eigen`'s λ0 and
‖M‖₂ certificates): Taylor's expansion of every entry about the box's centre with the Lagrange
remainder enclosed over the box, whose error is quadratic in the width where Weyl's bound on
the entries' enclosures alone is linear."""
from __future__ import annotations

import itertools
import math
from typing import Mapping

import numpy as np
import sympy as sp

from .enclosure import Undefined, enclosure

#: relative rounding margin of a floating-point eigenvalue (LAPACK's backward error is a small
#: multiple of machine epsilon times the norm; this is far above it)
EIG_MARGIN = 1e-12

#: the second-order bound evaluates λ_min at the 2^d corners of the linearised box: up to d = 6
MAX_VARIABLES = 6


class Taylor:
    """The second-order bound on a box (tighter than Weyl's where S varies smoothly: its error is
    quadratic in the width, so far fewer boxes are needed near the minimum).

    On a box with centre c and half-widths h, S(c + t) = S(c) + Σ_k S_k(c) t_k + ½ Σ_kl
    H_kl(ξ) t_k t_l for |t| ≤ h (Taylor with the Lagrange remainder, entrywise), so by Weyl's
    inequality λ_min(S(c + t)) ≥ λ_min(S(c) + Σ_k S_k(c) t_k) − ‖R‖₂, R bounding the
    remainder (and the rounding of S(c), S_k(c)) entrywise.  λ_min is concave on symmetric
    matrices (a minimum of linear functions vᵀAv), so over the box of t it is smallest at a
    corner: the bound is the least λ_min over the 2^d corners, minus the row sums of R."""

    def __init__(self, entries, variables):
        self.variables = variables
        self.first = [[sp.diff(e, x) for x in variables] for _, _, e in entries]
        self.second = [[[sp.diff(g, y) for y in variables[:k + 1]] for k, g in enumerate(row)]
                       for row in self.first]
        d = len(variables)
        self.corners = np.array(list(itertools.product((-1.0, 1.0), repeat=d)))

    def expand(self, entries, shape: tuple, b: Mapping, fixed: Mapping, symmetric: bool = True):
        """(S(c), the first derivatives S_k(c), the entrywise remainder R, the half-widths h) on
        box ``b``, or None where an enclosure fails; ``symmetric``: each entry (i, j) is also
        (j, i)."""
        xs = self.variables
        centre = {x: 0.5 * (b[x][0] + b[x][1]) for x in xs}
        h = np.array([0.5 * (b[x][1] - b[x][0]) for x in xs])
        d = len(xs)
        c0, r = np.zeros(shape), np.zeros(shape)
        ck = np.zeros((d,) + shape)
        try:
            for n, (i, j, e) in enumerate(entries):
                mid, rad = _mid_rad(enclosure(e, {**fixed, **centre}, precision=53))
                c0[i, j] = mid
                rem = rad
                for k in range(d):
                    mid, rad = _mid_rad(enclosure(self.first[n][k], {**fixed, **centre},
                                                  precision=53))
                    ck[k, i, j] = mid
                    rem += rad * h[k]
                for k in range(d):
                    for m in range(k + 1):
                        got = enclosure(self.second[n][k][m], {**fixed, **b}, precision=53)
                        mag = max(abs(float(got.a)), abs(float(got.b)))
                        rem += (0.5 if k == m else 1.0) * mag * h[k] * h[m]
                r[i, j] = rem * (1 + 1e-12)
                if symmetric:
                    c0[j, i], ck[:, j, i], r[j, i] = c0[i, j], ck[:, i, j], r[i, j]
        except (Undefined, ZeroDivisionError, ValueError, OverflowError):
            return None
        if not (np.isfinite(c0).all() and np.isfinite(ck).all() and np.isfinite(r).all()):
            return None                 # an entry beyond a double (cosh(1000)): no bound here
        return c0, ck, r, h

    def _margin(self, c0, ck, h) -> float:
        """The rounding margin of a floating-point eigenvalue or norm of c0 + Σ ck t_k h_k."""
        scale = float(np.max(np.abs(c0))) + float(np.sum(np.abs(ck).max(axis=(1, 2)) * h)) + 1.0
        return EIG_MARGIN * scale * max(c0.shape)

    def lower(self, entries, q: int, b: Mapping, fixed: Mapping) -> float | None:
        """The second-order lower bound on box ``b``, or None where an enclosure fails."""
        got = self.expand(entries, (q, q), b, fixed)
        if got is None:
            return None
        c0, ck, r, h = got
        with np.errstate(over="ignore", invalid="ignore"):   # a sum past a double: no bound
            least = min(float(np.linalg.eigvalsh(c0 + np.tensordot(t * h, ck, axes=1))[0])
                        for t in self.corners)
            bound = least - float(np.max(np.sum(r, axis=1))) * (1 + 4e-16 * q) \
                - self._margin(c0, ck, h)
        return bound if math.isfinite(bound) else None

    def upper_norm(self, entries, shape: tuple, b: Mapping, fixed: Mapping) -> float | None:
        """The second-order upper bound of ‖M(x)‖₂ on box ``b`` (None where an enclosure fails):
        ‖M(c + t)‖₂ ≤ ‖M(c) + Σ_k M_k(c) t_k‖₂ + ‖R‖_F, and the first term is a convex function
        of t (a norm of an affine function), so its largest value over the box is at a corner."""
        got = self.expand(entries, shape, b, fixed, symmetric=False)
        if got is None:
            return None
        c0, ck, r, h = got
        most = max(float(np.linalg.norm(c0 + np.tensordot(t * h, ck, axes=1), 2))
                   for t in self.corners)
        return (most * (1 + EIG_MARGIN) + float(np.sqrt(np.sum(r * r))) * (1 + 1e-12)
                + self._margin(c0, ck, h))


def _mid_rad(got) -> tuple[float, float]:
    a, b = float(got.a), float(got.b)
    mid = 0.5 * (a + b)
    return mid, max(mid - a, b - mid)


__all__ = ["EIG_MARGIN", "MAX_VARIABLES", "Taylor"]
