"""Disturbance models (#22): the linear exosystem ξ̇ = A ξ, w = C ξ that generates a disturbance.

A model file gives one ``[disturbance_model]`` table (a scalar model) or one
``[disturbance_model.NAME]`` table per disturbance (a vector model; a disturbance left out keeps
today's bounded-rate observer), each with a ``kind``:

* ``bounded_rate`` (the default): Chen & Guo (2004), only |ẇ| ≤ wd is known (A = 0, C = 1);
* ``polynomial`` of ``order`` r = 1..8: w a polynomial in t of degree r − 1 (A the r×r shift,
  ones above the diagonal, C = [1, 0, ..., 0]); order 1 is the bounded-rate observer itself;
* ``harmonic``: sinusoids of the known ``frequencies`` (rad/s, each > 0) with unknown amplitude
  and phase, plus a constant mode unless ``constant = false`` (A = diag(0, [[0, ω], [−ω, 0]],
  ...), C = [1, 1, 0, ...]);
* ``exosystem``: ``A`` (s×s) and ``C`` (1×s) given, numbers or expressions over the parameters.

The pair (A, C) must be observable at the parameter values (else the observer cannot estimate
ξ).  The exosystem observer's gain K is chosen in ``[observer]`` by ``bandwidth`` (every pole of
A − K n C at −λ), ``poles`` or ``K`` itself (:mod:`dobc_sym.design.exosystem` designs it).  This
module reads and checks the models (the Python API's ``disturbance_model=`` and the model file
alike) and writes them back for ``to_toml``; it never parses a string itself (the model file's
expressions come through :func:`dobc_sym.model.parse.parse_expression` in model/toml.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import sympy as sp

from ..errors import ModelError
from .fields import expr, finite_number, sequence

KINDS = ("bounded_rate", "polynomial", "harmonic", "exosystem")
#: the keys a [disturbance_model] table may hold, by kind
KEYS = {"bounded_rate": ("kind",), "polynomial": ("kind", "order"),
        "harmonic": ("kind", "frequencies", "constant"), "exosystem": ("kind", "A", "C")}
MAX_ORDER = 8
MAX_FREQUENCIES = 8
MAX_SIZE = 17          # the largest exosystem: 8 frequencies and a constant mode


@dataclass(frozen=True)
class DisturbanceModel:
    """One disturbance's exosystem ξ̇ = A ξ, w = C ξ (module docstring); build it with
    :func:`polynomial`, :func:`harmonic`, :func:`exosystem` or
    ``DisturbanceModel("bounded_rate")``."""

    kind: str = "bounded_rate"
    order: int | None = None            # polynomial
    frequencies: tuple = ()             # harmonic (rad/s)
    constant: bool = True               # harmonic: a constant mode too
    A: Any = None                       # exosystem: s×s (given; built for the other kinds)
    C: Any = None                       # exosystem: 1×s

    @property
    def size(self) -> int:
        """s, the dimension of ξ."""
        return self.matrices()[0].rows

    @property
    def classic(self) -> bool:
        """The bounded-rate observer of Chen & Guo: A = 0, C = 1."""
        return self.kind == "bounded_rate" or self.kind == "polynomial" and self.order == 1

    def matrices(self) -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]:
        """(A, C) exactly (parameters left as symbols for an exosystem)."""
        if self.kind == "exosystem":
            return self.A, self.C
        if self.kind == "harmonic":
            blocks = [sp.zeros(1, 1)] if self.constant else []
            blocks += [sp.Matrix([[0, w], [-w, 0]]) for w in self.frequencies]
            c = ([1] if self.constant else []) + [1, 0] * len(self.frequencies)
            return sp.ImmutableMatrix(sp.diag(*blocks)), sp.ImmutableMatrix([c])
        r = 1 if self.kind == "bounded_rate" else self.order
        shift = sp.Matrix(r, r, lambda i, j: 1 if j == i + 1 else 0)
        return sp.ImmutableMatrix(shift), sp.ImmutableMatrix([[1] + [0] * (r - 1)])

    def modes(self) -> tuple:
        """The modelled frequencies (rad/s), 0 for a constant mode (harmonic models; the
        others: the constant mode of a polynomial, none for a general exosystem)."""
        if self.kind == "harmonic":
            return ((sp.Integer(0),) if self.constant else ()) + tuple(self.frequencies)
        return () if self.kind == "exosystem" else (sp.Integer(0),)

    def table(self) -> dict:
        """The model file's table of this model (A and C as matrices: model/write.py prints
        their entries)."""
        out: dict[str, Any] = {"kind": self.kind}
        if self.kind == "polynomial":
            out["order"] = self.order
        elif self.kind == "harmonic":
            out["frequencies"] = list(self.frequencies)
            if not self.constant:
                out["constant"] = False
        elif self.kind == "exosystem":
            out.update(A=self.A, C=self.C)
        return out


def polynomial(order: int) -> DisturbanceModel:
    """w a polynomial in t of degree ``order`` − 1 (1 a constant, 2 a ramp, ...)."""
    return DisturbanceModel("polynomial", order=order)


def harmonic(frequencies, constant: bool = True) -> DisturbanceModel:
    """Sinusoids of the given ``frequencies`` (rad/s), plus a constant mode if ``constant``."""
    return DisturbanceModel("harmonic", frequencies=tuple(frequencies), constant=constant)


def exosystem(A, C) -> DisturbanceModel:
    """A general exosystem ξ̇ = A ξ, w = C ξ (numbers or expressions over the parameters)."""
    return DisturbanceModel("exosystem", A=A, C=C)


def read_models(raw: Any, disturbances: tuple, parameters: Mapping) -> tuple | None:
    """The models of ``disturbance_model=`` (a :class:`DisturbanceModel` or a table for a
    scalar model; a mapping disturbance name or Symbol -> model or table for a vector one),
    one per disturbance, checked; None when every disturbance keeps the bounded-rate observer
    (order 1 included: it is that observer)."""
    if raw is None:
        return None
    if isinstance(raw, (tuple, list)) and all(isinstance(m, DisturbanceModel) for m in raw):
        if len(raw) != len(disturbances):      # a validated system's own models, by position
            raise ModelError(f"has {len(raw)} models, expected {len(disturbances)} (one per "
                             "disturbance)", field="disturbance_model")
        models = _per_disturbance(dict(zip(disturbances, raw)), disturbances, parameters)
    elif len(disturbances) == 1 and _one_table(raw):
        models = (read_model(raw, "disturbance_model", parameters),)
    else:
        models = _per_disturbance(raw, disturbances, parameters)
    return None if all(m.classic for m in models) else models


def _one_table(raw: Any) -> bool:
    """A single model (a scalar model's table), not one table per disturbance."""
    return isinstance(raw, DisturbanceModel) or isinstance(raw, Mapping) and (
        "kind" in raw or not any(isinstance(v, (Mapping, DisturbanceModel))
                                 for v in raw.values()))


def _per_disturbance(raw: Any, disturbances: tuple, parameters: Mapping) -> tuple:
    """One model per disturbance from a mapping name or Symbol -> model or table (the
    disturbances it leaves out keep the bounded-rate observer)."""
    if not isinstance(raw, Mapping):
        raise ModelError("must be a table of one disturbance model per disturbance "
                         "([disturbance_model.NAME])", field="disturbance_model")
    by_name = {w.name: w for w in disturbances}
    given = {}
    for key, table in raw.items():
        name = key.name if isinstance(key, sp.Symbol) else key
        if name not in by_name:
            raise ModelError(f"{str(name)!r} is not a disturbance (known: "
                             f"{', '.join(by_name)})", field="disturbance_model")
        given[name] = read_model(table, f"disturbance_model.{name}", parameters)
    return tuple(given.get(w.name, DisturbanceModel()) for w in disturbances)


def read_model(raw: Any, where: str, parameters: Mapping) -> DisturbanceModel:
    """One disturbance model from a :class:`DisturbanceModel` or its table, checked."""
    if isinstance(raw, DisturbanceModel):
        raw = {"kind": raw.kind, "order": raw.order, "frequencies": raw.frequencies,
               "constant": raw.constant, "A": raw.A, "C": raw.C}
        raw = {k: v for k, v in raw.items() if k in KEYS.get(raw["kind"], ("kind",))}
    if not isinstance(raw, Mapping):
        raise ModelError("must be a table with a kind", field=where)
    kind = raw.get("kind", "bounded_rate")
    if kind not in KINDS:
        raise ModelError(f"unknown kind {kind!r} (known: {', '.join(KINDS)})",
                         field=f"{where}.kind")
    for key in raw:
        if key not in KEYS[kind]:
            raise ModelError(f"unknown key {str(key)!r} for kind {kind!r} (known: "
                             f"{', '.join(KEYS[kind])})", field=where)
    if kind == "polynomial":
        model = DisturbanceModel(kind, order=_order(raw.get("order"), f"{where}.order"))
    elif kind == "harmonic":
        model = _harmonic(raw, where)
    elif kind == "exosystem":
        model = _exosystem(raw, where, parameters)
    else:
        model = DisturbanceModel()
    check_observable(model, parameters, where)
    return model


def _order(raw: Any, where: str) -> int:
    if raw is None:
        raise ModelError("missing (1 = constant, 2 = ramp, ...)", field=where)
    if isinstance(raw, bool) or not isinstance(raw, int) and not (
            isinstance(raw, sp.Integer)):
        raise ModelError(f"must be an integer from 1 to {MAX_ORDER}, not {raw!r}", field=where)
    if not 1 <= int(raw) <= MAX_ORDER:
        raise ModelError(f"must be from 1 to {MAX_ORDER}, not {int(raw)}", field=where)
    return int(raw)


def _harmonic(raw: Mapping, where: str) -> DisturbanceModel:
    if "frequencies" not in raw:
        raise ModelError("missing (rad/s, one or more)", field=f"{where}.frequencies")
    items = sequence(raw["frequencies"], f"{where}.frequencies", kind="numbers")
    if not items:
        raise ModelError("must list at least one frequency", field=f"{where}.frequencies")
    if len(items) > MAX_FREQUENCIES:
        raise ModelError(f"more than {MAX_FREQUENCIES} frequencies",
                         field=f"{where}.frequencies")
    freqs = []
    for i, v in enumerate(items):
        at = f"{where}.frequencies[{i}]"
        try:
            w = finite_number(v, "a frequency")
        except ModelError as exc:
            raise exc.located(field=at) from None
        if not w > 0:
            raise ModelError(f"must be positive (rad/s), not {w}", field=at)
        if w in freqs:
            raise ModelError(f"{w} is listed twice: (A, C) would not be observable", field=at)
        freqs.append(w)
    constant = raw.get("constant", True)
    if not isinstance(constant, bool):
        raise ModelError(f"must be true or false, not {constant!r}", field=f"{where}.constant")
    return DisturbanceModel("harmonic", frequencies=tuple(freqs), constant=constant)


def _exosystem(raw: Mapping, where: str, parameters: Mapping) -> DisturbanceModel:
    for key in ("A", "C"):
        if key not in raw:
            raise ModelError("missing (an exosystem gives A and C)", field=f"{where}.{key}")
    A = _matrix(raw["A"], f"{where}.A", parameters)
    if A.rows != A.cols:
        raise ModelError(f"must be square, not {A.rows}x{A.cols}", field=f"{where}.A")
    if A.rows > MAX_SIZE:
        raise ModelError(f"larger than {MAX_SIZE}x{MAX_SIZE}", field=f"{where}.A")
    C = _matrix(raw["C"], f"{where}.C", parameters)
    if C.shape != (1, A.rows):
        raise ModelError(f"must be 1x{A.rows} (one row, one entry per column of A), not "
                         f"{C.rows}x{C.cols}", field=f"{where}.C")
    return DisturbanceModel("exosystem", A=A, C=C)


def _matrix(raw: Any, where: str, parameters: Mapping) -> sp.ImmutableMatrix:
    """A matrix of numbers or expressions over the parameters, as rows."""
    if isinstance(raw, sp.MatrixBase):
        raw = raw.tolist()
    rows = sequence(raw, where, kind="rows")
    if not rows or not all(isinstance(r, (list, tuple)) for r in rows):
        raise ModelError("must be a list of rows, e.g. [[0, 1], [-4, 0]]", field=where)
    width = len(rows[0])
    if not width or any(len(r) != width for r in rows):
        raise ModelError("every row must have the same (non-zero) number of entries",
                         field=where)
    out = sp.ImmutableMatrix([[expr(e, f"{where}[{i}][{j}]") for j, e in enumerate(r)]
                              for i, r in enumerate(rows)])
    extra = out.free_symbols - set(parameters)
    if extra:
        raise ModelError(f"may use the parameters only, not {', '.join(sorted(map(str, extra)))}",
                         field=where)
    return out


def at_values(m: sp.MatrixBase, parameters: Mapping) -> sp.ImmutableMatrix:
    """``m`` with the parameters at their (exact) values."""
    return sp.ImmutableMatrix(m.xreplace(dict(parameters)))


def check_observable(model: DisturbanceModel, parameters: Mapping, where: str) -> None:
    """(A, C) observable at the parameter values: rank [C; CA; ...; CA^(s−1)] = s (exact)."""
    A, C = (at_values(m, parameters) for m in model.matrices())
    rows, row = [], C
    for _ in range(A.rows):
        rows.append(row)
        row = row * A
    if sp.Matrix.vstack(*rows).rank() < A.rows:
        raise ModelError("(A, C) is not observable at the parameter values: the observer "
                         "could not estimate every mode of the exosystem", field=where)


def parsed_tables(raw: Mapping, parse) -> Mapping:
    """A model file's [disturbance_model] with the entries of each exosystem's A and C parsed
    by ``parse(text, where)`` (the model's whitelist parser over the parameters); every other
    value is left as read, for :func:`read_models` to check."""
    def one(table: Any, where: str) -> Any:
        if not isinstance(table, Mapping) or table.get("kind") != "exosystem":
            return table
        out = dict(table)
        for key in ("A", "C"):
            rows = table.get(key)
            if isinstance(rows, list) and all(isinstance(r, list) for r in rows):
                out[key] = [[parse(e, f"{where}.{key}[{i}][{j}]") for j, e in enumerate(r)]
                            for i, r in enumerate(rows)]
        return out
    if _one_table(raw):
        return one(raw, "disturbance_model")
    return {k: one(v, f"disturbance_model.{k}") for k, v in raw.items()}

def observer_fields(system, raw_model: Any) -> dict:
    """The system's disturbance model and the exosystem observer's gain options, checked:
    ``disturbance_model`` (None: today's observer, whose [observer] rules the system checks
    itself), ``observer_poles`` (one tuple per disturbance) and ``observer_gain`` (K, S×q).
    A scalar model of order 1 given poles [−λ] or K [k] is today's observer with bandwidth λ
    or p0 = k (the same design, byte for byte)."""
    models = read_models(raw_model, system.disturbances, system.parameters)
    given_poles, given_k = system.observer_poles, system.observer_gain
    if models is None and raw_model is not None and (given_poles is not None or
                                                      given_k is not None):
        if len(system.disturbances) == 1:
            return _classic_gain(system, given_poles, given_k)
        models = tuple(DisturbanceModel() for _ in system.disturbances)
    if models is None:
        if given_poles is not None or given_k is not None:
            raise ModelError("poles and K choose the gain of an exosystem observer: give a "
                             "[disturbance_model] too (or p0, bandwidth for today's observer)",
                             field="observer.poles" if given_poles is not None else "observer.K")
        return {"disturbance_model": None, "observer_poles": None, "observer_gain": None}
    chosen = [k for k, v in (("bandwidth", system.bandwidth), ("poles", given_poles),
                             ("K", given_k)) if v is not None]
    for key in ("p0", "error_bound"):
        if getattr(system, key) is not None:
            raise ModelError(f"{key} is for the bounded-rate observer; an exosystem observer "
                             "takes bandwidth, poles or K", field=f"observer.{key}")
    if len(chosen) != 1:
        raise ModelError("give one of bandwidth (every pole at -bandwidth), poles or K for "
                         "the exosystem observer" + (f", not {' and '.join(chosen)}"
                                                     if chosen else ""), field="observer")
    sizes = [m.size for m in models]
    out = {"disturbance_model": models, "observer_poles": None, "observer_gain": None,
           "bandwidth": None if system.bandwidth is None else
           _number(system.bandwidth, "observer.bandwidth", positive=True)}
    if given_poles is not None:
        out["observer_poles"] = _poles(given_poles, sizes)
    if given_k is not None:
        out["observer_gain"] = _gain(given_k, sum(sizes), len(sizes))
    return out


def _classic_gain(system, given_poles, given_k) -> dict:
    """Order 1 of a scalar model: poles [−λ] is bandwidth λ, K [k] is p0 = k."""
    given = [k for k in ("p0", "bandwidth", "error_bound") if getattr(system, k) is not None]
    given += [k for k, v in (("poles", given_poles), ("K", given_k)) if v is not None]
    if len(given) > 1:
        raise ModelError(f"give one of p0, bandwidth, poles and K, not {' and '.join(given)}",
                         field="observer")
    cleared = {"disturbance_model": None, "observer_poles": None, "observer_gain": None}
    if given_k is not None:
        return {**cleared, "p0": _gain(given_k, 1, 1)[0, 0]}
    (pole,), = _poles(given_poles, [1])
    if sp.im(pole) != 0:
        raise ModelError(f"a first-order observer has one real pole, not {pole}",
                         field="observer.poles")
    return {**cleared, "bandwidth": -pole}


def _poles(raw: Any, sizes: list) -> tuple:
    """One list of poles per disturbance (a scalar model: one list), each of its model's size."""
    from .poles import poles as read_poles
    rows = sequence(raw, "observer.poles", kind="poles")
    if len(sizes) > 1 or rows and isinstance(rows[0], (list, tuple)):
        if len(rows) != len(sizes) or not all(isinstance(r, (list, tuple)) for r in rows):
            raise ModelError(f"must be {len(sizes)} lists of poles, one per disturbance",
                             field="observer.poles")
    else:
        rows = [rows]
    out = []
    for k, (row, s) in enumerate(zip(rows, sizes)):
        where = "observer.poles" + (f"[{k}]" if len(sizes) > 1 else "")
        got = read_poles(list(row), where)
        if len(got) != s:
            raise ModelError(f"has {len(got)} poles, expected {s} (the size of the "
                             "disturbance model)", field=where)
        out.append(got)
    return tuple(out)


def _gain(raw: Any, size: int, q: int) -> sp.ImmutableMatrix:
    """K: S numbers (a scalar model) or S rows of q numbers."""
    if isinstance(raw, sp.MatrixBase):
        raw = raw.tolist()
    items = sequence(raw, "observer.K", kind="numbers")
    if q == 1 and not any(isinstance(v, (list, tuple)) for v in items):
        items = [[v] for v in items]
    if len(items) != size or any(not isinstance(r, (list, tuple)) or len(r) != q
                                 for r in items):
        shape = f"{size} numbers" if q == 1 else f"{size} rows of {q} numbers"
        raise ModelError(f"must be {shape} (one row per exosystem state)", field="observer.K")
    return sp.ImmutableMatrix([[_number(v, f"observer.K[{i}]" + (f"[{j}]" if q > 1 else ""))
                                for j, v in enumerate(r)] for i, r in enumerate(items)])


def _number(v: Any, where: str, positive: bool = False) -> sp.Expr:
    try:
        return finite_number(v, "the value", positive=positive)
    except ModelError as exc:
        raise exc.located(field=where) from None

__all__ = ["DisturbanceModel", "KINDS", "MAX_ORDER", "at_values", "check_observable",
           "exosystem", "harmonic", "observer_fields", "polynomial", "read_model",
           "read_models"]
