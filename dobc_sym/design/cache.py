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
  (a name of :data:`dobc_sym.functions.FUNCTIONS`, or ``"Abs'"``, the design's own
  sign(a) that Abs's derivative makes, :class:`dobc_sym.functions.AbsSlope`): that operation
  on earlier entries;
* ``["Float", sign, mantissa, exponent, precision]``: a sympy Float, exactly (certified bounds).

``design`` holds each part of the :class:`~dobc_sym.design.derivation.Derivation` under the
names of its shape's schema (:data:`TOP` and :data:`PARTS`, or :data:`VECTOR_TOP` and
:data:`VECTOR_PARTS`; an exosystem observer's, #22, :data:`.cache_format.EXO_TOP`: K, D̄, the
certificate, the observer's S-vectors, A and C rebuilt from the model), with expressions as node
numbers.  A cache is untrusted data: nothing in it
reaches eval, exec, sympify, parse_expr or lambdify; every value is type-checked.
"""
from __future__ import annotations

import json
import math
import os
from typing import Any, Callable, Mapping

import sympy as sp

from ..errors import DerivationError, ModelError
from ..functions import CONSTANTS, OPERATIONS
from ..model.parse import parse_expression
from ..model.system import ControlAffineSystem
from ..model.toml import load_model
from ..budget import limited
from ..symbolic.graph import Graph
from ..symbolic.lie import exact_parameter_values
from .derivation import Derivation
from .cache_checks import LARGEST, NORMAL, consistent, content_sha256, double_value
from .cache_format import (EXO_OBSERVER, FORMAT, MAX_CACHE_BYTES, MAX_DEPTH, MAX_NODES,
                           OPTIONAL_TOP, PARTS, TOP, VECTOR_PARTS, VECTOR_TOP, VERSION, _names,
                           _optional, _schema, model_sha256, save_design, to_cache)
from .exo_gain import exosystem_gain, exosystem_symbols
from .gain import MatrixGain, ScalarGain, shape_of
from .numbers import check_design
from .observer import Observer, RelativeDegree, drift_derivatives

__all__ = ["FORMAT", "VERSION", "PARTS", "TOP", "VECTOR_PARTS", "VECTOR_TOP", "model_sha256",
           "to_cache", "save_design", "from_cache", "load_design"]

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
        spec = OPERATIONS.get(op)
        if spec is None or spec.cls is None:
            raise ModelError(f"unknown operation {op!r}")
        if not spec.takes(len(args)):
            raise ModelError(f"{op} takes {spec.arguments()}")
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
    "float": (lambda v: isinstance(v, float) and math.isfinite(v), "a finite number"),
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
    if v.get("stability", "marginal") not in ("marginal", "inconclusive", "undecided"):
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
    q = len(system.disturbances)
    shape = shape_of(system)
    exo = _exosystem(system)
    schema, top = _schema(shape, exo is not None)
    symbols = shape.symbols(q) if exo is None else exosystem_symbols(exo.size, q, shape.scalar)
    dec = _Decoder(_names(system), [s for group in symbols for s in group], source, schema)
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
    common = {k: parts[k] for k in ("matching", "controller", "estimation_error_bound",
                                    "warnings")}
    if exo is not None:
        return _exosystem_design(system, exo, parts, common, source)
    if shape.scalar:
        chain, e = parts["chain"], parts["estimator"]
        return Derivation(system, (RelativeDegree(chain.rho, chain.lie_derivatives, (chain.n,)),),
                          ScalarGain(parts["bounds"], parts["p0"], parts["p0_source"]),
                          Observer((e.p,), sp.ImmutableMatrix([list(e.l)]), (e.z_dot,),
                                   (e.drift,), (e.w_hat,)),
                          disturbance_rate=system.disturbance_rate, **common)
    return _vector_design(system, parts, common, source)


def _vector_design(system, parts: dict, common: dict, source: str | None) -> Derivation:
    """A vector design from its cache parts, their shapes checked (D the rows of the chains)."""
    q = len(system.disturbances)
    shapes = {"n": (q, q), "p0": (q, q), "l": (q, len(system.states))}
    for key, shape in shapes.items():
        if parts[key].shape != shape:
            raise _fail(f"must be a {shape[0]}x{shape[1]} matrix", source, f"design.{key}")
    for key in ("p", "z_dot", "w_hat", "chains", "drift_derivative"):
        if key in parts and len(parts[key]) != q:
            raise _fail(f"must have {q} entries, one per disturbance", source, f"design.{key}")
    chains = parts["chains"]
    if any(len(c.n) != q for c in chains) or parts["n"] != sp.ImmutableMatrix(
            [list(c.n) for c in chains]):
        raise _fail("must be the matrix of the chains' rows n", source, "design.n")
    drift = parts.get("drift_derivative")
    if drift is None:       # a cache written before the design stored its drift
        drift = tuple(drift_derivatives(system, [c.output_derivative for c in chains], Graph()))
    gain = MatrixGain(parts["p0"], parts["lambda0"], parts["lambda0_method"], parts["rate_max"],
                      parts.get("lambda0_sampled"), parts.get("rate_max_sampled"))
    return Derivation(system, chains, gain,
                      Observer(parts["p"], parts["l"], parts["z_dot"], drift, parts["w_hat"]),
                      disturbance_rate=system.disturbance_rate, **common)


def _exosystem(system: ControlAffineSystem):
    """The model's exosystem (A, C at the parameter values, #22), None for today's observer."""
    if system.disturbance_model is None:
        return None
    from .exosystem import exosystem      # numpy and scipy: only for an exosystem design
    return exosystem(system.disturbance_model, exact_parameter_values(system))


def _exosystem_design(system, exo, parts: dict, common: dict, source: str | None) -> Derivation:
    """An exosystem design from its cache parts (:data:`EXO_TOP`), their shapes checked
    against the model's S, q and n; the poles and frequency response follow from K and D̄."""
    q, n, S = len(system.disturbances), len(system.states), exo.size
    sizes = {"K": (S, q), "nominal": (q, q), "l": (S, n),
             "certificate.P": (S, S)}
    for key, size in sizes.items():
        value = parts["certificate"].P if key == "certificate.P" else parts[key]
        if value.shape != size:
            raise _fail(f"must be a {size[0]}x{size[1]} matrix", source, f"design.{key}")
    for key, size in (("p", S), ("z_dot", S), ("drift", q), ("w_hat", q), ("chains", q)):
        if len(parts[key]) != size:
            raise _fail(f"must have {size} entries", source, f"design.{key}")
    if (parts["bounds"] is None) == shape_of(system).scalar:
        raise _fail("must be the certified bounds of n for a scalar model, null for a vector "
                    "one", source, "design.bounds")
    gain = exosystem_gain(exo, parts["K"], parts["K_source"], parts["nominal"],
                          parts["certificate"], parts["constant"], parts["bounds"],
                          shape_of(system).scalar)
    return Derivation(system, parts["chains"], gain,
                      Observer(*(parts[k] for k in EXO_OBSERVER)),
                      disturbance_rate=system.disturbance_rate, **common)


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
