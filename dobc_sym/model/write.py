"""A system back to a model file: :func:`to_toml`, the inverse of :func:`dobc_sym.load_model`.

What is written reads back as the same system, or :func:`to_toml` says why it cannot:

* every expression is printed in sympy syntax and parsed back at once with the model's own
  whitelist parser over the names the file declares; one that does not read back as the same
  expression (a sympy ``Float``, an unsupported function, an unevaluated form) is a ModelError
  naming the field;
* numbers are exact: a model file reads a decimal as the decimal it is (0.1 is 1/10), so an
  integer is written as an integer and a rational as the shortest decimal that reads back as
  exactly that rational; one that has none (1/3) is a ModelError naming the field;
* strings are TOML basic strings with every character TOML requires escaped.
"""
from __future__ import annotations

import datetime as _dt
import math
import re
from fractions import Fraction
from typing import Any, Mapping

import sympy as sp

from ..errors import ModelError
from .parse import parse_expression, shadowed_constants
from .keys import OBSERVER_KEYS

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")
_ESCAPES = {"\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r", '"': '\\"',
            "\\": "\\\\"}
_LINE = 96   # an array longer than this is written one item a line


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for ch in text:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(key: Any) -> str:
    if not isinstance(key, str):
        raise ModelError(f"a table key must be a string, not {type(key).__name__}")
    return key if _BARE_KEY.match(key) else toml_string(key)


def exact_number(value: Any, where: str) -> str:
    """A sympy integer or rational (or a Python int) as TOML text that reads back exactly."""
    if isinstance(value, bool):
        raise ModelError("must be a number, not a bool", field=where)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, sp.Integer):
        return str(int(value))
    if isinstance(value, sp.Rational):
        exact = Fraction(int(value.p), int(value.q))
        as_float = float(exact)
        if math.isfinite(as_float) and Fraction(repr(as_float)) == exact:
            return repr(as_float)
        raise ModelError(f"{value} has no decimal that a model file reads back exactly",
                         field=where)
    if isinstance(value, sp.Float):
        raise ModelError(f"{value} is a sympy Float (binary, inexact); a model file holds exact "
                         "decimals: give sp.Rational('...') or a Python number", field=where)
    raise ModelError(f"{value!r} is not a number that can be written exactly", field=where)


def _value(value: Any, where: str) -> str:
    """A TOML value (inline) of a plain-data value (a [simulation] table's contents)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, sp.Integer, sp.Rational, sp.Float)):
        return exact_number(value, where)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat()
    if isinstance(value, (list, tuple)):
        return _array([_value(v, f"{where}[{i}]") for i, v in enumerate(value)])
    if isinstance(value, Mapping):
        items = [f"{_key(k)} = {_value(v, f'{where}.{k}')}" for k, v in value.items()]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise ModelError(f"{type(value).__name__} cannot be written to a model file", field=where)


def _array(items: list[str]) -> str:
    one_line = "[" + ", ".join(items) + "]"
    if len(one_line) <= _LINE:
        return one_line
    return "[\n" + "".join(f"  {item},\n" for item in items) + "]"


def _shaped(items: list[str], vector: bool) -> str:
    """The entries of a vector model's list as an array; the scalar model (the 1×1 case) writes
    its one entry as itself (``input = "u"``, ``h = "x1"``, ``u_max = 2.0``)."""
    return _array(items) if vector else items[0]


def _index(j: int, vector: bool) -> str:
    """Where the ``j``-th entry of a list field is (``[j]``); a scalar model's one is the field."""
    return f"[{j}]" if vector else ""


def _expression(e: sp.Expr, names: Mapping[str, sp.Symbol], where: str) -> str:
    """``e`` in sympy syntax, checked to read back as ``e`` through the model parser."""
    if e.has(sp.Float):
        raise ModelError(f"{e} holds a sympy Float (binary, inexact); a model file holds exact "
                         "decimals: use sp.Rational('...')", field=where)
    text = sp.sstr(e.xreplace(shadowed_constants(names)))
    try:
        back = parse_expression(text, names)
    except ModelError as exc:
        raise ModelError(f"{e} cannot be written to a model file ({exc.message})",
                         field=where) from None
    if back != e:
        raise ModelError(f"{e} does not read back as the same expression (it reads as {back})",
                         field=where)
    return toml_string(text)


