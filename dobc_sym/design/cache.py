"""A derived design saved and loaded again without deriving: :func:`save_design`,
:func:`load_design`.

The cache is one JSON object::

    {"format": "dobc-sym design cache", "version": 1, "dobc_sym": "0.1.0",
     "model": "duffing", "model_sha256": "…", "design_sha256": "…",
     "nodes": [...], "design": {...}}

``model_sha256`` is the SHA-256 of the model the design was derived from: of the file's bytes
when the system was read from a file (``source_sha256``), else of its
:meth:`~dobc_sym.ControlAffineSystem.to_toml` text.  A cache is refused (ModelError) when it was
written for other model content or in another cache format version.  ``design_sha256`` is the
SHA-256 of the content itself (:func:`.cache_checks.content_sha256`): an edited or damaged
cache is refused.  Whatever the checksum says, reading bounds the work (each entry's depth at
most :data:`MAX_DEPTH`, every numeric entry computed in doubles and refused unless it is zero or
a normal double, the whole read under the time budget), and the loaded design must be
consistent (1 ≤ ρ ≤ n, the Lie chain from h, ρ entries long) and pass the number checks of
derive (:mod:`.numbers`).

``nodes`` is the expression graph of every quantity, one entry per distinct node, each after
the nodes it uses, so that a loaded design shares its subexpressions exactly as the derived one
did and generates byte-identical code (large results are kept unevaluated, as graphs: printing
them as text and parsing them back would rebuild them another way).  An entry is

* a string: a number (``"-3/4"``) or a model's name, read by the model's whitelist parser
  :func:`dobc_sym.model.parse.parse_expression` over the declared names (the states,
  parameters, inputs, disturbances and references);
* ``["internal", name]``: one of the design's own quantities (``p0``, ``z``, ``w_hat``, P0's
  entries ``p0_jk``, ``z_k``, ``w_hat_k``), never a model's name even when spelled alike
  (:mod:`dobc_sym.symbolic.internal`); ``["constant", "pi"]`` or ``["constant", "E"]``: the
  number, never a model's parameter ``pi`` or ``E``;
* ``["+", i, j, …]``, ``["*", i, j, …]``, ``["**", base, exponent]`` or ``[function, i, …]``
  (a name of :data:`dobc_sym.functions.FUNCTIONS`): that operation on earlier entries;
* ``["Float", sign, mantissa, exponent, precision]``: a sympy Float, exactly (certified bounds).

``design`` holds each part of the :class:`~dobc_sym.design.derivation.Derivation` by field
name (:data:`PARTS`), with expressions as node numbers.  A cache is untrusted data: nothing in it
reaches eval, exec, sympify, parse_expr or lambdify; every value is type-checked.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from typing import Any, Callable, Mapping

import sympy as sp

from .. import __version__
from ..errors import CodegenError, DerivationError, ModelError
from ..functions import BY_CLASS, CONSTANTS, FUNCTIONS
from ..model.parse import parse_expression
from ..model.system import ControlAffineSystem
from ..model.toml import load_model
from ..output import write_files
from ..budget import limited
from ..ownership import inputs
from ..symbolic.graph import MAX_NODES as GRAPH_MAX_NODES, fold
from .control import Controller, InputDegree, Matching
from .derivation import Derivation
from .cache_checks import LARGEST, NORMAL, consistent, content_sha256, double_value
from .numbers import check_design
from .observer import P0, W_HAT, Z, NBounds, Observer, RelativeDegree
from .vector import (VectorDerivation, VectorMatching, estimate_symbols, gain_symbols,
                     state_symbols)
from .vector_control import VectorController

FORMAT = "dobc-sym design cache"
VERSION = 2      # 2: internal symbols and constants tagged (a model may name a state z)
MAX_CACHE_BYTES = 256_000_000
#: a cache holds at most the graph's cap of distinct operations (what a derivation can build)
MAX_NODES = GRAPH_MAX_NODES
#: the deepest expression a cache may hold: derived designs are far shallower (the 12-state
#: chain benchmark's is 136 levels) and sympy's printers recurse once per level
MAX_DEPTH = 200

#: each part of a Derivation: its class and the kind of each field (what the JSON holds)
PARTS: Mapping[str, tuple[type, Mapping[str, str]]] = {
    "chain": (RelativeDegree, {"rho": "int", "lie_derivatives": "exprs", "n": "expr"}),
    "bounds": (NBounds, {"n0": "expr", "n_max": "expr", "sign": "int", "certified": "bool",
                         "method": "str"}),
    "estimator": (Observer, {"p": "expr", "l": "exprs", "z_dot": "expr", "drift": "expr",
                             "w_hat": "expr"}),
    "matching": (Matching, {"matched": "bool", "g0": "expr?", "reason": "str"}),
    "inp": (InputDegree, {"r": "int?", "gain": "expr?", "certified": "bool", "note": "str"}),
    "controller": (Controller, {"inp": "part", "coefficients": "exprs?", "alpha": "expr?",
                                "beta": "expr?", "beta_kind": "str", "beta_reason": "str",
                                "control": "expr?", "zero_dynamics": "data?",
                                "warnings": "strs"}),
}
#: the Derivation's own fields in the cache (disturbance_rate is the system's)
TOP: Mapping[str, str] = {"chain": "part", "bounds": "part", "p0": "expr", "p0_source": "str",
                          "estimator": "part", "matching": "part", "controller": "part",
                          "estimation_error_bound": "expr?", "warnings": "strs"}

#: a vector design's parts (#14): matrices are lists of rows of node numbers
VECTOR_PARTS: Mapping[str, tuple[type, Mapping[str, str]]] = {
    "chains": (RelativeDegree, {"rho": "int", "lie_derivatives": "exprs", "n": "exprs"}),
    "matching": (VectorMatching, {"matched": "bool", "g0": "matrix?", "reason": "str"}),
    "controller": (VectorController, {
        "input_degrees": "ints?", "decoupling": "matrix?", "decoupling_method": "str?",
        "coefficients": "rows?", "alpha": "exprs?", "beta": "matrix?", "beta_kind": "str",
        "beta_reason": "str", "control": "exprs?", "zero_dynamics": "data?",
        "warnings": "strs"}),
}
#: a VectorDerivation's own fields (its symbols follow from q; disturbance_rate is the system's)
VECTOR_TOP: Mapping[str, str] = {
    "chains": "parts", "n": "matrix", "p0": "matrix", "lambda0": "expr", "lambda0_method": "str",
    "rate_max": "expr", "p": "exprs", "l": "matrix", "z_dot": "exprs", "w_hat": "exprs",
    "matching": "part", "controller": "part", "estimation_error_bound": "expr?",
    "warnings": "strs", "drift_derivative": "exprs"}
#: keys a cache written by an earlier dobc-sym may lack (the design computes them then)
OPTIONAL_TOP = frozenset({"drift_derivative"})


def model_sha256(system: ControlAffineSystem) -> str:
    """The SHA-256 a cache is keyed by: of the model file's bytes, or of ``system.to_toml()``."""
    if system.source_sha256 is not None:
        return system.source_sha256
    return hashlib.sha256(system.to_toml().encode("utf-8")).hexdigest()


