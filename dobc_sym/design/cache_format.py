"""The design cache's format and its writer (:mod:`dobc_sym.design.cache` describes the format
and reads it back): the schema of each shape's parts, the node table of the expressions and
:func:`to_cache`/:func:`save_design`.

It imports no design class, only the classes of the parts, so a design's ``save`` and
``to_cache`` call it without an import cycle (the reader, which builds designs, is
:mod:`.cache`).
"""
from __future__ import annotations

import hashlib
import json
import os
from typing import Any, Mapping

import sympy as sp

from ..errors import CodegenError
from ..functions import BY_CLASS
from ..model.system import ControlAffineSystem
from ..symbolic.graph import MAX_NODES as GRAPH_MAX_NODES, fold
from ..symbolic.internal import internal_symbols
from ..version import __version__
from .cache_checks import content_sha256
from .control import Controller, InputDegree, Matching
from .decoupling import VectorController
from .observer import NBounds, Observer, RelativeDegree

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
    "matching": (Matching, {"matched": "bool", "g0": "matrix?", "reason": "str"}),
    "controller": (VectorController, {
        "input_degrees": "ints?", "decoupling": "matrix?", "decoupling_method": "str?",
        "coefficients": "rows?", "alpha": "exprs?", "beta": "matrix?", "beta_kind": "str",
        "beta_reason": "str", "control": "exprs?", "zero_dynamics": "data?",
        "warnings": "strs"}),
}
#: a vector design's own fields (its symbols follow from q; disturbance_rate is the system's)
VECTOR_TOP: Mapping[str, str] = {
    "chains": "parts", "n": "matrix", "p0": "matrix", "lambda0": "expr", "lambda0_method": "str",
    "rate_max": "expr", "p": "exprs", "l": "matrix", "z_dot": "exprs", "w_hat": "exprs",
    "matching": "part", "controller": "part", "estimation_error_bound": "expr?",
    "warnings": "strs", "drift_derivative": "exprs", "lambda0_sampled": "expr?",
    "rate_max_sampled": "expr?"}
#: keys a cache written by an earlier dobc-sym may lack (the design computes the drift then;
#: the sampled rates of #25 item 4 are None then)
OPTIONAL_TOP = frozenset({"drift_derivative", "lambda0_sampled", "rate_max_sampled"})


def _certificate(**fields):
    """:class:`.exosystem.Certificate` (imported when an exosystem cache is read: numpy)."""
    from .exosystem import Certificate
    return Certificate(**fields)


#: an exosystem observer's own parts (#22), either shape: the chains as the vector schema's
#: (n a row of D), a scalar model's certified bounds of n, the certificate P, λ0, √κ(P)
EXO_PARTS: Mapping[str, tuple[Any, Mapping[str, str]]] = {
    "chains": VECTOR_PARTS["chains"], "bounds": PARTS["bounds"],
    "certificate": (_certificate, {"P": "matrix", "lambda0": "expr", "sqrt_kappa": "float",
                                   "method": "str"}),
}
#: an exosystem design's fields: the gain's (K S×q, how it was chosen, D̄, whether D is
#: constant, the certificate, the bounds), the observer's (p, l, ż S entries; the drift, ŵ q
#: entries) and the shape's matching and controller; A and C are the model's, and the poles and
#: the frequency response of a constant D follow from K and D̄ (computed on loading)
EXO_GAIN = ("bounds", "K", "K_source", "nominal", "constant", "certificate")
EXO_OBSERVER = ("p", "l", "z_dot", "drift", "w_hat")
EXO_TOP: Mapping[str, str] = {
    "chains": "parts", "bounds": "part?", "K": "matrix", "K_source": "str", "nominal": "matrix",
    "constant": "bool", "certificate": "part", "p": "exprs", "l": "matrix", "z_dot": "exprs",
    "drift": "exprs", "w_hat": "exprs", "matching": "part", "controller": "part",
    "estimation_error_bound": "expr?", "warnings": "strs"}


def model_sha256(system: ControlAffineSystem) -> str:
    """The SHA-256 a cache is keyed by: of the model file's bytes, or of ``system.to_toml()``."""
    if system.source_sha256 is not None:
        return system.source_sha256
    return hashlib.sha256(system.to_toml().encode("utf-8")).hexdigest()


