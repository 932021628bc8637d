"""A certified lower bound of the smallest eigenvalue of a symmetric matrix function over a box.

For the vector observer the error dynamics are ė = ẇ − P0·D(x)·e, and the estimate converges at
least at λ0 = min over the box of λ_min(½(P0 D(x) + (P0 D(x))ᵀ)).  :func:`min_eigenvalue` gives a
rigorous λ0 by branch and bound, not by sampling:

* on a box B with centre c, Weyl's inequality gives λ_min(S(x)) ≥ λ_min(S(c)) − ‖S(x) − S(c)‖₂ for
  every x in B, and ‖S(x) − S(c)‖₂ ≤ ‖R‖₂ ≤ max row sum of R, where R bounds |S_ij(x) − S_ij(c)|
  entrywise over B (from the interval enclosure of each entry, :mod:`.enclosure`); λ_min(S(c)) is
  computed in floating point with a margin for its rounding;
* where at most 6 states vary, the second-order bound of :class:`_Taylor` (error quadratic in the
  width) is used too, whichever is higher;
* a large matrix (:func:`.batch_eigen.large`) is certified over batches of boxes in double
  interval arithmetic instead (:mod:`.batch_eigen`);
* the box with the weakest bound is bisected until the certified bound is within ``tolerance``
  (relative) of the smallest eigenvalue seen at a box centre, which brackets the true minimum.

When the minimum is not positive the search stops at a point where λ_min is certified ≤ 0 (the
enclosure of S at that point bounds the eigenvalue) and says whether the matrix is singular there.
The scalar case (1×1) is n(x)·p0, certified the same way as :func:`.certify.bound_abs` does.
"""
from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import sympy as sp

from .. import functions
from ..errors import DerivationError
from . import batch_eigen
from .enclosure import Undefined, enclosure
from .pencil import pencil_bounds
from .zeros import format_point

#: relative rounding margin of a floating-point eigenvalue (LAPACK's backward error is a small
#: multiple of machine epsilon times the norm; this is far above it)
_EIG_MARGIN = 1e-12


@dataclass(frozen=True)
class EigenBound:
    """λ_min(S(x)) ≥ lower over the box (rigorous); ``best`` is the smallest value seen at a point
    (``best_at``), so the true minimum lies in [lower, best]."""

    lower: float
    best: float
    best_at: dict
    boxes: int
    #: how the bound was found, in words (derive's method text)
    method: str = "second-order Taylor bounds and Weyl's inequality on interval enclosures"


class NotPositive(DerivationError):
    """λ_min(S(x)) is not positive somewhere in the box; ``point`` is the witness."""

    def __init__(self, message: str, point: Mapping):
        super().__init__(message)
        self.point = dict(point)


def _entries(matrix: sp.Matrix) -> list[tuple[int, int, sp.Expr]]:
    return [(i, j, matrix[i, j]) for i in range(matrix.rows) for j in range(i, matrix.cols)]


def _box_matrices(entries, q: int, box: Mapping, fixed: Mapping):
    """The centre matrix (floats) and the entrywise radius R over the box, or None where an
    entry is not defined over it."""
    centre = {x: 0.5 * (lo + hi) for x, (lo, hi) in box.items()}
    c = np.zeros((q, q))
    r = np.zeros((q, q))
    try:
        for i, j, e in entries:
            at = enclosure(e, {**fixed, **centre}, precision=53)
            over = enclosure(e, {**fixed, **box}, precision=53)
            mid = 0.5 * (float(at.a) + float(at.b))
            rad = max(mid - float(over.a), float(over.b) - mid, float(at.b) - mid)
            c[i, j] = c[j, i] = mid
            r[i, j] = r[j, i] = rad
    except (Undefined, ZeroDivisionError, ValueError, OverflowError):
        return None
    return centre, c, r


def _interval_lower(entries, q: int, box: Mapping, fixed: Mapping) -> float | None:
    """Weyl's bound about the midpoint of each entry's enclosure over the box (not its value at
    the centre): λ_min(mid) − max row sum of the half-widths, or None where an entry is not
    defined.  Used where an entry jumps (a step, Min, Max): there the value at the centre can
    sit at one end of the enclosure on every box that touches the jump, so the centred bound
    never tightens, while this one reaches the smaller side's value."""
    mid, half = np.zeros((q, q)), np.zeros((q, q))
    try:
        for i, j, e in entries:
            over = enclosure(e, {**fixed, **box}, precision=53)
            lo, hi = float(over.a), float(over.b)
            mid[i, j] = mid[j, i] = 0.5 * (lo + hi)
            half[i, j] = half[j, i] = max(mid[i, j] - lo, hi - mid[i, j])
    except (Undefined, ZeroDivisionError, ValueError, OverflowError):
        return None
    return _lower(mid, half)[0]


