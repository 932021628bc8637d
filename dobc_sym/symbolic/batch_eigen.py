"""λ0 = min λ_min(sym M(x)) and ν = max ‖M(x)‖₂ over a box for matrices too large for mpmath's
intervals: branch and bound over batches of boxes in double interval arithmetic
(:mod:`.interval_float`).  :mod:`.eigen` chooses it by size (:func:`large`), so the certificates
of small designs are unchanged to the last bit.

On each box every entry is enclosed by the intersection of its natural enclosure and its
centred (mean-value) form m(c) + Σ_k ∂m/∂x_k(B)·[−r_k, r_k], whose overestimate shrinks with the
square of the width.  With ``mid`` and ``rad`` the entrywise midpoint and radius of those
enclosures, every M(x) on the box is mid + E with |E| ≤ rad entrywise, so

* λ_min(sym M(x)) ≥ λ_min(mid) − max row sum of rad (Weyl's inequality, ‖E‖₂ ≤ ‖rad‖_∞ for a
  symmetric E), and
* ‖M(x)‖₂ ≤ ‖mid‖₂ + ‖rad‖_F,

each with the margin of :mod:`.eigen` for the rounding of LAPACK's eigenvalues and norms.  All
boxes whose bound is not yet within ``tolerance`` of the best value seen at a centre are halved
together along their widest side (relative to the domain).
"""
from __future__ import annotations

import time
from typing import Mapping

import numpy as np
import sympy as sp

from ..errors import DerivationError
from .fourier import fraction, trigonometric_form
from .interval_float import Unsupported, add, compile_exprs, mul, reciprocal, up

#: boxes evaluated together
BATCH = 2048
#: a matrix function is "large" (certified here) from this many tree operations in its entries
LARGE_OPS = 400
_EIG_MARGIN = 1e-12


def large(entries, count_ops) -> bool:
    """Whether the entries (``count_ops`` of each summed) are beyond what mpmath certifies in
    seconds, and every node has a double-interval rule."""
    return sum(count_ops(e) for e in entries) > LARGE_OPS


class _Entries:
    """The entries (i, j, e) of a matrix, each as numerator and denominator compiled with their
    gradients, enclosed over boxes."""

    def __init__(self, entries, shape, variables, fixed, symmetric: bool, split: bool = True):
        self.index = [(i, j) for i, j, _ in entries]
        self.shape, self.symmetric, self.d = shape, symmetric, len(variables)
        if split:           # numerator and denominator, each in its normal form when it has one
            parts = [trigonometric_form(p, variables, fixed) or p
                     for _, _, e in entries for p in fraction(e)]
        else:
            parts = [p for _, _, e in entries for p in (e, sp.Integer(1))]
        grads = [sp.diff(p, x) for p in parts for x in variables]
        self.program = compile_exprs(parts + grads, variables, fixed)

    def _centred(self, over, at, r, m: int):
        """The natural enclosure of part m intersected with its centred form, and its value at
        the centre."""
        k, d = 2 * len(self.index), self.d
        centred = at[m]
        for x in range(d):
            centred = add(centred, mul(over[k + m * d + x], (-r[:, x], r[:, x])))
        return (np.fmax(over[m][0], centred[0]), np.fmin(over[m][1], centred[1])), at[m]

    def matrices(self, lo: np.ndarray, hi: np.ndarray):
        """(mid, rad, centre values) as N×rows×cols arrays; NaN where undefined."""
        n = len(lo)
        mid_x = 0.5 * (lo + hi)
        r = np.maximum(mid_x - lo, hi - mid_x)
        over = self.program.evaluate(lo, hi)
        at = self.program.evaluate(mid_x, mid_x)
        mid, rad, val = (np.zeros((n,) + self.shape) for _ in range(3))
        for m, (i, j) in enumerate(self.index):
            num, num_at = self._centred(over, at, r, 2 * m)
            den, den_at = self._centred(over, at, r, 2 * m + 1)
            e_lo, e_hi = mul(num, reciprocal(den))
            v_lo, v_hi = mul(num_at, reciprocal(den_at))
            c = 0.5 * (e_lo + e_hi)
            spread = up(np.maximum(c - e_lo, e_hi - c))
            bad = np.isnan(e_lo) | np.isnan(e_hi) | np.isnan(v_lo)
            for a, b in ((i, j), (j, i)) if self.symmetric else ((i, j),):
                mid[:, a, b] = np.where(bad, np.nan, c)
                rad[:, a, b] = np.where(bad, np.nan, spread)
                val[:, a, b] = 0.5 * (v_lo + v_hi)
        return mid, rad, val


def _margin(mid: np.ndarray) -> np.ndarray:
    q = max(mid.shape[1:])
    return _EIG_MARGIN * (np.abs(mid).max(axis=(1, 2)) + 1.0) * q


def _split(lo, hi, widths):
    rel = (hi - lo) / widths
    axis = np.argmax(rel, axis=1)
    rows = np.arange(len(lo))
    cut = 0.5 * (lo[rows, axis] + hi[rows, axis])
    lo2, hi1 = lo.copy(), hi.copy()
    hi1[rows, axis] = cut
    lo2[rows, axis] = cut
    return np.concatenate([lo, lo2]), np.concatenate([hi1, hi]), rel.max(axis=1)


def _root(box, variables):
    lo = np.array([[float(box[x][0]) for x in variables]])
    hi = np.array([[float(box[x][1]) for x in variables]])
    return lo, hi, np.where(hi[0] > lo[0], hi[0] - lo[0], 1.0)


