"""How a :class:`~dobc_sym.design.derivation.Derivation` is printed: the JSON of
``dobc-sym derive --json`` and the text of ``dobc-sym derive``.  Data lives in the derivation;
presentation lives here."""
from __future__ import annotations

import math
from typing import Any

import sympy as sp

from ..budget import limited
from ..symbolic.graph import Graph
from ..symbolic.internal import design_spellings, printed_subs, renamed, shown
from ..symbolic.share import ORDER, common_subexpressions

#: JSON and text print an expression in full up to this many operations (as a tree); beyond it
#: the printed quantities share common subexpressions ``_s1, _s2, ...``
PRINT_LIMIT = 20_000


#: the keys of ``derive --json`` of each shape, in their order (a contract: extend, never
#: rename), before the closing keys (:func:`_closing`) that every shape shares
SCALAR_KEYS = ("name", "states", "input", "disturbance", "parameters", "references",
               "relative_degree", "output_derivative", "n", "n0", "n_sign", "n0_method",
               "n_max", "n0_certified", "max_euler_step", "p", "l", "p0", "p0_source",
               "observer", "matched", "input_relative_degree", "input_gain",
               "input_gain_certified", "beta_kind", "controller_kind", "coefficients",
               "zero_dynamics")
VECTOR_KEYS = ("name", "states", "inputs", "disturbances", "parameters", "relative_degree",
               "output_derivative", "n", "lambda0", "lambda0_method", "p", "l", "p0",
               "p0_symbols", "observer", "rate_max", "max_euler_step", "matched",
               "matching_reason", "references", "controller_kind", "input_relative_degree",
               "input_gain", "input_gain_method", "coefficients", "zero_dynamics", "beta_kind",
               "beta_reason", "lambda0_sampled", "rate_max_sampled")
#: the printed symbolic quantities, in the order their common subexpressions are numbered
EXPRESSIONS = ("output_derivative", "n", "p", "l", "observer", "g0", "beta", "alpha",
               "control", "input_gain", "coefficients")


def _tree(value) -> Any:
    """A quantity as the JSON holds it: a matrix as a list of rows, a tuple as a list."""
    if isinstance(value, sp.MatrixBase):
        return [list(value.row(i)) for i in range(value.rows)]
    if isinstance(value, (tuple, list)):
        return [_tree(v) for v in value]
    if isinstance(value, dict):
        return {k: _tree(v) for k, v in value.items()}
    return value


def expressions(d) -> dict[str, Any]:
    """The printed symbolic quantities, by JSON key (None where absent): a scalar design's as
    expressions (l a list, one entry per state), a vector design's as lists and rows."""
    tree = {key: _tree(getattr(d, key)) for key in EXPRESSIONS}
    if d.gain.scalar:
        tree["l"] = list(d.l)
    if d.exosystem is not None:          # #22: l as rows, ξ̂ and A − K D C
        from . import exo_printing       # imported by an exosystem design only
        tree.update(exo_printing.expressions(d))
    return tree


#: each key's value from the design ``d`` and its printed expressions ``e`` (what is not here
#: is an attribute of the design or, for an expression, its printed form)
_VALUES = {
    "name": lambda d, e: d.system.name,
    "states": lambda d, e: [s.name for s in d.system.states],
    "input": lambda d, e: d.system.input.name,
    "disturbance": lambda d, e: d.system.disturbance.name,
    "inputs": lambda d, e: [s.name for s in d.system.inputs],
    "disturbances": lambda d, e: [s.name for s in d.system.disturbances],
    "parameters": lambda d, e: {s.name: _num(v) for s, v in d.system.parameters.items()},
    "references": lambda d, e: [r.name for r in d.system.references],
    "controller_kind": lambda d, e: d.system.controller_kind,
    "p0": lambda d, e: _num(d.p0) if d.gain.scalar or d.p0 is None else [
        [_num(v) if v.is_number else sp.sstr(v) for v in row] for row in _tree(d.p0)],
    "p0_symbols": lambda d, e: None if d.p0 is None else [[str(v) for v in row] for row in _tree(
        shown(d.p0_symbol, renamed(design_spellings(d))))],
    "input_relative_degree": lambda d, e: _tree(d.input_relative_degree),
    "input_gain_method": lambda d, e: d.controller.decoupling_method,
    **{key: (lambda key: lambda d, e: _num(getattr(d, key)))(key)
       for key in ("n0", "n_max", "max_euler_step", "lambda0", "rate_max", "lambda0_sampled",
                   "rate_max_sampled")},
}


