"""The composite law of vector models (issue #14), by input decoupling: u = α(x) + β(x)·ŵ
with u ∈ ℝ^m, ŵ ∈ ℝ^q.

* α is given (``[controller] alpha = [...]``, m expressions), or designed for a square system
  (m = q outputs) by input-output linearisation, ``kind = "feedback_linearization"``: for each
  output j the relative degree r_j from the inputs, the input decoupling matrix
  A(x)_jk = L_(g1,k) L_f^(r_j−1) h_j, certified non-singular over the [domain], b_j = L_f^(r_j) h_j
  and α = A⁻¹(v − b) with v_j = y_dj^(r_j) − Σ_(i<r_j) c_ji (L_f^i h_j − y_dj^(i)).  For a robot
  arm with h = q this is computed torque (A = M(q)⁻¹, α = M v + C q̇ + G).
* β = −G0 when g1·G0 = g2 (Theorem 3 with matrices).  Otherwise, with a feedback-linearising
  baseline, β = −A⁻¹E with E_jk = Σ_(i=ρ_j..r_j) c_ji L_(g2,k) L_f^(i−1) h_j (c_j,r_j = 1; the row
  is 0 when ρ_j > r_j): the scalar mismatched gain row by row, which removes the steady output
  offset of a constant w.  With a given α and no matching, β = none: the law is α alone, with a
  warning (the observer stands).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import sympy as sp
from sympy import S

from ..budget import BudgetExceeded, limited, stage
from ..errors import DerivationError
from ..model.controller import base_references
from ..symbolic.certify import Vanishes, bound_abs
from ..symbolic.expansion import bounded
from ..symbolic.graph import Graph, finish
from ..symbolic.internal import spoken
from ..symbolic.lie import constant_value, state_dependence
from .control import (_defined_over_domain, coefficients_for, offset_gain, outer_loop,
                      zero_dynamics, zero_dynamics_warning)
from .observer import column_degree


@dataclass(frozen=True)
class VectorController:
    """The composite law of a vector model and what it was built from."""

    input_degrees: tuple | None       # r_j per output (feedback linearisation), else None
    decoupling: sp.ImmutableMatrix | None     # A(x), q×m
    decoupling_method: str | None     # how det A(x) ≠ 0 was shown
    coefficients: tuple | None        # (c_j0, ..., c_j(r_j−1)) per output
    alpha: tuple | None               # m expressions
    beta: sp.ImmutableMatrix | None   # m×q
    beta_kind: str                    # "matched", "mismatched" or "none"
    beta_reason: str
    control: tuple | None             # u = α + β ŵ, m expressions over w_hat_1..q
    zero_dynamics: dict | None
    warnings: tuple

    input_relative_degree = property(lambda self: self.input_degrees)
    input_gain = property(lambda self: self.decoupling)      # A(x)


def no_controller(matching) -> VectorController:
    """What a model without a [controller] has: β from the matching alone."""
    if matching.matched:
        return VectorController(None, None, None, None, None, -matching.g0, "matched",
                                "g1·G0 = g2 (eq. 11): beta = -G0 (Theorem 3)", None, None, ())
    return VectorController(None, None, None, None, None, None, "none",
                            f"not matched ({matching.reason}) and no baseline", None, None, ())


def vector_controller(system, graph: Graph, chains, outputs, matching, symbols,
                      seconds: float) -> VectorController:
    """α (given or computed torque), β and u = α + β ŵ (module docstring); ``outputs`` are the
    observer's :class:`~.observer.OutputChain` of each h_j (their L_f^k h_j are reused),
    ``symbols`` the design's P0, z and ŵ."""
    w_hat = symbols[2]
    if system.controller_kind is None:
        return no_controller(matching)
    warnings: list[str] = []
    degrees = A = method = coeffs = None
    if system.controller_kind == "feedback_linearization":
        with stage("the input relative degrees and the decoupling matrix A(x)"):
            degrees, A, b, outs = _decoupling(system, graph, outputs)
            method = _certify_decoupling(system, graph, A, seconds)
        coeffs = tuple(coefficients_for(system, system.poles and system.poles[j],
                                        system.coefficients and system.coefficients[j], r,
                                        f" of output {j + 1}")
                       for j, r in enumerate(degrees))
        with stage("the computed-torque law alpha = A^-1 (v - b)"):
            alpha = _linearising_law(system, A, b, outs, coeffs, graph)
    else:
        alpha = tuple(system.alpha)
    if matching.matched:
        beta, kind = -matching.g0, "matched"
        reason = "g1·G0 = g2 (eq. 11): beta = -G0 (Theorem 3)"
    elif coeffs is not None:
        with stage("the mismatched disturbance gain beta"):
            beta = _mismatched_gain(system, graph, chains, degrees, A, outs, coeffs)
        kind = "mismatched"
        reason = ("not matched: beta = -A^-1 E, E_jk = sum_{i=rho_j..r_j} c_ji L_g2k "
                  "L_f^(i-1) h_j, removes the steady output offset of a constant disturbance "
                  "(the scalar rule of Yang, Chen & Li 2011, row by row)")
    else:
        beta, kind = None, "none"
        reason = (f"not matched ({matching.reason}); a given alpha has no disturbance gain "
                  "without the matching condition g1·G0 = g2")
        warnings.append(f"the disturbances are not matched ({matching.reason}): beta = none, "
                        "so the control law is the baseline alpha alone and w_hat is not used; "
                        "use kind = \"feedback_linearization\" for a mismatched beta")
    if beta is not None:           # β divides by the state: certified defined, as the scalar's
        for k, j in itertools.product(range(beta.rows), range(beta.cols)):
            note = _defined_over_domain(system, graph, f"beta[{k}][{j}]", beta[k, j], seconds)
            if note:
                warnings.append(note + "; the composite law u = alpha + beta w_hat (8) is not "
                                       "defined there")
    control = alpha if beta is None else tuple(
        finish(a + sum((beta[k, j] * w_hat[j] for j in range(len(w_hat))), S.Zero), graph)
        for k, a in enumerate(alpha))
    zd = zero_dynamics(system, degrees) if degrees is not None else None
    if zero_dynamics_warning(zd):
        warnings.append(zero_dynamics_warning(zd))
    return VectorController(degrees, A, method, coeffs, alpha, beta, kind, reason, control, zd,
                            tuple(warnings))


