"""The derivation: every quantity of the Chen-Guo design as sympy objects, computed once.

:func:`derive` is the only place that does symbolic work; backends read a :class:`Derivation`
and never derive again.  A derivation is composed of the results of each step — the output chain
(ρ, L_f^k h, n), the certified bounds of n, the gain p0, the observer (Theorem 1), the matching
condition (11) and the controller (eq. 8, Theorem 3) — and reads them under the names of the
JSON keys.  How it is printed is :mod:`dobc_sym.design.printing`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import sympy as sp

from ..budget import scope, stage
from ..model.system import ControlAffineSystem
from ..symbolic.certify import check_denominators
from ..symbolic.domains import domain_warnings
from ..symbolic.graph import Graph, distinct_ops, finish
from . import printing
from .common import Design
from .control import Controller, Matching, controller, matching
from .numbers import check_design
from .vector import derive_vector
from .observer import (P0, W_HAT, Z, NBounds, Observer, OutputChain, RelativeDegree, choose_p0,
                       disturbance_relative_degree, n_bounds, observer, simplest)


class _From:
    """An attribute of the derivation read from one of its parts: ``n0 = _From("bounds")``
    reads ``self.bounds.n0`` (``attr`` when the part names it otherwise)."""

    def __init__(self, part: str, attr: str | None = None):
        self.part, self.attr = part, attr

    def __set_name__(self, owner, name: str) -> None:
        self.attr = self.attr or name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        return getattr(getattr(obj, self.part), self.attr)


@dataclass(frozen=True, eq=False)
class Derivation(Design):
    """The paper's design for one system.  Attribute names follow the JSON keys."""

    system: ControlAffineSystem
    chain: RelativeDegree                # ρ, L_f^k h for k < ρ, n (Assumption 1)
    bounds: NBounds                      # n0, n_max, the sign of n and how they were certified
    p0: sp.Expr                          # the gain's value (eq. 6)
    p0_source: str
    estimator: Observer                  # p, l, ż, ŵ of Theorem 1 (eqs. 3, 5, 6)
    matching: Matching                   # eq. (11)
    controller: Controller               # α, β and u = α + β·ŵ (eq. 8)
    disturbance_rate: sp.Expr | None     # wd of eq. (2)
    estimation_error_bound: sp.Expr | None   # |wd/(p0 n0)|, eq. (7)
    warnings: tuple
    p0_symbol: sp.Symbol = field(default=P0)
    z_symbol: sp.Symbol = field(default=Z)
    w_hat_symbol: sp.Symbol = field(default=W_HAT)

    relative_degree = _From("chain", "rho")          # ρ
    lie_derivatives = _From("chain")                 # L_f^k h for k = 0..ρ−1
    output_derivative = _From("chain")               # L_f^(ρ−1) h
    n = _From("chain")                               # L_g2 L_f^(ρ−1) h
    n0 = _From("bounds")                             # min |n(x)|
    n_max = _From("bounds")                          # max |n(x)|: the fastest rate is |p0|·n_max
    n_sign = _From("bounds", "sign")                 # the sign p0 must have (Remark 2)
    n0_method = _From("bounds", "method")
    n0_certified = _From("bounds", "certified")
    p = _From("estimator")                           # eq. (6), in terms of the symbol p0
    z_dot = _From("estimator")                       # eq. (3)
    drift_derivative = _From("estimator", "drift")   # L_(f+g1 u) L_f^(ρ−1) h
    w_hat = _From("estimator")                       # eq. (3)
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

    @property
    def l(self) -> sp.ImmutableMatrix:
        """l(x) = ∂p/∂x of eq. (5): a 1×n row (sympy Matrix), one entry per state."""
        return sp.ImmutableMatrix([list(self.estimator.l)])

    @property
    def input_relative_degree(self) -> int | None:
        """r, from u to h."""
        return self.controller.inp.r

    @property
    def input_gain(self) -> sp.Expr | None:
        """L_g1 L_f^(r−1) h."""
        return self.controller.inp.gain

    @property
    def input_gain_certified(self) -> bool:
        return self.controller.inp.certified

    @property
    def observer(self) -> dict:
        """{"z_dot": ż, "w_hat": ŵ} of eq. (3)."""
        return {"z_dot": self.z_dot, "w_hat": self.w_hat}

    @property
    def param_symbols(self) -> tuple:
        """The parameter vector's symbols: the model's [parameters] in file order, then p0."""
        return (*self.system.parameters, self.p0_symbol)

    def default_params(self) -> list[float]:
        """The parameter vector with the model's values (and the derived p0)."""
        return [float(v) for v in self.system.parameters.values()] + [float(self.p0)]

    def expressions(self) -> dict[str, Any]:
        """The printed symbolic quantities, by JSON key (None where absent)."""
        return printing.expressions(self)

    def __repr__(self) -> str:
        from ..reporting import display
        return display.derivation_repr(self)


