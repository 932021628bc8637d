"""The [simulation] table of a model: what a simulation runs (t_final, x0, dt, the references
and the disturbance w(t)), validated from untrusted data into a :class:`Scenario`.

Expressions of t go through the safe whitelist parser (:mod:`dobc_sym.model.parse`); nothing
here evaluates a string.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import ModelError
from ..model.parse import number, parse_expression
from ..model.controller import derivative_name, reference_order
from ..model.keys import check_keys
from ..model.uncertain import plant_entries
from .readers import measurement_noise as _measurement_noise, plain as _plain
from .readers import positive as _positive, seed as _seed

#: the time of scenario expressions, whose only other names are the model's parameters: a
#: parameter named t makes t ambiguous there (:class:`_TimeNames`), never silently one of them
T = sp.Symbol("t", real=True)


@dataclass(frozen=True)
class Disturbance:
    """w(t): a piecewise-linear table (held constant beyond its ends) or an expression of t,
    plus optional seeded Gaussian noise (sampled every ``noise_dt``, interpolated linearly).
    A vector model's scenario holds one per disturbance; ``stream`` (its index) then draws
    each disturbance's noise from its own generator, seeded (seed, stream)."""

    table_t: tuple = ()
    table_w: tuple = ()
    expression: sp.Expr | None = None
    noise_std: float = 0.0
    noise_dt: float | None = None
    seed: int = 0
    stream: int | None = None


@dataclass(frozen=True)
class LadrcOptions:
    """[simulation] ladrc: the linear ADRC's tuning (None: the default, :mod:`~.baselines`)."""

    observer_bandwidth: float | None = None
    controller_bandwidth: float | None = None
    b0: float | None = None


@dataclass(frozen=True)
class Scenario:
    t_final: float = 10.0
    x0: tuple = ()
    dt: float = 0.01
    references: tuple = ()                 # one expression of t per controller reference
    disturbance: Any = field(default_factory=Disturbance)   # a tuple of q for vector models
    rtol: float = 1e-8
    atol: float = 1e-10
    noise: tuple = ()                      # measurement noise: one std per state, () for none
    seed: int = 0                          # the measurement noise's seed (:mod:`.noise`)
    plant: tuple = ()    # the true plant's parameters that differ: ((name, value), ...) (#23)
    compare: tuple = ()                    # the laws compared with the DOBC (#24 item 7)
    ladrc: LadrcOptions = field(default_factory=LadrcOptions)


# the grid of a run is held whole (states, estimate, input, error of both runs, and the CSV):
# refuse a scenario above this many samples before anything is allocated
DEFAULT_MAX_SAMPLES = 200_000

FIELDS = ("t_final", "x0", "dt", "references", "disturbance", "rtol", "atol", "noise", "seed")
FIELDS += ("compare", "ladrc")             # the baselines of #24 item 7 (:func:`_compare`)
FIELDS += ("plant",)                       # the true plant's parameters (#23)
#: the laws ``compare`` may list (α alone is always run: the summary's *_without_observer)
LAWS = ("baseline", "pid", "ladrc")


class _Where:
    """How a field is named in errors: ``simulation.disturbance.t`` for a model file's table,
    ``disturbance['t']`` for an argument of the Python API (``disturbance=`` at the top)."""

    def __init__(self, api: bool):
        self.api = api

    def top(self, key: str) -> str:
        return f"{key}=" if self.api else f"simulation.{key}"

    def sub(self, where: str, key) -> str:
        base = where.rstrip("=")
        if isinstance(key, int):
            return f"{base}[{key}]"
        return f"{base}[{key!r}]" if self.api else f"{base}.{key}"


TABLE, API = _Where(False), _Where(True)


def scenario_from_table(system, table: Mapping | None) -> Scenario:
    """Validate a model's [simulation] table (untrusted data) into a :class:`Scenario`."""
    table = dict(table or {})
    check_keys(table, FIELDS, "simulation")
    try:
        return Scenario(**_fields(system, table, TABLE, defaults=True))
    except ModelError as exc:
        raise exc.located(source=system.source) from None


