"""The [simulation] table of a model: what a simulation runs (t_final, x0, dt, the references
and the disturbance w(t)), validated from untrusted data into a :class:`Scenario`.

Expressions of t go through the safe whitelist parser (:mod:`dobc_sym.model.parse`); nothing
here evaluates a string.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import ModelError
from ..model.parse import number, parse_expression

T = sp.Symbol("t", real=True)


@dataclass(frozen=True)
class Disturbance:
    """w(t): a piecewise-linear table (held constant beyond its ends) or an expression of t,
    plus optional seeded Gaussian noise (sampled every ``noise_dt``, interpolated linearly)."""

    table_t: tuple = ()
    table_w: tuple = ()
    expression: sp.Expr | None = None
    noise_std: float = 0.0
    noise_dt: float | None = None
    seed: int = 0


@dataclass(frozen=True)
class Scenario:
    t_final: float = 10.0
    x0: tuple = ()
    dt: float = 0.01
    references: tuple = ()                 # one expression of t per controller reference
    disturbance: Disturbance = field(default_factory=Disturbance)
    rtol: float = 1e-8
    atol: float = 1e-10


def _positive(value: Any, where: str) -> float:
    v = float(number(value, what=where))
    if not v > 0:
        raise ModelError(f"must be positive, not {value}", field=where)
    return v


def scenario_from_table(system, table: Mapping | None) -> Scenario:
    """Validate a model's [simulation] table (untrusted data) into a :class:`Scenario`."""
    table = dict(table or {})
    known = ("t_final", "x0", "dt", "references", "disturbance", "rtol", "atol")
    for k in table:
        if k not in known:
            raise ModelError(f"unknown key {k!r} (known: {', '.join(known)})", field="simulation")
    try:
        return _scenario(system, table)
    except ModelError as exc:
        raise exc.located(source=system.source) from None


def scenario_for(design, scenario: Scenario | None = None, overrides: Mapping | None = None
                 ) -> Scenario:
    """``scenario``, else the model's [simulation] table, with single fields replaced by
    ``overrides`` (t_final, x0, dt, references, disturbance, rtol, atol)."""
    if scenario is None:
        scenario = scenario_from_table(design.system, design.system.simulation)
    if overrides:
        scenario = replace(scenario, **overrides)
    return scenario


def _scenario(system, table: Mapping) -> Scenario:
    n = len(system.states)
    names = {s.name: s for s in system.parameters}
    names["t"] = T
    kw: dict[str, Any] = {}
    if "t_final" in table:
        kw["t_final"] = _positive(table["t_final"], "simulation.t_final")
    if "dt" in table:
        kw["dt"] = _positive(table["dt"], "simulation.dt")
    for k in ("rtol", "atol"):
        if k in table:
            kw[k] = _positive(table[k], f"simulation.{k}")
    x0 = table.get("x0", [0.0] * n)
    kw["x0"] = _x0(x0, n, "simulation.x0")
    refs_raw = table.get("references", {})
    if not isinstance(refs_raw, Mapping):
        raise ModelError("must be a table: reference name = expression of t",
                         field="simulation.references")
    ref_names = [r.name for r in system.references]
    for k in refs_raw:
        if k not in ref_names:
            raise ModelError(f"{k!r} is not a reference of the controller",
                             field="simulation.references")
    kw["references"] = tuple(
        _time_expr(refs_raw.get(r, 0), names, f"simulation.references.{r}") for r in ref_names)
    kw["disturbance"] = _disturbance(table.get("disturbance", {}), names)
    return Scenario(**kw)


def _x0(raw: Any, n: int, where: str) -> tuple:
    if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
        raise ModelError(f"must be a list of {n} numbers", field=where)
    if len(raw) != n:
        raise ModelError(f"has {len(raw)} entries, expected {n} (one per state)", field=where)
    return tuple(float(number(v, what=f"{where}[{i}]")) for i, v in enumerate(raw))


def _time_expr(raw: Any, names: Mapping, where: str) -> sp.Expr:
    try:
        return parse_expression(raw, names)
    except ModelError as exc:
        raise exc.located(field=where) from None


def _disturbance(raw: Any, names: Mapping) -> Disturbance:
    where = "simulation.disturbance"
    if isinstance(raw, (int, float, str)) and not isinstance(raw, bool):
        return Disturbance(expression=_time_expr(raw, names, where))
    if not isinstance(raw, Mapping):
        raise ModelError("must be a table (t, w) or (expression), or an expression", field=where)
    known = ("t", "w", "expression", "noise_std", "noise_dt", "seed")
    for k in raw:
        if k not in known:
            raise ModelError(f"unknown key {k!r} (known: {', '.join(known)})", field=where)
    kw: dict[str, Any] = {}
    if "expression" in raw:
        if "t" in raw or "w" in raw:
            raise ModelError("give a table (t, w) or an expression, not both", field=where)
        kw["expression"] = _time_expr(raw["expression"], names, f"{where}.expression")
    elif "t" in raw or "w" in raw:
        ts, ws = raw.get("t"), raw.get("w")
        if not isinstance(ts, list) or not isinstance(ws, list) or not ts:
            raise ModelError("t and w must be non-empty lists of numbers", field=where)
        if len(ts) != len(ws):
            raise ModelError(f"t has {len(ts)} entries and w {len(ws)}", field=where)
        tv = [float(number(v, what=f"{where}.t[{i}]")) for i, v in enumerate(ts)]
        wv = [float(number(v, what=f"{where}.w[{i}]")) for i, v in enumerate(ws)]
        for i in range(1, len(tv)):
            if not tv[i] > tv[i - 1]:
                raise ModelError(f"t is not increasing at entry {i} ({tv[i - 1]} then {tv[i]})",
                                 field=f"{where}.t")
        kw["table_t"], kw["table_w"] = tuple(tv), tuple(wv)
    if "noise_std" in raw:
        v = float(number(raw["noise_std"], what=f"{where}.noise_std"))
        if v < 0:
            raise ModelError("must not be negative", field=f"{where}.noise_std")
        kw["noise_std"] = v
    if "noise_dt" in raw:
        kw["noise_dt"] = _positive(raw["noise_dt"], f"{where}.noise_dt")
    if "seed" in raw:
        seed = raw["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ModelError("must be a non-negative integer", field=f"{where}.seed")
        kw["seed"] = seed
    return Disturbance(**kw)