def _names(system: ControlAffineSystem) -> dict[str, sp.Symbol]:
    """The model's names (what a string entry may name)."""
    return {s.name: s for s in (*system.states, *system.parameters, *system.inputs,
                                *system.disturbances, *system.references)}


def _vector_symbols(q: int) -> tuple:
    """A vector design's own symbols: P0's entries, z_1..z_q, w_hat_1..w_hat_q."""
    return (*gain_symbols(q), *state_symbols(q), *estimate_symbols(q))


def _schema(vector: bool):
    return (VECTOR_PARTS, VECTOR_TOP) if vector else (PARTS, TOP)


# --------------------------------------------------------------------------- writing

class _Encoder:
    """The node table of the expressions, one entry per distinct node (memoised by identity)."""

    def __init__(self, names: Mapping[str, sp.Symbol], internals, parts=PARTS):
        self.names, self.parts = names, parts
        self.internals = {s: s.name for s in internals}
        self.nodes: list = []
        self.memo: dict = {}

    def expr(self, e: Any, where: str) -> int:
        if not isinstance(e, sp.Basic):
            raise CodegenError(f"the design cannot be cached: {where} is not an expression")
        try:
            return fold(e, self.memo, self._node)
        except CodegenError as exc:
            raise CodegenError(f"the design cannot be cached: {where}: {exc}") from None

    def _node(self, node: sp.Basic, args: list[int]) -> int:
        self.nodes.append(self._entry(node, args))
        return len(self.nodes) - 1

    def _entry(self, node: sp.Basic, args: list[int]):
        if node in self.internals:
            return ["internal", self.internals[node]]
        if node.is_Symbol:
            if self.names.get(node.name) != node:
                raise CodegenError(f"the symbol {node.name} is not one the model declares")
            return node.name
        if node.is_Float:
            sign, man, exp, _ = node._mpf_
            return ["Float", sign, man, exp, node._prec]
        if node.is_Rational:
            if max(abs(node.p), node.q).bit_length() > 1024:
                raise CodegenError(f"the number {node} is too large")
            return str(node)
        if node in (sp.pi, sp.E):
            return ["constant", str(node)]
        if node.is_Add or node.is_Mul:
            return ["+" if node.is_Add else "*", *args]
        if node.is_Pow:
            return ["**", *args]
        spec = BY_CLASS.get(type(node))
        if spec is None:
            raise CodegenError(f"{type(node).__name__} is not an operation a cache holds")
        return [spec.name, *args]


