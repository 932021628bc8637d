"""The plant ẋ = f(x) + g1(x)·u + g2(x)·w, y = h(x) of the paper's eq. (1), validated once.

A :class:`ControlAffineSystem` is built either from sympy objects (the Python API) or from a TOML
model file by :func:`dobc_sym.model.toml.load_model`; either way it is validated here, once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import sympy as sp

from ..cnames import is_c_prefix
from ..errors import ModelError
from . import mechanics, uncertain
from .keys import argument_of, from_file
from .controller import controller_fields
from .disturbance_model import observer_fields
from .fields import (check_symbols as _check_symbols, expr as _expr,
                     finite_number as _finite_number, gain_matrix, listed_rows, matrix_rows,
                     sequence as _sequence, signal_list, symbol as _symbol)
from .parse import check_name


MAX_STATES = 200

def check_definition_name(name: Any, declared) -> str:
    """A definition's name: a valid name that no state, parameter, input, disturbance or
    reference already has (one rule for model files and the Python API)."""
    check_name(name, what="definition")
    if name in declared:
        raise ModelError(f"the definition {name!r} shadows the declared name {name!r}")
    return name


@dataclass(frozen=True, eq=False)
class ControlAffineSystem:
    """ẋ = f(x) + g1(x)·u + g2(x)·w, y = h(x) (eq. 1), with parameter values and design options.

    Arguments are sympy objects (numbers are accepted where a constant is meant).  ``parameters``
    maps each parameter symbol to its numeric value, in order, or to {"value": v, "range":
    (lo, hi)} for an uncertain one (the design uses v; kept in ``parameter_ranges``).  ``p0`` is the observer gain, or
    ``disturbance_rate`` (wd of eq. 2) and ``error_bound`` (the wanted |w − ŵ|) choose it, or
    ``bandwidth`` λ (1/s): p0 = sign(n)·λ/n0, so the error decays at least at λ over the domain.
    ``domain`` maps states to (lower, upper) bounds.  ``alpha`` is the baseline control law
    α(x, r) over the states, parameters and ``references`` (``controller_kind`` "expression");
    or ``controller_kind="feedback_linearization"`` designs α from ``poles`` (r closed-loop
    poles, complex ones in conjugate pairs) or ``coefficients`` [c0, ..., c(r-1)] of
    s^r + c(r-1) s^(r-1) + ... + c0, for tracking the first reference (default ``yd``; its
    derivatives are the references named ``yd_dot``, ``yd_ddot``, ... where listed, else 0).
    ``equilibrium`` (one value per state; default the origin) is where the zero dynamics are
    linearised.  ``u_min``/``u_max`` (a number, or one per input; either may be absent) are the
    actuator limits the simulations and the generated code apply to u, the observer fed the
    applied input (:mod:`dobc_sym.model.controller`).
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
    bandwidth: Any = None
    nominal: Sequence[Any] | None = None  # vector models: x̄ where bandwidth designs P0
    domain: Mapping[sp.Symbol, tuple] = field(default_factory=dict)
    references: Sequence[sp.Symbol] = ()
    alpha: Any = None
    controller_kind: str | None = None
    poles: Sequence[Any] | None = None
    coefficients: Sequence[Any] | None = None
    equilibrium: Sequence[Any] | None = None
    u_min: Any = None           # actuator limits: a number, or one per input (#24 item 4)
    u_max: Any = None
    name: str = "model"
    definitions: Mapping[str, Any] = field(default_factory=dict)   # [definitions], by name
    warnings: tuple = ()                  # what reading the model found worth saying
    source: str | None = None             # the model file's path as given (never printed into outputs)
    source_sha256: str | None = None      # SHA-256 of the bytes the model was read from
    simulation: Mapping[str, Any] | None = None
    inputs: Any = None          # the m inputs (a tuple after validation; (input,) when m = 1)
    disturbances: Any = None    # the q disturbances ((disturbance,) when q = 1)
    #: the uncertain parameters' ranges {symbol: (lower, upper)} (#23: a parameter given as
    #: {"value": v, "range": (lo, hi)} in ``parameters``; :mod:`.uncertain`)
    parameter_ranges: Mapping[sp.Symbol, tuple] = field(default_factory=dict)
    #: #22: the exosystem of each disturbance (model/disturbance_model.py; None: bounded rate)
    disturbance_model: Any = None
    observer_poles: Any = None  # the exosystem observer's poles (one list per disturbance)
    observer_gain: Any = None   # or its gain K (S×q)

    def __post_init__(self) -> None:
        try:
            self._validate()
        except ModelError as exc:
            if not from_file():          # built in Python: name the argument, not the table
                exc = ModelError(exc.message, source=exc.source, field=argument_of(exc.field))
            raise exc.located(source=self.source) from None

    # -- validation: normalises every field in place (the dataclass is frozen afterwards)
    def _validate(self) -> None:
        """Each step checks and normalises its fields in place (the dataclass is frozen
        afterwards); later steps read the normalised fields of earlier ones."""
        self._put(**mechanics.plain_fields(self))     # dynamicsymbols q(t) -> q
        self._check_name()
        seen = self._declarations()
        self._definitions(seen)
        self._dynamics()
        self._observer()
        self._domain()
        self._nominal_in_domain()
        self._controller(seen)

    def _put(self, **fields) -> None:
        for key, value in fields.items():
            object.__setattr__(self, key, value)

    def _check_name(self) -> None:
        if not is_c_prefix(self.name):
            raise ModelError(f"{self.name!r} is not a C identifier", field="name")
        if len(self.name) > 48:
            raise ModelError(f"{self.name!r} is longer than 48 characters", field="name")

    def _declarations(self) -> set[str]:
        """States, parameters, input, disturbance and references; every name declared once."""
        states = tuple(_symbol(x, "state") for x in _sequence(self.states, "states",
                                                              kind="symbols"))
        if not states:
            raise ModelError("at least one state is needed", field="states")
        if len(states) > MAX_STATES:
            raise ModelError(f"more than {MAX_STATES} states", field="states")
        params, ranges = uncertain.split_all(
            uncertain.merged(self.parameters, self.parameter_ranges),
            lambda k: _symbol(k, "parameter"))
        us = self._signals("input", "inputs")
        ws = self._signals("disturbance", "disturbances")
        refs = tuple(_symbol(r, "reference") for r in _sequence(self.references,
                                                                 "controller.references",
                                                                 kind="symbols"))
        seen: set[str] = set()
        for nm in (s.name for s in (*states, *us, *ws, *params, *refs)):
            if nm in seen:
                raise ModelError(f"the name {nm!r} is declared twice")
            seen.add(nm)
        scalar = len(us) == len(ws) == 1       # the 1×1 case: represented as it always was
        u, w = (us[0], ws[0]) if scalar else (us, ws)
        self._put(states=states, parameters=MappingProxyType(params), input=u, disturbance=w,
                  parameter_ranges=MappingProxyType(ranges),
                  references=refs, inputs=us, disturbances=ws)
        return seen

    def _signals(self, one: str, many: str) -> tuple:
        """The inputs (or disturbances): ``inputs=[...]``, a list-valued ``input``, or one
        symbol.  A list-valued ``input`` beside ``inputs`` is accepted when the two agree, as
        in a validated vector system, which holds the tuple in both (``dataclasses.replace``)."""
        raw = getattr(self, many)
        given = signal_list(getattr(self, one))
        if raw is not None and given is not None and given != signal_list(raw):
            raise ModelError(f"give {one} or {many}, not both", field=many)
        where = many if raw is not None else one
        items = signal_list(getattr(self, one) if raw is None else raw)
        if items is None:
            return (_symbol(getattr(self, one), one),)
        if not items:
            raise ModelError(f"at least one {one} is needed", field=where)
        return tuple(_symbol(s, one) for s in items)

    @classmethod
    def from_mechanics(cls, method, inputs, disturbances, *, h=None, **options):
        """The plant of a sympy.physics.mechanics ``KanesMethod`` or ``LagrangesMethod`` (its
        equations formed): states (q, speeds), f, g1, g2 from M⁻¹ and the forcing, which must be
        affine in ``inputs`` and ``disturbances`` (names, Symbols or dynamicsymbols); ``h``
        defaults to the coordinates; ``options`` are the other arguments (parameters, p0,
        domain, ...).  See :mod:`dobc_sym.model.mechanics`."""
        return mechanics.from_mechanics(cls, method, inputs, disturbances, h=h, **options)

    @property
    def is_vector(self) -> bool:
        """Several inputs or disturbances (m or q above 1): the vector observer of #14."""
        return len(self.inputs) > 1 or len(self.disturbances) > 1

    @property
    def outputs(self) -> tuple:
        """h as a tuple, one output per disturbance (a scalar model's h its one entry)."""
        return self.h if isinstance(self.h, tuple) else (self.h,)

    def _signal_set(self) -> set:
        return {*self.inputs, *self.disturbances}

    def _definitions(self, seen: set[str]) -> None:
        """Named subexpressions (shown in reports; the fields hold them substituted)."""
        out = {}
        for name, expr in dict(self.definitions).items():
            try:
                check_definition_name(name, seen)
            except ModelError as exc:
                raise exc.located(field="definitions") from None
            e = _expr(expr, f"definitions.{name}")
            _check_symbols(e, set(self.states) | set(self.parameters), f"definitions.{name}",
                           self._signal_set())
            out[name] = e
        if isinstance(self.warnings, str) or not all(isinstance(w, str) for w in self.warnings):
            raise ModelError("must be a tuple of strings", field="warnings")
        self._put(definitions=MappingProxyType(out), warnings=tuple(self.warnings))

    def _dynamics(self) -> None:
        """f, g1 (n×m), g2 (n×q) and h (q outputs), over the states and parameters only; the
        scalar model (m = q = 1) keeps g1, g2 as vectors and h as one expression."""
        n, q, vector = len(self.states), len(self.disturbances), self.is_vector
        vectors = {"f": self._entries("f", self.f)}
        for key, cols in (("g1", len(self.inputs)), ("g2", q)):
            raw = getattr(self, key)
            if vector or listed_rows(raw):     # the 1×1 case given as a matrix: its column
                g = matrix_rows(raw, n, cols, f"dynamics.{key}")
                vectors[key] = g if vector else tuple(g)
            else:
                vectors[key] = self._entries(key, raw)
        h = self._outputs(q)
        allowed = set(self.states) | set(self.parameters)
        for key, vec in vectors.items():
            for i, e in enumerate(vec):
                _check_symbols(e, allowed, f"dynamics.{key}[{i}]", self._signal_set())
        for j, e in enumerate(h if vector else (h,)):
            _check_symbols(e, allowed, f"dynamics.h[{j}]" if vector else "dynamics.h",
                           self._signal_set())
        g2 = vectors["g2"]
        for k, wk in enumerate(self.disturbances):
            column = g2[:, k] if vector else g2
            if all(e.is_zero for e in column):
                raise ModelError(f"g2 is zero{f' in column {k}' if vector else ''}: the "
                                 f"disturbance{f' {wk}' if vector else ''} does not "
                                 "enter the plant", field="dynamics.g2")
        self._put(h=h, **vectors)

    def _entries(self, key: str, raw) -> tuple:
        """The n expressions of a vector field (f; a scalar model's g1, g2)."""
        entries = _sequence(raw, f"dynamics.{key}", len(self.states))
        return tuple(_expr(e, f"dynamics.{key}[{i}]") for i, e in enumerate(entries))

    def _outputs(self, q: int):
        """h: q expressions, one per disturbance (a list, or one expression when q = 1); the
        scalar model's one expression as it is."""
        listed = isinstance(self.h, (list, tuple, sp.MatrixBase))
        entries = _sequence(self.h, "dynamics.h", kind="expressions") if listed else [self.h]
        if len(entries) != q:
            raise ModelError(f"has {len(entries)} outputs, expected {q} (one per disturbance)",
                             field="dynamics.h")
        indexed = listed or self.is_vector
        h = tuple(_expr(e, f"dynamics.h[{j}]" if indexed else "dynamics.h")
                  for j, e in enumerate(entries))
        return h if self.is_vector else h[0]

    def _observer(self) -> None:
        """p0, or what chooses it: bandwidth, or disturbance_rate with error_bound; or the
        exosystem observer of a disturbance model (:mod:`.disturbance_model`)."""
        self._put(**observer_fields(self, self.disturbance_model))
        wd = None if self.disturbance_rate is None else _finite_number(
            self.disturbance_rate, "disturbance_rate", positive=True)
        if self.disturbance_model is not None:
            self._put(disturbance_rate=wd)
            if self.is_vector:
                self._vector_bandwidth()
            elif self.nominal is not None:
                raise ModelError("nominal is for vector models", field="observer.nominal")
            return
        if self.is_vector:
            self._put(p0=self._gain(), disturbance_rate=wd, bandwidth=self._vector_bandwidth())
            return
        if self.nominal is not None:
            raise ModelError("nominal is for vector models (the point where bandwidth designs "
                             "P0); a scalar bandwidth needs none", field="observer.nominal")
        p0 = None if self.p0 is None else _finite_number(self.p0, "p0", nonzero=True)
        eps = None if self.error_bound is None else _finite_number(
            self.error_bound, "error_bound", positive=True)
        lam = None if self.bandwidth is None else _finite_number(
            self.bandwidth, "bandwidth", positive=True)
        chosen = [k for k, v in (("p0", p0), ("error_bound", eps), ("bandwidth", lam))
                  if v is not None]
        if not chosen or chosen == ["error_bound"] and wd is None:
            raise ModelError("give p0, or bandwidth (the slowest error rate, 1/s), or "
                             "disturbance_rate and error_bound to choose it", field="observer")
        if len(chosen) > 1:
            raise ModelError("give only one of p0, bandwidth and error_bound (bandwidth and "
                             f"error_bound each choose p0), not both {' and '.join(chosen)}",
                             field="observer")
        self._put(p0=p0, disturbance_rate=wd, error_bound=eps, bandwidth=lam)

    def _vector_bandwidth(self):
        """bandwidth λ of a vector model (P0 = λ·D(x̄)⁻¹ at ``nominal``, designed by derive), and
        the nominal point checked: one number per state (error_bound designs P0 there too)."""
        if self.bandwidth is None and self.error_bound is None:
            if self.nominal is not None:
                raise ModelError("nominal is the point where bandwidth designs P0: give "
                                 "bandwidth too", field="observer.nominal")
            return None
        lam = None if self.bandwidth is None else _finite_number(self.bandwidth, "bandwidth",
                                                                 positive=True)
        if self.nominal is not None:
            raw = _sequence(self.nominal, "observer.nominal", len(self.states), kind="numbers")
            self._put(nominal=tuple(_finite_number(v, f"observer.nominal[{i}]")
                                    for i, v in enumerate(raw)))
        return lam

    def _gain(self) -> sp.ImmutableMatrix | None:
        """P0 of a vector model: given, q×q, over the parameters; None when bandwidth designs it
        or error_bound choose it (P0 = c·D(x̄)⁻¹, the scale c from the certified rate)."""
        chosen = [k for k in ("p0", "bandwidth", "error_bound") if getattr(self, k) is not None]
        if len(chosen) != 1:
            raise ModelError("give p0 (a q×q matrix, or a number for that multiple of I), or "
                             "bandwidth (P0 = bandwidth·D(x̄)⁻¹), or disturbance_rate and "
                             "error_bound (P0 = c·D(x̄)⁻¹ with wd/lambda0 = error_bound), one of "
                             "them", field="observer")
        if self.error_bound is not None:
            eps = _finite_number(self.error_bound, "error_bound", positive=True)
            if self.disturbance_rate is None:
                raise ModelError("error_bound chooses P0 from disturbance_rate: give it too",
                                 field="observer.error_bound")
            self._put(error_bound=eps)
        q = len(self.disturbances)
        if self.p0 is None:
            return None
        p0 = gain_matrix(self.p0, q)
        for i, e in enumerate(p0):
            _check_symbols(e, set(self.parameters), f"observer.p0[{i // p0.cols}][{i % p0.cols}]",
                           self._signal_set())
        return p0

    def _domain(self) -> None:
        domain = {}
        for x, bounds in dict(self.domain).items():
            if x not in self.states:
                named = isinstance(x, str) and x in {s.name for s in self.states}
                raise ModelError(f"give the state's Symbol, not the string {x!r}" if named
                                 else f"{x} is not a state", field="domain")
            if hasattr(bounds, "tolist"):
                bounds = bounds.tolist()
            if isinstance(bounds, (str, bytes)) or not isinstance(bounds, Sequence) or len(bounds) != 2:
                raise ModelError(f"{x} must be [lower, upper]", field="domain")
            lo, hi = (float(_finite_number(b, f"domain.{x}")) for b in bounds)
            if not lo < hi:
                raise ModelError(f"{x}: lower bound {lo} is not below upper bound {hi}",
                                 field="domain")
            domain[x] = (lo, hi)
        self._put(domain=MappingProxyType(domain))

    def _nominal_in_domain(self) -> None:
        """The nominal point x̄ where bandwidth designs P0 lies in the [domain] box (a state
        without a domain interval takes any value): λ0 is certified over the box, so a design
        point outside it is a mistake in the model, not a design."""
        for x, v in zip(self.states, self.nominal or ()):
            lo, hi = self.domain.get(x, (-math.inf, math.inf))
            if not lo <= float(v) <= hi:
                raise ModelError(f"{x} = {float(v):g} is outside its domain [{lo:g}, {hi:g}]: "
                                 "the nominal point where bandwidth designs P0 lies in the "
                                 "[domain] box", field="observer.nominal")

    def _controller(self, seen: set[str]) -> None:
        """The baseline (:mod:`dobc_sym.model.controller`: alpha given, or designed from poles
        or coefficients; the references) and the equilibrium of the zero dynamics."""
        self._put(**controller_fields(self, seen), equilibrium=self._equilibrium())

    def _equilibrium(self) -> tuple | None:
        """Where the zero dynamics are linearised (one value per state), or None (the origin)."""
        if self.equilibrium is None:
            return None
        raw = _sequence(self.equilibrium, "controller.equilibrium", len(self.states),
                        kind="numbers")
        return tuple(_finite_number(v, f"controller.equilibrium[{i}]")
                     for i, v in enumerate(raw))

    @property
    def parameter_values(self) -> Mapping[sp.Symbol, sp.Expr]:
        """Each parameter symbol with its value (file order)."""
        return self.parameters

    @property
    def parameter_symbols(self) -> tuple[sp.Symbol, ...]:
        return tuple(self.parameters)

    def to_toml(self) -> str:
        """This system as a model file (:mod:`dobc_sym.model.write`): ``load_model`` reads the
        text back as the same system; a ModelError names what cannot be written exactly."""
        from .write import to_toml     # the writer: imported by what writes a model only
        return to_toml(self)

    def __repr__(self) -> str:
        return (f"ControlAffineSystem(name={self.name!r}, states={list(self.states)}, "
                f"parameters={list(self.parameters)})")

    # notebook display: thin calls into dobc_sym.reporting
    def _repr_html_(self) -> str:
        from ..reporting import display
        return display.system_html(self)

    def _repr_latex_(self) -> str:
        from ..reporting import display
        return display.system_latex(self)
