"""The composite control law of the paper: matching (11), β = −g0 (Theorem 3), u = α + βŵ (8)."""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import sympy as sp

from .. import functions
from ..errors import DerivationError
from ..model.controller import derivative_name
from ..budget import BudgetExceeded, limited
from ..symbolic.certify import Vanishes, bound_abs, check_denominators, denominators
from ..symbolic.expansion import bounded
from ..symbolic.graph import Graph, canonical, finish
from ..symbolic.internal import spoken
from ..symbolic.lie import (Undecided, constant_value, is_identically_zero, lie_derivative,
                             state_dependence)
from .observer import W_HAT, relative_degree


@dataclass(frozen=True)
class Matching:
    matched: bool
    g0: sp.Expr | sp.ImmutableMatrix | None    # a scalar model's g0; G0 (m×q) of a vector one
    reason: str



def _vanishes(expr, system, graph: Graph, what: str) -> bool:
    """The zero test of the matching condition (11): an undecided test is its error."""
    try:
        return is_identically_zero(expr, system, graph, what)
    except Undecided as exc:
        raise DerivationError(f"matching condition (11): {exc}") from None


def matching(system, graph: Graph) -> Matching:
    """Solve g1(x)·g0(x) = g2(x) (eq. 11) for a scalar g0, exactly.

    g0 is g2_i/g1_i for the first entry i where g1 is not identically zero; the condition holds
    when g1_j·g0 − g2_j is identically zero for every j.
    """
    g1, g2 = system.g1, system.g2
    pivot = next((i for i, gi in enumerate(g1) if not _vanishes(gi, system, graph, f"g1[{i}]")),
                 None)
    if pivot is None:
        return Matching(False, None, "g1 is zero: the input does not enter the plant")
    with limited("solving the matching condition (11)"):
        g0 = sp.cancel(bounded(g2[pivot] / g1[pivot]))
    for j in range(len(g1)):
        if j == pivot:
            continue
        with limited("solving the matching condition (11)"):
            residual = canonical(sp.cancel(bounded(g1[j] * g0 - g2[j])))
        if not _vanishes(residual, system, graph, f"g1[{j}]·g0 − g2[{j}]"):
            return Matching(False, None,
                            f"g1·g0 = g2 has no solution: with g0 = {g0} from entry {pivot}, "
                            f"entry {j} leaves {residual}")
    return Matching(True, g0, f"g0 = g2[{pivot}]/g1[{pivot}] solves g1·g0 = g2")


def vector_matching(system, graph: Graph) -> Matching:
    """G0 (m×q) with g1·G0 = g2: G0 = g1_S⁻¹ g2_S on the first set S of m rows where g1 is
    non-singular (its determinant not identically zero, by the zero test), then every entry of
    g1·G0 − g2 checked with the zero test.  When g1's columns are dependent (no such S) the
    system is solved by Gauss-Jordan elimination with the free entries set to 0."""
    g1, g2 = sp.Matrix(system.g1), sp.Matrix(system.g2)
    if g1.rows != g2.rows or g1.cols == 0:
        return Matching(False, None, "g1 has no columns")
    if (G0 := _copied_columns(g1, g2)) is not None:
        return Matching(True, G0, "G0 solves g1·G0 = g2 exactly")
    G0 = _square_solve(system, graph, g1, g2)
    if G0 is None:
        try:
            with limited("solving the matching condition g1·G0 = g2"):
                sol, free = g1.gauss_jordan_solve(g2)
                G0 = sol.xreplace({t: 0 for t in free})
        except ValueError:
            return Matching(False, None, "g1·G0 = g2 has no solution: g2 is not in the "
                                               "span of g1's columns")
    with limited("solving the matching condition g1·G0 = g2"):
        G0 = G0.applyfunc(lambda e: sp.factor(sp.cancel(bounded(e))))
        residual = (g1 * G0 - g2).applyfunc(lambda e: canonical(sp.cancel(bounded(e))))
    for i, j in itertools.product(range(residual.rows), range(residual.cols)):
        if not _vanishes(residual[i, j], system, graph, f"(g1·G0 − g2)[{i}][{j}]"):
            return Matching(False, None, f"g1·G0 = g2 has no solution: entry "
                                         f"[{i}][{j}] leaves {residual[i, j]}")
    return Matching(True, sp.ImmutableMatrix(G0), "G0 solves g1·G0 = g2 exactly")