def _optional(fn):
    """An encoder or decoder of one field kind, where a kind ending in "?" may be None."""
    def field(value: Any, kind: str, coder, where: str) -> Any:
        if value is None and kind.endswith("?"):
            return None
        return fn(value, kind.rstrip("?"), coder, where)
    return field


@_optional
def _encode(value: Any, kind: str, enc: _Encoder, where: str) -> Any:
    if kind == "expr":
        return enc.expr(value, where)
    if kind == "exprs":
        return [enc.expr(e, f"{where}[{i}]") for i, e in enumerate(value)]
    if kind == "part":
        cls, fields = enc.parts[where.rsplit(".", 1)[-1]]
        return {k: _encode(getattr(value, k), kk, enc, f"{where}.{k}") for k, kk in fields.items()}
    if kind == "parts":
        return [_encode(v, "part", enc, where) for v in value]
    if kind == "matrix":
        return [[enc.expr(value[i, j], f"{where}[{i}][{j}]") for j in range(value.cols)]
                for i in range(value.rows)]
    if kind == "rows":
        return [[enc.expr(e, f"{where}[{i}][{j}]") for j, e in enumerate(row)]
                for i, row in enumerate(value)]
    if kind in ("strs", "ints"):
        return list(value)
    return value  # int, bool, str, data: JSON as they are


def to_cache(design: Derivation) -> str:
    """The cache text of ``design`` (see the module docstring)."""
    vector = isinstance(design, VectorDerivation)
    parts, top = _schema(vector)
    symbols = (_vector_symbols(len(design.z_symbol)) if vector else
               (design.p0_symbol, design.z_symbol, design.w_hat_symbol))
    enc = _Encoder(_names(design.system), symbols, parts)
    body = {k: _encode(getattr(design, k), kind, enc, f"design.{k}") for k, kind in top.items()}
    doc = {"format": FORMAT, "version": VERSION, "dobc_sym": __version__,
           "model": design.system.name, "model_sha256": model_sha256(design.system),
           "design_sha256": content_sha256(enc.nodes, body), "nodes": enc.nodes, "design": body}
    return json.dumps(doc, separators=(",", ":")) + "\n"