def _model_fields(system: ControlAffineSystem) -> dict[str, sp.Expr]:
    fields = {}
    for key in ("f", "g1", "g2"):
        value = getattr(system, key)
        if isinstance(value, sp.MatrixBase):     # g1, g2 of a vector model
            for i in range(value.rows):
                for j in range(value.cols):
                    fields[f"dynamics.{key}[{i}][{j}]"] = value[i, j]
            continue
        for i, e in enumerate(value):
            fields[f"dynamics.{key}[{i}]"] = e
    if system.is_vector:
        fields.update({f"dynamics.h[{j}]": e for j, e in enumerate(system.h)})
    else:
        fields["dynamics.h"] = system.h
    if isinstance(system.alpha, tuple):          # a vector model's: one per input
        fields.update({f"controller.alpha[{k}]": a for k, a in enumerate(system.alpha)})
    elif system.alpha is not None:
        fields["controller.alpha"] = system.alpha
    return fields


def derive(system: ControlAffineSystem, *, time_budget: float = 60.0) -> Derivation:
    """The Chen-Guo design for ``system``: Theorem 1's observer and Theorem 3's composite law.

    ``time_budget`` (seconds) bounds the whole derivation (one deadline for every stage); past
    it the derivation stops with a BudgetExceeded (a DerivationError) naming the stage.
    """
    with scope(time_budget):
        with stage("checking the model's denominators over the domain"):
            check_denominators(system, _model_fields(system), seconds=time_budget)
        with stage("checking the domains of the model's functions (sqrt, log, ...)"):
            domains = domain_warnings(system, _model_fields(system))
        # several inputs or disturbances: the vector observer (#14)
        if not system.is_vector:
            design = _derive(system, time_budget)
        else:
            design = derive_vector(system, time_budget)
            domains += _unused_parameters(system)
        if domains:
            design = replace(design, warnings=design.warnings + domains)
    check_design(design)   # every number the backends use is a normal double (#20 item 7)
    return design


def _derive(system: ControlAffineSystem, time_budget: float) -> Derivation:
    graph = Graph()
    chain = OutputChain(system, graph)
    with stage("the relative degree from the disturbance (L_g2 L_f^k h)"):
        rd = disturbance_relative_degree(system, graph, chain)
        lie_derivatives = tuple(finish(e, graph) for e in rd.lie_derivatives)
        n = finish(rd.n, graph)
    if graph.symbols(n) & set(system.states):
        n = simplest(n, graph)  # n may be constant in disguise (sin**2 + cos**2)
    rd = RelativeDegree(rd.rho, lie_derivatives, n)
    with stage("certifying n(x) over the domain"):
        nb = n_bounds(system, n, graph, seconds=time_budget)
    p0, p0_source = choose_p0(system, nb.n0, nb.sign, nb.n_max)
    with stage("the observer (eqs. 3, 5, 6)"):
        obs = observer(system, rd.output_derivative, n, graph)
    match = matching(system, graph)
    with stage("the controller (eq. 8)"):
        ctrl = controller(system, graph, chain, rd.rho, match, time_budget)
    wd = system.disturbance_rate
    bound = None if wd is None else abs(wd / (p0 * nb.n0))
    design = Derivation(system=system, chain=rd, bounds=nb, p0=p0, p0_source=p0_source,
                        estimator=obs, matching=match, controller=ctrl, disturbance_rate=wd,
                        estimation_error_bound=bound, warnings=ctrl.warnings)
    notes = tuple(system.warnings) + _unused_parameters(system)
    return replace(design, warnings=design.warnings + notes) if notes else design


def _unused_parameters(system: ControlAffineSystem) -> tuple:
    """A warning for each parameter that no expression of the plant or controller uses (often a
    typo: k_1 for k1)."""
    used = set().union(*(e.free_symbols for e in _model_fields(system).values()))
    for c in system.coefficients or ():
        used |= set().union(*(e.free_symbols for e in c)) if isinstance(c, tuple) else c.free_symbols
    return tuple(f"parameter {p} is not used by f, g1, g2, h or the controller (a typo?)"
                 for p in system.parameters if p not in used)


__all__ = ["Derivation", "derive", "distinct_ops"]
