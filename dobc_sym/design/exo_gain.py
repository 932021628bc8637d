"""The exosystem observer as a step of the one derive pipeline (#22).

:class:`ExosystemShape` wraps the model's shape strategy (:class:`~.gain.ScalarGain` or
:class:`~.gain.MatrixGain`): the output chains, the matching condition and the controller stay
the shape's own; the gain and the observer are the exosystem's (:mod:`.exosystem` holds the
linear algebra):

* the nominal D̄: sign(n)·n0 (the certified bounds of n, as today's ``bandwidth`` rule) for a
  scalar model, D(x̄) at the nominal point for a vector one;
* K given, or placed from ``bandwidth``/``poles`` at D̄;
* the certificate P, λ0 over the domain: for a scalar n at both ends ±n0, ±n_max of its
  certified range, for a constant D at D itself, else by branch and bound over the box;
* the observer p = K φ, l = K ∂φ/∂x, ξ̂ = z + p, ż = A ξ̂ − K (D C ξ̂ + L_(f+g1 u) φ),
  ŵ = C ξ̂ (the issue's ż = (A − l g2 C) z + A p − l (g2 C p + f + g1 u) with l g2 = K D).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import sympy as sp

from ..budget import stage
from ..errors import DerivationError
from ..symbolic.graph import Graph, finish
from ..symbolic.lie import exact_parameter_values, gradient
from . import observer as obs
from .gain import gain_dependence, nominal_point, state_box
from .numbers import require_double

def _ex():
    """:mod:`.exosystem`, imported when an exosystem design is derived (numpy and scipy, which
    a bounded-rate derive does not load)."""
    from . import exosystem
    return exosystem


#: corners of the box sampled for λ0 before the branch and bound (beyond, centre and axes only)
_MAX_CORNER_STATES = 4


@dataclass(frozen=True)
class ExosystemGain:
    """K and what certifies it (the module docstring); read by the derivation and the
    printers under the names of their JSON keys."""

    exo: Any                         # exosystem.Exosystem
    K: sp.ImmutableMatrix            # S×q, exact
    K_source: str
    nominal: sp.ImmutableMatrix      # D̄, q×q
    certificate: Any                 # exosystem.Certificate
    constant: bool                   # D does not depend on the state (at the parameter values)
    poles: tuple | None              # the exact poles of A − K D C for a constant D
    response: tuple | None           # ex.frequency_response rows, for a constant D
    bounds: obs.NBounds | None       # a scalar model's n0, n_max, sign(n)
    scalar: bool

    p0 = None                        # the bounded-rate gain: none here
    p0_source = None
    rate_max = None
    lambda0_sampled = None           # the bounded-rate gain's samples (#25 item 4): none here
    rate_max_sampled = None

    @property
    def lambda0(self) -> sp.Rational:
        """The certified decay rate of the estimation error (1/s)."""
        return self.certificate.lambda0

    @property
    def lambda0_method(self) -> str:
        return self.certificate.method

    @property
    def euler_limit(self) -> sp.Expr | None:
        """Forward Euler on ė = M e is stable for dt < min over the poles μ of −2 Re μ/|μ|²
        (|1 + dt μ| < 1), exact; None when D depends on the state (not computed)."""
        if self.poles is None:
            return None
        return min((-2 * sp.re(p) / (sp.re(p) ** 2 + sp.im(p) ** 2) for p in self.poles),
                   key=float)

    def dt_limit(self, method) -> sp.Expr | None:
        """``disc_radius`` times the forward-Euler limit: dt·μ then lies in the disc D(−r, r) for
        every pole μ (|1 + dt μ/r| ≤ 1), inside the method's stability region; None when the
        method has no such disc or D depends on the state.  Forward Euler on ė = M e is what
        the JSON's ``max_euler_step`` reports; the sampled updates' own certified limits are
        :func:`.exo_discrete.step_limit`'s (rk4's stays below this one: it proves a contraction
        in one P for every D of the range, which the poles alone do not)."""
        if method.disc_radius is None or self.euler_limit is None:
            return None
        return sp.Rational(repr(method.disc_radius)) * self.euler_limit

    @property
    def matrix(self) -> sp.ImmutableMatrix:
        """No gain symbol enters the formulas: K's exact values do."""
        return sp.ImmutableMatrix(0, 0, [])

    def symbols(self, q: int) -> tuple:
        """(no gain symbols, z_1..z_S, ŵ): ŵ is w_hat for a scalar model, w_hat_k else."""
        return exosystem_symbols(self.exo.size, q, self.scalar)

    def error_bound(self, wd: sp.Expr) -> sp.Expr:
        """‖w − ŵ‖₂ ≤ ‖C‖₂·√κ(P)·sup‖δ‖/λ0 with sup‖δ‖ = wd (|w^(r)| for order r)."""
        return sp.Float(self.certificate.error_bound(wd, self.exo.C), 15)

    def check(self, design) -> None:
        """Every number the backends read is a normal double: K's entries, λ0, the bound."""
        for k, e in enumerate(self.K):
            require_double(f"K[{k // self.K.cols}][{k % self.K.cols}]", e, zero=True)
        require_double("lambda0", self.lambda0, why="the certified rate of A - K D C")
        if design.estimation_error_bound is not None:
            require_double("estimation_error_bound", design.estimation_error_bound,
                           why="|C| sqrt(kappa(P)) wd/lambda0")

    def describe(self, design) -> str:
        return (f"Derivation(name={design.name!r}, disturbance_model="
                f"{[m.kind for m in self.exo.models]}, S={self.exo.size}, "
                f"lambda0={float(self.lambda0):.6g}, matched={design.matched})")