def _copied_columns(g1: sp.Matrix, g2: sp.Matrix) -> sp.ImmutableMatrix | None:
    """G0 of unit columns when every column of g2 is (structurally) a column of g1 — g1 = g2
    for torques entering beside the inputs: g1·e_k = g2_c holds by construction, so no solve,
    cancel or zero test is needed (a 3-link arm's M⁻¹ took minutes there).  None otherwise."""
    cols = [list(g1.col(k)) for k in range(g1.cols)]
    G0 = sp.zeros(g1.cols, g2.cols)
    for c in range(g2.cols):
        column = list(g2.col(c))
        if column not in cols:
            return None
        G0[cols.index(column), c] = 1
    return sp.ImmutableMatrix(G0)


def _square_solve(system, graph: Graph, g1: sp.Matrix, g2: sp.Matrix) -> sp.Matrix | None:
    """g1_S⁻¹ g2_S for the first m rows S (in order, rows of zeros skipped) where det g1_S is
    not identically zero; None when no set of rows is tried successfully (at most 200)."""
    m = g1.cols
    rows = [i for i in range(g1.rows) if any(e != 0 for e in g1.row(i))]
    for k, S in enumerate(itertools.combinations(rows, m)):
        if k >= 200:
            return None
        sub = g1.extract(list(S), list(range(m)))
        with limited("solving the matching condition g1·G0 = g2"):
            det = sp.cancel(bounded(sub.det(method="berkowitz")))
        try:
            if is_identically_zero(det, system, graph, "a determinant of g1's rows"):
                continue
        except Undecided:
            continue
        with limited("solving the matching condition g1·G0 = g2"):
            return sub.adjugate() * g2.extract(list(S), list(range(g2.cols))) / det
    return None


def composite_law(system, match: Matching, alpha: sp.Expr | None,
                  beta: sp.Expr | None) -> sp.Expr | None:
    """u = α(x) + β(x)·ŵ (eq. 8), when there is a baseline α."""
    if alpha is None:
        return None
    if system.controller_kind == "expression" and not match.matched:
        raise DerivationError(
            f"the disturbance is not matched ({match.reason}); a hand-written alpha needs the "
            "matching condition g1·g0 = g2 (eq. 11) for beta = -g0. For an unmatched "
            "disturbance use [controller] kind = \"feedback_linearization\" with poles or "
            "coefficients: dobc-sym then designs alpha and the mismatched beta together")
    return alpha + beta * W_HAT


# --------------------------------------------------------------------------- the baseline

@dataclass(frozen=True)
class InputDegree:
    r: int | None                    # relative degree from u to h (None: u never reaches h)
    gain: sp.Expr | None             # L_g1 L_f^(r-1) h
    certified: bool                  # the gain is proven non-zero (constant, or over the domain)
    note: str


