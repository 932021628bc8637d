"""Rigorous interval enclosures of expressions (mpmath's ``iv`` context), folded over the graph.

:func:`enclosure` bounds an expression over a box of symbol values; every operation is done in
outward-rounded interval arithmetic, so the true value set lies inside the result.  It is the
witness behind the zero tests (an enclosure at a point that excludes 0 proves an expression is
not identically zero) and the base of domain certification.  The rule of each named function is
in :mod:`dobc_sym.functions`.
"""
from __future__ import annotations

from typing import Mapping

import sympy as sp
from mpmath import iv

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


__all__ = ["PRECISION", "Undefined", "enclosure", "point_enclosure"]