class ExosystemShape:
    """The model's shape strategy with the exosystem's gain and observer (module docstring)."""

    chain_stage = property(lambda self: self.base.chain_stage)
    observer_stage = "the exosystem observer (#22)"

    def __init__(self, base):
        self.base = base
        self.gain: ExosystemGain | None = None

    def outputs(self, system, graph):
        return self.base.outputs(system, graph)

    def chains(self, system, graph, outputs):
        return self.base.chains(system, graph, outputs)

    def matching(self, system, graph):
        return self.base.matching(system, graph)

    def controller(self, *args):
        return self.base.controller(*args)

    def warnings(self, *args):
        return self.base.warnings(*args)

    def design(self, system, D: sp.ImmutableMatrix, graph: Graph, seconds: float):
        """K and its certificate (no warnings of its own)."""
        values = exact_parameter_values(system)
        exo = _ex().exosystem(system.disturbance_model, values)
        scalar = not system.is_vector
        with stage("the exosystem observer's nominal D and its range over the domain"):
            if scalar:
                bounds = obs.n_bounds(system, D[0, 0], graph, seconds=seconds)
                nominal, ends, labels = _scalar_range(bounds)
                depends = []
            else:
                bounds = None
                nominal, depends = _vector_nominal(system, D, graph, values)
        K, source = _gain(system, exo, nominal)
        with stage("certifying the exosystem observer (A - K D C) over the domain"):
            if scalar or not depends:
                if not scalar:
                    ends, labels = [nominal], ["the constant D"]
                cert = _ex().certify(exo, K, nominal, ends, labels)
            else:
                cert = _box_certificate(system, exo, K, nominal, D, depends, values, seconds)
        constant = len(ends) == 1 if scalar else not depends
        self.gain = exosystem_gain(exo, K, source, nominal, cert, constant, bounds, scalar)
        return self.gain, ()

    def observer(self, system, chains, D, symbols, graph: Graph) -> obs.Observer:
        """p, l, ż, the drift and ŵ (module docstring), with ξ̂ = z + p."""
        gain = self.gain
        A, C, K = gain.exo.A, gain.exo.C, sp.Matrix(gain.K)
        Z = sp.Matrix(symbols[1])
        phi = sp.Matrix([c.output_derivative for c in chains])
        grads = sp.Matrix([list(gradient(e, system.states, graph)) for e in phi])
        drift = sp.Matrix(obs.drift_derivatives(system, phi, graph))
        p = K * phi
        xi = Z + p
        z_dot = A * xi - K * (sp.Matrix(D) * C * xi + drift)
        l = sp.ImmutableMatrix((K * grads).applyfunc(lambda e: finish(e, graph)))
        done = lambda m: tuple(finish(e, graph) for e in m)  # noqa: E731
        return obs.Observer(done(p), l, done(z_dot), done(drift), done(C * xi))