def save_design(design: Derivation, path: str | os.PathLike) -> None:
    """Write the cache of ``design`` to ``path`` (atomically: all or nothing; never over the
    model file the design was derived from)."""
    write_files({os.fspath(path): to_cache(design)}, inputs=inputs(design.system))


# --------------------------------------------------------------------------- reading

def _fail(message: str, source: str | None, where: str | None = None) -> ModelError:
    return ModelError(message, source=source, field=where)


class _Decoder:
    """The node table read back, each entry checked as it is built: its arguments earlier
    entries, its depth at most MAX_DEPTH, and a numeric entry's value (computed in doubles
    beside it: ``values``, None for an entry over a symbol) zero or a normal double, so that no
    later evaluation meets 1000^(1000^1000) or a 3000-level product."""

    def __init__(self, names: Mapping[str, sp.Symbol], internals, source: str | None,
                 parts=PARTS):
        self.names, self.source, self.parts = names, source, parts
        self.internals = {s.name: s for s in internals}
        self.nodes: list[sp.Expr] = []
        self.depths: list[int] = []
        self.values: list[float | None] = []

    def read(self, raw: Any) -> None:
        if not isinstance(raw, list) or len(raw) > MAX_NODES:
            raise _fail(f"must be a list of at most {MAX_NODES} entries", self.source, "nodes")
        for i, entry in enumerate(raw):
            try:
                node = self._node(entry)
                self._measure(entry, node)
            except ModelError as exc:
                raise exc.located(source=self.source, field=f"nodes[{i}]") from None
            self.nodes.append(node)

    def _measure(self, entry: Any, node: sp.Expr) -> None:
        """The depth and the double value of a new entry (see the class), or a ModelError."""
        leaf = not isinstance(entry, list) or entry[0] in ("Float", "internal", "constant")
        args = [] if leaf else entry[1:]
        depth = 1 + max((self.depths[a] for a in args), default=-1)
        if depth > MAX_DEPTH:
            raise ModelError(f"nested deeper than {MAX_DEPTH} levels")
        self.depths.append(depth)
        values = [self.values[a] for a in args]
        value = None
        if not args:
            value = float(node) if node.is_number else None
        elif None not in values:
            value = double_value(entry[0], node, values)
        if value is not None and not (value == 0 or NORMAL <= abs(value) <= LARGEST):
            raise ModelError(f"the constant {value!r} is not a normal double")
        self.values.append(value)

    def _node(self, entry: Any) -> sp.Expr:
        if isinstance(entry, str):
            return parse_expression(entry, self.names)
        if not isinstance(entry, list) or not entry or not isinstance(entry[0], str):
            raise ModelError("must be a string or a list [operation, argument, ...]")
        op, rest = entry[0], entry[1:]
        if op == "Float":
            return _float(rest)
        if op in ("internal", "constant"):
            table = self.internals if op == "internal" else CONSTANTS
            if len(rest) != 1 or not isinstance(rest[0], str) or rest[0] not in table:
                raise ModelError(f"{op!r} takes one of the names {', '.join(table)}")
            return table[rest[0]]
        args = [self._arg(a) for a in rest]
        if op in ("+", "*"):
            if len(args) < 2:
                raise ModelError(f"{op!r} takes at least 2 arguments")
            return (sp.Add if op == "+" else sp.Mul)._from_args(args)
        if op == "**":
            if len(args) != 2:
                raise ModelError("'**' takes 2 arguments")
            return sp.Pow(*args, evaluate=False)
        spec = FUNCTIONS.get(op)
        if spec is None or spec.cls is None:
            raise ModelError(f"unknown operation {op!r}")
        if len(args) != spec.arity:
            raise ModelError(f"{op} takes {spec.arity} argument(s)")
        return spec.cls(*args, evaluate=False)

    def _arg(self, a: Any) -> sp.Expr:
        if isinstance(a, bool) or not isinstance(a, int) or not 0 <= a < len(self.nodes):
            raise ModelError(f"argument {a!r} is not the number of an earlier entry")
        return self.nodes[a]

    def expr(self, a: Any, where: str) -> sp.Expr:
        if isinstance(a, bool) or not isinstance(a, int) or not 0 <= a < len(self.nodes):
            raise _fail(f"{a!r} is not the number of an entry of nodes", self.source, where)
        return self.nodes[a]


