"""The observer's gain, the one part of the design whose algorithm differs by shape (#21 item 1):
a strategy chosen by the model's shape, read by the one derive pipeline.

* :class:`ScalarGain` (one input, one disturbance, given as scalars): n(x) of Assumption 1 has
  certified bounds n0 ≤ |n(x)| ≤ n_max and a sign, p0 is chosen by :func:`~.observer.choose_p0`
  (given, the exact pole p0 = sign(n)·λ/n0 from ``bandwidth``, or from the bound (7)), the error
  decays at least at |p0|·n0 and |w − ŵ| ≤ |wd/(p0 n0)|.
* :class:`MatrixGain` (a vector model): P0 (q×q) given, or λ·D(x̄)⁻¹ from ``bandwidth`` at the
  nominal point x̄, scaled for ``error_bound``; the rate λ0 ≤ min λ_min(½(P0 D + (P0 D)ᵀ)) is
  certified over the domain (:func:`rate`) with the fastest rate ν ≥ max ‖P0·D(x)‖₂
  (:func:`fastest_rate`), and ‖w − ŵ‖₂ ≤ wd/λ0.

Each strategy also names the steps of the pipeline that keep their scalar form (the scalar
messages, the scalar matching and controller, the order of the warnings) so that a scalar
model's every output stays byte for byte what it was.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import ClassVar

import sympy as sp
from sympy.core.evalf import PrecisionExhausted

from ..budget import limited, stage
from ..errors import DerivationError
from ..symbolic.graph import Graph
from ..symbolic.lie import constant_value, exact_parameter_values, state_dependence
from . import control, observer as obs
from .numbers import check_gain, check_scalar, check_vector, require_double
from .observer import state_box  # the domain box of a certificate (exo_gain reads it here)


@dataclass(frozen=True)
class ScalarGain:
    """p0 and the certified bounds of n(x) it rests on (Assumption 1, Remark 2, eq. 6)."""

    bounds: obs.NBounds        # n0, n_max, the sign of n and how they were certified
    p0: sp.Expr
    p0_source: str

    scalar: ClassVar[bool] = True
    chain_stage: ClassVar[str] = "the relative degree from the disturbance (L_g2 L_f^k h)"

    @property
    def matrix(self) -> sp.ImmutableMatrix:
        """p0 as the 1×1 P0."""
        return sp.ImmutableMatrix([[self.p0]])

    @staticmethod
    def symbols(q: int) -> tuple:
        """P0 (1×1), z and ŵ of the formulas: the scalar p0, z, w_hat."""
        return sp.ImmutableMatrix([[obs.P0]]), (obs.Z,), (obs.W_HAT,)

    chains = staticmethod(obs.scalar_chain)
    matching = staticmethod(control.matching)

    @staticmethod
    def outputs(system, graph: Graph) -> tuple:
        """The output's chain L_f^k h (computed once, shared with the controller)."""
        return (obs.OutputChain(system, graph),)

    @classmethod
    def design(cls, system, D: sp.ImmutableMatrix, graph: Graph, seconds: float):
        """n0, n_max and sign(n) certified, then p0 chosen (no warnings of its own)."""
        with stage("certifying n(x) over the domain"):
            nb = obs.n_bounds(system, D[0, 0], graph, seconds=seconds)
        p0, source = obs.choose_p0(system, nb.n0, nb.sign, nb.n_max)
        return cls(nb, p0, source), ()

    controller = staticmethod(control.controller)

    def error_bound(self, wd: sp.Expr) -> sp.Expr:
        """|wd/(p0 n0)| (eq. 7)."""
        return abs(wd / (self.p0 * self.bounds.n0))

    def dt_limit(self, method) -> sp.Expr | None:
        """``step_limit``/(|p0|·n_max): below it ``method`` contracts the error (None: every dt)."""
        if method.step_limit is None:
            return None
        return sp.Rational(repr(method.step_limit)) / (abs(self.p0) * self.bounds.n_max)

    check = staticmethod(check_scalar)

    @staticmethod
    def warnings(system, gain: tuple, ctrl: tuple, unused: tuple, domains: tuple) -> tuple:
        """The scalar design's order: the controller's, the model's, then the checks'."""
        return ctrl + tuple(system.warnings) + unused + domains

    def describe(self, design) -> str:
        from ..reporting import display
        return display.derivation_repr(design)


