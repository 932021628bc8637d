"""Model files: a TOML document (untrusted data) to a validated :class:`ControlAffineSystem`.

The file is read as data only: every expression goes through the whitelist parser of
:mod:`dobc_sym.model.parse`; what the system checks itself (lengths, signs, the controller kind,
...) is left to :class:`ControlAffineSystem`, so each rule is written once.
"""
from __future__ import annotations

import hashlib
import os
import re
import tomllib
from collections.abc import Mapping
from typing import Any

import sympy as sp

from ..errors import ModelError
from .parse import check_name, number, parse_expression
from .disturbance_model import parsed_tables
from .keys import EXO_OBSERVER_KEYS, OBSERVER_KEYS, TOP_KEYS, check_keys, reading_file
from . import uncertain
from .system import ControlAffineSystem, check_definition_name

MAX_FILE_BYTES = 1_000_000
#: what the plant's fields (f, g1, g2, h, [definitions]) may use, for the messages
PLANT_SCOPE = "the states, the parameters and the definitions"
CONTROLLER_SCOPE = PLANT_SCOPE + ", and the references"
PARAMETER_SCOPE = "the parameters and the definitions over them"
_UNKNOWN = re.compile(r"unknown name '([A-Za-z][A-Za-z0-9_]*)'")


def _not_here(exc: ModelError, names: Mapping) -> ModelError | None:
    """For an "unknown name" error about a name the model declares (an input in h, a
    reference in f): the error saying what it is and what the field may use; else None."""
    m = _UNKNOWN.search(exc.message)
    role = m and getattr(names, "roles", {}).get(m[1])
    if not role:
        return None
    return ModelError(f"{m[1]!r} is the model's {role}, which this field may not use (it may "
                      f"use {names.scope})")


class _Names(Mapping):
    """The names an expression may use: declared symbols, and the [definitions] (each name
    stands for its expression); records which definitions were used.  ``roles`` (name -> what
    the model declared it as, for every declared name) and ``scope`` (what this field may use)
    let a declared name that the field may not use be named as such, not as unknown."""

    def __init__(self, symbols: Mapping, definitions: Mapping, used: set,
                 roles: Mapping | None = None, scope: str = PLANT_SCOPE):
        self.symbols, self.definitions, self.used = dict(symbols), definitions, used
        self.roles, self.scope = roles or {}, scope

    def plus(self, symbols: Mapping, scope: str) -> "_Names":
        return _Names({**self.symbols, **symbols}, self.definitions, self.used, self.roles,
                      scope)

    def only(self, symbols: Mapping, scope: str) -> "_Names":
        """The same definitions and roles over other ``symbols`` (the parameters of P0)."""
        return _Names(symbols, self.definitions, self.used, self.roles, scope)

    def __getitem__(self, key: str):
        if key in self.definitions:
            self.used.add(key)
            return self.definitions[key]
        return self.symbols[key]

    def __contains__(self, key) -> bool:
        return key in self.definitions or key in self.symbols

    def __iter__(self):
        return iter({**self.symbols, **self.definitions})

    def __len__(self) -> int:
        return len(set(self.symbols) | set(self.definitions))


def _roles(states, signals: Mapping, params, refs) -> dict[str, str]:
    """What the model declared each name as (for :func:`_not_here`)."""
    roles = {s.name: "state" for s in states}
    roles.update({s.name: one for one, group in signals.items() for s in group})
    roles.update({p.name: "parameter" for p in params})
    roles.update({r.name: "reference" for r in refs})
    return roles


def _definitions(table: Mapping, symbols: Mapping, seen: Mapping,
                 roles: Mapping) -> tuple[dict, set]:
    """[definitions]: named subexpressions, in order, over the states, the parameters and the
    definitions before them; each name stands for its expression in every later field."""
    definitions: dict = {}
    used: set = set()
    names = list(table)
    for i, (name, text) in enumerate(table.items()):
        where = f"definitions.{_key(name)}"
        try:
            check_definition_name(name, seen)
        except ModelError as exc:
            raise exc.located(field=where) from None
        try:
            # the definitions not yet read are declared names too (a keyword among them,
            # a definition ``def``, is then read as that name and said to come later)
            ahead = {n: "definition" for n in names[i:]}
            scope = _Names(symbols, definitions, used, {**ahead, **roles})
            definitions[name] = parse_expression(text, scope)
        except ModelError as exc:
            later = [n for n in names[i:] if f"unknown name {n!r}" in exc.message]
            if later:
                raise ModelError(f"uses the definition {later[0]!r} before it is defined "
                                 "(definitions are read in order, so none can refer to itself or "
                                 "to a later one)", field=where) from None
            raise (_not_here(exc, scope) or exc).located(field=where) from None
    return definitions, used