def _float(rest: list) -> sp.Float:
    ok = (len(rest) == 4 and all(isinstance(v, int) and not isinstance(v, bool) for v in rest)
          and rest[0] in (0, 1) and rest[1] >= 0 and rest[1].bit_length() <= 4096
          and abs(rest[2]) <= 1 << 20 and 1 <= rest[3] <= 4096)
    if not ok:
        raise ModelError("a Float is [\"Float\", sign (0 or 1), mantissa, exponent, precision]")
    sign, man, exp, prec = rest
    value = sp.Integer(man) * sp.Integer(2) ** exp * (-1 if sign else 1)
    return sp.Float(value, precision=prec)


_CHECKS: Mapping[str, tuple[Callable[[Any], bool], str]] = {
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "strs": (lambda v: isinstance(v, list) and all(isinstance(s, str) for s in v),
             "a list of strings"),
    "exprs": (lambda v: isinstance(v, list), "a list of node numbers"),
    "ints": (lambda v: isinstance(v, list) and all(isinstance(i, int) and not isinstance(i, bool)
                                                   for i in v), "a list of integers"),
    "matrix": (lambda v: _rows(v) and len({len(r) for r in v}) == 1,
               "a non-empty list of rows of node numbers, all of one length"),
    "rows": (lambda v: _rows(v), "a non-empty list of lists of node numbers"),
    "part": (lambda v: isinstance(v, dict), "an object"),
    "parts": (lambda v: isinstance(v, list) and v and all(isinstance(p, dict) for p in v),
              "a non-empty list of objects"),
    "data": (lambda v: _zero_dynamics(v), "the zero dynamics' object (equilibrium, input, computed, "
             "eigenvalues, stable, stability, reason)"),
}


def _rows(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(r, list) and r for r in v)


def _numbers(v: Any) -> bool:
    return isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                       and math.isfinite(x) for x in v)


def _zero_dynamics(v: Any) -> bool:
    """The zero dynamics as control.zero_dynamics gives them: numbers, flags, one reason."""
    if not isinstance(v, dict) or not set(v) <= {"equilibrium", "input", "computed",
                                                 "eigenvalues", "stable", "stability",
                                                 "reason"}:
        return False
    if v.get("stability", "marginal") not in ("marginal", "undecided"):
        return False
    return (isinstance(v.get("computed"), bool) and _numbers(v.get("equilibrium", []))
            and (v.get("input") is None or _numbers(v["input"] if isinstance(v["input"], list)
                                                    else [v["input"]]))
            and all(_numbers(e) and len(e) == 2 for e in v.get("eigenvalues", []))
            and isinstance(v.get("stable", False), bool) and isinstance(v.get("reason", ""), str))


@_optional
def _decode(raw: Any, kind: str, dec: _Decoder, where: str) -> Any:
    if kind == "expr":
        return dec.expr(raw, where)
    check, what = _CHECKS[kind]
    if not check(raw):
        raise _fail(f"must be {what}", dec.source, where)
    if kind == "exprs":
        return tuple(dec.expr(a, f"{where}[{i}]") for i, a in enumerate(raw))
    if kind in ("strs", "ints"):
        return tuple(raw)
    if kind == "matrix":
        return sp.ImmutableMatrix([[dec.expr(a, f"{where}[{i}][{j}]") for j, a in enumerate(r)]
                                   for i, r in enumerate(raw)])
    if kind == "rows":
        return tuple(tuple(dec.expr(a, f"{where}[{i}][{j}]") for j, a in enumerate(r))
                     for i, r in enumerate(raw))
    if kind == "parts":
        return tuple(_decode(p, "part", dec, where) for p in raw)
    if kind == "part":
        cls, fields = dec.parts[where.rsplit(".", 1)[-1]]
        if set(raw) != set(fields):
            raise _fail(f"must have the keys {', '.join(fields)}", dec.source, where)
        return cls(**{k: _decode(raw[k], kk, dec, f"{where}.{k}") for k, kk in fields.items()})
    return raw


