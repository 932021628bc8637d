"""Abs differentiated twice (review of 5240f0a): Abs's derivative is the design's own step
(functions.AbsSlope, printed and generated as sign), whose Dirac impulse a factor vanishing at
its argument's zero cancels (x·δ(x) = 0, so x·|x| is twice differentiable) and which is refused
anywhere else, naming the Abs the model wrote; a sign the model writes stays refused.  Every
value below is by hand."""
from __future__ import annotations

import casadi as ca
import pytest
import sympy as sp

import dobc_sym
from dobc_sym.codegen.casadi import Translator
from dobc_sym.codegen.ir import Dag
from dobc_sym.errors import DerivationError
from dobc_sym.functions import AbsSlope, NoDerivative
from dobc_sym.symbolic.adjoint import reverse_gradient
from dobc_sym.symbolic.graph import Graph
from dobc_sym.symbolic.lie import directional_derivative, state_dependence

X1, X2, X3 = sp.symbols("x1 x2 x3", real=True)
STATES = [X1, X2, X3]
BOX = {x: (-1.0, 1.0) for x in STATES}
DX1 = [sp.S.One, sp.S.Zero, sp.S.Zero]                                # the direction d/dx1


def absdrag(h=X1, f1=None, f=None):
    """/tmp/review/m/absdrag.toml: f = [x2 - d·x1·|x1|, x3, -x3], g1 = g2 = [0, 0, 1], h = x1,
    d = 0.1, p0 = 5, poles -3, -3, -3."""
    d = sp.Symbol("d", real=True)
    if f is None:
        f = [X2 - d * X1 * sp.Abs(X1) if f1 is None else f1, X3, -X3]
    return dobc_sym.ControlAffineSystem(
        states=STATES, f=f, g1=[0, 0, 1], g2=[0, 0, 1], h=h, parameters={d: 0.1}, p0=5.0,
        domain=BOX, controller_kind="feedback_linearization", poles=[-3, -3, -3])


def at(expr, x1, x2=-0.3, x3=0.7, **extra):
    """``expr`` at the state, the parameter d = 0.1 and ``extra`` (by name: p0 is the
    design's own symbol)."""
    values = {"x1": x1, "x2": x2, "x3": x3, "d": 0.1, **extra}
    return float(expr.xreplace({s: values[s.name] for s in expr.free_symbols}))


@pytest.mark.parametrize("x1", [0.5, -0.5, 0.25])
def test_quadratic_drag_derives_at_relative_degree_three(x1):
    # By hand, with d = 0.1, p0 = 5: L_f h = x2 - d x1|x1|, whose gradient is [-2d|x1|, 1, 0];
    # L_f² h = x3 - 2d|x1| (x2 - d x1|x1|) = x3 - 2d|x1| x2 + 2d² x1³, so n = L_g2 L_f² h = 1 and
    # ρ = 3; l = p0 ∇L_f² h = p0 [-2d sign(x1) x2 + 6d² x1², -2d|x1|, 1].  The baseline: r = 3,
    # L_g1 L_f² h = 1, (s + 3)³ = s³ + 9s² + 27s + 27, and
    # α = -L_f³ h - 9 L_f² h - 27 L_f h - 27 (x1 - yd) with
    # L_f³ h = (-2d sign(x1) x2 + 6d² x1²)(x2 - d x1|x1|) - 2d|x1| x3 - x3.
    # (Before: "the design differentiates sign(x1): a step has no derivative", a sign never
    # written.)
    design = dobc_sym.derive(absdrag())
    assert design.relative_degree == 3 and design.n == 1 and design.input_relative_degree == 3
    d, p0, x2, x3, s = 0.1, 5.0, -0.3, 0.7, (1.0 if x1 > 0 else -1.0)
    lf1 = x2 - d * x1 * abs(x1)
    lf2 = x3 - 2 * d * abs(x1) * x2 + 2 * d ** 2 * x1 ** 3
    dx1 = -2 * d * s * x2 + 6 * d ** 2 * x1 ** 2
    lf3 = dx1 * lf1 - 2 * d * abs(x1) * x3 - x3
    assert at(design.p, x1, p0=p0) == pytest.approx(p0 * lf2, rel=1e-12)
    assert [at(e, x1, p0=p0) for e in design.l] == pytest.approx(
        [p0 * dx1, p0 * -2 * d * abs(x1), p0], rel=1e-12)
    assert tuple(design.coefficients) == (27, 27, 9)
    assert at(design.alpha, x1, yd=0.2) == pytest.approx(
        -lf3 - 9 * lf2 - 27 * lf1 - 27 * (x1 - 0.2), rel=1e-12)


