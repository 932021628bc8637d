"""Exact witnesses over a box: where an expression is zero, where it is not defined, and the
words that say which — the evidence behind every failed certificate.

Branch and bound proves that an expression keeps its sign; when it does not, the user needs to
know exactly why: it vanishes at a point (given exactly when the zero set can be solved), it
changes sign (two points with values of both signs, each certified by interval arithmetic), or
it is unbounded or undefined somewhere (the denominator, square-root or logarithm argument that
reaches zero, and the point).  The first candidates are the ones found in milliseconds: the
box's corners, its edges and the axis lines through its centre, on which a rational function's
numerator is a polynomial in one variable whose real roots sympy finds exactly.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import sympy as sp

from ..budget import BudgetExceeded, time_limit
from .. import functions
from ..model.parse import exact_decimal
from .enclosure import point_enclosure

#: at most this many variables get the corner and edge search (2^k corners, k·2^(k−1) edges)
MAX_EXACT_VARIABLES = 6
#: expressions larger than this (operations as a tree) get no exact search: numeric witnesses only
MAX_EXACT_OPS = 4_000
#: the seconds the whole exact search of one expression may take
EXACT_SECONDS = 5.0


def exact(value) -> sp.Rational | sp.Expr:
    """A number as an exact sympy number: a float as the decimal it prints as (0.1 is 1/10)."""
    if isinstance(value, sp.Basic):
        return value
    if isinstance(value, float):
        return exact_decimal(value)
    return sp.Integer(value)


@dataclass(frozen=True)
class Place:
    """A point of the box and where it lies: "inside", "on the boundary" or "at a corner"."""

    point: dict
    where: str

    def text(self) -> str:
        return f"{format_point(self.point)} ({self.where} of the domain)" \
            if self.where != "inside" else f"{format_point(self.point)} (inside the domain)"


def format_point(point: Mapping) -> str:
    return ", ".join(f"{s} = {short(v)}" for s, v in sorted(point.items(), key=lambda kv: str(kv[0])))


def short(v) -> str:
    if isinstance(v, sp.Basic) and v.is_Rational:
        return str(v)
    if isinstance(v, sp.Basic):
        return f"{float(v):.6g}"
    return f"{v:.6g}"


def place(point: Mapping, box: Mapping) -> Place:
    on = sum(1 for x, v in point.items() if x in box and (v == exact(box[x][0]) or v == exact(box[x][1])))
    if on and on == len(box) and len(box) > 1:
        where = "a corner"
    elif on:
        where = "on the boundary"
    else:
        where = "inside"
    return Place(dict(point), where)


def _value(expr: sp.Expr, point: Mapping) -> sp.Expr | None:
    """The exact value of ``expr`` at ``point`` (a sympy number), None where it is undefined."""
    try:
        v = expr.xreplace(dict(point))
    except (ZeroDivisionError, ValueError, TypeError):
        return None
    if v.has(sp.zoo, sp.nan, sp.oo, -sp.oo) or v.is_real is False:
        return None
    return v


def is_zero_at(expr: sp.Expr, point: Mapping) -> bool:
    """True only when ``expr`` is exactly 0 at ``point`` (decided by sympy, not by rounding)."""
    v = _value(expr, point)
    if v is None:
        return False
    if v.is_Rational:
        return v == 0
    if v.is_zero is True:
        return True
    if v.is_zero is False:
        return False
    try:
        return sp.simplify(v) == 0
    except (TypeError, ValueError, NotImplementedError):
        return False


def _corners(box: Mapping) -> Iterable[dict]:
    xs = list(box)
    for ends in itertools.product(*[(exact(box[x][0]), exact(box[x][1])) for x in xs]):
        yield dict(zip(xs, ends))


def _lines(box: Mapping) -> Iterable[tuple[sp.Symbol, dict]]:
    """One free variable, the others fixed: through the centre first, then the box's edges."""
    xs = list(box)
    centre = {x: (exact(box[x][0]) + exact(box[x][1])) / 2 for x in xs}
    for x in xs:
        yield x, {y: centre[y] for y in xs if y != x}
    for x in xs:
        others = [y for y in xs if y != x]
        for ends in itertools.product(*[(exact(box[y][0]), exact(box[y][1])) for y in others]):
            yield x, dict(zip(others, ends))


