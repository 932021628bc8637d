"""Interval arithmetic primitives (mpmath's ``iv``, outward rounded) with the domain checks of the
real functions: what is undefined raises :class:`Undefined` instead of giving a wrong interval.

The rules for the named functions (sin, log, atan2, ...) are in :mod:`dobc_sym.functions`, the
one table of supported functions; :mod:`dobc_sym.symbolic.certify` folds them over expressions.
"""
from __future__ import annotations

import math

import sympy as sp
from mpmath import iv

class Undefined(Exception):
    """The expression is not defined (or not finite) somewhere in the box."""


def constant(value: sp.Basic):
    if value.is_Integer:
        return iv.mpf(int(value))
    if value.is_Rational:
        return iv.mpf(int(value.p)) / iv.mpf(int(value.q))
    if value.is_Float:
        return iv.mpf(sp.Rational(value).p) / iv.mpf(sp.Rational(value).q)
    if value is sp.pi:
        return iv.pi
    if value is sp.E:
        return iv.e
    raise Undefined(f"constant {value}")


def as_interval(v):
    if isinstance(v, tuple):
        lo, hi = as_interval(v[0]), as_interval(v[1])
        return iv.mpf([lo.a, hi.b])
    if isinstance(v, sp.Basic):
        return constant(v)
    return iv.mpf(v)


def finite(x):
    lo, hi = float(x.a), float(x.b)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise Undefined("not finite")
    return x


def contains_zero(x) -> bool:
    return x.a <= 0 <= x.b


def positive(x) -> bool:
    return x.a > 0


def sqrt(x):
    if x.a < 0:
        raise Undefined("sqrt of a negative number")
    return iv.sqrt(x)


def log(x):
    if not positive(x):
        raise Undefined("log of a non-positive number")
    return iv.log(x)


def div(a, b):
    if contains_zero(b):
        raise Undefined("division by an interval containing zero")
    return a / b


def power(base, ex: sp.Basic, ex_iv):
    if ex.is_Integer:
        k = int(ex)
        if k >= 0:
            return base ** k
        return div(iv.mpf(1), base ** (-k))
    if ex.is_Rational and ex.q == 2:
        root = sqrt(base)
        return power(root, sp.Integer(ex.p), None)
    if not positive(base):
        raise Undefined("real power of a non-positive number")
    return iv.exp(ex_iv * iv.log(base))


def sign(x):
    if x.a > 0:
        return iv.mpf(1)
    if x.b < 0:
        return iv.mpf(-1)
    if x.a == 0 and x.b == 0:
        return iv.mpf(0)
    return iv.mpf([-1, 1])


def monotone(fn, x, increasing: bool = True):
    """A monotone function over [x] from rigorous enclosures of its values at the two ends:
    tight where ``fn`` applied to the whole interval is not (a formula that holds x twice, as
    tan = sin/cos or cosh = (e^x + e^−x)/2, overestimates; the ends are exact degenerate
    intervals, so only the outward rounding of each end value widens the result)."""
    lo, hi = fn(iv.mpf(x.a)), fn(iv.mpf(x.b))
    return iv.mpf([lo.a, hi.b]) if increasing else iv.mpf([hi.a, lo.b])


def even(fn, x):
    """An even function increasing in |x| (cosh) over [x]: from its value at the point of [x]
    nearest 0 (0 itself when [x] holds it: cosh over [−1/2, 1/4] is [1, cosh(1/2)]) to its value
    at the farthest."""
    near = 0 if contains_zero(x) else min(abs(x.a), abs(x.b))
    return monotone(fn, iv.mpf([near, max(abs(x.a), abs(x.b))]))


def asin_acos_arg(x):
    if x.a < -1 or x.b > 1:
        raise Undefined("asin/acos argument outside [-1, 1]")
    return sqrt(iv.mpf(1) - x * x)