@dataclass(frozen=True)
class MatrixGain:
    """P0 (q×q) and the certified rates of P0·D(x) (the module docstring)."""

    p0: sp.ImmutableMatrix     # P0's values
    lambda0: sp.Expr           # ≤ min λ_min(½(P0 D + (P0 D)ᵀ)) over the domain
    lambda0_method: str
    rate_max: sp.Expr          # ≥ max ‖P0 D(x)‖₂ over the domain (the fastest rate)
    #: the sampled values beside the certified ones (#25 item 4): the smallest λ_min and the
    #: largest ‖P0·D‖₂ seen at points of the domain, so the truth lies in [lambda0,
    #: lambda0_sampled] and [rate_max_sampled, rate_max] (None: a cache written before them)
    lambda0_sampled: sp.Expr | None = None
    rate_max_sampled: sp.Expr | None = None

    scalar: ClassVar[bool] = False
    chain_stage: ClassVar[str] = "the relative degrees from the disturbances (L_g2 L_f^k h_j)"

    @property
    def matrix(self) -> sp.ImmutableMatrix:
        return self.p0

    @staticmethod
    def symbols(q: int) -> tuple:
        """P0's entries p0_11, ..., z_1..z_q, w_hat_1..w_hat_q."""
        return (obs.gain_symbols(q), tuple(obs.state_symbols(q)),
                tuple(obs.estimate_symbols(q)))

    chains = staticmethod(obs.output_chains)
    matching = staticmethod(control.vector_matching)

    @staticmethod
    def outputs(system, graph: Graph) -> tuple:
        """Each output's chain L_f^k h_j (computed once, shared with the controller)."""
        return tuple(obs.OutputChain(system, graph, h, f"h_{j + 1}")
                     for j, h in enumerate(system.h))

    @classmethod
    def design(cls, system, D: sp.ImmutableMatrix, graph: Graph, seconds: float):
        """P0 given or designed, λ0 and ν certified, with a warning when λ0 falls well below
        the bandwidth."""
        P0 = system.p0 if system.p0 is not None else designed_gain(
            system, D, 1 if system.bandwidth is None else system.bandwidth)
        check_gain(P0, system, "given" if system.p0 is not None else "bandwidth·D(x̄)⁻¹")
        with stage("certifying the rate λ0 of P0·D(x) over the domain"), _in_range(P0, system):
            depends = gain_dependence(system, sp.ImmutableMatrix(P0 * D), graph)
            lam0, method, lam_seen = rate(system, D, P0, graph, seconds, depends)
        if system.error_bound is not None:   # P0 scaled by c > 0: P0·D depends on the same states
            P0, lam0, method, lam_seen = _scaled_for_bound(system, P0, lam0, method, lam_seen)
        with stage("bounding the fastest rate max ‖P0·D(x)‖₂ over the domain"), \
                _in_range(P0, system):
            nu, nu_seen = fastest_rate(system, D, P0, graph, seconds, depends)
        notes = ()
        if system.bandwidth is not None and lam0 < system.bandwidth / 2:
            notes = (f"the certified rate lambda0 = {float(lam0):.6g} 1/s is below half the "
                     f"bandwidth {system.bandwidth} 1/s that designed P0 at the nominal point: "
                     "D(x) varies strongly over the domain",)
        return cls(P0, lam0, method, nu, lam_seen, nu_seen), notes

    @staticmethod
    def controller(*args):
        """:func:`.decoupling.vector_controller`, imported on first use (no scalar design does)."""
        from .decoupling import vector_controller
        return vector_controller(*args)

    def error_bound(self, wd: sp.Expr) -> sp.Expr:
        """wd/λ0."""
        return wd / self.lambda0

    def dt_limit(self, method) -> sp.Expr | None:
        """``disc_radius``·2λ0/ν² (ν = rate_max): the scalar limit when q = 1 (None: every dt)."""
        if method.disc_radius is None:
            return None
        return sp.Rational(repr(method.disc_radius)) * 2 * self.lambda0 / self.rate_max ** 2

    check = staticmethod(check_vector)

    @staticmethod
    def warnings(system, gain: tuple, ctrl: tuple, unused: tuple, domains: tuple) -> tuple:
        """The vector design's order: the model's, the gain's, the controller's, the checks'."""
        return tuple(system.warnings) + gain + ctrl + domains + unused

    def describe(self, design) -> str:
        return (f"VectorDerivation(name={design.name!r}, relative_degree="
                f"{design.relative_degree}, lambda0={float(self.lambda0):.6g}, "
                f"matched={design.matched})")