def _table(lines: list[str], name: str, table: Mapping, where: str) -> None:
    """``[name]`` with its plain values, then its sub-tables as ``[name.key]``."""
    plain = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
    subtables = {k: v for k, v in table.items() if isinstance(v, Mapping)}
    lines += ["", f"[{name}]"]
    lines += [f"{_key(k)} = {_value(v, f'{where}.{k}')}" for k, v in plain.items()]
    for k, v in subtables.items():
        _table(lines, f"{name}.{_key(k)}", v, f"{where}.{k}")


def _pole(value: sp.Expr, where: str) -> str:
    """A pole as a model file writes it: an integer, or a string "a", "a+bj", "a-bj"."""
    re_, im_ = sp.re(value), sp.im(value)
    if im_ == 0 and re_.is_Integer:
        return str(int(re_))
    real = exact_number(re_, where)
    if im_ == 0:
        return toml_string(real)
    imag = exact_number(abs(im_), where)
    return toml_string(f"{real}{'-' if im_ < 0 else '+'}{imag}j")


def _parameter(system, s, value) -> str:
    """A [parameters] value: the number, or an uncertain one's {value, range} (#23)."""
    where = f"parameters.{s.name}"
    rng = system.parameter_ranges.get(s)
    if rng is None:
        return exact_number(value, where)
    lo, hi = (exact_number(b, where) for b in rng)
    return f"{{ value = {exact_number(value, where)}, range = [{lo}, {hi}] }}"


def to_toml(system) -> str:
    """The model file of ``system`` (see the module docstring); ``load_model`` reads it back
    as the same system."""
    names = {s.name: s for s in (*system.states, *system.parameters)}
    strings = lambda symbols: _array([toml_string(s.name) for s in symbols])  # noqa: E731
    vector = system.is_vector
    lines = [f"name = {toml_string(system.name)}", f"states = {strings(system.states)}"]
    lines += [f"{one}{'s' if vector else ''} = "           # input = "u", inputs = ["u1", ...]
              + _shaped([toml_string(s.name) for s in group], vector)
              for one, group in (("input", system.inputs), ("disturbance", system.disturbances))]
    if system.parameters:
        lines += ["", "[parameters]"]
        lines += [f"{s.name} = {_parameter(system, s, v)}" for s, v in system.parameters.items()]
    f = _array([_expression(e, names, f"dynamics.f[{i}]") for i, e in enumerate(system.f)])
    lines += ["", "[dynamics]", f"f = {f}"]
    # g1, g2 as rows (a scalar model's as its column), h and P0 as lists (definitions substituted)
    lines += [f"{k} = " + _matrix(sp.Matrix(getattr(system, k)), names, f"dynamics.{k}",
                                  vector=vector) for k in ("g1", "g2")]
    lines.append("h = " + _shaped([_expression(e, names, f"dynamics.h{_index(j, vector)}")
                                   for j, e in enumerate(system.outputs)], vector))
    lines += ["", "[observer]"]
    for key in OBSERVER_KEYS:
        value = getattr(system, key)
        if value is None:
            continue
        if key == "p0" and vector:
            params = {p.name: p for p in system.parameters}
            lines.append(f"P0 = {_matrix(value, params, 'observer.p0', numbers=True)}")
        elif key == "nominal":
            lines.append(f"nominal = {_array([exact_number(v, f'observer.nominal[{i}]') for i, v in enumerate(value)])}")
        else:
            lines.append(f"{key} = {exact_number(value, f'observer.{key}')}")
    if system.disturbance_model is not None:
        lines += _disturbance_models(system)
    if system.domain:
        lines += ["", "[domain]"]
        lines += [f"{x.name} = [{_value(lo, 'domain')}, {_value(hi, 'domain')}]"
                  for x, (lo, hi) in system.domain.items()]
    if system.controller_kind is not None:
        lines += ["", "[controller]"] + _controller(system, names)
    if system.simulation is not None:
        _table(lines, "simulation", system.simulation, "simulation")
    return "\n".join(lines) + "\n"


