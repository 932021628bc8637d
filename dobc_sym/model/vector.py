"""Several inputs and disturbances (issue #14): the validation of a vector model's fields.

A model has m inputs and q disturbances.  m = q = 1 is the scalar model, represented exactly as
before (symbols ``input``/``disturbance``, vectors g1/g2, an expression h); otherwise the inputs
and disturbances are tuples of symbols, g1 is an n×m and g2 an n×q ImmutableMatrix, h a tuple of
q outputs and p0 the q×q gain P0.  Read by :class:`~dobc_sym.model.system.ControlAffineSystem`.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import sympy as sp

from ..errors import CodegenError, ModelError


def signal_list(raw: Any) -> list | None:
    """The symbols of ``inputs=``/``disturbances=`` (or a list-valued ``input``), or None for a
    single symbol."""
    if isinstance(raw, sp.MatrixBase):
        return list(raw)
    if isinstance(raw, (list, tuple)):
        return list(raw)
    return None


def unsupported(system, what: str) -> str:
    """The one line saying that ``what`` does not handle vector models yet."""
    return (f"vector models ({len(system.disturbances)} disturbances, {len(system.inputs)} "
            f"inputs) are not supported by {what} yet")


def refuse_vector(system, what: str, error=None) -> None:
    """Raise ``error`` (default CodegenError) when ``system`` is a vector model: the entry
    check of every stage that handles only the scalar design yet."""
    if getattr(system, "is_vector", False):
        raise (error or CodegenError)(unsupported(system, what))


def matrix_rows(raw: Any, n: int, cols: int, where: str, expr: Callable) -> sp.ImmutableMatrix:
    """An n×cols matrix from a sympy Matrix or a list of n rows of ``cols`` entries, each entry
    through ``expr(value, field)``."""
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


def gain_matrix(raw: Any, q: int, expr: Callable) -> sp.ImmutableMatrix:
    """P0: a q×q matrix (rows of numbers or parameter expressions), or a number c meaning c·I."""
    if isinstance(raw, (sp.MatrixBase, list, tuple)) or hasattr(raw, "tolist"):
        return matrix_rows(raw, q, q, "observer.p0", expr)
    return sp.ImmutableMatrix(sp.eye(q) * expr(raw, "observer.p0"))
