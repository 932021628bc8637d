"""Closed-loop poles as a model gives them: numbers, or strings "a+bj" read exactly (never
evaluated), in the open left half-plane, complex ones in conjugate pairs."""
from __future__ import annotations

import re
from fractions import Fraction
from typing import Any, Sequence

import sympy as sp

from ..errors import ModelError
from .parse import number


_COMPLEX = re.compile(r"\s*([+-]?[0-9.]+(?:[eE][+-]?[0-9]+)?)?\s*(?:([+-])\s*([0-9.]+(?:[eE][+-]?"
                      r"[0-9]+)?)?\s*[jJ])?\s*\Z")


def _pole(value: Any, where: str) -> sp.Expr:
    """A pole: a number, or a string "a+bj" / "a-bj" / "bj" (read exactly, never evaluated)."""
    if isinstance(value, sp.Basic):
        re_, im_ = sp.re(value), sp.im(value)
        if not (re_.is_number and im_.is_number):
            raise ModelError(f"{value} is not a number", field=where)
        return value
    if not isinstance(value, str):
        return number(value, what=where)
    m = _COMPLEX.match(value)
    if not m or not value.strip() or (m.group(1) is None and m.group(2) is None):
        raise ModelError(f"{value!r} is not a number like -8 or '-8+5.9j'", field=where)
    real = _decimal(m.group(1) or "0", where)
    imag = sp.Integer(0)
    if m.group(2) is not None:
        imag = _decimal(m.group(3) or "1", where) * (-1 if m.group(2) == "-" else 1)
    return real + sp.I * imag


def _decimal(text: str, where: str) -> sp.Rational:
    try:
        return sp.Rational(Fraction(text).numerator, Fraction(text).denominator)
    except (ValueError, ZeroDivisionError):
        raise ModelError(f"{text!r} is not a number", field=where) from None


def poles(raw: Any, where: str = "controller.poles") -> tuple:
    """The poles of ``raw`` (one list), checked: open left half-plane, conjugate pairs."""
    if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence) or not raw:
        raise ModelError("must be a non-empty list of poles", field=where)
    poles = [_pole(p, f"{where}[{i}]") for i, p in enumerate(raw)]
    for p in poles:
        if not sp.re(p) < 0:
            raise ModelError(f"pole {p} is not in the open left half-plane", field=where)
    rest = list(poles)
    while rest:
        p = rest.pop(0)
        if sp.im(p) != 0:
            conj = sp.conjugate(p)
            if conj not in rest:
                raise ModelError(f"pole {p} needs its complex conjugate {conj}", field=where)
            rest.remove(conj)
    return tuple(poles)