def _roots_on_line(expr: sp.Expr, x: sp.Symbol, fixed: Mapping, lo, hi) -> list:
    """Exact real roots of ``expr`` in [lo, hi] along x with the other variables ``fixed``:
    the numerator's roots when it is a polynomial in x with rational coefficients."""
    e = sp.together(expr.xreplace(dict(fixed)))
    num, _den = sp.fraction(e)
    if num.free_symbols - {x}:
        return []
    if num == 0:
        return [exact(lo)]           # zero all along the line
    if not num.is_polynomial(x):
        return []
    poly = sp.Poly(num, x)
    if poly.degree() > 24 or not all(c.is_Rational for c in poly.coeffs()):
        return []
    return [r for r in poly.real_roots() if exact(lo) <= r <= exact(hi)]


def exact_zero(expr: sp.Expr, box: Mapping, fixed: Mapping = (), *,
               prefer_inside: bool = True) -> Place | None:
    """A point of the closed ``box`` where ``expr`` (``fixed`` symbols at their values) is exactly
    zero, found among the corners and on the axis lines and edges; None when none is found (which
    proves nothing).  With ``prefer_inside`` a zero inside is reported before one on the
    boundary."""
    if not box or len(box) > MAX_EXACT_VARIABLES or sp.count_ops(expr) > MAX_EXACT_OPS:
        return None
    e = expr.xreplace({k: exact(v) for k, v in dict(fixed).items()})
    found: list[Place] = []
    try:
        with time_limit(EXACT_SECONDS, "finding an exact zero"):
            for x, others in _lines(box):
                for r in _roots_on_line(e, x, others, *box[x]):
                    pt = {**others, x: r}
                    if _value(e, pt) is not None and is_zero_at(e, pt):
                        found.append(place(pt, box))
                        if found[-1].where == "inside" or not prefer_inside:
                            return found[-1]
            for pt in _corners(box):
                if is_zero_at(e, pt):
                    found.append(place(pt, box))
                    break
    except (BudgetExceeded, sp.PolynomialError, ValueError, TypeError, NotImplementedError,
            RecursionError):
        pass  # what was found so far stands
    return found[0] if found else None


def on_jumps(exprs, box: Mapping, fixed: Mapping = ()) -> list[dict]:
    """Exact points of the closed ``box`` on the jumps of the steps in ``exprs`` (a zero of each
    step's argument, found as :func:`exact_zero` finds one): the candidates where a value the
    steps take only on their jump (sign(x1 - 3/10)**2 is 0 at x1 = 3/10 alone) is witnessed."""
    found = (exact_zero(a, box, fixed) for a in functions.step_arguments(exprs))
    return [got.point for got in found if got is not None]


def segment_zero(expr: sp.Expr, a: Mapping, b: Mapping, fixed: Mapping = ()) -> dict | None:
    """An exact zero of ``expr`` on the segment from point ``a`` to point ``b`` (a rational
    function's numerator along it is a polynomial in one variable), or None."""
    if sp.count_ops(expr) > MAX_EXACT_OPS:
        return None
    t = sp.Dummy("t", real=True)
    ea = {x: exact(v) for x, v in a.items()}
    eb = {x: exact(v) for x, v in b.items()}
    line = {x: ea[x] + t * (eb[x] - ea[x]) for x in ea}
    e = expr.xreplace({k: exact(v) for k, v in dict(fixed).items()})
    try:
        with time_limit(EXACT_SECONDS, "finding an exact zero"):
            for r in _roots_on_line(e.xreplace(line), t, {}, 0, 1):
                pt = {x: v.xreplace({t: r}) for x, v in line.items()}
                if is_zero_at(e, pt):
                    return pt
    except (BudgetExceeded, sp.PolynomialError, ValueError, TypeError, NotImplementedError,
            RecursionError):
        return None
    return None