def input_relative_degree(system, graph: Graph, chain, *, required: bool,
                          seconds: float = 60.0) -> InputDegree:
    """r from u to h, with L_g1 L_f^(r−1)h shown non-zero like n(x): exactly when it is constant,
    certified over the [domain] box otherwise.  ``required`` (a feedback-linearising baseline
    divides by it) turns what cannot be shown into an error."""
    rd = relative_degree(system, graph, chain, system.g1, "g1")
    if rd is None:
        if required:
            raise DerivationError("the input never reaches h (L_g1 L_f^k h is identically zero "
                                  "for every k): h cannot be feedback-linearised")
        return InputDegree(None, None, False, "the input does not reach h")
    gain = finish(rd.n, graph)
    what = f"L_g1 L_f^{rd.rho - 1} h"
    shown = f"{what} = " + (sp.sstr(spoken(gain, system)) if graph.tree_ops(gain) < 200 else
                            "L_g1 L_f^(r-1) h")

    def uncertified(note: str, why: str = "") -> InputDegree:
        """Only a feedback-linearising law needs the gain: for anything else, a warning."""
        if required:
            raise DerivationError(note + why)
        return InputDegree(rd.rho, gain, False, f"{note} (so the input relative degree is not "
                                                "certified; only a feedback-linearising "
                                                "baseline needs it)")
    try:
        depends = state_dependence(gain, system, graph, what)
        if not depends:
            if constant_value(gain, system, graph, what).is_zero:
                return uncertified(f"{shown} is zero at the model's parameter values")
            return InputDegree(rd.rho, gain, True, "constant")
        missing = [s.name for s in depends if s not in system.domain]
        if missing:
            return uncertified(f"{shown} depends on the state; add a [domain] table with "
                               + ", ".join(f"{m} = [lower, upper]" for m in missing)
                               + " to certify it")
        bound_abs(gain, {s: system.domain[s] for s in depends}, dict(system.parameter_values),
                  what=shown, tolerance=1e9, need_upper=False, seconds=seconds)
    except Vanishes as exc:
        return uncertified(str(exc), ": the feedback-linearising law divides by it")
    except BudgetExceeded:           # the command's budget is spent: that stops everything
        raise
    except DerivationError as exc:   # undecided, or past this certificate's own time limit
        return uncertified(str(exc))
    return InputDegree(rd.rho, gain, True, "certified non-zero over the domain")


def coefficients_for(system, poles, coefficients, r: int, which: str = "") -> tuple:
    """[c0, ..., c(r−1)] of one output's closed loop s^r + c(r−1) s^(r−1) + ... + c0: given, or
    from the poles (``which`` names the output in errors)."""
    if coefficients is not None:
        c = tuple(coefficients)
        if len(c) != r:
            raise DerivationError(f"controller.coefficients{which} has {len(c)} entries; the "
                                  f"relative degree from u to h{which} is {r}, so {r} are "
                                  f"needed (c0..c{r - 1})")
        _check_hurwitz(system, c)
        return c
    if len(poles) != r:
        raise DerivationError(f"controller.poles{which} has {len(poles)} entries; the relative "
                              f"degree from u to h{which} is {r}, so {r} poles are needed")
    s = sp.Symbol("s")
    poly = sp.Poly(sp.expand(sp.Mul(*[s - p for p in poles])), s)
    coeffs = poly.all_coeffs()[::-1]          # c0 .. c(r-1), 1: real, conjugates cancel
    return tuple(sp.re(sp.expand(c)) for c in coeffs[:-1])


def _check_hurwitz(system, c) -> None:
    import numpy as np  # deferred: `dobc-sym derive` without a baseline needs no numpy

    values = dict(system.parameter_values)
    try:
        num = [float(ci.xreplace(values)) for ci in c]
    except TypeError:
        raise DerivationError("controller.coefficients must be numbers at the parameter "
                              "values") from None
    roots = np.roots([1.0, *num[::-1]])
    if np.any(roots.real >= 0):
        raise DerivationError(
            "s^r + c(r-1) s^(r-1) + ... + c0 is not Hurwitz: its roots "
            + ", ".join(f"{z:.4g}" for z in roots) + " are not all in the open left half-plane")