def _lower(c: np.ndarray, r: np.ndarray) -> tuple[float, float]:
    """(a rigorous lower bound of λ_min over the box, λ_min at its centre)."""
    at_centre = float(np.linalg.eigvalsh(c)[0])
    # the row sums of R rounded up: each sum of q non-negative doubles is within q ulps
    spread = float(np.max(np.sum(r, axis=1))) * (1 + 4e-16 * c.shape[0])
    margin = _EIG_MARGIN * (float(np.max(np.abs(c))) + 1.0) * c.shape[0]
    return at_centre - spread - margin, at_centre


#: the second-order bound evaluates λ_min at the 2^d corners of the linearised box: up to d = 6
_MAX_TAYLOR_VARIABLES = 6


class _Taylor:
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
        return c0, ck, r, h

    def _margin(self, c0, ck, h) -> float:
        """The rounding margin of a floating-point eigenvalue or norm of c0 + Σ ck t_k h_k."""
        scale = float(np.max(np.abs(c0))) + float(np.sum(np.abs(ck).max(axis=(1, 2)) * h)) + 1.0
        return _EIG_MARGIN * scale * max(c0.shape)

    def lower(self, entries, q: int, b: Mapping, fixed: Mapping) -> float | None:
        """The second-order lower bound on box ``b``, or None where an enclosure fails."""
        got = self.expand(entries, (q, q), b, fixed)
        if got is None:
            return None
        c0, ck, r, h = got
        least = min(float(np.linalg.eigvalsh(c0 + np.tensordot(t * h, ck, axes=1))[0])
                    for t in self.corners)
        spread = float(np.max(np.sum(r, axis=1))) * (1 + 4e-16 * q)
        return least - spread - self._margin(c0, ck, h)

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
        return (most * (1 + _EIG_MARGIN) + float(np.sqrt(np.sum(r * r))) * (1 + 1e-12)
                + self._margin(c0, ck, h))


def _mid_rad(got) -> tuple[float, float]:
    a, b = float(got.a), float(got.b)
    mid = 0.5 * (a + b)
    return mid, max(mid - a, b - mid)


def min_eigenvalue(matrix: sp.Matrix, box: Mapping[sp.Symbol, tuple], fixed: Mapping, *,
                   what: str, tolerance: float = 0.005, seconds: float = 60.0,
                   max_boxes: int = 200_000, singular: sp.Matrix | None = None) -> EigenBound:
    """Certify λ_min(½(M + Mᵀ)) > 0 over ``box`` for the square ``matrix`` M(x) (``fixed``
    symbols at their values) and bound it from below within ``tolerance``.  ``singular``, when
    given, is the matrix whose singularity a failure also reports (D(x) for P0·D(x))."""
    q = matrix.rows
    sym = (matrix + matrix.T) / 2
    entries = _entries(sym)
    if batch_eigen.large([e for _, _, e in entries], sp.count_ops):
        try:
            return _batched_min(matrix, entries, box, fixed, what, tolerance, seconds,
                                max_boxes, lambda at: _failure(sym, singular, at, fixed, what))
        except batch_eigen.Unsupported:
            pass                    # a node without a double-interval rule: mpmath's below
    variables = sorted(box, key=lambda s: s.name)
    root = {x: (float(box[x][0]), float(box[x][1])) for x in variables}
    widths = {x: hi - lo for x, (lo, hi) in root.items()}
    deadline = time.monotonic() + seconds
    tick = itertools.count()
    heap: list = []
    best, best_at, count = math.inf, {}, 0
    taylor = (_Taylor(entries, variables)
              if 0 < len(variables) <= _MAX_TAYLOR_VARIABLES else None)
    jumps = any(e.has(*functions.NO_DERIVATIVE) for _, _, e in entries)

    def push(b: dict) -> None:
        nonlocal best, best_at, count
        count += 1
        got = _box_matrices(entries, q, b, fixed)
        if got is None:     # an entry's interval overestimates (a divisor holding 0): split
            heapq.heappush(heap, (-math.inf, next(tick), b))
            return
        centre, c, r = got
        lower, at_centre = _lower(c, r)
        if jumps and (other := _interval_lower(entries, q, b, fixed)) is not None:
            lower = max(lower, other)
        if taylor is not None:
            second = taylor.lower(entries, q, b, fixed)
            if second is not None:
                lower = max(lower, second)
        if at_centre < best:
            best, best_at = at_centre, centre
        if at_centre <= 0:
            raise _failure(sym, singular, centre, fixed, what)
        heapq.heappush(heap, (lower, next(tick), b))

    push(root)
    while True:
        lower, _, b = heapq.heappop(heap)
        if lower > 0 and best - lower <= tolerance * best:
            return EigenBound(lower, best, best_at, count)
        if all((b[x][1] - b[x][0]) <= 1e-9 * widths[x] for x in variables):
            raise _failure(sym, singular, {x: 0.5 * (lo + hi) for x, (lo, hi) in b.items()},
                           fixed, what)
        if time.monotonic() > deadline or count > max_boxes:
            raise DerivationError(f"could not certify {what} over the domain within the budget "
                                  f"({count} boxes, {seconds:g} s); best bound so far "
                                  f"{lower:.6g}")
        x = max(variables, key=lambda v: (b[v][1] - b[v][0]) / widths[v])
        lo, hi = b[x]
        mid = 0.5 * (lo + hi)
        push({**b, x: (lo, mid)})
        push({**b, x: (mid, hi)})


