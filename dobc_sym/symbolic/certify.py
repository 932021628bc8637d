"""Certificates over a box: an expression keeps one sign, with rigorous bounds of its size.

:func:`bound_abs` proves by interval branch and bound (enclosures of
:mod:`dobc_sym.symbolic.enclosure`) that an expression keeps one sign over the [domain] box and
bounds its magnitude from below and above.  When it cannot, :class:`Vanishes` says precisely why,
from the exact witnesses of :mod:`dobc_sym.symbolic.zeros`: the point where it vanishes, two
points where it has values of both signs, or the denominator, square root or logarithm that
leaves its domain and where.  :func:`check_denominators` applies it to the model's denominators.

Where the expression has a step (sign, Heaviside), a box across its jump encloses both sides'
values however small it is, and the extreme may sit on the jump alone, which no centre samples
(sign(x1 - 3/10)**2 + 1 is 1 at x1 = 3/10 only, 2 elsewhere): a box that shrinks to 1e-9 of the
domain with its bound still of the certified sign ends that search of :func:`bound_abs` with
the bound, which holds over the whole box, looser than the tolerance (its witness is then only
the best point sampled).  :func:`diagnose` looks for its witnesses on the jumps too.
"""
from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass
from typing import Mapping

import sympy as sp

from .. import functions
from ..errors import DerivationError
from .domains import outside_domain
from .enclosure import Undefined, enclosure, point_enclosure
from .zeros import (certified_sign, exact, exact_zero, format_point, is_zero_at, on_jumps, place,
                    segment_zero, short, sign_change, undefined_reason)


# --------------------------------------------------------------------------- branch and bound

@dataclass(frozen=True)
class Bounds:
    """Certified facts about an expression e over a box: sign(e) is constant and
    lower <= |e| <= upper everywhere in the box (both rigorous)."""

    sign: int
    lower: float
    upper: float
    lower_witness: dict     # a point where |e| is within the tolerance of ``lower`` (or the
    #                         best sampled, where a jump kept the bound looser: bound_abs)
    upper_witness: dict
    boxes: int              # boxes evaluated


class Vanishes(DerivationError):
    """The expression cannot be certified non-zero over the box; the message says why and
    ``point`` is the witness (empty when the reason names none)."""

    def __init__(self, message: str, point: Mapping):
        super().__init__(message)
        self.point = dict(point)


def diagnose(expr: sp.Expr, box: Mapping, fixed: Mapping, what: str,
             seen: list[Mapping] = ()) -> Vanishes:
    """Why ``expr`` cannot be certified non-zero over ``box``, each claim backed by a witness:
    undefined or unbounded (the condition that fails, at an exact point), vanishes (at an exact
    point), changes sign (two points whose values have certified opposite signs), or — when no
    witness is found — that it comes too close to zero to be certified."""
    reason = undefined_reason(expr, box, fixed) or outside_domain(expr, box, fixed)
    if reason is not None:
        return Vanishes(f"{what} {reason}", {})
    corners = [{x: exact(lo if i == 0 else hi) for x, (lo, hi), i in zip(box, box.values(), c)}
               for c in itertools.islice(itertools.product((0, 1), repeat=len(box)), 64)]
    mid = {x: (exact(lo) + exact(hi)) / 2 for x, (lo, hi) in box.items()}
    faces = [{**mid, x: exact(end)} for x in box for end in box[x]]
    jumps = on_jumps([expr], box, fixed)
    candidates = [*seen, mid, *faces, *corners, *jumps]
    change = sign_change(expr, candidates, fixed)
    zero = exact_zero(expr, box, fixed)
    if zero is None:        # a value the steps take on their jump alone
        zero = next((place(p, box) for p in jumps if is_zero_at(expr, p)), None)
    if zero is None and change is not None:
        at = segment_zero(expr, *change, fixed)
        zero = place(at, box) if at is not None else None
    parts = []
    if change is not None:
        pos, neg = change
        parts.append(f"changes sign over the domain: {_at(expr, pos, fixed)} and "
                     f"{_at(expr, neg, fixed)}")
    if zero is not None:
        parts.append(f"vanishes at {zero.text()}")
    if parts:
        return Vanishes(f"{what} " + "; it ".join(parts), zero.point if zero else {})
    near = min(seen, key=lambda p: _magnitude(expr, p, fixed), default=None)
    if near is None:
        return Vanishes(f"{what} could not be certified non-zero over the domain", {})
    return Vanishes(f"{what} could not be certified non-zero: it comes within "
                    f"{short(_magnitude(expr, near, fixed))} of zero near {format_point(near)} "
                    "(no point where it is zero or changes sign was found)", near)