def outer_loop(system, chain, coeffs: tuple, yd: sp.Symbol | None = None) -> sp.Expr:
    """v = y_d^(r) − Σ_(i<r) c_i (L_f^i h − y_d^(i)), r = len(coeffs), for one output's chain:
    y_d is the reference ``yd`` (default the first), its derivatives the references named after
    them (yd_dot, yd_ddot, yd_dddot, yd_d4, ...), 0 where not listed."""
    r = len(coeffs)
    yd = system.references[0] if yd is None else yd
    names = {s.name: s for s in system.references}
    ref = [yd] + [names.get(derivative_name(yd.name, i), sp.Integer(0)) for i in range(1, r + 1)]
    return ref[r] - sp.Add(*[coeffs[i] * (chain[i] - ref[i]) for i in range(r)])


def feedback_linearization(system, chain, gain: sp.Expr, coeffs: tuple, graph: Graph):
    """α = (v − L_f^r h)/(L_g1 L_f^(r−1) h), v the :func:`outer_loop` (input-output
    linearisation)."""
    v = outer_loop(system, chain, coeffs)
    return finish(sp.Mul(v - chain[len(coeffs)], sp.Pow(gain, -1)), graph)


def offset_gain(system, chain, coeffs: tuple, rho: int, column, graph: Graph) -> sp.Expr:
    """Σ_(i=ρ..r) c_i L_column L_f^(i−1) h (c_r = 1, r = len(coeffs)) of one output's chain:
    the numerator of the mismatched β, scalar or one entry of E."""
    c = list(coeffs) + [sp.Integer(1)]
    return sp.Add(*[c[i] * lie_derivative(chain[i - 1], system.states, column, graph)
                    for i in range(rho, len(c))])


def disturbance_gain(system, chain, rho: int, r: int | None, gain, coeffs, match: Matching,
                     graph: Graph) -> tuple[sp.Expr | None, str, str]:
    """β and its kind: −g0 when matched (Theorem 3); for a feedback-linearising baseline with an
    unmatched disturbance and ρ ≤ r, β = −(Σ_(i=ρ..r) c_i L_g2 L_f^(i−1) h)/(L_g1 L_f^(r−1) h),
    c_r = 1, which removes the steady output offset of a constant w; 0 when ρ > r."""
    if match.matched:
        return -match.g0, "matched", "g1·g0 = g2 (eq. 11): beta = -g0 (Theorem 3)"
    if coeffs is None:
        return None, "none", f"not matched ({match.reason}) and no feedback-linearising baseline"
    if rho > r:
        return sp.Integer(0), "none", (
            f"not matched, and the disturbance reaches h later than the input (rho = {rho} > "
            f"r = {r}): no static gain beta cancels it at the output, beta = 0")
    beta = finish(-offset_gain(system, chain, coeffs, rho, system.g2, graph) / gain, graph)
    return beta, "mismatched", (
        "not matched: beta = -(sum_{i=rho..r} c_i L_g2 L_f^(i-1) h)/(L_g1 L_f^(r-1) h) removes "
        "the steady output offset of a constant disturbance (Yang, Chen & Li 2011)")


