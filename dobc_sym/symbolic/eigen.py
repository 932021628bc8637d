"""A certified lower bound of the smallest eigenvalue of a symmetric matrix function over a box.

For the vector observer the error dynamics are ė = ẇ − P0·D(x)·e, and the estimate converges at
least at λ0 = min over the box of λ_min(½(P0 D(x) + (P0 D(x))ᵀ)).  :func:`min_eigenvalue` gives a
rigorous λ0 by branch and bound, not by sampling:

* on a box B with centre c, Weyl's inequality gives λ_min(S(x)) ≥ λ_min(S(c)) − ‖S(x) − S(c)‖₂ for
  every x in B, and ‖S(x) − S(c)‖₂ ≤ ‖R‖₂ ≤ max row sum of R, where R bounds |S_ij(x) − S_ij(c)|
  entrywise over B (from the interval enclosure of each entry, :mod:`.enclosure`); λ_min(S(c)) is
  computed in floating point with a margin for its rounding;
* where at most 6 states vary, the second-order bound of :class:`.taylor.Taylor` (error
  quadratic in the width) is used too, whichever is higher;
* a large matrix (:func:`.batch_eigen.large`) is certified over batches of boxes in double
  interval arithmetic instead (:mod:`.batch_eigen`);
* the box with the weakest bound is bisected until the certified bound is within ``tolerance``
  (relative) of the smallest eigenvalue seen at a box centre, which brackets the true minimum.

Where an entry jumps or kinks (a step, Min, Max) the bounds from the enclosures alone join them
(:func:`_interval_lower`).  A step (sign, Heaviside) is split into its cases on each box across
its jump (:mod:`.step_cases`), its values on the jump itself are sampled where an exact point
of it is found (:func:`_on_jumps`), and a box across the jump that shrinks to 1e-9 of the domain
with a positive bound ends the search with that bound (it holds, looser: :func:`_stalled`).

When the minimum is not positive the search stops at a point where λ_min is certified ≤ 0 (the
enclosure of S at that point bounds the eigenvalue) and says whether the matrix is singular there;
where λ_min is positive at the point the search stopped at, it says that it could not certify
the bound there (:class:`NotCertified`), never that the matrix comes near zero.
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
from .step_cases import StepCases
from .taylor import EIG_MARGIN as _EIG_MARGIN, MAX_VARIABLES as _MAX_TAYLOR_VARIABLES
from .taylor import Taylor as _Taylor
from .domains import outside_domain
from .zeros import format_point, on_jumps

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


class _AtPoint(DerivationError):
    """A refusal of the certificate that names a ``point`` of the box."""

    def __init__(self, message: str, point: Mapping):
        super().__init__(message)
        self.point = dict(point)


class NotPositive(_AtPoint):
    """λ_min(S(x)) is not positive somewhere in the box; ``point`` is the witness."""


class NotCertified(_AtPoint):
    """λ_min(S(x)) is positive at ``point`` but the search could not bound it above 0 on the
    boxes around it (a jump there): not a witness of a zero, the refusal of a certificate."""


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
    """A bound from each entry's enclosure over the box alone (not its value at the centre),
    or None where an entry is not defined.  Used where an entry jumps (a step, Min, Max): there
    the value at the centre can sit at one end of the enclosure on every box that touches the
    jump, so the centred bound never tightens.  The higher of two rigorous bounds:

    * Weyl's about the midpoints: λ_min(mid) − max row sum of the half-widths;
    * the diagonal at its lower ends: every S(x) on the box is L + Δ + E, L the lower ends on
      the diagonal and the midpoints off it, Δ ≥ 0 diagonal (it raises every eigenvalue) and
      |E| ≤ the off-diagonal half-widths, so λ_min(S(x)) ≥ λ_min(L) − max off-diagonal row
      sum.  Weyl's bound charges half a diagonal jump to every eigenvalue: on a box across
      x1 = 0, sym(P0 D) = diag(5 (sign(x1) + 2), 5) encloses to diag([5, 15], 5), whose
      midpoint diag(10, 5) Weyl's bound lowers by 5 to 0 on every such box however small,
      while the least value, and this bound, is 5."""
    lo, hi = np.zeros((q, q)), np.zeros((q, q))
    try:
        for i, j, e in entries:
            over = enclosure(e, {**fixed, **box}, precision=53)
            lo[i, j] = lo[j, i] = float(over.a)
            hi[i, j] = hi[j, i] = float(over.b)
    except (Undefined, ZeroDivisionError, ValueError, OverflowError):
        return None
    mid = 0.5 * (lo + hi)
    half = np.maximum(mid - lo, hi - mid)
    diagonal = np.diag_indices(q)
    low = mid.copy()
    low[diagonal] = lo[diagonal]
    off = half.copy()
    off[diagonal] = 0.0
    return max(_lower(mid, half)[0], _lower(low, off)[0])


def _lower(c: np.ndarray, r: np.ndarray) -> tuple[float, float]:
    """(a rigorous lower bound of λ_min over the box, λ_min at its centre)."""
    at_centre = float(np.linalg.eigvalsh(c)[0])
    # the row sums of R rounded up: each sum of q non-negative doubles is within q ulps
    spread = float(np.max(np.sum(r, axis=1))) * (1 + 4e-16 * c.shape[0])
    margin = _EIG_MARGIN * (float(np.max(np.abs(c))) + 1.0) * c.shape[0]
    return at_centre - spread - margin, at_centre


class _BoxBound:
    """The best of the rigorous lower bounds of λ_min over a box for one list of entries:
    Weyl's about the centre, from the enclosures alone where an entry jumps or kinks
    (:func:`_interval_lower`), and the second-order one where at most 6 states vary."""

    def __init__(self, entries, q: int, variables, fixed: Mapping):
        self.entries, self.q, self.fixed = entries, q, fixed
        self.taylor = (_Taylor(entries, variables)
                       if 0 < len(variables) <= _MAX_TAYLOR_VARIABLES else None)
        self.kinks = any(e.has(*functions.NO_DERIVATIVE) for _, _, e in entries)

    def lower(self, b: Mapping, got=None) -> float:
        """The bound on box ``b`` (``got``: its :func:`_box_matrices` when known); −inf where an
        entry is not enclosed over it."""
        got = _box_matrices(self.entries, self.q, b, self.fixed) if got is None else got
        if got is None:
            return -math.inf
        lower = _lower(got[1], got[2])[0]
        if self.kinks and (other := _interval_lower(self.entries, self.q, b,
                                                    self.fixed)) is not None:
            lower = max(lower, other)
        if self.taylor is not None and (second := self.taylor.lower(self.entries, self.q, b,
                                                                    self.fixed)) is not None:
            lower = max(lower, second)
        return lower


class _SplitBound:
    """The least over the cases of the steps possible on a box of each case's
    :class:`_BoxBound` (:mod:`.step_cases`: it holds over the box, and tends to the least value
    near a jump as the box shrinks onto it, where the enclosures of the steps do not)."""

    def __init__(self, entries, q: int, variables, fixed: Mapping):
        self.steps = StepCases([e for _, _, e in entries])
        self.index = [(i, j) for i, j, _ in entries]
        self.shape = (q, variables, fixed)
        self.bounds: dict[tuple, _BoxBound] = {}

    def lower(self, b: Mapping) -> float | None:
        """The bound on box ``b``, None where its cases are not split (too many, or an
        argument not enclosed)."""
        cases = self.steps.cases(b, self.shape[2])
        if cases is None:
            return None
        return min(self._bound(case).lower(b) for case in cases)

    def _bound(self, case: tuple) -> _BoxBound:
        if case not in self.bounds:
            entries = [(i, j, e) for (i, j), e in zip(self.index, self.steps.substituted(case))]
            self.bounds[case] = _BoxBound(entries, *self.shape)
        return self.bounds[case]


def min_eigenvalue(matrix: sp.Matrix, box: Mapping[sp.Symbol, tuple], fixed: Mapping, *,
                   what: str, tolerance: float = 0.005, seconds: float = 60.0,
                   max_boxes: int = 200_000, singular: sp.Matrix | None = None) -> EigenBound:
    """Certify λ_min(½(M + Mᵀ)) > 0 over ``box`` for the square ``matrix`` M(x) (``fixed``
    symbols at their values) and bound it from below within ``tolerance``.  ``singular``, when
    given, is the matrix whose singularity a failure also reports (D(x) for P0·D(x))."""
    q = matrix.rows
    sym = (matrix + matrix.T) / 2
    entries = _entries(sym)
    _defined(sym, box, fixed, what)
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
    plain = _BoxBound(entries, q, variables, fixed)
    split = (_SplitBound(entries, q, variables, fixed)
             if any(e.has(*functions.STEPS) for _, _, e in entries) else None)

    def push(b: dict) -> None:
        nonlocal best, best_at, count
        count += 1
        got = _box_matrices(entries, q, b, fixed)
        if got is None:     # an entry's interval overestimates (a divisor holding 0): split
            heapq.heappush(heap, (-math.inf, next(tick), b))
            return
        centre, c, _ = got
        at_centre = float(np.linalg.eigvalsh(c)[0])
        lower = plain.lower(b, got)
        if split is not None and (other := split.lower(b)) is not None:
            lower = max(lower, other)
        if at_centre < best:
            best, best_at = at_centre, centre
        if at_centre <= 0:
            raise _failure(sym, singular, centre, fixed, what)
        heapq.heappush(heap, (lower, next(tick), b))

    method = EigenBound.method
    if split is not None:   # the values on the jumps, which no centre samples
        best, best_at = _on_jumps(sym, singular, root, fixed, what)
        method += ", the steps split into their cases"
    push(root)
    while True:
        lower, _, b = heapq.heappop(heap)
        if lower > 0 and best - lower <= tolerance * best:
            return EigenBound(lower, best, best_at, count, method)
        if all((b[x][1] - b[x][0]) <= 1e-9 * widths[x] for x in variables):
            at = {x: 0.5 * (lo + hi) for x, (lo, hi) in b.items()}
            if split is not None and lower > 0:     # it holds, looser (_stalled)
                return EigenBound(lower, best, best_at, count, _stalled(method, lower, at))
            raise _failure(sym, singular, at, fixed, what, bound=lower)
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


def _stalled(method: str, lower: float, at: Mapping) -> str:
    """The method of a bound where a box shrank to 1e-9 of the domain with its bound still short
    of the tolerance but positive: λ_min ≥ ``lower`` > 0 holds over the whole box (the
    certificate is true, only looser than the tolerance asks).  Only a jump does this: the least
    value may sit on the jump alone, where no centre samples it and :func:`_on_jumps` found no
    exact point (sign(sin(x1) - 3/10)**2 + 1 is 1 at x1 = asin(3/10) only), so the true
    minimum lies in [lower, best] as always."""
    return (f"{method}; the bound stays {lower:.6g} on the boxes around {format_point(at)}, "
            "where the entries jump")


def _on_jumps(sym: sp.Matrix, singular: sp.Matrix | None, box: Mapping, fixed: Mapping,
              what: str) -> tuple[float, dict]:
    """(the least λ_min at the exact points of ``box`` on the jumps of its steps that
    :func:`.zeros.on_jumps` finds, that point; inf and {} where none): the values the steps
    take on their jumps alone (sign(x1 - 3/10)**2 is 0 at x1 = 3/10 only), which no box centre
    samples.  Where one is not certified positive it is the witness of the failure."""
    best, best_at = math.inf, {}
    for at in on_jumps([e for _, _, e in _entries(sym)], box, fixed):
        got = _box_matrices(_entries(sym.xreplace(at)), sym.rows, {}, fixed)
        if got is None or _lower(got[1], got[2])[0] <= 0:
            raise _failure(sym, singular, at, fixed, what)
        value = float(np.linalg.eigvalsh(got[1])[0])
        if value < best:
            best, best_at = value, {x: float(v) for x, v in at.items()}
    return best, best_at


def _defined(matrix: sp.Matrix, box: Mapping, fixed: Mapping, what: str) -> None:
    """Refuse, first, a matrix an entry of which leaves its functions' domain in the box (the
    sqrt of a negative number), in the words the scalar gain gets: no box search can bound it."""
    for i, entry in enumerate(matrix):
        if entry.is_Number:
            continue
        reason = outside_domain(entry, box, fixed)
        if reason is not None:
            row, col = divmod(i, matrix.cols)
            raise NotPositive(f"{what}: its entry ({row + 1}, {col + 1}) = {sp.sstr(entry)} "
                              f"{reason}", {})


def _failure(sym: sp.Matrix, singular: sp.Matrix | None, point: Mapping, fixed: Mapping,
             what: str, bound: float | None = None) -> DerivationError:
    """The witness: λ_min at ``point``, certified ≤ 0 when the enclosure says so, and whether the
    matrix ``singular`` is singular there; where λ_min is certified positive at ``point`` (the
    search stopped on a box around it whose ``bound`` stayed ≤ 0: an entry jumps there), a
    :class:`NotCertified` that says so: never a zero that is not there.  An exact ``point``
    (sympy numbers: on a jump) is substituted exactly first: a step takes its own value there,
    which an enclosure around the rounded point would blur."""
    if all(isinstance(v, sp.Basic) for v in point.values()):
        sym = sym.xreplace(point)
        singular = None if singular is None else singular.xreplace(point)
    got = _box_matrices(_entries(sym), sym.rows, {x: (v, v) for x, v in point.items()}, fixed)
    where = format_point(point)
    if got is None:
        return NotPositive(f"{what} is not defined at {where}", point)
    _, c, r = got
    lower, value = _lower(c, r)
    if lower > 0:
        bounded = ("do not bound it above 0" if bound is None else
                   f"bound it only by {bound + 0.0:.6g}")      # + 0.0: -0.0 is shown as 0
        why = (" (an entry jumps there, and its value on the jump itself may be that low)"
               if sym.has(*functions.STEPS) else "")
        return NotCertified(
            f"{what} is not certified positive near {where}: its smallest eigenvalue is "
            f"{value:.6g} at that point, but the interval enclosures over every box around it, "
            f"down to 1e-9 of the domain, {bounded}{why}", point)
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
    6 states vary, the second-order bound of :meth:`.taylor.Taylor.upper_norm` (error quadratic
    in the width: interval enclosures of each entry alone overestimate a curved D(x) by a factor
    that only halves with each bisection).  The box with the largest bound is bisected until the bound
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


__all__ = ["EigenBound", "NotCertified", "NotPositive", "NormBound", "max_norm", "min_eigenvalue",
           "norm_bound"]