def exosystem_symbols(size: int, q: int, scalar: bool) -> tuple:
    """The internal symbols of an exosystem design with S = ``size`` states: (no gain symbols,
    z_1..z_S, ŵ); read by the design and by the cache, which must know them before the gain."""
    W = (obs.W_HAT,) if scalar else tuple(obs.estimate_symbols(q))
    return sp.ImmutableMatrix(0, 0, []), tuple(obs.state_symbols(size)), W


def exosystem_gain(exo, K, source: str, nominal, cert, constant: bool, bounds,
                   scalar: bool) -> ExosystemGain:
    """The gain with, for a constant D, the exact poles of A − K D C and the frequency response
    (computed from K and D̄ alone: derive and a loaded cache share this)."""
    poles = response = None
    if constant:
        ex = _ex()
        M = ex.error_matrix(exo, K, nominal)
        poles, response = tuple(ex.exact_poles(M)), tuple(ex.frequency_response(exo, K, nominal))
    return ExosystemGain(exo, sp.ImmutableMatrix(K), source, sp.ImmutableMatrix(nominal), cert,
                         constant, poles, response, bounds, scalar)


def _scalar_range(bounds: obs.NBounds):
    """D̄ = sign(n)·n0 and the ends sign(n)·n0, sign(n)·n_max of n's certified range."""
    lo, hi = (sp.Integer(bounds.sign) * v for v in (bounds.n0, bounds.n_max))
    nominal = sp.Matrix([[lo]])
    if lo == hi:
        return nominal, [nominal], [f"n = {lo}"]
    return nominal, [nominal, sp.Matrix([[hi]])], [f"n = {float(lo):.6g}", f"n = {float(hi):.6g}"]


def _vector_nominal(system, D, graph, values):
    """D(x̄) at the nominal point, exact, and the states D depends on."""
    at = nominal_point(system)
    nominal = sp.Matrix(D.xreplace({**values, **at}))
    return nominal, gain_dependence(system, D, graph)


def _gain(system, exo, nominal) -> tuple:
    """K given, or placed at D̄ from bandwidth or poles, and how it was chosen."""
    if system.observer_gain is not None:
        return sp.ImmutableMatrix(system.observer_gain), "given"
    if system.bandwidth is not None:
        K = _ex().design_gain(exo, nominal, bandwidth=system.bandwidth)
        return K, (f"placed from bandwidth = {system.bandwidth}: every pole of A - K D C at "
                   f"-{system.bandwidth} 1/s at the nominal D")
    K = _ex().design_gain(exo, nominal, poles=system.observer_poles)
    return K, "placed at the given poles at the nominal D"


def _box_certificate(system, exo, K, nominal, D, depends, values, seconds):
    """The branch-and-bound certificate over the domain's box of the states D depends on."""
    box = state_box(system, depends, "D(x)", "the exosystem observer")
    centre = {s: 0.5 * (lo + hi) for s, (lo, hi) in box.items()}
    if len(depends) <= _MAX_CORNER_STATES:
        samples = [dict(zip(depends, c)) for c in itertools.product(*box.values())]
    else:
        samples = [{**centre, s: v} for s in depends for v in box[s]]
    return _ex().certify_over_box(exo, K, nominal, D, box, dict(values), [centre, *samples],
                               seconds)


__all__ = ["ExosystemGain", "ExosystemShape", "exosystem_gain", "exosystem_symbols"]