def to_dict(d) -> dict[str, Any]:
    """What ``dobc-sym derive --json`` prints for any design (its keys are a contract: extend,
    never rename): the shape's keys (:data:`SCALAR_KEYS` or :data:`VECTOR_KEYS`), then the
    closing keys every shape shares; a model with parameter ranges adds ``lumped_disturbance``
    (:mod:`.lumped`, #23)."""
    with limited("printing the derivation"):
        exprs, subexpressions = _printable(expressions(d), d)
    keys = SCALAR_KEYS if d.gain.scalar else VECTOR_KEYS
    out = {key: exprs[key] if key in exprs else
           _VALUES[key](d, exprs) if key in _VALUES else getattr(d, key) for key in keys}
    if d.exosystem is not None:          # #22: the exosystem observer's own keys
        from . import exo_printing
        out.update(exo_printing.json_keys(d, exprs))
    out = _closing(out, d, exprs, subexpressions)
    if (lumped := _lumped(d)) is not None:
        out["lumped_disturbance"] = lumped.to_dict()
    return out


def to_text(d) -> str:
    """A readable derivation, one quantity a line (what ``dobc-sym derive`` prints): the
    header, the observer's rows, the rows after the observer (the shape's tail), the warnings
    and the lumped disturbance (if any)."""
    lumped = _lumped(d)
    data = to_dict(d)
    rows = _observer_rows(d, data) + _tail(d, data)
    body = _layout(_header(d, data), rows, d.warnings, data)
    return body + ("" if lumped is None else lumped.to_text())


def _lumped(d):
    """:func:`.lumped.lumped_disturbance` of ``d``: None without parameter ranges, and then
    :mod:`.lumped` is not imported (most designs never need it)."""
    if not d.system.parameter_ranges:
        return None
    from .lumped import lumped_disturbance
    return lumped_disturbance(d)


def _header(d, data: dict) -> list:
    """The model's line (its signals as the shape names them), then the shared
    subexpressions."""
    signals = ((f"input: {data['input']}  disturbance: {data['disturbance']}") if d.gain.scalar
               else (f"inputs: {', '.join(data['inputs'])}  disturbances: "
                     f"{', '.join(data['disturbances'])}"))
    lines = [f"model: {data['name']}  states: {', '.join(data['states'])}  {signals}"]
    return lines + [f"  {s[0]} = {s[1]}" for s in data.get("subexpressions", [])]


def _observer_rows(d, data: dict) -> list:
    """The output chains, n(x) with n0 or the rows of D(x), then the observer: a scalar
    design's p0 and (3), a vector design's P0, λ0 and rows, or the exosystem observer's rows
    (#22, :func:`.exo_printing.text_rows`; its chains always numbered)."""
    if d.gain.scalar and d.exosystem is None:
        rows = [("relative degree rho (w to h)", data["relative_degree"]),
                ("L_f^(rho-1) h", data["output_derivative"])]
    else:
        rhos, phis = (([data["relative_degree"]], [data["output_derivative"]]) if d.gain.scalar
                      else (data["relative_degree"], data["output_derivative"]))
        rows = []
        for j, (rho, phi) in enumerate(zip(rhos, phis)):
            rows += [(f"rho_{j + 1} (w to h_{j + 1})", rho), (f"L_f^(rho-1) h_{j + 1}", phi)]
    if d.gain.scalar:
        rows += [("n = L_g2 L_f^(rho-1) h", data["n"]),
                 ("n0 = min |n|", f"{data['n0']}  ({data['n0_method']})")]
    else:
        rows += [(f"D row {j + 1}", ", ".join(r)) for j, r in enumerate(data["n"])]
    if d.exosystem is not None:
        from . import exo_printing
        return rows + exo_printing.text_rows(d, data)
    return rows + _gain_rows(d, data) + _observed(d, data)


#: the text's label of each quantity, (a scalar design's, a vector design's): ``{j}`` numbers
#: an entry or a row from 1, ``{i}`` from 0, ``{state}`` is the state of a scalar l's entry
_LABELS = {
    "p": ("p = p0 L_f^(rho-1) h  (6)", "p_{j} = (P0 phi)_{j}"),
    "l": ("l[{i}] = dp/d{state}  (5)", "l row {j} = dp_{j}/dx"),
    "z_dot": ("z_dot  (3)", "z_dot_{j}"),
    "w_hat": ("w_hat  (3)", "w_hat_{j}"),
    "g0": ("g0", "G0 row {j}"),
    "matched_beta": ("beta = -g0  (Theorem 3)", "beta = -G0 row {j}"),
    "beta": ("beta ({kind})", "beta ({kind}) row {j}"),
    "input_relative_degree": ("relative degree r (u to h)", "relative degrees r_j (u to h_j)"),
    "input_gain": ("L_g1 L_f^(r-1) h", "A row {j} = L_g1 L_f^(r_j-1) h_{j}"),
    "alpha": ("alpha (baseline)", "alpha_{j} (baseline)"),
    "control": ("u = alpha + beta w_hat  (8)", "u_{j} = (alpha + beta w_hat)_{j}  (8)"),
    "estimation_error_bound": ("|w - w_hat| bound wd/(p0 n0)  (7)",
                               "|w - w_hat| bound wd/lambda0"),
}