def test_abs_twice_where_the_step_survives_is_refused_naming_abs():
    # h = x1 + x1|x1|, f = [x2, x3, 0]: h' = 1 + 2|x1| (>= 1, so n = h' never vanishes) and
    # h'' = 2 sign(x1).  L_f h = h' x2, L_f² h = 2 sign(x1) x2² + (1 + 2|x1|) x3: ρ = 3, and
    # l = p0 ∇L_f² h needs d sign(x1)/dx1 times 2 x2², which does not vanish at x1 = 0: an
    # impulse, refused, said of the model's Abs (before: "differentiates sign(x1)")
    graph = Graph()
    h = X1 + X1 * sp.Abs(X1)
    f = [X2, X3, sp.S.Zero]
    lf2 = directional_derivative(directional_derivative(h, STATES, f, graph), STATES, f, graph)
    for x1 in (0.5, -0.5):
        s = 1.0 if x1 > 0 else -1.0
        assert at(lf2, x1) == pytest.approx(2 * s * 0.09 + (1 + 2 * abs(x1)) * 0.7, rel=1e-12)
    with pytest.raises(DerivationError) as info:
        dobc_sym.derive(absdrag(h=h, f=f))
    text = str(info.value)
    assert "differentiates Abs(x1): its derivative sign(x1) is a step" in text
    assert "differentiates sign" not in text


@pytest.mark.parametrize("expr, want", [
    (X1 * sp.Abs(X1), lambda x1: 2 * abs(x1)),               # |x1| + x1 sign(x1)
    (X1 ** 2 * sp.Abs(X1), lambda x1: 3 * x1 * abs(x1)),     # 2x1|x1| + x1² sign(x1)
    (sp.Abs(X1) ** 3, lambda x1: 3 * x1 * abs(x1)),          # 3|x1|² sign(x1)
    (sp.sin(X1 * sp.Abs(X1)), lambda x1: 2 * abs(x1) * sp.cos(x1 * abs(x1))),
])
def test_second_derivatives_where_a_vanishing_factor_cancels_the_impulse(expr, want):
    # the first derivative holds sign(x1) times a factor x1, x1² or |x1|²: its impulse
    # 2δ(x1) times that factor is 0, so the second derivative is the a.e. one: d/dx1 of the
    # forms above, e.g. d²(x1|x1|)/dx1² = 2 sign(x1), d²(x1²|x1|)/dx1² = 6|x1|
    second = {X1 * sp.Abs(X1): lambda x1: 2 * (1 if x1 > 0 else -1),
              X1 ** 2 * sp.Abs(X1): lambda x1: 6 * abs(x1),
              sp.Abs(X1) ** 3: lambda x1: 6 * abs(x1)}
    for gradient in (_forward, _reverse):
        graph = Graph()
        first = gradient(expr, graph)
        for x1 in (0.5, -0.75):
            assert at(first, x1) == pytest.approx(float(want(x1)), rel=1e-12)
        if expr in second:
            again = gradient(first, graph)
            for x1 in (0.5, -0.75):
                assert at(again, x1) == pytest.approx(second[expr](x1), rel=1e-12)


