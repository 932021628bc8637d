"""Interval arithmetic in doubles over many boxes at once (numpy arrays), outward rounded.

mpmath's ``iv`` (:mod:`.interval`) costs milliseconds per enclosure of a mid-sized expression;
a branch and bound over a 3- or 4-link arm's mass matrix needs 10⁴–10⁶ of them.  Here an
expression is compiled once (:func:`compile_exprs`: its distinct nodes in order, shared between
the expressions) and evaluated over N boxes in one pass of numpy operations.  Every result stays
a rigorous enclosure:

* +, −, ×, ÷ and sqrt are correctly rounded in IEEE 754 (within ½ ulp), so moving each computed
  end one double outwards (``numpy.nextafter``) encloses the exact result;
* integer powers are products (binary powering) of those;
* sin and cos: numpy's are within 4 ulps of the truth (far less than 10⁻¹⁵ for values in
  [−1, 1]), so the end values are widened by 10⁻¹⁵; an extremum (±1) is included whenever the
  argument interval comes within 10⁻⁹ (relative) of where one lies, which only widens;
* constants are exact doubles or the two doubles around them.

What the interval is not defined over (a divisor interval holding 0, sqrt of a negative
number) or is not finite gives NaN for that box, never a wrong interval.  A node without a rule
here raises :class:`Unsupported`: the caller then uses the mpmath enclosures.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import sympy as sp

from .. import functions

_TRIG_SLACK = 1e-15      # > 4 ulps of any double in [-1, 1]
_TWO_PI = 2 * math.pi


class Unsupported(Exception):
    """The expression holds a node without a double-interval rule here."""


def down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, -np.inf)


def up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, np.inf)


def constant(value: sp.Basic) -> tuple[float, float]:
    """The two doubles around a number (one when it is a double)."""
    if value is sp.pi:
        return float(np.nextafter(math.pi, -np.inf)), float(np.nextafter(math.pi, np.inf))
    if not value.is_Rational and not value.is_Float:
        raise Unsupported(f"constant {value}")
    exact = sp.Rational(value)
    v = float(exact)
    if not math.isfinite(v):
        raise Unsupported(f"constant {value} beyond doubles")
    if sp.Rational(v) == exact:
        return v, v
    return float(np.nextafter(v, -np.inf)), float(np.nextafter(v, np.inf))


def add(a, b):
    return down(a[0] + b[0]), up(a[1] + b[1])


def mul(a, b):
    p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    return down(lo), up(hi)


def reciprocal(a):
    bad = (a[0] <= 0) & (a[1] >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lo, hi = down(1.0 / a[1]), up(1.0 / a[0])
    return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)


def _point_power(v: np.ndarray, k: int):
    """An enclosure of v**k (k >= 1) at each double v, by binary powering."""
    result, base = None, (v, v)
    while k:
        if k & 1:
            result = base if result is None else mul(result, base)
        k >>= 1
        if k:
            base = mul(base, base)
    return result


def power(a, k: int):
    """a**k for an integer k: monotone for odd k, through |a| for even k."""
    if k == 0:
        return np.ones_like(a[0]), np.ones_like(a[0])
    if k < 0:
        return reciprocal(power(a, -k))
    if k % 2:
        return _point_power(a[0], k)[0], _point_power(a[1], k)[1]
    small = np.where(a[0] > 0, a[0], np.where(a[1] < 0, -a[1], 0.0))
    large = np.maximum(np.abs(a[0]), np.abs(a[1]))
    return _point_power(small, k)[0], _point_power(large, k)[1]


def sqrt(a):
    bad = a[0] < 0
    with np.errstate(invalid="ignore"):
        lo, hi = np.maximum(down(np.sqrt(a[0])), 0.0), up(np.sqrt(a[1]))
    return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)


def _holds(a, offset: float) -> np.ndarray:
    """Whether [a] comes near offset + 2kπ for an integer k (True when unsure)."""
    slack = 1e-9 * (1.0 + np.maximum(np.abs(a[0]), np.abs(a[1])))
    k = np.ceil((a[0] - slack - offset) / _TWO_PI)
    return (offset + k * _TWO_PI <= a[1] + slack) | (np.abs(a[1]) > 1e6) | (np.abs(a[0]) > 1e6)


def cos(a):
    return _periodic(a, np.cos, 0.0, math.pi)


def sin(a):
    return _periodic(a, np.sin, 0.5 * math.pi, -0.5 * math.pi)


def _periodic(a, fn, top: float, bottom: float):
    """sin or cos over [a]: the end values widened, ±1 where the interval reaches an extremum
    (``top``, ``bottom``: where fn is 1 and −1, modulo 2π)."""
    ends = fn(a[0]), fn(a[1])
    lo = np.minimum(ends[0], ends[1]) - _TRIG_SLACK
    hi = np.maximum(ends[0], ends[1]) + _TRIG_SLACK
    wide = (a[1] - a[0]) >= _TWO_PI
    lo = np.where(wide | _holds(a, bottom), -1.0, np.maximum(lo, -1.0))
    hi = np.where(wide | _holds(a, top), 1.0, np.minimum(hi, 1.0))
    bad = ~(np.isfinite(a[0]) & np.isfinite(a[1]))
    return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)


_NAMED = {"sin": sin, "cos": cos}


class Program:
    """Expressions compiled to a list of steps over their distinct nodes (shared between them)."""

    def __init__(self, exprs: Sequence[sp.Expr], variables: Sequence[sp.Symbol],
                 fixed: Mapping[sp.Symbol, object] = {}):
        self.variables = list(variables)
        self.fixed = fixed
        self.slot: dict = {}
        self.steps: list = []
        self.outputs = [self._node(e) for e in exprs]

    def _node(self, node) -> int:
        """The slot of ``node``, its operands first (iterative: deep expressions)."""
        stack = [node]
        while stack:
            e = stack[-1]
            if e in self.slot:
                stack.pop()
                continue
            todo = [a for a in self._operands(e) if a not in self.slot]
            if todo:
                stack.extend(todo)
                continue
            stack.pop()
            self.slot[e] = len(self.steps)
            self.steps.append(self._step(e))
        return self.slot[node]

    @staticmethod
    def _operands(e) -> tuple:
        if e.is_Pow:
            return (e.args[0],)
        return e.args if e.args else ()

    def _step(self, e):
        if e.is_Symbol:
            if e in self.fixed:
                return ("const", constant(_number(self.fixed[e])))
            if e not in self.variables:
                raise Unsupported(f"no value for {e}")
            return ("var", self.variables.index(e))
        if e.is_Number or e is sp.pi:
            return ("const", constant(e))
        args = [self.slot[a] for a in self._operands(e)]
        if e.is_Add:
            return ("add", args)
        if e.is_Mul:
            return ("mul", args)
        if e.is_Pow:
            ex = e.args[1]
            if ex.is_Integer:
                return ("pow", args[0], int(ex))
            if ex == sp.Rational(1, 2):
                return ("sqrt", args[0])
            if ex == sp.Rational(-1, 2):
                return ("rsqrt", args[0])
            raise Unsupported(f"power {ex}")
        spec = functions.of(e)
        if spec is not None and spec.name in _NAMED and len(args) == 1:
            return ("fn", _NAMED[spec.name], args[0])
        raise Unsupported(type(e).__name__)

    def evaluate(self, lo: np.ndarray, hi: np.ndarray) -> list:
        """The enclosures (lo, hi) of each expression over the boxes ``lo[:, k] <= x_k <=
        hi[:, k]`` (N×d arrays); NaN where an expression is not defined over a box."""
        shape = lo.shape[:1]
        vals: list = []
        for step in self.steps:
            kind = step[0]
            if kind == "var":
                got = lo[:, step[1]], hi[:, step[1]]
            elif kind == "const":
                got = np.full(shape, step[1][0]), np.full(shape, step[1][1])
            elif kind in ("add", "mul"):
                op = add if kind == "add" else mul
                got = vals[step[1][0]]
                for k in step[1][1:]:
                    got = op(got, vals[k])
            elif kind == "pow":
                got = power(vals[step[1]], step[2])
            elif kind == "sqrt":
                got = sqrt(vals[step[1]])
            elif kind == "rsqrt":
                got = reciprocal(sqrt(vals[step[1]]))
            else:
                got = step[1](vals[step[2]])
            vals.append(_finite(got))
        return [vals[k] for k in self.outputs]


def _finite(got):
    lo, hi = got
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    if bad.any():
        return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)
    return got


def _number(v) -> sp.Basic:
    """A parameter's value as an exact sympy number (a double's exact binary value)."""
    if isinstance(v, sp.Basic):
        return v
    if isinstance(v, (int, float)):
        return sp.Rational(v)
    raise Unsupported(f"value {v!r}")


def compile_exprs(exprs: Sequence[sp.Expr], variables: Sequence[sp.Symbol],
                  fixed: Mapping[sp.Symbol, object]) -> Program:
    """A :class:`Program` for ``exprs`` over ``variables``, the ``fixed`` symbols (parameters)
    at their exact values (each an interval of one or two doubles, never rounded by sympy)."""
    return Program(list(exprs), variables, fixed)


__all__ = ["Program", "Unsupported", "compile_exprs", "add", "mul", "power", "reciprocal",
           "sin", "cos", "sqrt"]