def shape_of(system) -> type:
    """The gain strategy of ``system``'s shape: :class:`MatrixGain` for several inputs or
    disturbances, else :class:`ScalarGain` (the one place the shape is decided for a design)."""
    return MatrixGain if system.is_vector else ScalarGain


# --------------------------------------------------------------------------- P0 and its rates

def _scaled_for_bound(system, P, lam1, method, seen):
    """P0 = c·P for error_bound ε: λ_min(sym(c P D)) = c·λ_min(sym(P D)) ≥ c·λ1 for c > 0, so
    c = wd/(ε λ1) (rounded up) gives wd/λ0 ≤ ε.  P0 is kept exact (the rationals of P's binary
    entries times c), so the certificate of P holds for it exactly; the sampled λ_min ``seen``
    scales by c too."""
    wd, eps = system.disturbance_rate, system.error_bound
    exact = sp.Rational(repr(float(wd))) / (sp.Rational(repr(float(eps))) * sp.Rational(lam1))
    require_double("the scale c = wd/(error_bound·lambda0) of P0", exact)
    c = sp.Rational(float(exact) * (1 + 1e-12))
    P0 = sp.ImmutableMatrix(P.applyfunc(lambda e: c * sp.Rational(e)))
    check_gain(P0, system, "scaled for error_bound")
    lam0 = sp.Float(float(c * sp.Rational(lam1)) * (1 - 1e-14), 15)
    return P0, lam0, (f"{method}; P0 = c·D(x̄)⁻¹ scaled by c = {float(c):.6g} so that "
                      f"wd/lambda0 <= error_bound = {float(eps):g}"), \
        sp.Float(float(c) * float(seen), 15)


@contextmanager
def _in_range(P0, system):
    """The rate computations with P0 in the range of doubles but its products beyond it
    (P0 = 1e308·I): a one-line DerivationError naming P0 rather than mpmath's or Python's
    arithmetic error."""
    try:
        yield
    except (PrecisionExhausted, OverflowError, ZeroDivisionError) as exc:
        values = exact_parameter_values(system)
        largest = max((abs(float(e.xreplace(values))) for e in P0), default=0.0)
        raise DerivationError(f"P0 (entries up to {largest:.4g} in magnitude) is beyond the "
                              f"range where the rate of P0·D(x) can be computed in doubles "
                              f"({type(exc).__name__}): use a smaller gain or bandwidth") \
            from None


def nominal_point(system) -> dict:
    """x̄, where bandwidth or error_bound design P0: ``nominal``, else the domain's centre (0 for
    a state without a domain), exact."""
    if system.nominal is not None:
        return dict(zip(system.states, system.nominal))
    return {x: (sp.Rational(repr(system.domain[x][0])) + sp.Rational(repr(system.domain[x][1])))
            / 2 if x in system.domain else sp.Integer(0) for x in system.states}


def designed_gain(system, D: sp.ImmutableMatrix, lam=None) -> sp.ImmutableMatrix:
    """P0 = λ·D(x̄)⁻¹ for ``bandwidth`` λ (or ``lam``): P0·D(x̄) = λ·I, so the error decays at λ in every
    direction at the nominal point x̄ (``nominal``, default the domain's centre, 0 for a state
    without a domain); rate() then certifies what holds over the whole domain."""
    values = exact_parameter_values(system)
    at = nominal_point(system)
    with limited("designing P0 from the bandwidth"):
        Dbar = sp.Matrix(D.xreplace({**values, **at}))          # exact numbers
        scale = max((abs(float(e)) for e in Dbar), default=1.0) or 1.0
        if abs(float(Dbar.det())) <= 1e-12 * scale ** Dbar.rows:
            raise DerivationError("D(x) is singular at the nominal point "
                                  + ", ".join(f"{x} = {v}" for x, v in at.items())
                                  + ": bandwidth cannot design P0 = bandwidth·D⁻¹ there (give "
                                  "[observer] nominal = [...] elsewhere, or P0)")
        lam = system.bandwidth if lam is None else lam
        P0 = (lam * Dbar.inv()).applyfunc(lambda e: sp.Float(sp.N(e, 30), 15))
    return sp.ImmutableMatrix(P0)