def _label(d, key: str) -> str:
    """The label of ``key`` in the text of ``d``'s shape (:data:`_LABELS`)."""
    return _LABELS[key][0 if d.gain.scalar else 1]


def _each(d, key: str, value, kind: str = "", states: list = ()) -> list:
    """The rows of one quantity under its label (:data:`_LABELS`, with β's ``kind`` and the
    state of each of a scalar l's entries filled in): one row of a scalar's expression, one per
    entry of a list, one per row of a matrix (its entries joined by commas)."""
    label = _label(d, key)
    if not isinstance(value, list):
        return [(label.format(kind=kind), value)]
    return [(label.format(i=i, j=i + 1, kind=kind, state=states[i] if i < len(states) else ""),
             ", ".join(map(str, e)) if isinstance(e, list) else e)
            for i, e in enumerate(value)]


def _gain_rows(d, data: dict) -> list:
    """The gain's rows: a scalar design's p0 (how it was chosen), a vector design's P0 by rows
    and its certified rate λ0."""
    if d.gain.scalar:
        return [("p0", f"{data['p0']}  ({data['p0_source']})")]
    return [(f"P0 row {j + 1}", ", ".join(map(str, r))) for j, r in enumerate(data["p0"])] + [
        ("lambda0 = min lambda_min(sym(P0 D))", f"{data['lambda0']}  ({data['lambda0_method']})")]


def _observed(d, data: dict) -> list:
    """The observer's rows after the gain: p (6), l (5), z_dot and w_hat (3)."""
    return (_each(d, "p", data["p"]) + _each(d, "l", data["l"], states=data["states"])
            + _each(d, "z_dot", data["observer"]["z_dot"])
            + _each(d, "w_hat", data["observer"]["w_hat"]))


def _tail(d, data: dict) -> list:
    """The rows after the observer: matching, the controller's parts in the shape's order
    (:data:`_TAIL`), the baseline α and the law, the actuator limits, the bound."""
    rows = [("matched  (11)", f"{data['matched']}  ({d.matching_reason})")]
    for part in _TAIL[d.gain.scalar]:
        rows += part(d, data)
    if data["alpha"] is not None:
        rows += _each(d, "alpha", data["alpha"]) + _each(d, "control", data["control"])
    rows += _limit_rows(data, data["inputs"] if "inputs" in data else [data["input"]])
    if data["estimation_error_bound"] is not None:
        rows += [(_bound_label(d, _label(d, "estimation_error_bound")),
                  data["estimation_error_bound"])]
    return rows


def _beta_rows(d, data: dict) -> list:
    """g0 and β = −g0 of a matched design, the mismatched β (with its reason, for a scalar's
    one row) otherwise."""
    if data["matched"]:
        return _each(d, "g0", data["g0"]) + _each(d, "matched_beta", data["beta"])
    if data["beta"] is None:
        return []
    beta = data["beta"] if isinstance(data["beta"], list) else f"{data['beta']}  ({d.beta_reason})"
    return _each(d, "beta", beta, kind=data["beta_kind"])


def _input_rows(d, data: dict) -> list:
    """The relative degree from u, L_g1 L_f^(r−1) h (or A(x) by rows and its certificate)."""
    if data["input_relative_degree"] is None:
        return []
    rows = [(_label(d, "input_relative_degree"), data["input_relative_degree"])]
    rows += _each(d, "input_gain", data["input_gain"])
    return rows + ([("det A(x) != 0", data["input_gain_method"])]
                   if "input_gain_method" in data else [])


def _zero_rows(d, data: dict) -> list:
    """The linearised zero dynamics' eigenvalues, or why there are none."""
    zd = data["zero_dynamics"]
    if zd is None:
        return []
    return [("zero dynamics", ", ".join(f"{complex(a, b):.4g}" for a, b in zd["eigenvalues"])
             if zd["computed"] else zd["reason"])]


def _coefficient_rows(d, data: dict) -> list:
    """The closed loop's coefficients."""
    if data["coefficients"] is None:
        return []
    return [("closed loop s^r + ... coefficients c0..", ", ".join(data["coefficients"]))]


#: the controller's parts of the text after the matching row, by shape (scalar or not): the
#: scalar text has the zero dynamics and the coefficients, the vector text A's certificate
_TAIL = {True: (_input_rows, _zero_rows, _beta_rows, _coefficient_rows),
         False: (_beta_rows, _input_rows)}