def zero_dynamics(system, degrees) -> dict | None:
    """The zero dynamics' linearisation at the equilibrium, when r < n (``degrees``: r, or one
    r_j per output): the invariant zeros of the linearised plant (A, B, C) — the finite
    generalised eigenvalues of the Rosenbrock pencil [[A, B], [C, 0]] − s·[[I, 0], [0, 0]] —
    and whether they are stable, decided exactly (:mod:`.zero_stability`): ``stable`` only when
    that is certified; ``stability`` ("marginal", "inconclusive" or "undecided") and ``reason``
    when ``stable`` alone would not say it (absent, ``stable`` false means unstable)."""
    degrees = (degrees,) if isinstance(degrees, int) else tuple(degrees)
    n = len(system.states)
    if sum(degrees) >= n:
        return None
    import numpy as np  # deferred (after the return above): scipy.linalg costs 0.2 s of import
    import scipy.linalg  # that a model without zero dynamics never needs
    from .zero_stability import exact_verdict   # (nor this exact verdict on them)
    values = dict(system.parameter_values)
    xe = system.equilibrium or tuple(sp.Integer(0) for _ in system.states)
    at = {**values, **dict(zip(system.states, xe))}
    X = sp.Matrix(system.states)
    f = sp.Matrix(system.f)
    g1 = sp.Matrix(system.g1)                  # n×1, or n×m for a vector model
    f0 = np.array(f.xreplace(at), dtype=float).ravel()
    B = np.array(g1.xreplace(at), dtype=float).reshape(n, -1)
    m = B.shape[1]
    # the input that holds xe: least squares of g1(xe) u = -f(xe) (one input's in closed form)
    b = B[:, 0]
    ue = (np.array([-(b @ f0) / (b @ b) if b @ b > 0 else 0.0]) if m == 1
          else np.linalg.lstsq(B, -f0, rcond=None)[0])
    residual = np.abs(f0 + B @ ue).max()
    point = [float(v) for v in xe]
    if residual > 1e-9 * max(1.0, np.abs(f0).max()):
        return {"equilibrium": point, "computed": False,
                "reason": "the point is not an equilibrium (f + g1 u = 0 has no solution u); "
                          "give [controller] equilibrium"}
    kink = functions.kink_at([*f, *system.outputs], at, system.states)
    if kink is not None:
        return {"equilibrium": point, "computed": False,
                "reason": f"the model has no linearisation at the equilibrium "
                          f"({spoken(kink, system)} jumps or "
                          "kinks there)"}
    A = np.array((f + g1 * sp.Matrix(ue)).jacobian(X).xreplace(at), dtype=float)
    C = np.array(sp.Matrix(system.outputs).jacobian(X).xreplace(at), dtype=float)
    q = C.shape[0]
    M = np.block([[A, B], [C, np.zeros((q, m))]])
    N = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((q, n + m))]])
    ue = float(ue[0]) if m == 1 else [float(v) for v in ue]    # one input's as a number
    ev = scipy.linalg.eigvals(M, N)
    verdict = exact_verdict(system, degrees)
    zeros = sorted((_on_axis(complex(z), verdict.axis) for z in ev if np.isfinite(z)),
                   key=lambda z: (z.real, z.imag))
    out = {"equilibrium": point, "input": ue, "computed": True,
           "eigenvalues": [[z.real, z.imag] for z in zeros],
           "stable": verdict.stability == "stable"}
    if verdict.stability in ("marginal", "inconclusive", "undecided"):
        out.update(stability=verdict.stability, reason=verdict.reason)
    return out


def _on_axis(z: complex, axis: tuple) -> complex:
    """``z`` with a real part of exactly 0 when it is the rounded image of a root jω that the
    exact test put on the imaginary axis (the nearest such root, within rounding)."""
    for w in axis:
        if abs(z - complex(0.0, w)) <= 1e-6 * max(1.0, abs(w)):
            return complex(0.0, z.imag)
    return z


def zero_dynamics_warning(zd: dict | None) -> str | None:
    """The warning when the zero dynamics are not certified asymptotically stable."""
    if zd is None or not zd["computed"] or zd["stable"]:
        return None
    shown = ", ".join(f"{complex(a, b):.4g}" for a, b in zd["eigenvalues"])
    kind = zd.get("stability")
    if kind == "marginal":
        return (f"the zero dynamics are only marginally stable at the equilibrium: eigenvalues "
                f"{shown}; {zd['reason']}, and an input-output linearising baseline does not "
                "act on them")
    if kind == "undecided":
        return f"{zd['reason']} (eigenvalues {shown} in floating point)"
    if kind == "inconclusive":
        return (f"the zero dynamics' stability is {zd['reason']} (eigenvalues {shown}); an "
                "input-output linearising baseline does not act on them")
    return ("the zero dynamics are not asymptotically stable at the equilibrium: eigenvalues "
            f"{shown} are not all in the open left half-plane, and an input-output "
            "linearising baseline does not act on them")