def _forward(expr, graph):
    return directional_derivative(expr, STATES, DX1, graph)


def _reverse(expr, graph):
    return reverse_gradient(expr, STATES, graph)[0]


@pytest.mark.parametrize("expr", [
    X2 * sp.Abs(X1),                      # x2 sign(x1): jumps at x1 = 0 for x2 ≠ 0
    X1 * sp.Abs(X1) / sp.sin(X1),         # ~ |x1|·(x1/sin x1): its slope jumps; 1/sin x1 is
                                          # unbounded at 0, so x1 does not cancel the impulse
    sp.Abs(X1) ** 2 * sp.Abs(X1) ** -1,   # sympy keeps |x1|: its derivative is a step
])
def test_a_surviving_impulse_is_refused_naming_abs(expr):
    for gradient in (_forward, _reverse):
        graph = Graph()
        first = gradient(expr, graph)
        with pytest.raises(NoDerivative, match=r"differentiates Abs\(x1\)"):
            gradient(first, graph)


def test_a_written_sign_stays_refused():
    # x1·sign(x1) is |x1|, but a sign the model writes is a step of the model's: refused
    # (only Abs's own derivative cancels), in the Lie derivatives and in a whole design
    with pytest.raises(NoDerivative, match=r"differentiates sign\(x1\): a step"):
        _forward(X1 * sp.sign(X1), Graph())
    d = sp.Symbol("d", real=True)
    with pytest.raises(NoDerivative, match=r"differentiates sign\(x1\): a step"):
        dobc_sym.derive(absdrag(f1=X2 - d * X1 * sp.Abs(X1) + sp.sign(X1) / 10))


@pytest.mark.parametrize("expr, domain, states", [
    (AbsSlope(X1), BOX, [X1]),                              # -1, 0, 1 over [-1, 1]
    (X1 * AbsSlope(X1), BOX, [X1]),                          # |x1|
    (AbsSlope(X1 + 2), BOX, [X1]),                           # 1 on [-1, 1], yet never
    (AbsSlope(X1), {}, [X1]),                                # called constant; no bounds
    (sp.Abs(AbsSlope(X2)) + X1 - X1, BOX, [X2]),             # 0 at x2 = 0, 1 elsewhere
])
def test_the_internal_step_is_never_state_independent(expr, domain, states):
    system = dobc_sym.ControlAffineSystem(states=STATES, f=[X2, X3, 0], g1=[0, 0, 1],
                                          g2=[0, 0, 1], h=X1, domain=domain, bandwidth=2.0)
    assert state_dependence(expr + 5, system, Graph(), "n") == states


def test_the_internal_step_is_not_the_models_sign_and_prints_as_it():
    # a distinct object (sympy compares types) that every printer and backend writes as sign
    ours, theirs = AbsSlope(X1 - 1), sp.sign(X1 - 1)
    assert ours != theirs and sp.diff(sp.Abs(X1), X1) == sp.sign(X1)
    for show in (sp.sstr, sp.latex, sp.mathml):
        assert show(ours) == show(theirs)
    dag = Dag()
    leaf = dag.leaf("x[0]")
    assert dag.from_sympy(ours, {X1: leaf}) == dag.from_sympy(theirs, {X1: leaf})
    x = ca.SX.sym("x")
    assert str(Translator({X1: x})(ours)) == str(Translator({X1: x})(theirs))


def test_the_cache_keeps_the_internal_step(tmp_path):
    # saved and loaded, the design's sign(x1) of Abs's derivative is still its own object
    system = absdrag()
    design = dobc_sym.derive(system)
    path = tmp_path / "absdrag.json"
    design.save(path)
    loaded = dobc_sym.load_design(system, path)
    assert loaded.l[0].atoms(AbsSlope) == {AbsSlope(X1)}
    assert not loaded.l[0].atoms(sp.sign) - {AbsSlope(X1)}