def _bound_label(d, label: str) -> str:
    """The bound's row: ``label``, or the exosystem observer's bound (#22)."""
    return label if d.exosystem is None else "|w - w_hat| bound |C| sqrt(kappa(P)) wd/lambda0"


def _closing(out: dict, d, exprs: dict, subexpressions: list) -> dict:
    """The JSON's last keys, the same for every shape: the warnings, g0, β, α and u, wd, the
    error bound and the shared subexpressions (if any)."""
    out["warnings"] = list(d.warnings)
    out.update({key: exprs[key] for key in ("g0", "beta", "alpha", "control")})
    out["disturbance_rate"] = _num(d.disturbance_rate)
    out["estimation_error_bound"] = _num(d.estimation_error_bound)
    out.update(_limits(d))
    moved = {s.name: n for s, n in design_spellings(d).items() if n != s.name}
    if moved:   # only when a model name took an internal quantity's spelling
        out["internal_names"] = moved
    if subexpressions:
        out["subexpressions"] = subexpressions
    return out


def _limits(d) -> dict:
    """u_min/u_max when the model gives them (#24 item 4): one entry per input, squeezed to a
    number for a scalar model, null for an unbounded side."""
    out = {}
    for key in ("u_min", "u_max"):
        values = getattr(d.system, key)
        if values is not None:
            out[key] = d.squeezed([v if math.isfinite(v) else None for v in values], list)
    return out


def _limit_rows(data: dict, inputs: list) -> list:
    """The text's rows of the actuator limits: the interval each input is clamped to."""
    if "u_min" not in data and "u_max" not in data:
        return []

    def side(key, k, default):
        v = data.get(key)
        v = v[k] if isinstance(v, list) else v
        return default if v is None else f"{v:g}"
    return [(f"{u} applied: clamped to", f"[{side('u_min', k, '-inf')}, "
             f"{side('u_max', k, 'inf')}]  (actuator limits; the observer is fed the applied "
             "input)") for k, u in enumerate(inputs)]


def _layout(lines: list, rows: list, warnings, data: dict) -> str:
    """The text: the header ``lines``, the internal quantities printed under another name,
    then one ``name : value`` row a line, then warnings."""
    width = max(len(k) for k, _ in rows)
    lines = lines + [f"  {new} is dobc-sym's {old} (the model declares {old})"
                     for old, new in data.get("internal_names", {}).items()]
    lines += [f"{k.ljust(width)} : {v}" for k, v in rows]
    lines += [f"warning: {w}" for w in warnings]
    return "\n".join(lines) + "\n"


def _num(v) -> float | int | None:
    """A number for the JSON: null where absent or beyond a double (the derivation warns)."""
    if v is None:
        return None
    if isinstance(v, (int, float)):
        return v if math.isfinite(v) else None
    if v.is_Integer:
        return int(v)
    out = float(v)
    return out if math.isfinite(out) else None


def _flatten(tree: Any, out: list) -> None:
    if isinstance(tree, dict):
        for v in tree.values():
            _flatten(v, out)
    elif isinstance(tree, list):
        for v in tree:
            _flatten(v, out)
    elif tree is not None:
        out.append(tree)


def _rebuild(tree: Any, values: list) -> Any:
    if isinstance(tree, dict):
        return {k: _rebuild(v, values) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_rebuild(v, values) for v in tree]
    if tree is None:
        return None
    return values.pop(0)


def shared(flat: list, limit: int = PRINT_LIMIT) -> tuple[list, list]:
    """``flat`` unchanged and no subexpressions when every expression has at most ``limit``
    operations (as a tree); else the expressions over common subexpressions ``_s1, _s2, ...``
    and those subexpressions, in order, as (symbol, expression) pairs: each node of the
    expressions' shared graph referred to from two places, found in one pass over the graph
    (:func:`~..symbolic.share.common_subexpressions`; ``sympy.cse`` walks the trees)."""
    graph = Graph()
    if max((graph.tree_ops(e) for e in flat), default=0) <= limit:
        return list(flat), []
    return common_subexpressions(flat, sp.numbered_symbols("_s", start=1))


def _printable(tree: dict, d) -> tuple[dict, list]:
    """Strings for every expression; common subexpressions when any of them is large.  The
    design's internal symbols are printed under their spellings (``w_hat_1_`` in a model that
    names a state ``w_hat_1``: :func:`~..symbolic.internal.spellings`)."""
    flat: list = []
    _flatten(tree, flat)
    subs = printed_subs(d)
    flat = [shown(e, subs) for e in flat]
    reduced, replacements = shared(flat)
    order = ORDER if replacements else None
    subs = [[str(s), sp.sstr(e, order=order)] for s, e in replacements]
    return _rebuild(tree, [sp.sstr(e, order=order) for e in reduced]), subs