def gain_dependence(system, M: sp.ImmutableMatrix, graph: Graph) -> list:
    """The states P0·D (``M``) depends on at the parameter values, in the order found (the zero
    test of :func:`~dobc_sym.symbolic.lie.state_dependence` on every entry)."""
    depends = []
    for i, e in enumerate(M):
        for x in state_dependence(e, system, graph, f"(P0·D)[{i // M.cols}][{i % M.cols}]"):
            if x not in depends:
                depends.append(x)
    return depends


def rate(system, D: sp.ImmutableMatrix, P0: sp.ImmutableMatrix, graph: Graph,
         seconds: float, depends: list | None = None) -> tuple[sp.Expr, str, sp.Expr]:
    """(λ0, how it was found, the smallest λ_min sampled): λ0 exact when P0·D depends on no
    state (at the parameter values; the sample is λ0 itself), else a certified lower bound of
    min λ_min(½(P0 D + (P0 D)ᵀ)) over the [domain] box, beside the smallest value the branch
    and bound saw at a point.  ``depends``: the states of :func:`gain_dependence`, when
    known."""
    M = sp.ImmutableMatrix(P0 * D)
    what = "the symmetric part of P0·D(x)"
    if depends is None:
        depends = gain_dependence(system, M, graph)
    if not depends:
        values = exact_parameter_values(system)
        A = sp.Matrix(M.shape[0], M.shape[1], lambda i, j: constant_value(
            M[i, j], system, graph, "P0·D"))
        with limited("the eigenvalues of P0·D"):
            eigs = sp.Matrix((A + A.T) / 2).eigenvals()
            lam0 = min(eigs, key=lambda v: float(sp.re(v)))
        if not lam0 > 0:
            singular = sp.Matrix(D.xreplace(values)).det() == 0
            raise DerivationError(f"{what} has smallest eigenvalue {lam0}, not positive: the "
                                  "observer error does not converge"
                                  + ("; D is singular" if singular else ""))
        return (lam0, "exact: P0·D does not depend on the state at the model's parameter values",
                lam0)
    box = state_box(system, depends, "P0·D(x)", "λ0")
    from ..symbolic.eigen import min_eigenvalue  # deferred: numpy, which a scalar derive skips
    b = min_eigenvalue(M, box, dict(system.parameter_values), what=what, seconds=seconds,
                       singular=D)
    where = ", ".join(f"{s.name} in [{lo:g}, {hi:g}]" for s, (lo, hi) in box.items())
    return sp.Float(b.lower, 15), (f"certified by branch and bound ({b.method}) over {where} "
                                   f"({b.boxes} boxes)"), sp.Float(b.best, 15)


def fastest_rate(system, D: sp.ImmutableMatrix, P0: sp.ImmutableMatrix, graph: Graph,
                 seconds: float, depends: list | None = None) -> tuple[sp.Expr, sp.Expr]:
    """(ν ≥ max over the domain of ‖P0 D(x)‖₂, the largest norm sampled): exact (rounded up)
    when P0·D depends on no state, else certified by
    :func:`~dobc_sym.symbolic.eigen.norm_bound` over the [domain] box."""
    M = sp.ImmutableMatrix(P0 * D)
    if depends is None:
        depends = gain_dependence(system, M, graph)
    values = dict(system.parameter_values)
    if not depends:
        import numpy as np
        A = np.array([[float(constant_value(M[i, j], system, graph, "P0·D"))
                       for j in range(M.cols)] for i in range(M.rows)])
        norm = float(np.linalg.norm(A, 2))
        return sp.Float(norm * (1 + 1e-12), 15), sp.Float(norm, 15)
    box = {s: system.domain[s] for s in depends}
    from ..symbolic.eigen import norm_bound       # deferred: numpy (as min_eigenvalue)
    got = norm_bound(M, box, values, what="P0·D(x)", seconds=min(seconds, 30.0))
    return sp.Float(got.upper, 15), sp.Float(got.best, 15)