def scenario_for(design, scenario: Scenario | None = None, overrides: Mapping | None = None
                 ) -> Scenario:
    """``scenario``, else the model's [simulation] table, with single fields replaced by
    ``overrides`` (t_final, x0, dt, references, disturbance, rtol, atol, compare, ladrc), each
    in a form the [simulation] table takes (``disturbance`` also a :class:`Disturbance`,
    expressions also sympy expressions of ``t``) and validated like it; errors name the
    argument (``x0=``).
    A vector model's ``disturbance`` is a table {t, one list or expression per disturbance
    name, noise_std, noise_dt, seed} or a tuple of one :class:`Disturbance` per disturbance."""
    if scenario is None:
        scenario = scenario_from_table(design.system, design.system.simulation)
        note = defaults_note(design.system, set(overrides or ()))
        if note:
            warnings.warn(note, DefaultScenarioWarning, stacklevel=3)
    if overrides:
        for k in overrides:
            if k not in FIELDS:
                raise ModelError(f"unknown argument {k}= (known: {', '.join(FIELDS)})")
        scenario = replace(scenario, **_fields(design.system, overrides, API, defaults=False))
    return scenario


class DefaultScenarioWarning(UserWarning):
    """A simulation ran defaults the caller did not choose: the model has no [simulation]
    table and the call gave no scenario (#24 item 8)."""


def defaults_note(system, given: set, spelled: Mapping | None = None) -> str | None:
    """What a run of ``system`` without a [simulation] table takes by default, the fields in
    ``given`` excepted (None when the model has the table or every default is overridden);
    ``spelled`` names how the caller sets a field (the command's flags), else ``field=``."""
    if system.simulation is not None:
        return None
    d = Scenario()
    parts = [(k, text) for k, text in (
        ("t_final", f"for t_final = {d.t_final:g} s"), ("x0", "from x0 = 0"),
        ("dt", f"at dt = {d.dt:g} s"), ("references", "with every reference 0"),
        ("disturbance", "with no disturbance (w = 0)")) if k not in given]
    if not parts:
        return None
    ways = [(spelled or {}).get(k, f"{k}=") for k, _ in parts if spelled is None or k in spelled]
    return ("the model has no [simulation] table: simulating " + ", ".join(t for _, t in parts)
            + " (give a [simulation] table" + ("" if spelled is not None else ", a scenario")
            + "".join(f", {w}" for w in ways) + ")")


def check_size(scenario: Scenario, max_samples: int, *, dt: float | None = None) -> int:
    """The number of samples of ``scenario``'s grid (at ``dt`` if given, else its own), checked
    against ``max_samples`` before anything is allocated; the disturbance's noise grid too."""
    if isinstance(max_samples, bool) or not isinstance(max_samples, int) or max_samples < 2:
        raise ModelError(f"max_samples must be an integer of at least 2, not {max_samples!r}")
    grids = [("t_final/dt", scenario.dt if dt is None else dt)]
    for noise in components(scenario):
        if noise.noise_std > 0:
            grids.append(("t_final/noise_dt", noise.noise_dt or scenario.dt))
    count = 0
    for what, step in grids:
        ratio = scenario.t_final / step
        if not ratio + 1 <= max_samples:  # also catches inf and nan
            raise ModelError(f"{what} = {scenario.t_final:g}/{step:g} gives {ratio + 1:.4g} "
                             f"samples, more than the limit of {max_samples} (raise it with "
                             "max_samples= or --max-samples)")
        count = count or max(1, int(round(ratio))) + 1
    return count


def _fields(system, table: Mapping, where: _Where, *, defaults: bool) -> dict:
    """The Scenario fields of ``table`` (untrusted); ``defaults`` fills x0, the references and
    the disturbance when absent (a model file), else only the given fields are returned."""
    n = len(system.states)
    names = _TimeNames({s.name: s for s in system.parameters})
    kw: dict[str, Any] = {}
    for k in ("t_final", "dt", "rtol", "atol"):
        if k in table:
            kw[k] = _positive(_plain(table[k]), where.top(k))
    if "plant" in table:
        kw["plant"] = plant_entries(system, table["plant"], where.top("plant"))
    if "x0" in table or defaults:
        kw["x0"] = _x0(table.get("x0", [0.0] * n), n, where.top("x0"))
    if "references" in table or defaults:
        kw["references"] = _references(system, table.get("references", {}), names, where)
    if "noise" in table:
        kw["noise"] = _measurement_noise(system, table["noise"], where.top("noise"))
    if "seed" in table:
        kw["seed"] = _seed(table["seed"], where.top("seed"))
    if "disturbance" in table or defaults:
        raw = table.get("disturbance", {})
        if system.is_vector:
            kw["disturbance"] = _vector_disturbance(system, raw, names, where)
        else:
            kw["disturbance"] = raw if isinstance(raw, Disturbance) else _disturbance(
                raw, names, where, system.disturbance.name)
    kw.update(_compare(table, where))
    return kw