def domain_conditions(expr: sp.Expr) -> list[tuple[str, sp.Expr]]:
    """What ``expr`` needs to be defined: ("divides by", d) for each denominator (d ≠ 0), ("takes
    the square root of", a) (a ≥ 0) and ("takes the logarithm of", a) (a > 0)."""
    out: list[tuple[str, sp.Expr]] = []
    for node in sp.preorder_traversal(expr):
        if node.is_Pow and node.exp.is_Rational:
            if node.exp.is_negative:
                out.append(("divides by", node.base if node.exp == -1 else
                            node.base ** -node.exp))
            if node.exp.q == 2:
                out.append(("takes the square root of", node.base))
        elif (spec := functions.of(node)) is not None:
            out.extend(spec.requires(*node.args))      # the table says what each one needs
    return list(dict.fromkeys(out))


def undefined_reason(expr: sp.Expr, box: Mapping, fixed: Mapping = ()) -> str | None:
    """Why ``expr`` is not defined, or unbounded, somewhere in the closed box: the condition that
    fails and an exact point where it does (a denominator or square-root argument at zero, ...)."""
    values = {k: exact(v) for k, v in dict(fixed).items()}
    for verb, arg in domain_conditions(expr):
        zero = exact_zero(arg, box, fixed, prefer_inside=False)
        if zero is None:
            continue
        if verb == "divides by":
            grows = _blows_up(expr, arg, zero.point, values)
            if grows and zero.where != "inside":
                kind = f"is unbounded near {zero.text()}"
            else:
                kind = f"is not defined at {zero.text()}" + (" and unbounded near it" if grows
                                                             else "")
            return f"{kind}: it divides by {sp.sstr(arg)}, which is 0 there"
        if verb == "takes the logarithm of":
            return (f"is not defined at {zero.text()}: it takes the logarithm of {sp.sstr(arg)}, "
                    "which is 0 there")
    return None


def _blows_up(expr: sp.Expr, den: sp.Expr, point: Mapping, values: Mapping) -> bool:
    """True when expr·den has a non-zero value at ``point``, where den is 0: then |expr| grows
    without bound towards the point (a removable singularity such as sin(x)/x gives False)."""
    try:
        with time_limit(EXACT_SECONDS, "finding an exact zero"):
            rest = sp.cancel(sp.together(expr.xreplace(values) * den.xreplace(values)))
            v = _value(rest, point)
            return v is not None and v.is_zero is False
    except (BudgetExceeded, sp.PolynomialError, ValueError, TypeError, NotImplementedError):
        return False


def certified_sign(expr: sp.Expr, point: Mapping, fixed: Mapping = ()) -> int:
    """+1 or −1 when an outward-rounded enclosure of ``expr`` at ``point`` excludes 0, else 0."""
    got = point_enclosure(expr, {**dict(fixed), **dict(point)})
    if got is None:
        return 0
    lo, hi = got
    return 1 if lo > 0 else -1 if hi < 0 else 0


def sign_change(expr: sp.Expr, points: Sequence[Mapping], fixed: Mapping = ()) -> tuple | None:
    """Two of ``points`` where ``expr`` has certified values of opposite signs, with the values."""
    pos = neg = None
    for p in points:
        s = certified_sign(expr, p, fixed)
        if s > 0 and pos is None:
            pos = p
        elif s < 0 and neg is None:
            neg = p
        if pos is not None and neg is not None:
            return pos, neg
    return None


__all__ = ["Place", "certified_sign", "domain_conditions", "exact", "exact_zero",
           "format_point", "is_zero_at", "place", "segment_zero", "short", "sign_change",
           "undefined_reason"]