# --------------------------------------------------------------------------- the controller

def _defined_over_domain(system, graph: Graph, label: str, expr, seconds: float) -> str | None:
    """None when ``expr`` (g0 or beta) is certified defined over the [domain] box, or none of its
    denominators depends on the state; else what is wrong, with the point (a warning: the
    observer stands)."""
    if expr is None:
        return None
    try:
        over = {x for den in denominators(expr)
                for x in state_dependence(den, system, graph, f"a denominator of {label}")}
        if not over:
            return None
        missing = [x.name for x in system.states if x in over and x not in system.domain]
        if missing:
            return (f"{label} = {expr} divides by an expression of the state; add a [domain] "
                    "table with " + ", ".join(f"{m} = [lower, upper]" for m in missing)
                    + " to certify that it is defined")
        check_denominators(system, {label: expr}, seconds=seconds)
    except Vanishes as exc:
        return str(exc)
    except BudgetExceeded:
        raise
    except DerivationError as exc:
        return f"{label} = {expr} could not be certified defined over the domain: {exc}"
    return None


@dataclass(frozen=True)
class Controller:
    """The composite law and what it was built from (eqs. 8, 11, Theorem 3, the baseline)."""

    inp: InputDegree                 # r, L_g1 L_f^(r-1) h and its certificate
    coefficients: tuple | None       # c0..c(r−1) of a feedback-linearising baseline
    alpha: sp.Expr | None            # the baseline
    beta: sp.Expr | None             # −g0 (Theorem 3), or the mismatched gain
    beta_kind: str                   # "matched", "mismatched" or "none"
    beta_reason: str
    control: sp.Expr | None          # eq. (8)
    zero_dynamics: dict | None       # linearised at the equilibrium, when r < n
    warnings: tuple

    @property
    def input_relative_degree(self) -> int | None:
        """r, from u to h."""
        return self.inp.r

    @property
    def input_gain(self) -> sp.Expr | None:
        """L_g1 L_f^(r−1) h."""
        return self.inp.gain


def controller(system, graph: Graph, chains, outputs, match: Matching, symbols,
               seconds: float) -> Controller:
    """The baseline α (given, or feedback-linearising), β and u = α + β·ŵ (8), with the input
    relative degree and the zero dynamics they rest on (``outputs``: h's one chain, shared with
    the observer's ``chains``; ``symbols``: the design's P0, z and ŵ, the scalar W_HAT)."""
    chain, rho = outputs[0], chains[0].rho
    fl = system.controller_kind == "feedback_linearization"
    inp = input_relative_degree(system, graph, chain, required=fl, seconds=seconds)
    coeffs = alpha = None
    if fl:
        coeffs = coefficients_for(system, system.poles, system.coefficients, inp.r)
        alpha = feedback_linearization(system, chain, inp.gain, coeffs, graph)
    elif system.alpha is not None:
        alpha = system.alpha
    beta, beta_kind, beta_reason = disturbance_gain(system, chain, rho, inp.r, inp.gain,
                                                    coeffs, match, graph)
    control = composite_law(system, match, alpha, beta)
    warnings = []
    zd = zero_dynamics(system, inp.r) if inp.r is not None else None
    if zero_dynamics_warning(zd):
        warnings.append(zero_dynamics_warning(zd))
    if inp.r is not None and not inp.certified:
        warnings.append(inp.note)
    for label, gain in (("g0", match.g0), ("beta", beta)):
        note = _defined_over_domain(system, graph, label, gain, seconds)
        if note:
            warnings.append(note + ("; the composite law u = alpha + beta w_hat (8) is not "
                                    "defined there" if control is not None else ""))
    return Controller(inp, coeffs, alpha, beta, beta_kind, beta_reason, control, zd,
                      tuple(warnings))