def _compare(table: Mapping, where: _Where) -> dict:
    """``compare`` (a list of :data:`LAWS`, each once) and ``ladrc`` (a table of positive
    observer_bandwidth and controller_bandwidth, a non-zero b0), those given."""
    kw: dict[str, Any] = {}
    if "compare" in table:
        at, raw = where.top("compare"), _plain(table["compare"])
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
            raise ModelError(f"must be a list of laws ({', '.join(LAWS)})", field=at)
        for i, law in enumerate(raw):
            if not isinstance(law, str) or law not in LAWS:
                raise ModelError(f"{law!r} is not a law to compare (known: {', '.join(LAWS)})",
                                 field=where.sub(at, i))
            if law in raw[:i]:
                raise ModelError(f"{law!r} is listed twice", field=where.sub(at, i))
        kw["compare"] = tuple(raw)
    if "ladrc" in table:
        at, raw = where.top("ladrc"), _plain(table["ladrc"])
        keys = ("observer_bandwidth", "controller_bandwidth", "b0")
        if not isinstance(raw, Mapping):
            raise ModelError(f"must be a table with {', '.join(keys)}", field=at)
        check_keys(raw, keys, at)
        opts = {k: _positive(_plain(raw[k]), where.sub(at, k)) for k in keys[:2] if k in raw}
        if "b0" in raw:     # u = (u0 − ẑ_(r+1))/b0
            opts["b0"] = float(number(_plain(raw["b0"]), what=where.sub(at, "b0")))
            if opts["b0"] == 0:
                raise ModelError("must not be zero", field=where.sub(at, "b0"))
        kw["ladrc"] = LadrcOptions(**opts)
    return kw


class _TimeNames(dict):
    """The names of a scenario expression: the model's parameters and the time ``t``.  A model
    whose parameter is named ``t`` keeps it, and ``t`` is then ambiguous in these expressions:
    using it is an error that says so, never a silent choice of one of the two."""

    def __init__(self, params: Mapping):
        super().__init__(params)
        self.clash = "t" in params
        self["t"] = T

    def __getitem__(self, name: str):
        if name == "t" and self.clash:
            raise ModelError("'t' is ambiguous: it is the time in a scenario expression and "
                             "the model declares a parameter named t (rename the parameter "
                             "to use the time)")
        return super().__getitem__(name)


def components(scenario: Scenario) -> tuple:
    """The scenario's disturbances, one :class:`Disturbance` each (one for a scalar model)."""
    d = scenario.disturbance
    return d if isinstance(d, tuple) else (d,)


def _references(system, raw: Any, names: Mapping, where: _Where) -> tuple:
    top = where.top("references")
    if not isinstance(raw, Mapping):
        raise ModelError("must be a table: reference name = expression of t", field=top)
    ref_names = [r.name for r in system.references]
    for k in raw:
        if k not in ref_names:
            known = ", ".join(ref_names) or "none"
            raise ModelError(f"{k!r} is not a reference of the controller (references: {known})",
                             field=top)
    given = {r: _time_expr(_not_table(raw[r], where.sub(top, r)), names, where.sub(top, r))
             for r in ref_names if r in raw}
    orders = {r: reference_order(r, set(ref_names)) or (r, 0) for r in ref_names}
    return tuple(given[r] if r in given else _derived_reference(r, given, orders, top)
                 for r in ref_names)


def _not_table(raw: Any, where: str) -> Any:
    """A reference is an expression of t, never a table (#24 item 1): a tracking law needs its
    derivatives, and a piecewise-linear table's are steps (its slopes) and impulses, which
    would be taken as zero at every order above the first — refused, never a silent zero."""
    value = _plain(raw)
    if isinstance(value, (Mapping, list, tuple)):
        raise ModelError(f"expected an expression string, not {type(value).__name__}: a "
                         "reference is an expression of t, not a table: a tracking law "
                         "needs its derivatives, and a piecewise-linear table has none above "
                         "its slopes (write it as an expression of t; its derivatives are "
                         "then exact)", field=where)
    return raw