def _decoupling(system, graph: Graph, outputs):
    """r_j, A(x) (rows L_g1 L_f^(r_j−1) h_j) and b_j = L_f^(r_j) h_j, with each output's chain
    (``outputs``, extended where r_j goes past the observer's ρ_j)."""
    m = len(system.inputs)
    columns = [list(system.g1[:, k]) for k in range(m)]
    labels = [f"g1_{k + 1}" for k in range(m)]
    degrees, rows, b, outs = [], [], [], []
    for j, (h, chain) in enumerate(zip(system.h, outputs)):
        rd = column_degree(system, graph, chain, columns, labels,
                           what="relative degree from the inputs through")
        if rd is None:
            raise DerivationError(f"no input reaches h_{j + 1} = {spoken(h, system)} (L_g1 L_f^k h_{j + 1} is "
                                  "identically zero for every k): it cannot be "
                                  "feedback-linearised")
        degrees.append(rd.rho)
        rows.append([finish(c, graph) for c in rd.n])
        b.append(finish(chain[rd.rho], graph))
        outs.append(chain)
    return tuple(degrees), sp.ImmutableMatrix(rows), b, outs


def _certify_decoupling(system, graph: Graph, A: sp.ImmutableMatrix, seconds: float) -> str:
    """det A(x) ≠ 0: exactly when it depends on no state, else certified over the [domain]."""
    with limited("the determinant of the decoupling matrix A(x)"):
        det = sp.factor(sp.cancel(bounded(A.det())))
    shown = spoken(det, system) if graph.tree_ops(det) < 200 else "det A(x)"
    depends = state_dependence(det, system, graph, "det A(x)")
    if not depends:
        if constant_value(det, system, graph, "det A(x)").is_zero:
            raise DerivationError(f"the decoupling matrix A(x) is singular (det A = {shown} is "
                                  "zero at the parameter values): the system cannot be "
                                  "feedback-linearised with these outputs")
        return "exact: det A(x) does not depend on the state"
    missing = [s.name for s in depends if s not in system.domain]
    if missing:
        raise DerivationError(f"det A(x) = {shown} depends on the state; the computed-torque "
                              "law divides by it: add a [domain] table with "
                              + ", ".join(f"{x} = [lower, upper]" for x in missing))
    box = {s: system.domain[s] for s in depends}
    try:
        got = bound_abs(det, box, dict(system.parameter_values), what=f"det A(x) = {shown}",
                        tolerance=1e9, need_upper=False, seconds=seconds)
    except Vanishes as exc:
        raise DerivationError(f"the decoupling matrix A(x) is singular inside the domain: "
                              f"{exc}") from None
    except BudgetExceeded:
        raise
    return (f"certified: |det A(x)| >= {float(got.lower):.6g} over "
            + ", ".join(f"{s.name} in [{lo:g}, {hi:g}]" for s, (lo, hi) in box.items()))


def _linearising_law(system, A, b, outs, coeffs, graph: Graph) -> tuple:
    """α = A⁻¹(v − b), simplified (for an arm: M v + C q̇ + G)."""
    refs = base_references(system.references)
    v = [outer_loop(system, chain, c, refs[j]) for j, (chain, c) in enumerate(zip(outs, coeffs))]
    with limited("solving A(x) alpha = v - b"):
        inverse = A.inv(method="ADJ").applyfunc(lambda e: sp.factor(sp.cancel(bounded(e))))
        rhs = sp.Matrix([vj - bj for vj, bj in zip(v, b)])
        alpha = (inverse * rhs).applyfunc(lambda e: sp.expand(sp.cancel(bounded(e))))
    return tuple(finish(e, graph) for e in alpha)


def _mismatched_gain(system, graph, chains, degrees, A, outs, coeffs) -> sp.ImmutableMatrix:
    """β = −A⁻¹E (module docstring)."""
    q = len(system.disturbances)
    columns = [list(system.g2[:, k]) for k in range(q)]
    E = sp.zeros(len(degrees), q)
    for j, (rho, r) in enumerate(zip((c.rho for c in chains), degrees)):
        if rho > r:
            continue
        for k, col in enumerate(columns):
            E[j, k] = offset_gain(system, outs[j], coeffs[j], rho, col, graph)
    with limited("solving A(x) beta = -E"):
        beta = (-A.inv(method="ADJ") * E).applyfunc(lambda e: sp.factor(sp.cancel(bounded(e))))
    return sp.ImmutableMatrix(beta.applyfunc(lambda e: finish(e, graph)))
