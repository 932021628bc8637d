"""The ``[controller]`` of every model, validated by one set of rules for every shape.

``alpha`` is given (kind "expression": one expression per input) or designed (kind
"feedback_linearization", a square system m = q: ``poles`` or ``coefficients``, one list per
output, and one reference per output with its derivatives named ``<ref>_dot``, ``<ref>_ddot``,
...).  The scalar model (m = q = 1) is the 1×1 case, kept in its own shape for its readers:
alpha one expression, poles and coefficients one list, the default reference ``yd`` (``yd_1``,
..., ``yd_q`` otherwise).  Read by :class:`~dobc_sym.model.system.ControlAffineSystem`.

The actuator limits ``u_min``/``u_max`` (#24 item 4) bound the input the plant receives: a
number (a scalar model), a list of one number per input (a vector model; a number applies to
every input), either may be absent, and an entry may be -inf/inf (no bound on that side).
Validated to a tuple of m floats each (None when absent), every u_min below its u_max;
:func:`saturated` is the applied input min(max(u, u_min), u_max) that every backend uses.
"""
from __future__ import annotations

import math

import sympy as sp

from ..errors import ModelError
from .fields import check_symbols, expr, finite_number, sequence

_KINDS = (None, "expression", "feedback_linearization")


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


def controller_fields(system, seen: set[str]) -> dict:
    """The [controller] of ``system`` (its states, parameters, signals and references already
    validated), normalised: the fields controller_kind, alpha, poles, coefficients, references.
    ``seen`` holds every declared name (a default reference must not take one)."""
    kind = system.controller_kind
    if kind is None:
        kind = "expression" if system.alpha is not None else None
    if kind not in _KINDS:
        raise ModelError(f"unknown kind {kind!r} (known: 'expression', "
                         "'feedback_linearization')", field="controller.kind")
    refs = system.references
    out = {"controller_kind": kind, "alpha": None, "poles": None, "coefficients": None,
           "references": refs, **_limits(system, kind)}
    if kind == "expression":
        out["alpha"] = _alpha(system, refs)
    elif kind == "feedback_linearization":
        out.update(_linearization(system, seen))
    elif refs:
        raise ModelError("references are given but no controller", field="controller")
    return out


def _allowed(system) -> set:
    return set(system.states) | set(system.parameters)


def _check(system, e, allowed: set, where: str) -> None:
    check_symbols(e, allowed, where, {*system.inputs, *system.disturbances})


def _alpha(system, refs):
    """alpha of kind "expression": one expression per input over the states, parameters and
    references (the scalar model: its one expression, never a list)."""
    raw, m, vector = system.alpha, len(system.inputs), system.is_vector
    if raw is None:
        raise ModelError("kind 'expression' needs alpha", field="controller")
    entries = list(raw) if vector and isinstance(raw, (sp.MatrixBase, list, tuple)) else [raw]
    if len(entries) != m:
        raise ModelError(f"must be a list of {m} expressions, one per input "
                         f"({', '.join(u.name for u in system.inputs)})",
                         field="controller.alpha")
    where = [f"controller.alpha[{k}]" if vector else "controller.alpha" for k in range(m)]
    alpha = tuple(expr(a, w) for a, w in zip(entries, where))
    for a, w in zip(alpha, where):
        _check(system, a, _allowed(system) | set(refs), w)
    return alpha if vector else alpha[0]


def _linearization(system, seen: set[str]) -> dict:
    """poles or coefficients (one list per output) and the references of kind
    "feedback_linearization", which designs alpha for a square system."""
    m, q = len(system.inputs), len(system.disturbances)
    if system.alpha is not None:
        raise ModelError("kind 'feedback_linearization' designs alpha: do not give it",
                         field="controller.alpha")
    if m != q:
        raise ModelError(f"feedback linearisation needs as many inputs as outputs (the "
                         f"model has {m} inputs and {q} outputs)", field="controller.kind")
    if (system.poles is None) == (system.coefficients is None):
        raise ModelError("give poles or coefficients (one of them)", field="controller")
    refs = _references(system, seen, q)
    if system.poles is not None:
        from .poles import poles as read_poles   # (a model giving poles: imported by one)
        return {"references": refs, "poles": _rows(
            system, system.poles, "controller.poles", lambda row, where: read_poles(row))}
    return {"references": refs, "coefficients": _rows(
        system, system.coefficients, "controller.coefficients",
        lambda row, where: _coefficients(system, row, where), flat=False)}