def weyl_bounds(entries, q: int, variables, fixed):
    """bounds(lo, hi) -> (lower bound of λ_min(sym M) on each box by Weyl's inequality, λ_min
    at each centre) for the upper-triangle ``entries`` of a symmetric matrix."""
    ents = _Entries(entries, (q, q), variables, fixed, True)

    def bounds(lo, hi, best):
        mid, rad, val = ents.matrices(lo, hi)
        lower = np.linalg.eigvalsh(np.nan_to_num(mid))[:, 0] - rad.sum(axis=2).max(axis=1) * \
            (1 + 4e-16 * q) - _margin(np.nan_to_num(mid))
        lower = np.where(np.isnan(rad).any(axis=(1, 2)), -np.inf, lower)
        return lower, np.linalg.eigvalsh(np.nan_to_num(val, nan=-1.0))[:, 0]
    return bounds


def lambda_min(bounds, variables, box: Mapping, *, tolerance: float, seconds: float,
               max_boxes: int, fail, what: str):
    """(certified lower bound, smallest value at a centre, that centre, boxes) of a function
    whose per-box bounds ``bounds(lo, hi, best)`` gives (lower bounds, values at the centres;
    ``best`` the least centre value so far), by
    halving every box whose bound is not within ``tolerance`` of the smallest centre value;
    ``fail(point)`` builds the exception raised where a centre value is not positive or a box
    shrinks to 1e-9 of the domain undecided."""
    lo, hi, widths = _root(box, variables)
    deadline = time.monotonic() + seconds
    kept_lo, kept_hi, kept = lo[:0], hi[:0], np.zeros(0)
    best, best_at, count = np.inf, {}, 0
    pending = (lo, hi)
    while True:
        lo, hi = pending
        count += len(lo)
        lower, centre = bounds(lo, hi, best)
        k = int(np.argmin(centre))
        if centre[k] < best:
            best, best_at = float(centre[k]), dict(zip(variables, 0.5 * (lo[k] + hi[k])))
        if best <= 0:
            raise fail(best_at)
        kept_lo, kept_hi = np.concatenate([kept_lo, lo]), np.concatenate([kept_hi, hi])
        kept = np.concatenate([kept, lower])
        weak = kept < best * (1 - tolerance)
        if not weak.any():
            return float(kept.min()), best, best_at, count
        if time.monotonic() > deadline or count > max_boxes:
            raise DerivationError(
                f"could not certify {what} over the domain within the budget ({count} boxes, "
                f"{seconds:g} s); best bound so far {kept.min():.6g}")
        order = np.argsort(np.where(weak, kept, np.inf))[:BATCH // 2]
        order = order[weak[order]]
        lo2, hi2, rel = _split(kept_lo[order], kept_hi[order], widths)
        if np.any(rel <= 1e-9):
            raise fail(dict(zip(variables, 0.5 * (kept_lo[order[0]] + kept_hi[order[0]]))))
        keep = np.ones(len(kept), bool)
        keep[order] = False
        kept_lo, kept_hi, kept = kept_lo[keep], kept_hi[keep], kept[keep]
        pending = (lo2, hi2)


def norm_max(entries, shape: tuple, box: Mapping, fixed: Mapping, *, tolerance: float,
             seconds: float, max_boxes: int):
    """(certified upper bound of ‖M(x)‖₂, the largest norm at a centre, boxes); at the time or
    box limit the bound reached so far (it holds, looser)."""
    variables = sorted(box, key=lambda s: s.name)
    ents = _Entries(entries, shape, variables, fixed, False)
    lo, hi, widths = _root(box, variables)
    deadline = time.monotonic() + seconds
    kept_lo, kept_hi, kept = lo[:0], hi[:0], np.zeros(0)
    best, count = 0.0, 0
    pending = (lo, hi)
    while True:
        lo, hi = pending
        count += len(lo)
        mid, rad, val = ents.matrices(lo, hi)
        upper = np.linalg.norm(np.nan_to_num(mid), 2, axis=(1, 2)) * (1 + _EIG_MARGIN) + \
            np.sqrt((np.nan_to_num(rad) ** 2).sum(axis=(1, 2))) * (1 + _EIG_MARGIN) + \
            _margin(np.nan_to_num(mid)) + 1e-300
        upper = np.where(np.isnan(rad).any(axis=(1, 2)), np.inf, upper)
        best = max(best, float(np.nanmax(np.linalg.norm(np.nan_to_num(val), 2, axis=(1, 2)))))
        kept_lo, kept_hi = np.concatenate([kept_lo, lo]), np.concatenate([kept_hi, hi])
        kept = np.concatenate([kept, upper])
        strong = kept > best * (1 + tolerance)
        if not strong.any() or time.monotonic() > deadline or count > max_boxes \
                or not variables:
            return float(kept.max()), best, count
        order = np.argsort(np.where(strong, -kept, np.inf))[:BATCH // 2]
        order = order[strong[order]]
        lo2, hi2, rel = _split(kept_lo[order], kept_hi[order], widths)
        if np.any(rel <= 1e-12):
            return float(kept.max()), best, count
        keep = np.ones(len(kept), bool)
        keep[order] = False
        kept_lo, kept_hi, kept = kept_lo[keep], kept_hi[keep], kept[keep]
        pending = (lo2, hi2)


__all__ = ["LARGE_OPS", "Unsupported", "lambda_min", "large", "norm_max"]
