"""Readers of one model field, shared by the system's validation and its [controller] rules.

Each reader turns a Python API argument or a model-file value into the normalised sympy value
(an expression, a list, an n×cols matrix, a finite number) or raises a ModelError naming the
field.  A model with m inputs and q disturbances keeps m = q = 1 as the scalar model (vectors
g1, g2, an expression h); otherwise g1 is n×m, g2 n×q and p0 the q×q gain P0.
"""
from __future__ import annotations

import numbers
from fractions import Fraction
from typing import Any, Sequence

import sympy as sp

from ..errors import ModelError
from ..symbolic.internal import Internal
from .parse import check_name, finite_constant, number


def sequence(raw: Any, what: str, n: int | None = None, kind: str = "expressions") -> list:
    """The entries of a list argument: a list, a tuple or any sequence, a sympy Matrix (a row or
    a column) or a numpy array; a string or a scalar is a ModelError."""
    if isinstance(raw, sp.MatrixBase):
        if min(raw.shape) > 1:
            raise ModelError(f"must be a vector, not a {raw.rows}x{raw.cols} matrix", field=what)
        raw = list(raw)
    elif hasattr(raw, "tolist") and hasattr(raw, "ndim"):       # a numpy array
        if raw.ndim != 1:
            raise ModelError(f"must be a vector, not an array of shape {raw.shape}", field=what)
        raw = raw.tolist()
    if isinstance(raw, (str, bytes, sp.Basic)) or not isinstance(raw, Sequence):
        raise ModelError(f"must be a list of {n} {kind}" if n is not None else
                         f"must be a list of {kind}", field=what)
    raw = list(raw)
    if n is not None and len(raw) != n:
        raise ModelError(f"has {len(raw)} entries, expected {n} (one per state)", field=what)
    return raw


def expr(value: Any, what: str) -> sp.Expr:
    """A sympy expression from a Python API argument (sympy object or plain number)."""
    if isinstance(value, sp.Basic):
        if not isinstance(value, sp.Expr):
            raise ModelError(f"must be {_AN_EXPRESSION}, not {type(value).__name__}", field=what)
        for constant in _constants(value):
            try:
                text = sp.sstr(constant)
                finite_constant(constant, text if len(text) <= 40 else sp.sstr(sp.N(constant, 4)))
            except ModelError as exc:
                raise exc.located(field=what) from None
        return value
    if isinstance(value, (numbers.Real, Fraction)) and not isinstance(value, bool):
        try:
            return number(value, what="the value")
        except ModelError as exc:
            raise exc.located(field=what) from None
    if isinstance(value, str):
        raise ModelError("strings are not parsed here; give sympy objects, or use load_model for "
                         "a model file", field=what)
    raise ModelError(f"must be {_AN_EXPRESSION}, not {_kind(value)}", field=what)


def _constants(e: sp.Expr):
    """The largest subexpressions of ``e`` without a symbol (10**400 in 10**400*x1, nan, I,
    sqrt(2)*exp(3)): what the generated code computes as constants."""
    stack = [e]
    while stack:
        node = stack.pop()
        if getattr(node, "is_number", False):
            yield node
        else:
            stack.extend(a for a in node.args if isinstance(a, sp.Basic))


#: what an expression may be, in words for both kinds of user
_AN_EXPRESSION = ("one expression (a string in a model file; a sympy expression or a number "
                  "from Python)")


def _kind(value: Any) -> str:
    """A value's kind as a model-file user reads it (a TOML array is a list of entries)."""
    return "a list (one entry too deep?)" if isinstance(value, (list, tuple)) else \
        type(value).__name__


def symbol(value: Any, what: str) -> sp.Symbol:
    """A model's own sympy Symbol with a valid name (never an internal quantity of a design)."""
    if not isinstance(value, sp.Symbol):
        raise ModelError(f"{what} must be a sympy Symbol, not {type(value).__name__}")
    if isinstance(value, Internal):
        raise ModelError(f"{what} {value.name} is a quantity of a dobc-sym design (from "
                         "d.symbols), not a model's own Symbol: use sp.Symbol")
    check_name(value.name, what=what)
    return value


def finite_number(value: Any, what: str, *, positive: bool = False, nonzero: bool = False):
    """A finite real number (a sympy number or a plain one), optionally positive or nonzero."""
    if isinstance(value, sp.Basic):
        if not (value.is_number and value.is_real and value.is_finite):
            raise ModelError(f"{what} must be a finite real number, not {value}")
        out = value
    else:
        out = number(value, what=what)
    if positive and not out > 0:
        raise ModelError(f"{what} must be positive, not {out}")
    if nonzero and out.is_zero:
        raise ModelError(f"{what} must not be zero")
    return out


def signal_list(raw: Any) -> list | None:
    """The symbols of ``inputs=``/``disturbances=`` (or a list-valued ``input``), or None for a
    single symbol."""
    return list(raw) if isinstance(raw, (sp.MatrixBase, list, tuple)) else None


def matrix_rows(raw: Any, n: int, cols: int, where: str) -> sp.ImmutableMatrix:
    """An n×cols matrix from a sympy Matrix or a list of n rows of ``cols`` entries, each entry
    an expression (:func:`expr`)."""
    if isinstance(raw, sp.MatrixBase):
        if raw.shape != (n, cols):
            raise ModelError(f"must be a {n}x{cols} matrix, not {raw.rows}x{raw.cols}",
                             field=where)
        rows = raw.tolist()
    else:
        if hasattr(raw, "tolist"):
            raw = raw.tolist()
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence) or len(raw) != n:
            raise ModelError(f"must be a list of {n} rows (one per state) of {cols} entries",
                             field=where)
        rows = [list(r) if isinstance(r, Sequence) and not isinstance(r, (str, bytes)) else
                [r] if cols == 1 else None for r in raw]      # one column: a vector will do
        for i, r in enumerate(rows):
            if r is None or len(r) != cols:
                raise ModelError(f"row {i} must have {cols} entries (one per column)",
                                 field=where)
    return sp.ImmutableMatrix([[expr(e, f"{where}[{i}][{j}]") for j, e in enumerate(r)]
                               for i, r in enumerate(rows)])


def gain_matrix(raw: Any, q: int) -> sp.ImmutableMatrix:
    """P0: a q×q matrix (rows of numbers or parameter expressions), or a number c meaning c·I."""
    if isinstance(raw, (sp.MatrixBase, list, tuple)) or hasattr(raw, "tolist"):
        return matrix_rows(raw, q, q, "observer.p0")
    return sp.ImmutableMatrix(sp.eye(q) * expr(raw, "observer.p0"))


def listed_rows(raw: Any) -> bool:
    """A list of rows (each itself a list), as a matrix is written in a model file."""
    return (isinstance(raw, Sequence) and not isinstance(raw, (str, bytes)) and bool(raw)
            and all(isinstance(r, (list, tuple)) for r in raw))


def check_symbols(e: sp.Expr, allowed: set, where: str, signals: set) -> None:
    """``e`` uses only ``allowed`` symbols; an input or disturbance in it gets its own message
    (the plant is affine in them)."""
    extra = e.free_symbols - allowed
    if not extra:
        return
    names = ", ".join(sorted(s.name for s in extra))
    if extra & signals:
        raise ModelError(f"must not contain the input or the disturbance ({names}): the plant "
                         "is affine in them, give their coefficients in g1 and g2", field=where)
    raise ModelError(f"unknown name(s) {names}", field=where)