def _key(key: Any) -> str:
    """A table key as an error names it: long ones shortened (the message stays one line)."""
    text = str(key)
    return text if len(text) <= 70 else text[:64] + f"... ({len(text)} characters)"


def _table(doc: Mapping, key: str, *, required: bool = False) -> Mapping:
    value = doc.get(key)
    if value is None:
        if required:
            raise ModelError("missing table", field=f"[{key}]")
        return {}
    if not isinstance(value, Mapping):
        raise ModelError("must be a table", field=key)
    return value


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ModelError(f"must be a string, not {type(value).__name__}", field=where)
    return value


def _expr_list(raw: Any, n: int, where: str, names: Mapping) -> list:
    """n expressions, or n rows of expressions (a matrix: g1, g2 and P0 of a vector model; the
    system checks the rows' lengths)."""
    if not isinstance(raw, list):
        raise ModelError(f"must be a list of {n} expressions", field=where)
    if len(raw) != n:
        raise ModelError(f"has {len(raw)} entries, expected {n} (one per state)", field=where)
    return _parsed(raw, where, names)


def _parsed(raw: Any, where: str, names: Mapping, depth: int = 2):
    """An expression, or a list of them (``depth`` 2: a list of rows too), each parsed and
    located by its index (``where[i]``, ``where[i][j]``): one reader for the scalar's single
    expression and the vector model's lists (h, alpha, coefficients, P0, g1, g2)."""
    if depth and isinstance(raw, list):
        return [_parsed(item, f"{where}[{i}]", names, depth - 1) for i, item in enumerate(raw)]
    return _parse(raw, where, names)


def _signals(doc: Mapping, one: str, many: str, declare) -> list:
    """The inputs (or disturbances): `inputs = [...]`, a list-valued `input`, or one name
    (default u, w); a single one is the scalar model."""
    if many in doc and one in doc:
        raise ModelError(f"give {one} or {many}, not both", field=many)
    where = many if many in doc else one
    raw = doc.get(many, doc.get(one, "u" if one == "input" else "w"))
    if not isinstance(raw, list):
        return [declare(raw, one, where)]
    if not raw:
        raise ModelError("must be a non-empty list of names", field=where)
    return [declare(nm, one, f"{where}[{i}]") for i, nm in enumerate(raw)]


def _parse(text: Any, where: str, names: Mapping) -> sp.Expr:
    try:
        return parse_expression(text, names)
    except ModelError as exc:
        raise (_not_here(exc, names) or exc).located(field=where) from None


def _parameter(raw: Any):
    """A [parameters] entry: a number, or an uncertain parameter's table {value, range}
    (:mod:`.uncertain` checks it whole, the system again)."""
    if not isinstance(raw, Mapping):
        return number(raw, what="value")
    value, rng = uncertain.split(raw, "")
    return {"value": value, "range": rng} if rng is not None else value


def model_from_dict(doc: Mapping, *, source: str, default_name: str) -> ControlAffineSystem:
    """Build a system from a parsed TOML document (untrusted data)."""
    try:
        return _from_dict(doc, default_name)
    except ModelError as exc:
        raise exc.located(source=source) from None


