"""The plant ẋ = f(x) + g1(x)·u + g2(x)·w, y = h(x) of the paper's eq. (1), validated once.

A :class:`ControlAffineSystem` is built either from sympy objects (the Python API) or from a TOML
model file by :func:`load_model`, which reads the file as data only: every expression goes
through the whitelist parser in :mod:`dobc_sym.parse`.
"""
from __future__ import annotations

import os
import re
import tomllib
from fractions import Fraction
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import ModelError
from .parse import check_name, number, parse_expression

C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern
float for goto if inline int long register restrict return short signed sizeof static struct
switch typedef union unsigned void volatile while _Bool _Complex _Imaginary bool true false
NULL main""".split())

MAX_FILE_BYTES = 1_000_000
MAX_STATES = 200

_TOP_KEYS = ("name", "states", "input", "disturbance", "parameters", "dynamics", "observer",
             "domain", "controller", "simulation")


def _expr(value: Any, what: str) -> sp.Expr:
    """A sympy expression from a Python API argument (sympy object or plain number)."""
    if isinstance(value, sp.Basic):
        if not isinstance(value, sp.Expr):
            raise ModelError(f"{what} must be a sympy expression, not {type(value).__name__}")
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return number(value, what=what)
    if isinstance(value, str):
        raise ModelError(f"{what}: strings are not parsed here; give sympy objects, or use "
                         "load_model for a model file")
    raise ModelError(f"{what} must be a sympy expression or a number, not {type(value).__name__}")


def _symbol(value: Any, what: str) -> sp.Symbol:
    if not isinstance(value, sp.Symbol):
        raise ModelError(f"{what} must be a sympy Symbol, not {type(value).__name__}")
    check_name(value.name, what=what)
    return value


def _finite_number(value: Any, what: str, *, positive: bool = False, nonzero: bool = False):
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


@dataclass(frozen=True, eq=False)
class ControlAffineSystem:
    """ẋ = f(x) + g1(x)·u + g2(x)·w, y = h(x) (eq. 1), with parameter values and design options.

    Arguments are sympy objects (numbers are accepted where a constant is meant).  ``parameters``
    maps each parameter symbol to its numeric value, in order.  ``p0`` is the observer gain, or
    ``disturbance_rate`` (wd of eq. 2) and ``error_bound`` (the wanted |w − ŵ|) choose it.
    ``domain`` maps states to (lower, upper) bounds.  ``alpha`` is the baseline control law
    α(x, r) over the states, parameters and ``references`` (``controller_kind`` "expression");
    or ``controller_kind="feedback_linearization"`` designs α from ``poles`` (r closed-loop
    poles, complex ones in conjugate pairs) or ``coefficients`` [c0, ..., c(r-1)] of
    s^r + c(r-1) s^(r-1) + ... + c0, for tracking the first reference (default ``yd``; its
    derivatives are the references named ``yd_dot``, ``yd_ddot``, ... where listed, else 0).
    ``equilibrium`` (one value per state; default the origin) is where the zero dynamics are
    linearised.
    """

    states: Sequence[sp.Symbol]
    f: Sequence[Any]
    g1: Sequence[Any]
    g2: Sequence[Any]
    h: Any
    input: sp.Symbol = sp.Symbol("u", real=True)
    disturbance: sp.Symbol = sp.Symbol("w", real=True)
    parameters: Mapping[sp.Symbol, Any] = field(default_factory=dict)
    p0: Any = None
    disturbance_rate: Any = None
    error_bound: Any = None
    domain: Mapping[sp.Symbol, tuple] = field(default_factory=dict)
    references: Sequence[sp.Symbol] = ()
    alpha: Any = None
    controller_kind: str | None = None
    poles: Sequence[Any] | None = None
    coefficients: Sequence[Any] | None = None
    equilibrium: Sequence[Any] | None = None
    name: str = "model"
    source: str | None = None
    simulation: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        try:
            self._validate()
        except ModelError as exc:
            raise exc.located(source=self.source) from None

    # -- validation: normalises every field in place (the dataclass is frozen afterwards)
    def _validate(self) -> None:
        put = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if not isinstance(self.name, str) or not self.name.isidentifier() or not self.name.isascii():
            raise ModelError(f"{self.name!r} is not a C identifier", field="name")
        if self.name in C_KEYWORDS:
            raise ModelError(f"{self.name!r} is a C keyword", field="name")
        if len(self.name) > 48:
            raise ModelError(f"{self.name!r} is longer than 48 characters", field="name")

        states = tuple(_symbol(x, "state") for x in self.states)
        if not states:
            raise ModelError("at least one state is needed", field="states")
        if len(states) > MAX_STATES:
            raise ModelError(f"more than {MAX_STATES} states", field="states")
        params = {_symbol(k, "parameter"): _finite_number(v, f"parameter {k}")
                  for k, v in dict(self.parameters).items()}
        u = _symbol(self.input, "input")
        w = _symbol(self.disturbance, "disturbance")
        refs = tuple(_symbol(r, "reference") for r in self.references)
        names = [s.name for s in (*states, u, w, *params, *refs)]
        seen: set[str] = set()
        for nm in names:
            if nm in seen:
                raise ModelError(f"the name {nm!r} is declared twice")
            seen.add(nm)

        n = len(states)
        vectors = {}
        for key in ("f", "g1", "g2"):
            raw = getattr(self, key)
            if isinstance(raw, (str, sp.Basic)) or not isinstance(raw, Sequence):
                raise ModelError(f"must be a list of {n} expressions", field=f"dynamics.{key}")
            if len(raw) != n:
                raise ModelError(f"has {len(raw)} entries, expected {n} (one per state)",
                                 field=f"dynamics.{key}")
            vectors[key] = tuple(_expr(e, f"dynamics.{key}[{i}]") for i, e in enumerate(raw))
        h = _expr(self.h, "dynamics.h")

        allowed = set(states) | set(params)
        for key, vec in vectors.items():
            for i, e in enumerate(vec):
                _check_symbols(e, allowed, f"dynamics.{key}[{i}]", u, w)
        _check_symbols(h, allowed, "dynamics.h", u, w)
        if all(e.is_zero for e in vectors["g2"]):
            raise ModelError("g2 is zero: the disturbance does not enter the plant",
                             field="dynamics.g2")

        p0 = None if self.p0 is None else _finite_number(self.p0, "p0", nonzero=True)
        wd = None if self.disturbance_rate is None else _finite_number(
            self.disturbance_rate, "disturbance_rate", positive=True)
        eps = None if self.error_bound is None else _finite_number(
            self.error_bound, "error_bound", positive=True)
        if p0 is None and (wd is None or eps is None):
            raise ModelError("give p0, or disturbance_rate and error_bound to choose it",
                             field="observer")
        if p0 is not None and eps is not None:
            raise ModelError("give either p0 or error_bound, not both (error_bound chooses p0)",
                             field="observer")

        domain = {}
        for x, bounds in dict(self.domain).items():
            if x not in states:
                raise ModelError(f"{x} is not a state", field="domain")
            if isinstance(bounds, (str, bytes)) or not isinstance(bounds, Sequence) or len(bounds) != 2:
                raise ModelError(f"{x} must be [lower, upper]", field="domain")
            lo, hi = (float(_finite_number(b, f"domain.{x}")) for b in bounds)
            if not lo < hi:
                raise ModelError(f"{x}: lower bound {lo} is not below upper bound {hi}",
                                 field="domain")
            domain[x] = (lo, hi)

        kind = self.controller_kind
        if kind is None:
            kind = "expression" if self.alpha is not None else None
        if kind not in (None, "expression", "feedback_linearization"):
            raise ModelError(f"unknown kind {kind!r} (known: 'expression', "
                             "'feedback_linearization')", field="controller.kind")
        alpha = poles = coefficients = None
        if kind == "expression":
            if self.alpha is None:
                raise ModelError("kind 'expression' needs alpha", field="controller")
            alpha = _expr(self.alpha, "controller.alpha")
            _check_symbols(alpha, allowed | set(refs), "controller.alpha", u, w)
        elif kind == "feedback_linearization":
            if self.alpha is not None:
                raise ModelError("kind 'feedback_linearization' designs alpha: do not give it",
                                 field="controller.alpha")
            if (self.poles is None) == (self.coefficients is None):
                raise ModelError("give poles or coefficients (one of them)", field="controller")
            if not refs:
                refs = (sp.Symbol("yd", real=True),)
                if refs[0].name in seen:
                    raise ModelError("the default reference name 'yd' is taken: list the "
                                     "references", field="controller.references")
            if self.poles is not None:
                poles = _poles(self.poles)
            else:
                if isinstance(self.coefficients, (str, bytes)) or \
                        not isinstance(self.coefficients, Sequence) or not self.coefficients:
                    raise ModelError("must be a list", field="controller.coefficients")
                coefficients = tuple(_expr(c, f"controller.coefficients[{i}]")
                                     for i, c in enumerate(self.coefficients))
                for i, c in enumerate(coefficients):
                    _check_symbols(c, set(params), f"controller.coefficients[{i}]", u, w)
        elif refs:
            raise ModelError("references are given but no controller", field="controller")
        equilibrium = None
        if self.equilibrium is not None:
            if isinstance(self.equilibrium, (str, bytes)) or \
                    not isinstance(self.equilibrium, Sequence) or len(self.equilibrium) != n:
                raise ModelError(f"must be a list of {n} numbers", field="controller.equilibrium")
            equilibrium = tuple(_finite_number(v, f"controller.equilibrium[{i}]")
                                for i, v in enumerate(self.equilibrium))

        put("states", states)
        put("parameters", MappingProxyType(params))
        put("input", u)
        put("disturbance", w)
        put("references", refs)
        put("f", vectors["f"])
        put("g1", vectors["g1"])
        put("g2", vectors["g2"])
        put("h", h)
        put("p0", p0)
        put("disturbance_rate", wd)
        put("error_bound", eps)
        put("domain", MappingProxyType(domain))
        put("alpha", alpha)
        put("controller_kind", kind)
        put("poles", poles)
        put("coefficients", coefficients)
        put("equilibrium", equilibrium)

    @property
    def parameter_values(self) -> Mapping[sp.Symbol, sp.Expr]:
        """Each parameter symbol with its value (file order)."""
        return self.parameters

    @property
    def parameter_symbols(self) -> tuple[sp.Symbol, ...]:
        return tuple(self.parameters)

    def __repr__(self) -> str:
        return (f"ControlAffineSystem(name={self.name!r}, states={list(self.states)}, "
                f"parameters={list(self.parameters)})")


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


def _poles(raw: Any) -> tuple:
    where = "controller.poles"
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


def _check_symbols(e: sp.Expr, allowed: set, where: str, u: sp.Symbol, w: sp.Symbol) -> None:
    extra = e.free_symbols - allowed
    if not extra:
        return
    names = ", ".join(sorted(s.name for s in extra))
    if u in extra or w in extra:
        raise ModelError(f"must not contain the input or the disturbance ({names}): the plant "
                         "is affine in them, give their coefficients in g1 and g2", field=where)
    raise ModelError(f"unknown name(s) {names}", field=where)


# --------------------------------------------------------------------------- TOML files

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
    if not isinstance(raw, list):
        raise ModelError(f"must be a list of {n} expressions", field=where)
    if len(raw) != n:
        raise ModelError(f"has {len(raw)} entries, expected {n} (one per state)", field=where)
    return [_parse(item, f"{where}[{i}]", names) for i, item in enumerate(raw)]


def _parse(text: Any, where: str, names: Mapping) -> sp.Expr:
    try:
        return parse_expression(text, names)
    except ModelError as exc:
        raise exc.located(field=where) from None


def model_from_dict(doc: Mapping, *, source: str, default_name: str) -> ControlAffineSystem:
    """Build a system from a parsed TOML document (untrusted data)."""
    try:
        return _from_dict(doc, default_name)
    except ModelError as exc:
        raise exc.located(source=source) from None


def _from_dict(doc: Mapping, default_name: str) -> ControlAffineSystem:
    unknown = [k for k in doc if k not in _TOP_KEYS]
    if unknown:
        raise ModelError(f"unknown key {unknown[0]!r} (known: {', '.join(_TOP_KEYS)})")
    name = _string(doc.get("name", default_name), "name")
    raw_states = doc.get("states")
    if not isinstance(raw_states, list) or not raw_states:
        raise ModelError("must be a non-empty list of names", field="states")
    if len(raw_states) > MAX_STATES:
        raise ModelError(f"more than {MAX_STATES} states", field="states")

    def declare(nm: Any, what: str, where: str) -> sp.Symbol:
        try:
            return sp.Symbol(check_name(nm, what=what), real=True)
        except ModelError as exc:
            raise exc.located(field=where) from None

    states = [declare(s, "state", f"states[{i}]") for i, s in enumerate(raw_states)]
    u = declare(doc.get("input", "u"), "input", "input")
    w = declare(doc.get("disturbance", "w"), "disturbance", "disturbance")
    params_raw = _table(doc, "parameters")
    params = {}
    for k, v in params_raw.items():
        sym = declare(k, "parameter", f"parameters.{k}")
        try:
            params[sym] = number(v, what="value")
        except ModelError as exc:
            raise exc.located(field=f"parameters.{k}") from None
    controller = _table(doc, "controller")
    known_ctrl = ("references", "alpha", "kind", "poles", "coefficients", "equilibrium")
    for k in controller:
        if k not in known_ctrl:
            raise ModelError(f"unknown key {k!r} (known: {', '.join(known_ctrl)})",
                             field="controller")
    kind = controller.get("kind", "expression" if controller else None)
    if kind not in (None, "expression", "feedback_linearization"):
        raise ModelError(f"unknown kind {kind!r} (known: 'expression', 'feedback_linearization')",
                         field="controller.kind")
    refs_raw = controller.get("references", [])
    if not isinstance(refs_raw, list):
        raise ModelError("must be a list of names", field="controller.references")
    refs = [declare(r, "reference", f"controller.references[{i}]") for i, r in enumerate(refs_raw)]

    all_syms = [*states, u, w, *params, *refs]
    seen: dict[str, sp.Symbol] = {}
    for s in all_syms:
        if s.name in seen:
            raise ModelError(f"the name {s.name!r} is declared twice")
        seen[s.name] = s
    plant_names = {s.name: s for s in (*states, *params)}

    dyn = _table(doc, "dynamics", required=True)
    for k in dyn:
        if k not in ("f", "g1", "g2", "h"):
            raise ModelError(f"unknown key {k!r} (known: f, g1, g2, h)", field="dynamics")
    n = len(states)
    vecs = {}
    for key in ("f", "g1", "g2"):
        if key not in dyn:
            raise ModelError("missing", field=f"dynamics.{key}")
        vecs[key] = _expr_list(dyn[key], n, f"dynamics.{key}", plant_names)
    if "h" not in dyn:
        raise ModelError("missing", field="dynamics.h")
    h = _parse(dyn["h"], "dynamics.h", plant_names)

    obs = _table(doc, "observer")
    for k in obs:
        if k not in ("p0", "disturbance_rate", "error_bound"):
            raise ModelError(f"unknown key {k!r} (known: p0, disturbance_rate, error_bound)",
                             field="observer")
    opts = {}
    for k in ("p0", "disturbance_rate", "error_bound"):
        if k in obs:
            try:
                opts[k] = number(obs[k], what="value")
            except ModelError as exc:
                raise exc.located(field=f"observer.{k}") from None

    domain_raw = _table(doc, "domain")
    domain = {}
    for k, v in domain_raw.items():
        if k not in plant_names or plant_names[k] not in states:
            raise ModelError(f"{k!r} is not a state", field=f"domain.{k}")
        if not isinstance(v, list) or len(v) != 2:
            raise ModelError("must be [lower, upper]", field=f"domain.{k}")
        domain[plant_names[k]] = tuple(v)

    alpha = None
    if "alpha" in controller:
        ctrl_names = dict(plant_names)
        ctrl_names.update({r.name: r for r in refs})
        alpha = _parse(controller["alpha"], "controller.alpha", ctrl_names)
    fl = {}
    if "coefficients" in controller:
        raw = controller["coefficients"]
        if not isinstance(raw, list):
            raise ModelError("must be a list", field="controller.coefficients")
        param_names = {p.name: p for p in params}
        fl["coefficients"] = [_parse(c, f"controller.coefficients[{i}]", param_names)
                              for i, c in enumerate(raw)]
    if "poles" in controller:
        fl["poles"] = controller["poles"]
    if "equilibrium" in controller:
        fl["equilibrium"] = controller["equilibrium"]
    simulation = doc.get("simulation")
    if simulation is not None and not isinstance(simulation, Mapping):
        raise ModelError("must be a table", field="simulation")

    return ControlAffineSystem(
        states=states, f=vecs["f"], g1=vecs["g1"], g2=vecs["g2"], h=h, input=u,
        disturbance=w, parameters=params, domain=domain, references=refs, alpha=alpha,
        controller_kind=kind, name=name, simulation=simulation, **fl, **opts)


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
        text = data.decode("utf-8")
        doc = tomllib.loads(text)
    except UnicodeDecodeError:
        raise ModelError("not UTF-8 text", source=source) from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"not valid TOML ({exc})", source=source) from None
    except RecursionError:
        raise ModelError("not valid TOML (nested too deeply)", source=source) from None
    stem = os.path.splitext(os.path.basename(source))[0]
    system = model_from_dict(doc, source=source, default_name=stem)
    object.__setattr__(system, "source", source)
    return system
