"""Rigorous interval enclosures of expressions (mpmath's ``iv`` context), memoised on the graph.

:func:`enclosure` bounds an expression over a box of symbol values; every operation is done in
outward-rounded interval arithmetic, so the true value set lies inside the result.  It is the
witness behind the zero tests (an enclosure at a point that excludes 0 proves an expression is
not identically zero) and the base of domain certification.
"""
from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass
from typing import Mapping

import sympy as sp
from mpmath import iv

from ..budget import BudgetExceeded, time_limit
from ..errors import DerivationError
from .. import functions
from .graph import fold
from .interval import Undefined, as_interval, constant, finite, power

PRECISION = 113  # bits (quadruple precision)


def enclosure(expr: sp.Expr, box: Mapping[sp.Symbol, object], precision: int = PRECISION):
    """An mpmath interval enclosing ``expr`` over ``box`` (symbol -> number or (lo, hi)).

    Raises :class:`~dobc_sym.symbolic.interval.Undefined` where the expression is not defined or not finite over the box.
    """
    old = iv.prec
    iv.prec = precision
    try:
        values = {s: as_interval(v) for s, v in box.items()}

        def combine(node, args):
            if not node.args:
                if node.is_Symbol:
                    if node not in values:
                        raise Undefined(f"no value for {node}")
                    return values[node]
                return constant(node)
            if node.is_Add:
                out = args[0]
                for a in args[1:]:
                    out = out + a
            elif node.is_Mul:
                out = args[0]
                for a in args[1:]:
                    out = out * a
            elif node.is_Pow:
                out = power(args[0], node.args[1], args[1])
            elif (fn := functions.of(node)) is not None and fn.interval is not None:
                out = fn.interval(*args)
            else:
                raise Undefined(f"no interval rule for {type(node).__name__}")
            return finite(out)

        return fold(expr, {}, combine)
    finally:
        iv.prec = old


def point_enclosure(expr: sp.Expr, point: Mapping[sp.Symbol, object],
                    precision: int = PRECISION):
    """(lo, hi) floats enclosing ``expr`` at a point, or None where it is not defined there."""
    try:
        box = enclosure(expr, point, precision)
    except (Undefined, ZeroDivisionError, ValueError, OverflowError):
        return None
    return float(box.a), float(box.b)


# --------------------------------------------------------------------------- branch and bound

@dataclass(frozen=True)
class Bounds:
    """Certified facts about an expression e over a box: sign(e) is constant and
    lower <= |e| <= upper everywhere in the box (both rigorous)."""

    sign: int
    lower: float
    upper: float
    lower_witness: dict     # a point where |e| is within the tolerance of ``lower``
    upper_witness: dict
    boxes: int              # boxes evaluated


class Vanishes(DerivationError):
    """The expression is zero, changes sign or is undefined somewhere in the box."""

    def __init__(self, message: str, point: Mapping):
        super().__init__(message)
        self.point = dict(point)


def _fmt_point(point: Mapping) -> str:
    return ", ".join(f"{s} = {_short(v)}" for s, v in sorted(point.items(), key=lambda kv: str(kv[0])))


def _short(v) -> str:
    if isinstance(v, sp.Basic) and v.is_Rational:
        return str(v)
    if isinstance(v, sp.Basic):
        return f"{float(v):.6g}"
    return f"{v:.6g}"


def _zero_of_polynomial(expr: sp.Expr, box: Mapping, fixed: Mapping) -> dict | None:
    """An exact zero of a one-state rational expression inside the box, where sympy finds one."""
    if len(box) != 1:
        return None
    (x, (lo, hi)), = box.items()
    try:
        with time_limit(5.0, "finding an exact zero"):
            e = sp.together(expr.xreplace({k: sp.Rational(v) if isinstance(v, float) else v
                                          for k, v in fixed.items()}))
            num, _ = e.as_numer_denom()
            if not num.is_polynomial(x):
                return None
            poly = sp.Poly(num, x)
            if poly.degree() > 12 or not all(c.is_Rational for c in poly.coeffs()):
                return None
            roots = [r for r in poly.real_roots() if lo <= r <= hi]
    except (sp.PolynomialError, ValueError, TypeError, NotImplementedError, BudgetExceeded):
        return None  # no exact zero: the numeric witness is reported instead
    return {x: roots[0]} if roots else None