def _batched_min(matrix, entries, box, fixed, what, tolerance, seconds, max_boxes, fail):
    """:func:`min_eigenvalue` of a large matrix over batches of boxes: on the congruent pencil
    of :mod:`.pencil` when the matrix is N/δ in trigonometric polynomials, else by Weyl's
    inequality on its entries (:mod:`.batch_eigen`)."""
    variables = sorted(box, key=lambda s: s.name)
    got = pencil_bounds(sp.Matrix(matrix), box, fixed, tolerance)
    if got is not None:
        bounds, pencil = got
        method = ("first-order Taylor bounds and Weyl's inequality on double-interval "
                  f"enclosures of {pencil}")
    else:
        bounds = batch_eigen.weyl_bounds(entries, matrix.rows, variables, fixed)
        method = "Weyl's inequality on centred double-interval enclosures"
    lower, best, at, count = batch_eigen.lambda_min(
        bounds, variables, box, tolerance=tolerance, seconds=seconds,
        max_boxes=max(max_boxes, 2_000_000), fail=fail, what=what)
    return EigenBound(lower, best, at, count, method)


def _failure(sym: sp.Matrix, singular: sp.Matrix | None, point: Mapping, fixed: Mapping,
             what: str) -> NotPositive:
    """The witness: λ_min at ``point``, certified ≤ 0 when the enclosure says so, and whether the
    matrix ``singular`` is singular there."""
    got = _box_matrices(_entries(sym), sym.rows, {x: (v, v) for x, v in point.items()}, fixed)
    where = format_point(point)
    if got is None:
        return NotPositive(f"{what} is not defined at {where}", point)
    _, c, r = got
    lower, value = _lower(c, r)
    upper = value + float(np.max(np.sum(r, axis=1))) + _EIG_MARGIN * (np.max(np.abs(c)) + 1)
    claim = "is not positive" if upper <= 0 else "comes within rounding of zero"
    text = f"{what} {claim} at {where}: its smallest eigenvalue is {value:.6g}"
    if singular is not None:
        d = np.array([[_float(singular[i, j], point, fixed) for j in range(singular.cols)]
                      for i in range(singular.rows)])
        if np.all(np.isfinite(d)):
            cond = np.linalg.cond(d)
            if not math.isfinite(cond) or cond > 1e12:
                text += f"; D(x) is singular or nearly so there (condition number {cond:.3g})"
    return NotPositive(text, point)


def _float(e: sp.Expr, point: Mapping, fixed: Mapping) -> float:
    try:
        got = enclosure(e, {**fixed, **point}, precision=53)
        return 0.5 * (float(got.a) + float(got.b))
    except (Undefined, ZeroDivisionError, ValueError, OverflowError):
        return math.nan


@dataclass(frozen=True)
class NormBound:
    """max ‖M(x)‖₂ ≤ upper over the box (rigorous); ``best`` is the largest norm seen at a box
    centre (a sampling), so the true maximum lies in [best, upper]."""

    upper: float
    best: float
    boxes: int


def max_norm(matrix: sp.Matrix, box: Mapping[sp.Symbol, tuple], fixed: Mapping, *, what: str,
             tolerance: float = 0.01, seconds: float = 30.0, max_boxes: int = 20_000) -> float:
    """A rigorous upper bound of max over ``box`` of the spectral norm ‖M(x)‖₂ (the fastest rate
    of ė = −M e, which bounds the explicit step sizes): :func:`norm_bound`'s ``upper``."""
    return norm_bound(matrix, box, fixed, what=what, tolerance=tolerance, seconds=seconds,
                      max_boxes=max_boxes).upper