def _at(expr: sp.Expr, point: Mapping, fixed: Mapping) -> str:
    got = point_enclosure(expr, {**fixed, **point})
    return f"{short(0.5 * (got[0] + got[1]))} at {format_point(point)}"


def _magnitude(expr: sp.Expr, point: Mapping, fixed: Mapping) -> float:
    got = point_enclosure(expr, {**fixed, **point}, precision=53)
    return math.inf if got is None else abs(0.5 * (got[0] + got[1]))


def _centre(b: Mapping) -> dict:
    """The centre of the box ``b``."""
    return {x: 0.5 * (lo + hi) for x, (lo, hi) in b.items()}


def bound_abs(expr: sp.Expr, box: Mapping[sp.Symbol, tuple], fixed: Mapping[sp.Symbol, object],
              *, what: str, tolerance: float = 0.005, need_upper: bool = True,
              seconds: float = 60.0, max_boxes: int = 200_000) -> Bounds:
    """Certify that ``expr`` keeps one sign over ``box`` and bound |expr| from below and above.

    The quick witnesses first (an exact zero at a corner, on an edge or an axis line, a
    denominator that reaches zero): found in milliseconds, they end the search before it starts.
    Then branch and bound on interval enclosures: the box with the weakest bound is bisected along
    its widest side until the certified bound is within ``tolerance`` (relative) of the best
    value sampled at box centres, which brackets the true extremum.  A centre where the value is
    not certified to have the sign of the first is a witness of failure; so is a box that stays
    undecided down to a width of 1e-9 of the domain.  Failures raise :class:`Vanishes` with the
    words of :func:`diagnose`; a box across a step's jump ends the search (the module's text).
    """
    # the closures below share the box, the counters and the witnesses of one search
    variables = sorted(box, key=lambda s: s.name)
    widths = {x: float(box[x][1]) - float(box[x][0]) for x in variables}
    deadline = time.monotonic() + seconds
    count = 0
    seen: list[dict] = []

    def value_at(point: Mapping) -> tuple[float | None, int]:
        """The value at a point (None where undefined) and its certified sign (0: not sure)."""
        got = point_enclosure(expr, {**fixed, **point}, precision=53)
        if got is None:
            return None, 0
        return 0.5 * (got[0] + got[1]), (1 if got[0] > 0 else -1 if got[1] < 0 else 0)

    def encl(b: Mapping):
        nonlocal count
        count += 1
        try:
            e = enclosure(expr, {**fixed, **b}, precision=53)
        except (Undefined, ZeroDivisionError, ValueError, OverflowError):
            return None
        return float(e.a), float(e.b)

    def split(b: Mapping):
        x = max(variables, key=lambda v: (b[v][1] - b[v][0]) / widths[v])
        lo, hi = b[x]
        mid = 0.5 * (lo + hi)
        return ({**b, x: (lo, mid)}, {**b, x: (mid, hi)})

    def small(b: Mapping) -> bool:
        return all((b[v][1] - b[v][0]) <= 1e-9 * widths[v] for v in variables)

    root = {x: (float(box[x][0]), float(box[x][1])) for x in variables}
    if exact_zero(expr, root, fixed) is not None or undefined_reason(expr, root, fixed):
        raise diagnose(expr, root, fixed, what, [_centre(root)])
    c0 = _centre(root)
    sign = certified_sign(expr, c0, fixed)
    if sign == 0:
        raise diagnose(expr, root, fixed, what, [c0])
    v0, _ = value_at(c0)

    def fail(point: Mapping, other: Mapping):
        seen.append(dict(point))
        raise diagnose(expr, root, fixed, what, [other, *seen[-20:]])

    def search(lower: bool) -> tuple[float, dict]:
        """lower=True: certified min of sign*e; False: certified max."""
        key = (lambda enc: sign * enc[0] if sign > 0 else -enc[1]) if lower else \
              (lambda enc: -(sign * enc[1] if sign > 0 else -enc[0]))
        best_v, best_p = abs(v0), c0
        heap = []
        tick = itertools.count()

        def push(b):
            enc = encl(b)
            k = -math.inf if enc is None else key(enc)
            heapq.heappush(heap, (k, next(tick), b))

        push(root)
        while True:
            k, _, b = heapq.heappop(heap)
            bound = k if lower else -k
            if (lower and bound > 0 and best_v - bound <= tolerance * bound) or \
               (not lower and math.isfinite(bound) and bound - best_v <= tolerance * best_v):
                return bound, best_p
            if small(b):
                if functions.step_arguments([expr]) and (bound > 0 if lower else
                                                         math.isfinite(bound)):
                    return bound, best_p        # it holds, looser (see the docstring)
                fail(_centre(b), c0)
            if time.monotonic() > deadline or count > max_boxes:
                raise DerivationError(
                    f"could not certify {what} over the domain within the budget "
                    f"({count} boxes, {seconds:g} s); best bound so far {bound:.6g}")
            for half in split(b):
                c = _centre(half)
                v, s = value_at(c)
                if s != sign:
                    fail(c, c0)
                if (lower and abs(v) < best_v) or (not lower and abs(v) > best_v):
                    best_v, best_p = abs(v), c
                push(half)

    lo, lo_at = search(True)
    hi, hi_at = search(False) if need_upper else (math.inf, {})
    return Bounds(sign, lo, hi, lo_at, hi_at, count)