def nearest_derivative(base: str, order: int, given: Mapping, field: str) -> sp.Expr | None:
    """The ``order``-th derivative of the reference ``base``: the exact time derivative of the
    nearest lower one in ``given`` (``base`` itself at worst), None when none is; a derivative
    that jumps (a Dirac impulse where a lower one steps) is an error located at ``field``."""
    name = derivative_name(base, order)
    for k in range(order - 1, -1, -1):
        lower = derivative_name(base, k) if k else base
        if lower in given:
            derived = sp.diff(given[lower], T, order - k)
            if derived.has(sp.DiracDelta):
                raise ModelError(f"{name} is not given, and the derivative of {lower} = "
                                 f"{given[lower]} jumps (a Dirac impulse where it has a step): "
                                 f"give {name}", field=field)
            return derived
    return None


def _derived_reference(name: str, given: Mapping, orders: Mapping, top: str) -> sp.Expr:
    """A reference the scenario does not give (``orders``: each reference's (base, k), k-th
    derivative of base).  A derivative (yd_dot, yd_ddot, ... of yd) is the exact time derivative
    of the nearest lower one given — never a silent 0 under a given reference (#20).  With none
    of its lower ones given the reference is 0, and so are the ones above it, consistently —
    unless one of those is given, which a 0 here would contradict: an error."""
    base, order = orders[name]
    derived = nearest_derivative(base, order, given, top)
    if derived is not None:
        return derived
    higher = [r for r in given if orders[r][0] == base and orders[r][1] > order]
    if higher:
        raise ModelError(f"gives {', '.join(higher)} but not {name}: give {name} (the "
                         "derivatives not given are then derived from it)", field=top)
    return sp.Integer(0)


def _x0(raw: Any, n: int, where: str) -> tuple:
    raw = _plain(raw)
    if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
        raise ModelError(f"must be a list of {n} numbers", field=where)
    if len(raw) != n:
        raise ModelError(f"has {len(raw)} entries, expected {n} (one per state)", field=where)
    return tuple(float(number(_plain(v), what=f"{where.rstrip('=')}[{i}]"))
                 for i, v in enumerate(raw))


def _time_expr(raw: Any, names: Mapping, where: str) -> sp.Expr:
    if isinstance(raw, sp.Basic):  # from the Python API: through the same whitelist, by name
        raw = str(raw)
    try:
        return parse_expression(_plain(raw), names)
    except ModelError as exc:
        raise exc.located(field=where) from None


def _numbers(raw: Any, where: str) -> list[float]:
    return [float(number(_plain(v), what=f"{where}[{i}]")) for i, v in enumerate(raw)]


def _value_key(raw: Mapping, name: str, where: str) -> str:
    """The key of a scalar table's values: ``w`` (the paper's name) or the model's name for
    the disturbance (``F = [...]``, as a vector model's table names each one), not both; a
    disturbance named like one of the table's own keys (``seed``, ...) uses ``w``."""
    if name not in ("w", "expression", "noise_std", "noise_dt", "seed") and name in raw:
        for other in ("w", "expression"):
            if other in raw:
                raise ModelError(f"give {name} or {other}, not both ({name} is the model's "
                                 "name for w)", field=where)
        return name
    return "w"


def _disturbance(raw: Any, names: Mapping, at: _Where, name: str = "w") -> Disturbance:
    """w(t) of a scalar model: an expression, or a table with t and the values under ``w`` or
    the model's disturbance name ``name`` (a list with t, or an expression of t), or
    ``expression``; noise_std, noise_dt and seed."""
    where = at.top("disturbance")
    raw = _plain(raw)
    if isinstance(raw, (int, float, str, sp.Basic)) and not isinstance(raw, bool):
        return Disturbance(expression=_time_expr(raw, names, where))
    if not isinstance(raw, Mapping):
        raise ModelError(f"must be a table (t, {name}) or (expression), or an expression",
                         field=where)
    known = tuple(dict.fromkeys(("t", "w", name, "expression", "noise_std", "noise_dt",
                                 "seed")))
    check_keys(raw, known, where)
    key = _value_key(raw, name, where)
    kw: dict[str, Any] = {}
    value = _plain(raw.get(key))
    if key != "w" and not isinstance(value, (list, tuple)):     # F = "expression of t"
        if "t" in raw:
            raise ModelError(f"t is given but {key} is not a list", field=where)
        kw["expression"] = _time_expr(value, names, at.sub(where, key))
    elif "expression" in raw:
        if "t" in raw or "w" in raw:
            raise ModelError("give a table (t, w) or an expression, not both", field=where)
        kw["expression"] = _time_expr(raw["expression"], names, at.sub(where, "expression"))
    elif "t" in raw or key in raw:
        kw["table_t"], kw["table_w"] = _table(raw.get("t"), raw.get(key), key, where, at)
    kw.update(_noise(raw, where, at))
    return Disturbance(**kw)