def _from_dict(doc: Mapping, default_name: str) -> ControlAffineSystem:
    # One pass over the tables in the file's order: the names each table declares are what
    # the expressions of the tables after it may use (each table's reader below).
    check_keys(doc, TOP_KEYS, shown=_key)
    name = _string(doc.get("name", default_name), "name")
    raw_states = doc.get("states")
    if not isinstance(raw_states, list) or not raw_states:
        raise ModelError("must be a non-empty list of names", field="states")

    def declare(nm: Any, what: str, where: str) -> sp.Symbol:
        try:
            return sp.Symbol(check_name(nm, what=what), real=True)
        except ModelError as exc:
            raise exc.located(field=where) from None

    states = [declare(s, "state", f"states[{i}]") for i, s in enumerate(raw_states)]
    signals = {one: _signals(doc, one, many, declare) for one, many in
               (("input", "inputs"), ("disturbance", "disturbances"))}
    params = _parameters(doc, declare)
    controller = _table(doc, "controller")
    known_ctrl = ("references", "alpha", "kind", "poles", "coefficients", "equilibrium",
                  "u_min", "u_max")
    check_keys(controller, known_ctrl, "controller", _key)
    kind = controller.get("kind", "expression" if controller else None)  # checked by the system
    refs_raw = controller.get("references", [])
    if not isinstance(refs_raw, list):
        raise ModelError("must be a list of names", field="controller.references")
    refs = [declare(r, "reference", f"controller.references[{i}]") for i, r in enumerate(refs_raw)]

    all_syms = [*states, *(s for group in signals.values() for s in group), *params, *refs]
    seen: dict[str, sp.Symbol] = {}
    for s in all_syms:
        if s.name in seen:
            raise ModelError(f"the name {s.name!r} is declared twice")
        seen[s.name] = s
    roles = _roles(states, signals, params, refs)
    definitions, used = _definitions(_table(doc, "definitions"), {s.name: s for s in
                                                                  (*states, *params)}, seen, roles)
    plant_names = _Names({s.name: s for s in (*states, *params)}, definitions, used, roles)

    vecs, h = _dynamics(doc, len(states), plant_names)
    param_names = plant_names.only({p.name: p for p in params}, PARAMETER_SCOPE)
    opts = _observer_options(doc, param_names)
    domain = _domain(doc, states, plant_names)
    alpha, fl = _controller_options(controller, refs, param_names, plant_names)
    simulation = doc.get("simulation")
    if simulation is not None and not isinstance(simulation, Mapping):
        raise ModelError("must be a table", field="simulation")

    with reading_file():
        return ControlAffineSystem(
            states=states, f=vecs["f"], g1=vecs["g1"], g2=vecs["g2"], h=h,
            inputs=signals["input"], disturbances=signals["disturbance"],  # 1: the scalar
            parameters=params, domain=domain, references=refs, alpha=alpha,
            controller_kind=kind, name=name, simulation=simulation, definitions=definitions,
            warnings=tuple(f"the definition {k} is not used by any expression"
                           for k in definitions if k not in used), **fl, **opts)


def _parameters(doc: Mapping, declare) -> dict:
    """[parameters]: each name declared, each value a number or {value, range}."""
    params_raw = _table(doc, "parameters")
    params = {}
    for k, v in params_raw.items():
        sym = declare(k, "parameter", f"parameters.{_key(k)}")
        try:
            params[sym] = _parameter(v)
        except ModelError as exc:
            raise exc.located(field=f"parameters.{_key(k)}") from None
    return params


def _dynamics(doc: Mapping, n: int, plant_names) -> tuple:
    """[dynamics]: f, g1, g2 (n entries each) and h (an expression, or a list: a vector model)."""
    dyn = _table(doc, "dynamics", required=True)
    check_keys(dyn, ("f", "g1", "g2", "h"), "dynamics", _key)
    vecs = {}
    for key in ("f", "g1", "g2"):
        if key not in dyn:
            raise ModelError("missing", field=f"dynamics.{key}")
        vecs[key] = _expr_list(dyn[key], n, f"dynamics.{key}", plant_names)
    if "h" not in dyn:
        raise ModelError("missing", field="dynamics.h")
    return vecs, _parsed(dyn["h"], "dynamics.h", plant_names)