def _first_order_norm(entries, shape: tuple, b: Mapping, fixed: Mapping, what: str):
    """(‖M(c)‖₂ at the centre, the bound ‖M(c)‖₂ + ‖R‖_F over box ``b``), R the entrywise
    radius of the interval enclosures around M(c)."""
    centre = {x: 0.5 * (lo + hi) for x, (lo, hi) in b.items()}
    c, r = np.zeros(shape), np.zeros(shape)
    try:
        for i, j, e in entries:
            at = enclosure(e, {**fixed, **centre}, precision=53)
            over = enclosure(e, {**fixed, **b}, precision=53)
            mid = 0.5 * (float(at.a) + float(at.b))
            c[i, j] = mid
            r[i, j] = max(mid - float(over.a), float(over.b) - mid, float(at.b) - mid)
    except (Undefined, ZeroDivisionError, ValueError, OverflowError):
        where = ", ".join(f"{x} in [{lo:.6g}, {hi:.6g}]" for x, (lo, hi) in b.items())
        raise DerivationError(f"{what} could not be enclosed over the box {where}") from None
    norm = float(np.linalg.norm(c, 2))
    upper = (norm * (1 + _EIG_MARGIN) + float(np.sqrt(np.sum(r * r))) * (1 + _EIG_MARGIN)
             + 1e-300)
    return norm, upper


def norm_bound(matrix: sp.Matrix, box: Mapping[sp.Symbol, tuple], fixed: Mapping, *, what: str,
               tolerance: float = 0.01, seconds: float = 30.0,
               max_boxes: int = 20_000) -> NormBound:
    """max over ``box`` of ‖M(x)‖₂ bounded from above by branch and bound, with the largest norm
    sampled at a box centre beside it.

    On each box the bound is the smaller of two rigorous ones: ‖M(c)‖₂ + ‖R‖_F (R the entrywise
    radius of the interval enclosures around M(c), error linear in the width) and, where at most
    6 states vary, the second-order bound of :meth:`_Taylor.upper_norm` (error quadratic in the
    width: interval enclosures of each entry alone overestimate a curved D(x) by a factor that
    only halves with each bisection).  The box with the largest bound is bisected until the bound
    is within ``tolerance`` of the largest norm seen at a centre, or the box or time limit is
    reached (the bound then holds, looser)."""
    rows, cols = matrix.shape
    entries = [(i, j, matrix[i, j]) for i in range(rows) for j in range(cols)]
    if batch_eigen.large([e for _, _, e in entries], sp.count_ops):
        try:
            return NormBound(*batch_eigen.norm_max(entries, (rows, cols), box, fixed,
                                                   tolerance=tolerance, seconds=seconds,
                                                   max_boxes=max(max_boxes, 1_000_000)))
        except batch_eigen.Unsupported:
            pass
    variables = sorted(box, key=lambda s: s.name)
    root = {x: (float(box[x][0]), float(box[x][1])) for x in variables}
    widths = {x: (hi - lo) or 1.0 for x, (lo, hi) in root.items()}
    taylor = (_Taylor(entries, variables)
              if 0 < len(variables) <= _MAX_TAYLOR_VARIABLES else None)
    deadline = time.monotonic() + seconds
    tick = itertools.count()
    heap: list = []
    best, count = 0.0, 0

    def push(b: dict) -> None:
        nonlocal best, count
        count += 1
        norm, upper = _first_order_norm(entries, (rows, cols), b, fixed, what)
        if taylor is not None and (second := taylor.upper_norm(entries, (rows, cols), b,
                                                                fixed)) is not None:
            upper = min(upper, second)
        best = max(best, norm)
        heapq.heappush(heap, (-upper, next(tick), b))

    push(root)
    while True:
        upper = -heap[0][0]
        if upper - best <= tolerance * best or not variables:
            return NormBound(upper, best, count)
        if time.monotonic() > deadline or count > max_boxes:
            return NormBound(upper, best, count)
        _, _, b = heapq.heappop(heap)
        x = max(variables, key=lambda v: (b[v][1] - b[v][0]) / widths[v])
        lo, hi = b[x]
        mid = 0.5 * (lo + hi)
        push({**b, x: (lo, mid)})
        push({**b, x: (mid, hi)})


__all__ = ["EigenBound", "NotPositive", "NormBound", "max_norm", "min_eigenvalue", "norm_bound"]