def _table(ts: Any, ws: Any, key: str, where: str, at: _Where) -> tuple[tuple, tuple]:
    """(t, w) of a piecewise-linear table: non-empty lists of numbers, as long, t increasing."""
    ts, ws = _plain(ts), _plain(ws)
    if not isinstance(ts, (list, tuple)) or not isinstance(ws, (list, tuple)) or not ts:
        raise ModelError(f"t and {key} must be non-empty lists of numbers", field=where)
    if len(ts) != len(ws):
        raise ModelError(f"t has {len(ts)} entries and {key} {len(ws)}", field=where)
    tv, wv = _numbers(ts, at.sub(where, "t")), _numbers(ws, at.sub(where, key))
    for i in range(1, len(tv)):
        if not tv[i] > tv[i - 1]:
            raise ModelError(f"t is not increasing at entry {i} ({tv[i - 1]} then {tv[i]})",
                             field=at.sub(where, "t"))
    return tuple(tv), tuple(wv)


def _noise(raw: Mapping, where: str, at: _Where) -> dict:
    """noise_std, noise_dt and seed of a disturbance table, those given."""
    kw: dict[str, Any] = {}
    if "noise_std" in raw:
        v = float(number(_plain(raw["noise_std"]), what=at.sub(where, "noise_std")))
        if v < 0:
            raise ModelError("must not be negative", field=at.sub(where, "noise_std"))
        kw["noise_std"] = v
    if "noise_dt" in raw:
        kw["noise_dt"] = _positive(_plain(raw["noise_dt"]), at.sub(where, "noise_dt"))
    if "seed" in raw:
        kw["seed"] = _seed(raw["seed"], at.sub(where, "seed"))
    return kw


def _vector_disturbance(system, raw: Any, names: Mapping, at: _Where) -> tuple:
    """One :class:`Disturbance` per disturbance of a vector model from a table {t: [...], and
    per disturbance name a list (one entry per t) or an expression of t; noise_std, noise_dt,
    seed for all}; a disturbance not named is 0.  ``raw`` may also be that tuple already."""
    where = at.top("disturbance")
    ws = [w.name for w in system.disturbances]
    if isinstance(raw, tuple) and all(isinstance(d, Disturbance) for d in raw):
        if len(raw) != len(ws):
            raise ModelError(f"has {len(raw)} disturbances, expected {len(ws)} "
                             f"({', '.join(ws)})", field=where)
        return raw
    raw = _plain(raw)
    if not isinstance(raw, Mapping):
        raise ModelError(f"must be a table: t = [...] and one list or expression of t per "
                         f"disturbance ({', '.join(ws)})", field=where)
    known = ("t", *ws, "noise_std", "noise_dt", "seed")
    check_keys(raw, known, where)
    lists = [k for k in ws if isinstance(_plain(raw.get(k)), (list, tuple))]
    if "t" in raw and not lists:
        raise ModelError(f"t is given but no disturbance has a list ({', '.join(ws)})",
                         field=where)
    if lists and "t" not in raw:
        raise ModelError(f"{lists[0]} is a list: give t = [...] too", field=where)
    noise = _noise(raw, where, at)
    out = []
    for k, name in enumerate(ws):
        kw: dict[str, Any] = {"stream": k, **noise}
        if name in lists:
            kw["table_t"], kw["table_w"] = _table(raw["t"], raw[name], name, where, at)
        elif name in raw:
            value = _plain(raw[name])
            if isinstance(value, bool) or not isinstance(value, (int, float, str, sp.Basic)):
                raise ModelError("must be a list of numbers (one per t) or an expression of t",
                                 field=at.sub(where, name))
            kw["expression"] = _time_expr(value, names, at.sub(where, name))
        out.append(Disturbance(**kw))
    return tuple(out)
