"""Uncertain parameters (#23 item 1): a parameter's nominal value and the range the true plant's
value may take.

A model file writes ``m = { value = 1.0, range = [0.8, 1.2] }`` in ``[parameters]`` (a plain
number stays a plain number: no range); the Python API takes the same mapping
(``parameters={m: {"value": 1.0, "range": (0.8, 1.2)}}``).  The design uses the value; the
ranges are the box over which the true plant may lie: the robust analysis
(:mod:`dobc_sym.robust`) and the lumped disturbance (:mod:`dobc_sym.design.lumped`) read it,
and the true plant of a run (``[simulation] plant``, ``simulate(plant=...)``) is checked
against it by :func:`check_plant`.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import ModelError
from .fields import finite_number

#: the keys of an uncertain parameter's table
KEYS = ("value", "range")


def split(raw: Any, what: str) -> tuple[Any, tuple | None]:
    """(the value, the (lower, upper) range or None) of one parameter entry: a number, or a
    mapping {value, range}; the value must lie in the range, whose lower bound is below its
    upper one.  Errors name ``what`` (the parameter; "" when the caller locates them)."""
    at = f"{what}: " if what else ""
    if not isinstance(raw, Mapping):
        return finite_number(raw, what or "value"), None
    unknown = [k for k in raw if k not in KEYS]
    if unknown:
        raise ModelError(f"{at}unknown key {str(unknown[0])[:40]!r} (known: value, range)")
    if "value" not in raw:
        raise ModelError(f"{at}give its value (the nominal one the design uses)")
    value = finite_number(raw["value"], f"{what} value".strip())
    if "range" not in raw:
        return value, None
    bounds = raw["range"]
    if hasattr(bounds, "tolist"):
        bounds = bounds.tolist()
    if isinstance(bounds, (str, bytes, Mapping)) or not hasattr(bounds, "__len__") \
            or len(bounds) != 2:
        raise ModelError(f"{at}range must be [lower, upper]")
    lo, hi = (finite_number(b, f"{what} range".strip()) for b in bounds)
    if not lo < hi:
        raise ModelError(f"{at}range lower bound {float(lo):g} is not below its upper bound "
                         f"{float(hi):g}")
    if not lo <= value <= hi:
        raise ModelError(f"{at}value {float(value):g} is outside its range [{float(lo):g}, "
                         f"{float(hi):g}]")
    return value, (lo, hi)


def split_all(parameters: Mapping, symbol) -> tuple[dict, dict]:
    """({symbol: value}, {symbol: (lower, upper)}) of a ``parameters`` mapping (keys made
    symbols by ``symbol``), in order; only the uncertain parameters have a range."""
    values, ranges = {}, {}
    for k, v in dict(parameters).items():
        sym = symbol(k)
        values[sym], rng = split(v, f"parameter {sym}")
        if rng is not None:
            ranges[sym] = rng
    return values, ranges


def box(system) -> dict:
    """{parameter symbol: (lower, upper) floats} of the uncertain parameters, in file order."""
    return {s: (float(lo), float(hi)) for s, (lo, hi) in system.parameter_ranges.items()}


def check_plant(system, values: Mapping[str, float], prefix: str = "plant parameters: ") -> None:
    """The true plant's values by name: each a parameter of the model, within its range when
    it has one; a one-line error naming the first that is not."""
    names = {s.name: s for s in system.parameters}
    for name, value in values.items():
        if name not in names:
            raise ModelError(f"{prefix}{str(name)[:60]!r} is not a parameter of the model (its "
                             f"parameters: {', '.join(names) or 'none'})")
        rng = system.parameter_ranges.get(names[name])
        if rng is not None and not float(rng[0]) <= float(value) <= float(rng[1]):
            raise ModelError(f"{prefix}{name} = {float(value):g} is outside its range "
                             f"[{float(rng[0]):g}, {float(rng[1]):g}]")


def merged(parameters: Mapping, ranges: Mapping) -> dict:
    """``parameters`` with ``ranges`` (a system's ``parameter_ranges``: {parameter: (lower,
    upper)}, as ``dataclasses.replace`` passes it back) folded in as {value, range} entries."""
    if not ranges:
        return dict(parameters)
    out = dict(parameters)
    by_name = {str(k): k for k in out}
    for k, rng in dict(ranges).items():
        if str(k) not in by_name:
            raise ModelError(f"parameter_ranges: {str(k)[:60]!r} is not a parameter")
        key = by_name[str(k)]
        value = out[key]["value"] if isinstance(out[key], Mapping) else out[key]
        out[key] = {"value": value, "range": rng}
    return out


def plant_entries(system, raw: Any, where: str) -> tuple:
    """``[simulation] plant = { m = 1.1 }`` (or ``plant=`` of the API): the true plant's values
    that differ from the model's, as ((name, value), ...) in the given order; each a finite
    number, a parameter of the model and within its range (:func:`check_plant`)."""
    if not isinstance(raw, Mapping):
        raise ModelError("must be a table {parameter: value}", field=where)
    out = []
    try:
        for name, value in raw.items():
            out.append((str(name), float(finite_number(value, f"{str(name)[:60]}"))))
        check_plant(system, dict(out), prefix="")
    except ModelError as exc:
        raise exc.located(field=where) from None
    return tuple(out)


__all__ = ["KEYS", "box", "check_plant", "merged", "plant_entries", "split", "split_all"]