def _references(system, seen: set[str], q: int) -> tuple:
    """The listed references, or the default ones (yd; yd_1, ..., yd_q): one per output, plus
    derivatives."""
    refs = system.references
    if not refs:
        names = ["yd"] if not system.is_vector else [f"yd_{j + 1}" for j in range(q)]
        refs = tuple(sp.Symbol(nm, real=True) for nm in names)
        taken = [r.name for r in refs if r.name in seen]
        if taken:
            raise ModelError(f"the default reference name {taken[0]!r} is taken: list the "
                             "references", field="controller.references")
    if system.is_vector:
        base = base_references(refs)
        if len(base) != q:
            raise ModelError(f"needs one reference per output ({q}), plus their derivatives "
                             f"named <ref>_dot, <ref>_ddot, ...; found {len(base)}: "
                             + ", ".join(r.name for r in base), field="controller.references")
    return refs


def _coefficients(system, row, where: str) -> tuple:
    """One output's c0, c1, ...: a non-empty list of expressions over the parameters."""
    raw = sequence(row, where, kind="numbers")
    if not raw:
        raise ModelError("must be a non-empty list of coefficients c0, c1, ...", field=where)
    got = tuple(expr(c, f"{where}[{k}]") for k, c in enumerate(raw))
    for k, c in enumerate(got):
        _check(system, c, set(system.parameters), f"{where}[{k}]")
    return got


def _rows(system, raw, where: str, read, flat: bool = True) -> tuple:
    """One entry per output: a list of q lists, or (``flat``) one list for every output; the
    scalar model's one list as it is."""
    if not system.is_vector:
        return read(raw, where)
    q = len(system.disturbances)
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


# --------------------------------------------------------------------------- actuator limits

LIMITS = ("u_min", "u_max")


def _limits(system, kind) -> dict:
    """u_min and u_max normalised (module docstring), each None when not given."""
    m = len(system.inputs)
    out = {key: _limit(getattr(system, key), key, m, system.is_vector) for key in LIMITS}
    given = [key for key in LIMITS if out[key] is not None]
    if given and kind is None:
        raise ModelError(f"{' and '.join(given)} limit the controller's input, but there is "
                         "no controller", field=f"controller.{given[0]}")
    if len(given) == 2:
        for k, (lo, hi) in enumerate(zip(out["u_min"], out["u_max"])):
            if not lo < hi:
                which = f"[{k}]" if system.is_vector else ""
                raise ModelError(f"u_min{which} = {lo:g} is not below u_max{which} = {hi:g}",
                                 field=f"controller.u_min{which}")
    return out


def _limit(raw, key: str, m: int, vector: bool) -> tuple | None:
    """One limit: a number (every input) or, for a vector model, a list of m numbers."""
    if raw is None:
        return None
    where = f"controller.{key}"
    is_list = isinstance(raw, (list, tuple)) or getattr(raw, "ndim", 0) == 1
    if vector and is_list:
        entries = sequence(raw, where, kind="numbers")
        if len(entries) != m:
            raise ModelError(f"has {len(entries)} entries; the model has {m} inputs, one "
                             "limit each", field=where)
        return tuple(_bound(v, key, f"{where}[{k}]") for k, v in enumerate(entries))
    if is_list:
        raise ModelError("must be a number (the model has one input)", field=where)
    return (_bound(raw, key, where),) * m


def _bound(value, key: str, where: str) -> float:
    """A finite number, or the infinity of its side (-inf for u_min, inf for u_max: no bound)."""
    side = -math.inf if key == "u_min" else math.inf
    if isinstance(value, (int, float, sp.Number)) and not isinstance(value, bool) and (
            float(value) == side):
        return side
    return float(finite_number(value, where))


def bounds(system) -> list[tuple[float, float]]:
    """(u_min, u_max) of each input, -inf/inf for an open or absent side; [] without limits."""
    if not has_limits(system):
        return []
    m = len(system.inputs)
    lows, highs = ((getattr(system, key) or (side,) * m) for key, side in
                   (("u_min", -math.inf), ("u_max", math.inf)))
    return list(zip(lows, highs))


def saturated(system, inputs) -> tuple:
    """The applied inputs: each of ``inputs`` (sympy expressions, one per input) clamped to
    [u_min, u_max] as Min(Max(u, u_min), u_max), an open side left out; the inputs unchanged
    for a model without limits."""
    out = list(inputs)
    for k, (lo, hi) in enumerate(bounds(system)):
        if math.isfinite(lo):
            out[k] = sp.Max(out[k], sp.Float(lo))
        if math.isfinite(hi):
            out[k] = sp.Min(out[k], sp.Float(hi))
    return tuple(out)


def clipped(system, u):
    """``u`` (a number, or one per input) clamped to the limits in NumPy, as :func:`saturated`."""
    import numpy as np  # deferred: the model layer needs NumPy only here
    limits = bounds(system)
    if not limits:
        return u
    lows, highs = zip(*limits)
    out = np.clip(u, lows, highs)
    return float(out[0]) if np.ndim(u) == 0 else out


def has_limits(system) -> bool:
    return any(getattr(system, key) is not None for key in LIMITS)