def bound_abs(expr: sp.Expr, box: Mapping[sp.Symbol, tuple], fixed: Mapping[sp.Symbol, object],
              *, what: str, tolerance: float = 0.005, need_upper: bool = True,
              seconds: float = 60.0, max_boxes: int = 200_000) -> Bounds:
    """Certify that ``expr`` keeps one sign over ``box`` and bound |expr| from below and above.

    Branch and bound on interval enclosures: the box with the weakest bound is bisected along its
    widest side until the certified bound is within ``tolerance`` (relative) of the best value
    sampled at box centres, which brackets the true extremum.  A centre where the expression is
    zero, has the other sign, or is undefined is a witness of failure and raises
    :class:`Vanishes` naming the point; so does a box that stays undecided down to a width of
    1e-9 of the domain.
    """
    variables = sorted(box, key=lambda s: s.name)
    widths = {x: float(box[x][1]) - float(box[x][0]) for x in variables}
    deadline = time.monotonic() + seconds
    count = 0

    def value_at(point: Mapping) -> float | None:
        got = point_enclosure(expr, {**fixed, **point}, precision=53)
        return None if got is None else 0.5 * (got[0] + got[1])

    def encl(b: Mapping):
        nonlocal count
        count += 1
        try:
            e = enclosure(expr, {**fixed, **b}, precision=53)
        except (Undefined, ZeroDivisionError, ValueError, OverflowError):
            return None
        return float(e.a), float(e.b)

    def centre(b: Mapping) -> dict:
        return {x: 0.5 * (lo + hi) for x, (lo, hi) in b.items()}

    def split(b: Mapping):
        x = max(variables, key=lambda v: (b[v][1] - b[v][0]) / widths[v])
        lo, hi = b[x]
        mid = 0.5 * (lo + hi)
        return ({**b, x: (lo, mid)}, {**b, x: (mid, hi)})

    def small(b: Mapping) -> bool:
        return all((b[v][1] - b[v][0]) <= 1e-9 * widths[v] for v in variables)

    root = {x: (float(box[x][0]), float(box[x][1])) for x in variables}
    c0 = centre(root)
    v0 = value_at(c0)
    if v0 is None:
        raise Vanishes(f"{what} is not defined at {_fmt_point(c0)} inside the domain", c0)
    if v0 == 0:
        raise Vanishes(f"{what} vanishes at {_fmt_point(c0)} inside the domain", c0)
    sign = 1 if v0 > 0 else -1

    def fail(point: Mapping, v: float | None, other: Mapping):
        exact = _zero_of_polynomial(expr, box, fixed)
        if exact is not None:
            raise Vanishes(f"{what} vanishes at {_fmt_point(exact)} inside the domain", exact)
        if v is None:
            raise Vanishes(f"{what} is not defined (it divides by zero or leaves its domain) "
                           f"near {_fmt_point(point)} inside the domain", point)
        if v == 0:
            raise Vanishes(f"{what} vanishes at {_fmt_point(point)} inside the domain", point)
        # locate the sign change between ``other`` (sign) and ``point`` (-sign) by bisection
        a, b = dict(other), dict(point)
        for _ in range(60):
            m = {x: 0.5 * (a[x] + b[x]) for x in variables}
            vm = value_at(m)
            if vm is None or vm == 0:
                b = m
                break
            if (vm > 0) == (sign > 0):
                a = m
            else:
                b = m
        raise Vanishes(f"{what} changes sign and vanishes near {_fmt_point(b)} inside the domain "
                       f"({_short(sign * abs(v0))} at {_fmt_point(other)}, {_short(v)} at "
                       f"{_fmt_point(point)})", b)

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
                c = centre(b)
                fail(c, value_at(c), c0)
            if time.monotonic() > deadline or count > max_boxes:
                raise DerivationError(
                    f"could not certify {what} over the domain within the budget "
                    f"({count} boxes, {seconds:g} s); best bound so far {bound:.6g}")
            for half in split(b):
                c = centre(half)
                v = value_at(c)
                if v is None or v == 0 or (v > 0) != (sign > 0):
                    fail(c, v, c0)
                if (lower and abs(v) < best_v) or (not lower and abs(v) > best_v):
                    best_v, best_p = abs(v), c
                push(half)

    lo, lo_at = search(True)
    hi, hi_at = search(False) if need_upper else (math.inf, {})
    return Bounds(sign, lo, hi, lo_at, hi_at, count)


def denominators(expr: sp.Expr) -> list[sp.Expr]:
    """The expressions ``expr`` divides by: bases of negative powers, cos of a tan."""
    out: list[sp.Expr] = []
    for node in sp.preorder_traversal(expr):
        if node.is_Pow and node.exp.is_negative:
            out.append(node.base)
        elif isinstance(node, sp.tan):
            out.append(sp.cos(node.args[0]))
    return list(dict.fromkeys(out))


def check_denominators(system, fields: Mapping[str, sp.Expr], seconds: float = 60.0) -> None:
    """Every denominator of the model's expressions is non-zero over the [domain] box.

    A denominator over states without a domain is not checked (nothing to check it over).
    Raises :class:`Vanishes` naming the field, the expression and a point where it is zero.
    """
    states = set(system.states)
    values = dict(system.parameter_values)
    for where, expr in fields.items():
        for den in denominators(expr):
            over = sorted((s for s in den.free_symbols if s in states), key=lambda s: s.name)
            if not over or any(s not in system.domain for s in over):
                continue
            box = {s: system.domain[s] for s in over}
            try:
                bound_abs(den, box, values, what=f"the denominator {den} of {where}",
                          tolerance=1e9, need_upper=False, seconds=seconds)
            except Vanishes as exc:
                raise Vanishes(f"{exc}: {where} is not defined there", exc.point) from None