def from_cache(system: ControlAffineSystem, text: str | bytes, *,
               source: str | None = None) -> Derivation:
    """The design of ``system`` from a cache's text; a ModelError when the cache is not one
    for this model content in this cache format version, or is malformed."""
    try:
        doc = json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        raise _fail(f"not a dobc-sym design cache (not valid JSON: {exc})", source) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise _fail("not a dobc-sym design cache", source)
    if doc.get("version") != VERSION:
        raise _fail(f"written in cache format version {doc.get('version')!r}; this dobc-sym "
                    f"reads version {VERSION}: derive the design again", source)
    want = model_sha256(system)
    if doc.get("model_sha256") != want:
        raise _fail(f"derived from other model content (SHA-256 {doc.get('model_sha256')!r}; "
                    f"the model's is {want}): derive the design again", source)
    with limited("loading the design cache"):
        design = _from_doc(system, doc, source)
    try:
        consistent(design)
        check_design(design)        # the numbers the backends use, as derive checks them
    except DerivationError as exc:
        raise _fail(f"the saved design does not hold: {exc}", source) from None
    return design


def _from_doc(system: ControlAffineSystem, doc: dict, source: str | None):
    """The design of a cache document whose format, version and model were checked."""
    vector = system.is_vector
    q = len(system.disturbances)
    schema, top = _schema(vector)
    dec = _Decoder(_names(system), _vector_symbols(q) if vector else (P0, Z, W_HAT), source,
                   schema)
    dec.read(doc.get("nodes"))
    body = doc.get("design")
    if not isinstance(body, dict) or not set(top) - OPTIONAL_TOP <= set(body) <= set(top):
        raise _fail(f"must be an object with the keys {', '.join(top)}", source, "design")
    parts = {k: _decode(body[k], kind, dec, f"design.{k}") for k, kind in top.items()
             if k in body}
    if doc.get("design_sha256") != content_sha256(doc["nodes"], body):
        raise _fail("the design's content does not match its design_sha256 (the cache was "
                    "edited or damaged, or written without one): derive the design again",
                    source)
    if not vector:
        return Derivation(system=system, disturbance_rate=system.disturbance_rate, **parts)
    shapes = {"n": (q, q), "p0": (q, q), "l": (q, len(system.states))}
    for key, shape in shapes.items():
        if parts[key].shape != shape:
            raise _fail(f"must be a {shape[0]}x{shape[1]} matrix", source, f"design.{key}")
    for key in ("p", "z_dot", "w_hat", "chains", "drift_derivative"):
        if key in parts and len(parts[key]) != q:
            raise _fail(f"must have {q} entries, one per disturbance", source, f"design.{key}")
    return VectorDerivation(system=system, p0_symbol=gain_symbols(q), z_symbol=state_symbols(q),
                            disturbance_rate=system.disturbance_rate, **parts)


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def load_design(model: ControlAffineSystem | str | os.PathLike,
                cache: str | os.PathLike) -> Derivation:
    """The design saved by :meth:`Derivation.save` (or :func:`save_design`), for ``model`` (a
    system or a model file's path), without deriving it again.  A ModelError when the cache was
    written for other model content or by another cache format version: derive it again."""
    system = model if isinstance(model, ControlAffineSystem) else load_model(model)
    source = os.fspath(cache)
    try:
        with open(source, "rb") as fh:
            data = fh.read(MAX_CACHE_BYTES + 1)
    except OSError as exc:
        raise _fail(f"cannot read the file ({exc.strerror or exc})", source) from None
    if len(data) > MAX_CACHE_BYTES:
        raise _fail(f"larger than {MAX_CACHE_BYTES} bytes", source)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise _fail("not UTF-8 text", source) from None
    return from_cache(system, text, source=source)