def _observer_options(doc: Mapping, param_names) -> dict:
    """[observer] (P0 read as p0) and [disturbance_model]: the system's keyword arguments
    (expressions over ``param_names``: the parameters and the definitions over them)."""
    obs = _table(doc, "observer")
    if "P0" in obs:          # the matrix gain of a vector model, as the paper writes it
        if "p0" in obs:
            raise ModelError("give p0 or P0, not both", field="observer")
        obs = {("p0" if k == "P0" else k): v for k, v in obs.items()}
    check_keys(obs, (*OBSERVER_KEYS, *EXO_OBSERVER_KEYS), "observer", _key)
    opts = {arg: obs[k] for k, arg in EXO_OBSERVER_KEYS.items() if k in obs}  # checked later
    raw_model = _table(doc, "disturbance_model")
    if raw_model:
        opts["disturbance_model"] = parsed_tables(
            raw_model, lambda text, where: _parse(text, where, param_names))
    for k in OBSERVER_KEYS:
        if k in obs:
            try:
                if k == "nominal":
                    if not isinstance(obs[k], list):
                        raise ModelError("must be a list of numbers, one per state")
                    opts[k] = [number(v, what=f"entry {i}") for i, v in enumerate(obs[k])]
                    continue
                opts[k] = (_parsed(obs[k], "observer.p0", param_names)
                           if k == "p0" and isinstance(obs[k], list) else
                           number(obs[k], what="value"))
            except ModelError as exc:
                raise exc.located(field=f"observer.{k}") from None
    return opts


def _domain(doc: Mapping, states, plant_names) -> dict:
    """[domain]: each state's [lower, upper] (checked by the system)."""
    domain_raw = _table(doc, "domain")
    domain = {}
    for k, v in domain_raw.items():
        if k not in plant_names or plant_names[k] not in states:
            raise ModelError(f"{k!r} is not a state", field=f"domain.{_key(k)}")
        if not isinstance(v, list) or len(v) != 2:
            raise ModelError("must be [lower, upper]", field=f"domain.{_key(k)}")
        domain[plant_names[k]] = tuple(v)
    return domain


def _controller_options(controller: Mapping, refs, param_names, plant_names) -> tuple:
    """[controller]'s alpha (over the references) and the feedback-linearisation and limit keys."""
    alpha = None
    if "alpha" in controller:
        ctrl_names = plant_names.plus({r.name: r for r in refs}, CONTROLLER_SCOPE)
        alpha = _parsed(controller["alpha"], "controller.alpha", ctrl_names, depth=1)
    fl = {}
    if "coefficients" in controller:
        raw = controller["coefficients"]
        if not isinstance(raw, list):
            raise ModelError("must be a list", field="controller.coefficients")
        # one list, or a vector model's one list per output
        fl["coefficients"] = _parsed(raw, "controller.coefficients", param_names)
    if "poles" in controller:
        fl["poles"] = controller["poles"]
    if "equilibrium" in controller:
        fl["equilibrium"] = controller["equilibrium"]
    fl.update({k: controller[k] for k in ("u_min", "u_max") if k in controller})
    return alpha, fl


def load_model(path: str | os.PathLike) -> ControlAffineSystem:
    """Read a TOML model file (see README) into a validated :class:`ControlAffineSystem`."""
    source = os.fspath(path)
    try:
        with open(source, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ModelError(f"cannot read the file ({exc.strerror or exc})", source=source) from None
    if len(data) > MAX_FILE_BYTES:
        raise ModelError(f"larger than {MAX_FILE_BYTES} bytes", source=source)
    try:
        text = data.decode("utf-8-sig")       # a byte-order mark, as some editors write, is fine
        doc = tomllib.loads(text)
    except UnicodeDecodeError:
        raise ModelError("not UTF-8 text", source=source) from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"not valid TOML ({exc})", source=source) from None
    except ValueError as exc:               # an integer too long for Python to convert
        raise ModelError("not valid TOML (a number with more than 4300 digits)"
                         if "digits" in str(exc) else f"not valid TOML ({exc})",
                         source=source) from None
    except RecursionError:
        raise ModelError("not valid TOML (nested too deeply)", source=source) from None
    stem = os.path.splitext(os.path.basename(source))[0]
    system = model_from_dict(doc, source=source, default_name=stem)
    object.__setattr__(system, "source", source)
    object.__setattr__(system, "source_sha256", hashlib.sha256(data).hexdigest())
    return system
