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


def derivative_name(base: str, order: int) -> str:
    """The name of a reference's ``order``-th derivative: yd_dot, yd_ddot, yd_dddot, yd_d4, ..."""
    return f"{base}_{'d' * order}ot" if order <= 3 else f"{base}_d{order}"


def reference_order(name: str, names) -> tuple[str, int] | None:
    """(base, k) when ``name`` is the k-th derivative of the reference ``base`` in ``names``
    (:func:`derivative_name`), else None."""
    for k in (1, 2, 3):
        suffix = derivative_name("", k)
        if name.endswith(suffix) and name[:-len(suffix)] in names:
            return name[:-len(suffix)], k
    head, _, tail = name.rpartition("_d")
    if head and tail.isdigit() and head in names:
        return head, int(tail)
    return None


def base_references(refs) -> list:
    """The references that are not derivatives of another listed one (``yd_1`` of ``yd_1``,
    ``yd_1_dot``, ``yd_1_ddot``, ...): one per output, in order."""
    names = {r.name for r in refs}
    return [r for r in refs if reference_order(r.name, names) is None]


def controller_fields(system, seen: set[str], refs: tuple, expr, check, poles) -> dict:
    """The [controller] of a vector model, normalised: ``alpha`` a tuple of m expressions
    (kind "expression"), or kind "feedback_linearization" for a square system (m = q) with
    ``poles`` or ``coefficients`` one list per output (a flat list of poles: the same for every
    output) and one reference per output (default yd_1, ..., yd_q; derivatives named
    ``<ref>_dot``, ``<ref>_ddot``, ... where listed, else 0).  ``expr``, ``check`` and ``poles``
    are the system's own readers of an expression, a symbol check and a pole list."""
    m, q = len(system.inputs), len(system.disturbances)
    kind = system.controller_kind
    if kind is None:
        kind = "expression" if system.alpha is not None else None
    if kind not in (None, "expression", "feedback_linearization"):
        raise ModelError(f"unknown kind {kind!r} (known: 'expression', "
                         "'feedback_linearization')", field="controller.kind")
    out = {"controller_kind": kind, "alpha": None, "poles": None, "coefficients": None,
           "references": refs}
    allowed = set(system.states) | set(system.parameters)
    if kind == "expression":
        raw = system.alpha
        if raw is None:
            raise ModelError("kind 'expression' needs alpha", field="controller")
        if isinstance(raw, sp.MatrixBase):
            raw = list(raw)
        if not isinstance(raw, (list, tuple)):
            raw = [raw]
        if len(raw) != m:
            raise ModelError(f"must be a list of {m} expressions, one per input "
                             f"({', '.join(u.name for u in system.inputs)})",
                             field="controller.alpha")
        alpha = tuple(expr(a, f"controller.alpha[{k}]") for k, a in enumerate(raw))
        for k, a in enumerate(alpha):
            check(a, allowed | set(refs), f"controller.alpha[{k}]")
        out["alpha"] = alpha
    elif kind == "feedback_linearization":
        if system.alpha is not None:
            raise ModelError("kind 'feedback_linearization' designs alpha: do not give it",
                             field="controller.alpha")
        if m != q:
            raise ModelError(f"feedback linearisation needs as many inputs as outputs (the "
                             f"model has {m} inputs and {q} outputs)", field="controller.kind")
        if (system.poles is None) == (system.coefficients is None):
            raise ModelError("give poles or coefficients (one of them)", field="controller")
        if not refs:
            refs = tuple(sp.Symbol(f"yd_{j + 1}", real=True) for j in range(q))
            taken = [r.name for r in refs if r.name in seen]
            if taken:
                raise ModelError(f"the default reference name {taken[0]!r} is taken: list the "
                                 "references", field="controller.references")
        base = base_references(refs)
        if len(base) != q:
            raise ModelError(f"needs one reference per output ({q}), plus their derivatives "
                             f"named <ref>_dot, <ref>_ddot, ...; found {len(base)}: "
                             + ", ".join(r.name for r in base), field="controller.references")
        out["references"] = refs
        if system.poles is not None:
            out["poles"] = _per_output(system.poles, q, "controller.poles",
                                       lambda row, where: poles(row))
        else:
            def read(row, where):
                if isinstance(row, (str, bytes)) or not isinstance(row, (list, tuple)) or not row:
                    raise ModelError("must be a non-empty list of coefficients c0, c1, ...",
                                     field=where)
                got = tuple(expr(c, f"{where}[{k}]") for k, c in enumerate(row))
                for k, c in enumerate(got):
                    check(c, set(system.parameters), f"{where}[{k}]")
                return got
            out["coefficients"] = _per_output(system.coefficients, q, "controller.coefficients",
                                              read, flat=False)
    elif refs:
        raise ModelError("references are given but no controller", field="controller")
    return out


def _per_output(raw, q: int, where: str, read, flat: bool = True) -> tuple:
    """One entry per output: a list of q lists, or (``flat``) one list for every output."""
    if isinstance(raw, (str, bytes)) or not isinstance(raw, (list, tuple)) or not raw:
        raise ModelError(f"must be a list of {q} lists, one per output", field=where)
    if all(isinstance(r, (list, tuple)) for r in raw):
        if len(raw) != q:
            raise ModelError(f"has {len(raw)} lists; the model has {q} outputs, one list each",
                             field=where)
        return tuple(read(r, f"{where}[{j}]") for j, r in enumerate(raw))
    if not flat:
        raise ModelError(f"must be a list of {q} lists, one per output", field=where)
    one = read(raw, where)
    return tuple(one for _ in range(q))