def _disturbance_models(system) -> list[str]:
    """The exosystem observer's poles or K (the end of [observer]), then [disturbance_model]
    (a scalar model) or one [disturbance_model.NAME] per modelled disturbance (#22)."""
    vector = system.is_vector
    lines = []
    if system.observer_poles is not None:
        rows = [_array([_pole(p, f"observer.poles[{k}][{i}]") for i, p in enumerate(row)])
                for k, row in enumerate(system.observer_poles)]
        lines.append(f"poles = {_shaped(rows, vector)}")
    if system.observer_gain is not None:
        K = _matrix(system.observer_gain, {}, "observer.K", numbers=True, vector=vector)
        lines.append(f"K = {K}")
    params = {p.name: p for p in system.parameters}
    for w, model in zip(system.disturbances, system.disturbance_model):
        if model.kind == "bounded_rate":
            continue
        name = f"disturbance_model.{_key(w.name)}" if vector else "disturbance_model"
        lines += ["", f"[{name}]"]
        for key, value in model.table().items():
            if isinstance(value, sp.MatrixBase):
                lines.append(f"{key} = {_matrix(value, params, f'{name}.{key}', numbers=True)}")
            else:
                lines.append(f"{key} = {_value(value, f'{name}.{key}')}")
    return lines


def _matrix(m: sp.MatrixBase, names: Mapping[str, sp.Symbol], where: str,
            numbers: bool = False, vector: bool = True) -> str:
    """A matrix as rows of expressions (``numbers``: a number as a TOML number); a scalar
    model's column (not ``vector``: g1, g2, K) as the list of its entries."""
    def entry(e, at):
        return exact_number(e, at) if numbers and e.is_number else _expression(e, names, at)
    return _array([_shaped([entry(m[i, j], f"{where}[{i}]{_index(j, vector)}")
                            for j in range(m.cols)], vector) for i in range(m.rows)])


def _controller(system, names: Mapping[str, sp.Symbol]) -> list[str]:
    lines = []
    if system.references:
        lines.append(f"references = {_array([toml_string(r.name) for r in system.references])}")
    vector = system.is_vector       # alpha one per input; poles and coefficients per output
    if system.controller_kind == "expression":
        with_refs = {**names, **{r.name: r for r in system.references}}
        alpha = system.alpha if vector else (system.alpha,)
        lines.append("alpha = " + _shaped([_expression(
            a, with_refs, f"controller.alpha{_index(k, vector)}") for k, a in enumerate(alpha)],
            vector))
        return lines + _equilibrium(system) + _limits(system)
    lines.append(f"kind = {toml_string(system.controller_kind)}")
    params = {p.name: p for p in system.parameters}
    for key, entry in (("poles", _pole),
                       ("coefficients", lambda c, at: _expression(c, params, at))):
        if getattr(system, key) is not None:
            rows = getattr(system, key) if vector else (getattr(system, key),)
            lists = [_array([entry(v, f"controller.{key}{_index(j, vector)}[{i}]")
                             for i, v in enumerate(row)]) for j, row in enumerate(rows)]
            lines.append(f"{key} = {_shaped(lists, vector)}")
    return lines + _equilibrium(system) + _limits(system)


def _limits(system) -> list[str]:
    """u_min/u_max as given (#24 item 4): a number for a scalar model, a list per input."""
    def text(v: float) -> str:
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    lines = []
    for key in ("u_min", "u_max"):
        values = getattr(system, key)
        if values is not None:
            lines.append(f"{key} = {_shaped([text(v) for v in values], system.is_vector)}")
    return lines


def _equilibrium(system) -> list[str]:
    if system.equilibrium is None:
        return []
    values = [exact_number(v, f"controller.equilibrium[{i}]")
              for i, v in enumerate(system.equilibrium)]
    return [f"equilibrium = {_array(values)}"]
