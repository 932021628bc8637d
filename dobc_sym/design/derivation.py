"""The derivation: every quantity of the Chen-Guo design as sympy objects, computed once.

:func:`derive` is the only place that does symbolic work; backends read a :class:`Derivation`
and never derive again.  One pipeline serves every model: the output chains (ρ_j, L_f^k h_j and
the rows of D(x); the scalar model's ρ, L_f^k h and n are the 1×1 case), the gain (the shape's
strategy, :mod:`.gain`: p0 with the certified n0, or P0 with the certified λ0), the observer
(Theorem 1), the matching condition (11) and the controller (eq. 8, Theorem 3).  A design holds
shapes (tuples and matrices) and shows them as users read them: a scalar model's quantities as
scalars (``relative_degree`` an int, ``z_dot`` an expression), as python-control squeezes a SISO
system.  How it is printed is :mod:`dobc_sym.design.printing`, how it is saved
:mod:`dobc_sym.design.cache_format`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, Mapping

import sympy as sp

from ..budget import scope, stage
from ..functions import NoDerivative
from ..heap import paused
from ..model.parse import names_in
from ..model.system import ControlAffineSystem
from ..symbolic import internal
from ..symbolic.certify import check_denominators
from ..symbolic.domains import domain_warnings
from ..symbolic.graph import Graph, distinct_ops
from ..symbolic.lie import exact_parameter_values
from . import printing
from .control import Matching
from .discrete import discretization
from .gain import MatrixGain, ScalarGain, shape_of
from .numbers import check_design
from .observer import Observer, observer

if TYPE_CHECKING:   # the exosystem observer's gain (#22): imported by a design that has one
    from .exo_gain import ExosystemGain


class _From:
    """An attribute of the derivation read from one of its parts: ``g0 = _From("matching")``
    reads ``self.matching.g0`` (``attr`` when the part names it otherwise)."""

    def __init__(self, part: str, attr: str | None = None):
        self.part, self.attr = part, attr

    def __set_name__(self, owner, name: str) -> None:
        self.attr = self.attr or name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        return getattr(getattr(obj, self.part), self.attr)


def _shaped(entries, vector=tuple) -> property:
    """A quantity with one entry per output or disturbance (``entries(design)``), as users read
    it: the entry itself for a scalar model, ``vector(entries)`` for a vector one."""
    return property(lambda self: self.squeezed(entries(self), vector))


@dataclass(frozen=True, eq=False)
class Derivation:
    """The paper's design for one system, of every shape.  Attribute names follow the JSON
    keys; a scalar model's read as scalars, a vector model's as lists, tuples and matrices."""

    system: ControlAffineSystem
    chains: tuple                        # one RelativeDegree per output (n: its row of D)
    gain: ScalarGain | MatrixGain        # p0 or P0 and the certificate of the error's rate
    estimator: Observer                  # p, l, ż, the drift, ŵ (eqs. 3, 5, 6), q entries each
    matching: Matching                   # eq. (11)
    controller: Any                      # Controller or VectorController: α, β, u (eq. 8)
    disturbance_rate: sp.Expr | None     # wd of eq. (2)
    estimation_error_bound: sp.Expr | None   # |wd/(p0 n0)| (eq. 7), or wd/λ0
    warnings: tuple

    #: every name printed in the formulas -> its sympy object (the model's names, and p0, z,
    #: w_hat under their printed spellings): ``d.z_dot.subs(d.symbols["p0"], 3)``
    symbols = property(internal.symbols)

    @cached_property
    def internals(self) -> tuple:
        """The design's own symbols as shapes: P0 (q×q: p0_11, ...), z and ŵ (q-tuples); the
        scalar model's are p0, z and w_hat."""
        return self.gain.symbols(len(self.chains))

    @cached_property
    def step_limits(self) -> dict:
        """The memo of :func:`.exo_discrete.step_limit`, method -> (limit, why): an exosystem
        observer's certified step limits, computed on first use and kept with this design
        only (they depend on it alone)."""
        return {}

    @property
    def exosystem(self) -> ExosystemGain | None:
        """The exosystem observer's gain and certificate (#22), None for today's bounded-rate
        observer."""
        if isinstance(self.gain, (ScalarGain, MatrixGain)):   # bounded rate: no exo_gain import
            return None
        from .exo_gain import ExosystemGain
        return self.gain if isinstance(self.gain, ExosystemGain) else None

    @property
    def name(self) -> str:
        return self.system.name

    @property
    def D(self) -> sp.ImmutableMatrix:
        """D(x), q×q: row j is L_g2 L_f^(ρ_j−1) h_j (a scalar model's 1×1 n(x))."""
        return sp.ImmutableMatrix([list(c.n) for c in self.chains])

    n = _shaped(lambda self: self.D, lambda m: m)    # n(x) (Assumption 1), or D(x)
    relative_degree = _shaped(lambda self: [c.rho for c in self.chains], list)
    output_derivative = _shaped(lambda self: [c.output_derivative for c in self.chains], list)
    lie_derivatives = _shaped(lambda self: [c.lie_derivatives for c in self.chains])
    p = _shaped(lambda self: self.estimator.p)                 # eq. (6): P0·φ
    z_dot = _shaped(lambda self: self.estimator.z_dot)         # eq. (3)
    w_hat = _shaped(lambda self: self.estimator.w_hat)         # eq. (3)
    drift_derivative = _shaped(lambda self: self.estimator.drift)  # L_(f+g1 u) φ
    p0_symbol = _shaped(lambda self: self.internals[0], lambda m: m)  # p0, or p0_11, ...
    z_symbol = _shaped(lambda self: self.internals[1], sp.ImmutableMatrix)
    w_hat_symbol = _shaped(lambda self: self.internals[2], sp.ImmutableMatrix)
    l = _From("estimator")               # ∂p/∂x (eq. 5): q×n (a scalar model's 1×n row)
    p0 = _From("gain")                   # the gain's value: a number, or P0 (q×q)
    p0_source = _From("gain")            # scalar models: how p0 was chosen
    lambda0 = _From("gain")              # vector models: the certified rate of P0·D
    lambda0_method = _From("gain")
    rate_max = _From("gain")             # vector models: ν ≥ max ‖P0·D(x)‖₂
    lambda0_sampled = _From("gain")      # vector models: the sampled values beside them
    rate_max_sampled = _From("gain")
    matched = _From("matching")
    matching_reason = _From("matching", "reason")
    g0 = _From("matching")
    alpha = _From("controller")
    beta = _From("controller")
    beta_kind = _From("controller")
    beta_reason = _From("controller")
    control = _From("controller")
    coefficients = _From("controller")
    zero_dynamics = _From("controller")
    input_relative_degree = _From("controller")   # r, or r_j per output
    input_gain = _From("controller")              # L_g1 L_f^(r−1) h, or A(x)

    # a scalar model's certified bounds of n(x) (Assumption 1, Remark 2)
    n0 = property(lambda self: self.gain.bounds.n0)            # min |n(x)|
    n_max = property(lambda self: self.gain.bounds.n_max)      # max |n(x)|: rate |p0|·n_max
    n_sign = property(lambda self: self.gain.bounds.sign)      # the sign p0 must have
    n0_method = property(lambda self: self.gain.bounds.method)
    n0_certified = property(lambda self: self.gain.bounds.certified)
    input_gain_certified = property(lambda self: self.controller.inp.certified)

    @property
    def observer(self) -> dict:
        """{"z_dot": ż, "w_hat": ŵ} of eq. (3)."""
        return {"z_dot": self.squeezed(self.estimator.z_dot, list),
                "w_hat": self.squeezed(self.estimator.w_hat, list)}

    def squeezed(self, values, vector=tuple):
        """``values`` (one per output or disturbance) as users read them: the entry itself for
        a scalar model, ``vector(values)`` for a vector one (an exosystem observer's S states of a
        scalar model, #22, stay a vector)."""
        return values[0] if self.gain.scalar and len(values) == 1 else vector(values)

    @property
    def param_symbols(self) -> tuple:
        """The parameter vector's symbols: the model's [parameters] in file order, then p0 (P0's
        entries row by row, p0_11, p0_12, ..., p0_qq)."""
        return (*self.system.parameters, *self.internals[0])

    def default_params(self) -> list[float]:
        """The parameter vector with the model's values and p0's (given or designed)."""
        values = exact_parameter_values(self.system)
        return ([float(v) for v in self.system.parameters.values()]
                + [float(v.xreplace(values)) for v in self.gain.matrix])

    @property
    def max_euler_step(self) -> sp.Expr:
        """The euler entry's step limit (:meth:`~.discrete.Discretization.dt_limit`): forward
        Euler on (3) is stable only for dt below c/(|p0|·n_max), c = 2, or for a vector design
        contracts only for dt below 2·λ0/ν² (the scalar limit when q = 1)."""
        return discretization("euler").dt_limit(self)

    def expressions(self) -> dict[str, Any]:
        """The printed symbolic quantities, by JSON key (None where absent)."""
        return printing.expressions(self)

    def to_dict(self) -> dict[str, Any]:
        """What ``dobc-sym derive --json`` prints."""
        return printing.to_dict(self)

    def to_json(self, indent: int | None = 2) -> str:
        """The JSON text of :meth:`to_dict`: always valid JSON (no NaN or Infinity)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def to_text(self) -> str:
        """A readable derivation, one quantity a line (what ``dobc-sym derive`` prints)."""
        return printing.to_text(self)

    def to_cache(self) -> str:
        """The design as a cache text (:mod:`dobc_sym.design.cache`), for ``load_design``."""
        from . import cache_format
        return cache_format.to_cache(self)

    def save(self, path) -> None:
        """Write the design's cache to ``path``; ``dobc_sym.load_design(model, path)`` reads it
        back without deriving again (:mod:`dobc_sym.design.cache`)."""
        from . import cache_format
        cache_format.save_design(self, path)

    # notebook display (as sympy objects have): thin calls into dobc_sym.reporting.display,
    # imported here, not at the top (reporting reads the design package)
    def _repr_html_(self) -> str:
        from ..reporting import display
        return display.derivation_html(self)

    def _repr_latex_(self) -> str:
        from ..reporting import display
        return display.derivation_latex(self)

    def __repr__(self) -> str:
        return self.gain.describe(self)


#: the name of a vector model's design before #21 (one type for every shape): kept one release
VectorDerivation = Derivation


def _entries(key: str, value) -> dict[str, sp.Expr]:
    """A model field's expressions under their names in the model file: ``key[i][j]`` for a
    matrix (g1, g2 of a vector model), ``key[i]`` for a list (f, a vector model's h and alpha),
    ``key`` for one expression, nothing when absent."""
    if value is None:
        return {}
    if isinstance(value, sp.MatrixBase):
        return {f"{key}[{i}][{j}]": value[i, j] for i in range(value.rows)
                for j in range(value.cols)}
    if isinstance(value, (tuple, list)):
        return {f"{key}[{i}]": e for i, e in enumerate(value)}
    return {key: value}


def _model_fields(system: ControlAffineSystem) -> dict[str, sp.Expr]:
    """Every expression of the plant and the controller, by its field name."""
    fields = {}
    for key in ("f", "g1", "g2", "h"):
        fields.update(_entries(f"dynamics.{key}", getattr(system, key)))
    fields.update(_entries("controller.alpha", system.alpha))
    return fields


def derive(system: ControlAffineSystem, *, time_budget: float = 60.0) -> Derivation:
    """The Chen-Guo design for ``system``: Theorem 1's observer and Theorem 3's composite law.

    ``time_budget`` (seconds) bounds the whole derivation (one deadline for every stage); past
    it the derivation stops with a BudgetExceeded (a DerivationError) naming the stage.
    """
    with paused():                   # no cycles made: no collector passes (heap.py)
        try:
            return _checked(system, time_budget)
        except NoDerivative as exc:  # its step printed as the model's messages print
            raise exc.within(exc.where, system) from None


def _checked(system: ControlAffineSystem, time_budget: float) -> Derivation:
    """:func:`derive`'s work: the model's checks, the pipeline, the numbers' check."""
    with scope(time_budget):
        fields = _model_fields(system)
        with stage("checking the model's denominators over the domain"):
            check_denominators(system, fields, seconds=time_budget)
        with stage("checking the domains of the model's functions (sqrt, log, ...)"):
            domains = tuple(domain_warnings(system, fields))
        shape = shape_of(system)
        if system.disturbance_model is not None:      # #22: the exosystem observer
            from .exo_gain import ExosystemShape
            shape = ExosystemShape(shape)
        design = _derive(system, shape, domains, time_budget)
    check_design(design)   # every number the backends use is a normal double (#20 item 7)
    return design


def _derive(system: ControlAffineSystem, shape, domains: tuple, seconds: float) -> Derivation:
    """The one pipeline; ``shape`` (:class:`ScalarGain` or :class:`MatrixGain`) names the steps
    whose algorithm differs by shape."""
    graph = Graph()
    outputs = shape.outputs(system, graph)
    with stage(shape.chain_stage):
        chains = shape.chains(system, graph, outputs)
    D = sp.ImmutableMatrix([list(c.n) for c in chains])
    gain, notes = shape.design(system, D, graph, seconds)
    symbols = gain.symbols(len(chains))
    with stage("the observer (eqs. 3, 5, 6)"):
        estimator = getattr(shape, "observer", observer)(system, chains, D, symbols, graph)
    match = shape.matching(system, graph)
    with stage("the controller (eq. 8)"):
        ctrl = shape.controller(system, graph, chains, outputs, match, symbols, seconds)
    wd = system.disturbance_rate
    warnings = shape.warnings(system, notes, ctrl.warnings, _unused_parameters(system), domains)
    return Derivation(system, chains, gain, estimator, match, ctrl, wd,
                      None if wd is None else gain.error_bound(wd), warnings)


def _unused_parameters(system: ControlAffineSystem) -> tuple:
    """A warning for each parameter that no expression of the plant, the controller or the
    [simulation] scenario uses (often a typo: k_1 for k1)."""
    used = set().union(*(e.free_symbols for e in _model_fields(system).values()))
    table = system.simulation or {}
    spelled = _scenario_names([table.get("references"), table.get("disturbance")])
    used |= {p for p in system.parameters if p.name in spelled}
    for c in system.coefficients or ():
        used |= set().union(*(e.free_symbols for e in c)) if isinstance(c, tuple) else c.free_symbols
    return tuple(f"parameter {p} is not used by f, g1, g2, h or the controller (a typo?)"
                 for p in system.parameters if p not in used)


def _scenario_names(table) -> frozenset[str]:
    """The names the strings of ``table`` spell, at any depth: given the [simulation] table's
    expressions (its references, "r0 + sin(t)", and its disturbance), a parameter only the
    scenario uses is used; the labels of ``compare`` are no use of a name."""
    if isinstance(table, str):
        return names_in(table)
    if isinstance(table, Mapping):
        table = table.values()
    elif not isinstance(table, (list, tuple)):
        return frozenset()
    return frozenset().union(*map(_scenario_names, table))


__all__ = ["Derivation", "VectorDerivation", "derive", "distinct_ops"]