def _names(system: ControlAffineSystem) -> dict[str, sp.Symbol]:
    """The model's names (what a string entry may name)."""
    return {s.name: s for s in (*system.states, *system.parameters, *system.inputs,
                                *system.disturbances, *system.references)}


def _schema(shape, exosystem: bool = False):
    """The parts and top-level keys of the cache of a design of ``shape`` (its gain or the
    gain's class); an exosystem design's keeps its shape's matching and controller."""
    parts, top = (PARTS, TOP) if shape.scalar else (VECTOR_PARTS, VECTOR_TOP)
    if exosystem:
        return {**parts, **EXO_PARTS}, EXO_TOP
    return parts, top


def _part(design, key: str):
    """The design's part stored under ``key``: each shape's schema is the one of the caches
    written before #21, so a scalar design's chain, bounds and observer are stored squeezed to
    its scalars."""
    if design.exosystem is not None:
        owner = (design.gain if key in EXO_GAIN else
                 design.estimator if key in EXO_OBSERVER else design)
        return getattr(owner, key)
    if not design.gain.scalar or key not in ("chain", "bounds", "estimator"):
        return getattr(design, key)
    chain, e = design.chains[0], design.estimator
    return {"chain": RelativeDegree(chain.rho, chain.lie_derivatives, chain.n[0]),
            "bounds": design.gain.bounds,
            "estimator": Observer(e.p[0], tuple(e.l), e.z_dot[0], e.drift[0], e.w_hat[0])}[key]


# --------------------------------------------------------------------------- writing

class _Encoder:
    """The node table of the expressions, one entry per distinct node by structure: the walk is
    memoised by identity (fast), and an entry equal to one already in the table (the same
    operation on the same entries) is that entry (hash-consing).  Which equal subexpressions
    sympy's cache made one object depends on what the process derived before; the table, in
    the order of first appearance in the walk, depends on the expressions' structure only."""

    def __init__(self, names: Mapping[str, sp.Symbol], internals, parts=PARTS):
        self.names, self.parts = names, parts
        self.internals = {s: s.name for s in internals}
        self.nodes: list = []
        self.memo: dict = {}
        self.index: dict[str, int] = {}      # an entry's JSON -> its number in the table

    def expr(self, e: Any, where: str) -> int:
        if not isinstance(e, sp.Basic):
            raise CodegenError(f"the design cannot be cached: {where} is not an expression")
        try:
            return fold(e, self.memo, self._node)
        except CodegenError as exc:
            raise CodegenError(f"the design cannot be cached: {where}: {exc}") from None

    def _node(self, node: sp.Basic, args: list[int]) -> int:
        entry = self._entry(node, args)
        key = json.dumps(entry, separators=(",", ":"))
        if key not in self.index:
            self.index[key] = len(self.nodes)
            self.nodes.append(entry)
        return self.index[key]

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
        written = spec.operands(node)      # Heaviside's value at 0 is the function's own
        if written is None:
            raise CodegenError(f"{type(node).__name__} with arguments {node.args} is not an "
                               "operation a cache holds")
        return [spec.name, *args[:len(written)]]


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
    if kind == "float":
        return float(value)    # JSON's shortest repr: read back exactly
    return value  # int, bool, str, data: JSON as they are


def to_cache(design) -> str:
    """The cache text of ``design`` (see the module docstring)."""
    parts, top = _schema(design.gain, design.exosystem is not None)
    enc = _Encoder(_names(design.system), internal_symbols(design), parts)
    body = {k: _encode(_part(design, k), kind, enc, f"design.{k}") for k, kind in top.items()}
    doc = {"format": FORMAT, "version": VERSION, "dobc_sym": __version__,
           "model": design.system.name, "model_sha256": model_sha256(design.system),
           "design_sha256": content_sha256(enc.nodes, body), "nodes": enc.nodes, "design": body}
    return json.dumps(doc, separators=(",", ":")) + "\n"


def save_design(design, path: str | os.PathLike) -> None:
    """Write the cache of ``design`` to ``path`` (atomically: all or nothing; never over the
    model file the design was derived from, nor over a file that is not a saved design)."""
    from ..output import write_files   # deferred: `derive` alone writes no file
    from ..ownership import inputs
    write_files({os.fspath(path): to_cache(design)}, inputs=inputs(design.system),
                kinds={os.fspath(path): "design"})