def denominators(expr: sp.Expr) -> list[sp.Expr]:
    """The expressions ``expr`` divides by: bases of negative powers, and what a function of the
    table divides by (cos of a tan)."""
    out: list[sp.Expr] = []
    for node in sp.preorder_traversal(expr):
        if node.is_Pow and node.exp.is_negative:
            out.append(node.base)
        elif (spec := functions.of(node)) is not None:
            out.extend(e for verb, e in spec.requires(*node.args) if verb == "divides by")
    return list(dict.fromkeys(out))


def check_denominators(system, fields: Mapping[str, sp.Expr], seconds: float = 60.0) -> None:
    """Every denominator of the model's expressions is non-zero over the [domain] box, and one
    that depends on no state is non-zero at the parameter values (m = 0 in 1/m).

    A denominator over states without a domain is not checked (nothing to check it over).
    Each denominator is certified once, first by the fast double-interval branch and bound of
    :func:`~.batch_sign.keeps_sign`, then (what that cannot certify) by :func:`bound_abs`, whose
    witnesses word the failure.
    Raises :class:`Vanishes` naming the field, the expression and a point where it is zero.
    """
    states = set(system.states)
    values = dict(system.parameter_values)
    certified: set = set()      # each denominator once (det M(q) divides every entry of M⁻¹)
    for name, expr in fields.items():
        for den in denominators(expr):
            over = sorted((s for s in den.free_symbols if s in states), key=lambda s: s.name)
            if not over:
                at = {k: exact(v) for k, v in values.items() if k in den.free_symbols}
                if sp.simplify(den.xreplace(at)) == 0:
                    raise Vanishes(f"{name} = {expr} divides by {den}, which is 0 at the model's "
                                   f"parameter values ({format_point(at)})", {})
                continue
            if any(s not in system.domain for s in over):
                continue
            box = {s: system.domain[s] for s in over}
            from .batch_sign import keeps_sign   # deferred: numpy, which a scalar derive skips
            if den in certified or keeps_sign(den, box, values, seconds=seconds / 2):
                certified.add(den)
                continue
            where = f"{name} = {expr}"   # printed only here: a large field prints slowly
            try:
                bound_abs(den, box, values, what=f"the denominator {den} of {where}",
                          tolerance=1e9, need_upper=False, seconds=seconds)
            except Vanishes as exc:
                reason = undefined_reason(expr, box, values)
                if reason:
                    text = f"{where} {reason}"
                elif exc.point:        # a point where the denominator is zero, found exactly
                    text = f"{exc}: {where} is not defined there"
                else:
                    text = f"{exc} ({where} divides by it)"
                raise Vanishes(text, exc.point) from None
            certified.add(den)
