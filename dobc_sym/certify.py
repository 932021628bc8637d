"""Rigorous interval enclosures of expressions (mpmath's ``iv`` context), memoised on the graph.

:func:`enclosure` bounds an expression over a box of symbol values; every operation is done in
outward-rounded interval arithmetic, so the true value set lies inside the result.  It is the
witness behind the zero tests (an enclosure at a point that excludes 0 proves an expression is
not identically zero) and the base of domain certification.
"""
from __future__ import annotations

import math
from typing import Mapping

import sympy as sp
from mpmath import iv

PRECISION = 113  # bits (quadruple precision)


class _Undefined(Exception):
    """The expression is not defined (or not finite) somewhere in the box."""


def _const(value: sp.Basic):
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
    raise _Undefined(f"constant {value}")


def _as_interval(v):
    if isinstance(v, tuple):
        lo, hi = _as_interval(v[0]), _as_interval(v[1])
        return iv.mpf([lo.a, hi.b])
    if isinstance(v, sp.Basic):
        return _const(v)
    return iv.mpf(v)


def _finite(x):
    lo, hi = float(x.a), float(x.b)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _Undefined("not finite")
    return x


def _contains_zero(x) -> bool:
    return x.a <= 0 <= x.b


def _pos(x) -> bool:
    return x.a > 0


def _sqrt(x):
    if x.a < 0:
        raise _Undefined("sqrt of a negative number")
    return iv.sqrt(x)


def _log(x):
    if not _pos(x):
        raise _Undefined("log of a non-positive number")
    return iv.log(x)


def _div(a, b):
    if _contains_zero(b):
        raise _Undefined("division by an interval containing zero")
    return a / b


def _pow(base, ex: sp.Basic, ex_iv):
    if ex.is_Integer:
        k = int(ex)
        if k >= 0:
            return base ** k
        return _div(iv.mpf(1), base ** (-k))
    if ex.is_Rational and ex.q == 2:
        root = _sqrt(base)
        return _pow(root, sp.Integer(ex.p), None)
    if not _pos(base):
        raise _Undefined("real power of a non-positive number")
    return iv.exp(ex_iv * iv.log(base))


def _sign(x):
    if x.a > 0:
        return iv.mpf(1)
    if x.b < 0:
        return iv.mpf(-1)
    if x.a == 0 and x.b == 0:
        return iv.mpf(0)
    return iv.mpf([-1, 1])


def _asin_acos_arg(x):
    if x.a < -1 or x.b > 1:
        raise _Undefined("asin/acos argument outside [-1, 1]")
    return _sqrt(iv.mpf(1) - x * x)


def _function(e: sp.Function, args):
    (x, *rest) = args
    if isinstance(e, sp.sin):
        return iv.sin(x)
    if isinstance(e, sp.cos):
        return iv.cos(x)
    if isinstance(e, sp.tan):
        c = iv.cos(x)
        return _div(iv.sin(x), c)
    if isinstance(e, sp.exp):
        return iv.exp(x)
    if isinstance(e, sp.log):
        return _log(x)
    if isinstance(e, sp.sinh):
        return (iv.exp(x) - iv.exp(-x)) / 2
    if isinstance(e, sp.cosh):
        return (iv.exp(x) + iv.exp(-x)) / 2
    if isinstance(e, sp.tanh):
        # tanh(x) = 1 - 2/(exp(2x)+1), one occurrence of x: tight
        return iv.mpf(1) - iv.mpf(2) / (iv.exp(2 * x) + 1)
    if isinstance(e, sp.atan):
        return iv.atan2(x, iv.mpf(1))
    if isinstance(e, sp.asin):
        return iv.atan2(x, _asin_acos_arg(x))
    if isinstance(e, sp.acos):
        return iv.atan2(_asin_acos_arg(x), x)
    if isinstance(e, sp.atan2):
        y, xx = x, rest[0]
        if _contains_zero(xx) and _contains_zero(y):
            raise _Undefined("atan2 at the origin")
        if xx.a <= 0 and _contains_zero(y):
            raise _Undefined("atan2 across its branch cut")
        return iv.atan2(y, xx)
    if isinstance(e, sp.Abs):
        return abs(x)
    if isinstance(e, sp.sign):
        return _sign(x)
    raise _Undefined(f"no interval rule for {type(e).__name__}")


def enclosure(expr: sp.Expr, box: Mapping[sp.Symbol, object]):
    """An mpmath interval enclosing ``expr`` over ``box`` (symbol -> number or (lo, hi)).

    Raises ``_Undefined`` where the expression is not defined or not finite over the box.
    """
    values = {s: _as_interval(v) for s, v in box.items()}
    memo: dict[int, tuple[object, sp.Basic]] = {}
    old = iv.prec
    iv.prec = PRECISION
    try:
        stack = [(expr, False)]
        while stack:
            node, ready = stack.pop()
            if id(node) in memo:
                continue
            if not node.args:
                if node.is_Symbol:
                    if node not in values:
                        raise _Undefined(f"no value for {node}")
                    memo[id(node)] = (values[node], node)
                else:
                    memo[id(node)] = (_const(node), node)
                continue
            if not ready:
                stack.append((node, True))
                stack.extend((a, False) for a in node.args if id(a) not in memo)
                continue
            args = [memo[id(a)][0] for a in node.args]
            if node.is_Add:
                out = args[0]
                for a in args[1:]:
                    out = out + a
            elif node.is_Mul:
                out = args[0]
                for a in args[1:]:
                    out = out * a
            elif node.is_Pow:
                out = _pow(args[0], node.args[1], args[1])
            elif isinstance(node, sp.Function):
                out = _function(node, args)
            else:
                raise _Undefined(f"no interval rule for {type(node).__name__}")
            memo[id(node)] = (_finite(out), node)
        return memo[id(expr)][0]
    finally:
        iv.prec = old


def point_enclosure(expr: sp.Expr, point: Mapping[sp.Symbol, object]):
    """(lo, hi) floats enclosing ``expr`` at a point, or None where it is not defined there."""
    try:
        box = enclosure(expr, point)
    except (_Undefined, ZeroDivisionError, ValueError, OverflowError):
        return None
    return float(box.a), float(box.b)
