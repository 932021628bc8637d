"""Heaviside (step), Min, Max and sat in model and scenario expressions (#24 item 2): the parser,
their interval rules, C and CasADi against NumPy on both sides of each kink, a step load, and
the errors where a derivative through them would be needed."""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import sympy as sp
from mpmath import libmp

from support.compilers import needs_gcc

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.errors import DerivationError, ModelError
from dobc_sym.functions import FUNCTIONS, NoDerivative
from dobc_sym.model.parse import check_name, parse_expression
from dobc_sym.symbolic.enclosure import enclosure

X, Y = sp.symbols("x y", real=True)
NAMES = {"x": X, "y": Y}


@pytest.mark.parametrize("text, want", [
    ("Heaviside(x - 1)", sp.Heaviside(X - 1)),
    ("step(x - 1)", sp.Heaviside(X - 1)),                 # the alias
    ("Min(x, y)", sp.Min(X, Y)),
    ("Max(x, y, 1)", sp.Max(X, Y, 1)),                     # two or more arguments
    ("sat(x, -1, 2)", sp.Min(sp.Max(X, -1), 2)),           # min(max(x, lo), hi)
    ("0.3*step(x - 2)", sp.Rational(3, 10) * sp.Heaviside(X - 2)),   # decimals exactly
])
def test_parser_builds_the_step_functions(text, want):
    assert parse_expression(text, NAMES) == want


def test_heaviside_is_one_half_at_zero():
    # the stated value at the jump: 0 below, 1/2 at 0, 1 above (sympy's and NumPy's 0.5)
    assert [parse_expression(f"step({v})", {}) for v in ("-1", "0", "1")] == [0, sp.S.Half, 1]


@pytest.mark.parametrize("text, words", [
    ("sat(x, 2, 1)", "sat(x, lo, hi) needs lo <= hi, not lo = 2, hi = 1 in 'sat(x, 2, 1)'"),
    ("Min(x)", "Min takes 2 or more arguments in 'Min(x)'"),
    ("Heaviside(x, 1)", "Heaviside takes 1 argument(s)"),
    ("sat(x, 1)", "sat takes 3 argument(s)"),
    ("x*(x > 1)", "Compare is not allowed in an expression (a step is step(x) or Heaviside(x)"),
    ("x if x > 0 else 0", "IfExp is not allowed in an expression (a step is step(x)"),
])
def test_parser_refuses_wrong_calls(text, words):
    with pytest.raises(ModelError, match=words.replace("(", r"\(").replace(")", r"\)")
                       .replace("*", r"\*")):
        parse_expression(text, NAMES)


def test_the_names_are_functions_a_model_may_still_declare():
    # they came after models that may use the names (see the test of such a model below); an
    # older function name stays refused
    for name in ("Heaviside", "step", "Min", "Max", "sat"):
        assert name in FUNCTIONS and check_name(name, what="parameter") == name
    with pytest.raises(ModelError, match="is the name of a function"):
        check_name("sin", what="parameter")


@pytest.mark.parametrize("expr, box, lo, hi", [
    # by hand: the step's value set over the box, 1/2 only where the box holds 0
    (sp.Heaviside(X), {X: (-2, -1)}, 0, 0),
    (sp.Heaviside(X), {X: (-1, 0)}, 0, 0.5),
    (sp.Heaviside(X), {X: (0, 0)}, 0.5, 0.5),
    (sp.Heaviside(X), {X: (0, 3)}, 0.5, 1),
    (sp.Heaviside(X), {X: (-1, 1)}, 0, 1),
    (sp.Heaviside(X - 1), {X: (1.5, 2)}, 1, 1),
    # Min/Max: [min of lows, min of highs], [max of lows, max of highs]
    (sp.Min(X, Y), {X: (-1, 2), Y: (0, 1)}, -1, 1),
    (sp.Max(X, Y, -3), {X: (-1, 2), Y: (0, 1)}, 0, 2),
    # sat(x, -1, 1) = min(max(x, -1), 1)
    (sp.Min(sp.Max(X, -1), 1), {X: (-5, 0.5)}, -1, 0.5),
    (sp.Min(sp.Max(X, -1), 1), {X: (2, 3)}, 1, 1),
])
def test_interval_rules_by_hand(expr, box, lo, hi):
    got = enclosure(expr, box)
    assert (float(got.a), float(got.b)) == (lo, hi)


def test_min_interval_is_outward_for_an_inexact_bound():
    # min(x, 1/3) over x in [0, 1]: [0, 1/3], and 1/3 is enclosed though no double equals it
    got = enclosure(sp.Min(X, sp.Rational(1, 3)), {X: (0, 1)})
    low, high = (Fraction(*libmp.to_rational(e)) for e in got._mpi_)
    assert low == 0 and Fraction(1, 3) < high < Fraction(1, 3) + Fraction(1, 2 ** 100)


# ----------------------------------------------------------------- C and CasADi against NumPy

X1, X2, YD = sp.symbols("x1 x2 yd", real=True)


def _kinky_system():
    """f2 holds every step-like function (the last level of h = x1's chain: not differentiated);
    alpha a saturation."""
    f2 = (-X1 + sp.Rational(1, 2) * sp.Heaviside(X1 - sp.Rational(1, 5)) + sp.Min(X1, X2)
          - sp.Max(X1, sp.Rational(1, 10), X2) + parse_expression("sat(x1, -0.3, 0.4)",
                                                                   {"x1": X1}))
    alpha = -X1 - X2 + sp.Min(sp.Max(YD - X1, -1), 1)
    return dobc_sym.ControlAffineSystem(states=[X1, X2], f=[X2, f2], g1=[0, 1], g2=[0, 1],
                                        h=X1, p0=2.0, references=[YD], alpha=alpha,
                                        name="kinky")


def _f2_numpy(x1, x2):
    return (-x1 + 0.5 * np.heaviside(x1 - 0.2, 0.5) + np.minimum(x1, x2)
            - np.maximum(np.maximum(x1, 0.1), x2) + np.clip(x1, -0.3, 0.4))


def _expected(x1, x2, z, u, w_hat, yd):
    """ż = −p0 (p0 x2 + z) − p0 (f2 + u) (h = x1, g1 = g2 = e2, p0 = 2), ŵ = z + p0 x2,
    u = α − ŵ: the observer of eq. (3) for this model, by hand."""
    p0 = 2.0
    z_dot = -p0 * (p0 * x2 + z) - p0 * (_f2_numpy(x1, x2) + u)
    alpha = -x1 - x2 + np.clip(yd - x1, -1, 1)
    return z_dot, z + p0 * x2, alpha - w_hat


# each kink from both sides and on it: x1 around 0.2 (the step), -0.3 and 0.4 (sat), 0.1 (Max);
# x2 around x1 (Min, Max); yd - x1 around ±1 (alpha's saturation)
POINTS = [(0.2 - 1e-9, 0.5, 0.1, 0.3, 0.2, 1.2), (0.2, 0.5, 0.1, 0.3, 0.2, 1.2 + 1e-9),
          (0.2 + 1e-9, 0.5, 0.1, 0.3, 0.2, 1.2 - 1e-9), (-0.3 - 1e-7, -0.3, -0.2, 0.0, 1.0, -1.3),
          (-0.3 + 1e-7, -0.3, 0.0, 1.0, -1.0, 0.7), (0.4 + 1e-7, 0.4, 0.5, -1.0, 0.0, -0.6),
          (0.4 - 1e-7, 0.4 + 1e-7, 0.0, 0.0, 0.0, 0.0), (0.1, 0.1 - 1e-8, 1.0, 2.0, 3.0, 4.0),
          (0.05, 0.05, 0.0, 0.0, 0.0, 0.05), (0.3, -0.7, 0.25, -0.5, 0.5, -5.0)]


def test_casadi_agrees_with_numpy_on_both_sides_of_every_kink():
    fns = dobc_sym.to_casadi(dobc_sym.derive(_kinky_system()))
    for x1, x2, z, u, w_hat, yd in POINTS:
        z_dot, est, ctrl = _expected(x1, x2, z, u, w_hat, yd)
        assert float(fns["observer_rhs"]([x1, x2], z, u, 2.0)) == pytest.approx(z_dot, abs=1e-12)
        assert float(fns["disturbance_estimate"]([x1, x2], z, 2.0)) == pytest.approx(est)
        assert float(fns["control"]([x1, x2], w_hat, yd, 2.0)) == pytest.approx(ctrl, abs=1e-12)


@needs_gcc
def test_c_agrees_with_numpy_on_both_sides_of_every_kink(tmp_path):
    from test_c import build, run, write
    design = dobc_sym.derive(_kinky_system())
    files = cgen.generate_files(design)
    c = files["kinky_dobc.c"]
    assert "fmin(" in c and "fmax(" in c and ">= 0.0" in c
    folder = write(files, tmp_path / "gen")
    body = "\n".join(
        f"    {{ const double x[2] = {{{p[0]!r}, {p[1]!r}}}; const double zz = {p[2]!r}; "
        f"const double r[1] = {{{p[5]!r}}}; double zd; "
        f"kinky_observer_rhs(x, &zz, {p[3]!r}, &prm, &zd); "
        f"printf(\"%.17g %.17g %.17g\\n\", zd, kinky_disturbance_estimate(x, &zz, &prm), "
        f"kinky_control(x, {p[4]!r}, r, &prm)); }}" for p in POINTS)
    exe = build(folder, "kinky", "#include <stdio.h>\n#include \"kinky_dobc.h\"\n"
                "int main(void)\n{\n    kinky_params prm;\n    kinky_params_default(&prm);\n"
                + body + "\n    return 0;\n}\n")
    for row, p in zip(run(exe), POINTS):
        assert np.allclose(row, _expected(*p), rtol=1e-13, atol=1e-13), (row, p)


# ----------------------------------------------------------------- where no derivative exists

def _system(**kw):
    base = dict(states=[X1, X2], f=[X2, -X1], g1=[0, 1], g2=[0, 1], h=X1, p0=1.0, name="m")
    base.update(kw)
    return dobc_sym.ControlAffineSystem(**base)


@pytest.mark.parametrize("h, words", [
    (sp.Heaviside(X1 - 1), "h's chain differentiates Heaviside(x1 - 1): a step has no "
                           "derivative; use it in a disturbance or reference only, or in a "
                           "part that is not differentiated"),
    (sp.Max(X1, 0), "h's chain differentiates Max(0, x1): Max has no derivative where its "
                    "arguments are equal (a kink"),
    (X1 + sp.Min(sp.Max(X2, -1), 1), "h's chain differentiates Max(-1, x2): Max has"),
])
def test_a_differentiated_step_is_a_clear_one_line_error(h, words):
    with pytest.raises(DerivationError) as exc:
        dobc_sym.derive(_system(h=h))
    assert isinstance(exc.value, NoDerivative)
    assert str(exc.value).startswith(words) and "\n" not in str(exc.value)


def test_a_step_in_the_drift_chain_is_the_same_error():
    # h = x1, f1 = x2 + Heaviside(x2): L_f h = x2 + Heaviside(x2), which L_g2 differentiates
    with pytest.raises(NoDerivative, match=r"h's chain differentiates Heaviside\(x2\)"):
        dobc_sym.derive(_system(f=[X2 + sp.Heaviside(X2), -X1]))


def test_the_command_prints_it_as_one_line(tmp_path, capsys):
    from dobc_sym.cli import main
    model = tmp_path / "stepped.toml"
    model.write_text('name = "stepped"\nstates = ["x1", "x2"]\n[dynamics]\n'
                     'f = ["x2", "-x1"]\ng1 = ["0", "1"]\ng2 = ["0", "1"]\n'
                     'h = "step(x1 - 1)"\n[observer]\np0 = 1.0\n')
    assert main(["derive", str(model)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1
    assert "h's chain differentiates Heaviside(x1 - 1): a step has no derivative" in err


X3 = sp.Symbol("x3", real=True)


@pytest.mark.parametrize("kinked, stable", [
    # zero dynamics x3' = -x3 + (a step or kink at the equilibrium x3 = 0): no linearisation
    (sp.Heaviside(X3) - sp.Rational(1, 2), None),
    (sp.Max(X3, 0), None),
    # the kink of sat(x3, -1, 1) is at ±1, away from the equilibrium: η' = -x3 - x3 = -2 x3
    (-sp.Min(sp.Max(X3, -1), 1), True),
])
def test_zero_dynamics_at_a_kink_say_there_is_no_linearisation(kinked, stable):
    system = dobc_sym.ControlAffineSystem(
        states=[X1, X2, X3], f=[X2, -X1, -X3 + kinked + X1], g1=[0, 1, 0], g2=[0, 1, 0],
        h=X1, p0=1.0, controller_kind="feedback_linearization", poles=[-1, -2], name="zd")
    zd = dobc_sym.derive(system).zero_dynamics
    if stable is None:
        assert zd["computed"] is False
        assert "no linearisation at the equilibrium" in zd["reason"]
    else:
        assert zd["computed"] and zd["eigenvalues"] == [[-2.0, 0.0]]


# ----------------------------------------------------------------- a step load

def test_duffing_step_load_via_heaviside_equals_a_table_step(duffing_path):
    """The Duffing loop under a 20 N step at t = 0.5 s written as 20*Heaviside(t - 0.5) and as
    a table jumping within 1e-9 s: the same run to the integrator's tolerance (the two loads
    differ by at most 20 N over 1e-9 s, a state difference far below 1e-6)."""
    design = dobc_sym.derive(dobc_sym.load_model(duffing_path))
    common = dict(t_final=2.0, dt=0.01, rtol=1e-10, atol=1e-12)
    a = dobc_sym.simulate(design, disturbance="20*Heaviside(t - 0.5)", **common)
    b = dobc_sym.simulate(design, disturbance={"t": [0.0, 0.5, 0.5 + 1e-9, 2.0],
                                               "w": [0.0, 0.0, 20.0, 20.0]}, **common)
    ra, rb = a.with_observer, b.with_observer
    at = np.flatnonzero(np.isclose(ra.t, 0.5))
    assert ra.t[at] == 0.5 and ra.w[at] == 10.0 and rb.w[at] == 0.0   # H(0) = 1/2: 10 N
    assert ra.w[ra.t < 0.5].max() == 0 and ra.w[ra.t > 0.5].min() == 20
    assert np.array_equal(np.delete(ra.w, at), np.delete(rb.w, at))
    assert np.max(np.abs(ra.x - rb.x)) < 1e-7
    assert np.max(np.abs(ra.w_hat - rb.w_hat)) < 1e-5
    assert np.max(np.abs(ra.x[:, 0])) > 1e-3           # the load does move the plant
    # a jump has no finite rate: the scenario's rate and bound are not numbers
    assert a.summary()["scenario_max_disturbance_rate"] is None
    assert a.summary()["scenario_error_bound"] is None


def test_a_saturated_ramp_reference_needs_its_derivatives_given_where_they_jump():
    """yd = sat(t, 0, 1): yd_dot = Heaviside(t)·Heaviside(1 - t) (piecewise, 1/2 at the kinks),
    but yd_ddot would be a Dirac impulse at t = 0 and 1: a one-line error asking for it."""
    yd, yd_dot, yd_ddot = sp.symbols("yd yd_dot yd_ddot", real=True)
    design = dobc_sym.derive(_system(controller_kind="feedback_linearization", poles=[-2, -3],
                                     references=[yd, yd_dot, yd_ddot], p0=5.0))
    with pytest.raises(ModelError, match=r"yd_ddot is not given, and the derivative of yd = "
                                         r"Min\(1, Max\(0, t\)\) jumps .*: give yd_ddot"):
        dobc_sym.simulate(design, references={"yd": "sat(t, 0, 1)"}, t_final=2.0)
    # given as the piecewise values with yd_ddot = 0, the error e = x1 - yd obeys
    # e'' + 5 e' + 6 e = 0 between the kinks, e' jumping by -1 at t = 0 and by +1 at t = 1
    # (the impulses of the true yd_ddot): e(t) = -(e^-2t - e^-3t) + (e^-2(t-1) - e^-3(t-1))
    run = dobc_sym.simulate(design, references={"yd": "sat(t, 0, 1)",
                                                "yd_dot": "step(t)*step(1 - t)",
                                                "yd_ddot": "0"}, t_final=4.0, dt=0.01,
                            rtol=1e-10, atol=1e-12)
    hand = -(np.exp(-8.0) - np.exp(-12.0)) + (np.exp(-6.0) - np.exp(-9.0))
    assert run.with_observer.error[-1] == pytest.approx(hand, rel=1e-5)


def test_a_saved_design_keeps_the_step_functions():
    """The cache writes Heaviside with its one written argument (its value at 0 is the
    function's) and Min/Max with all of theirs; read back, every expression is the same."""
    from dobc_sym.design.cache import from_cache
    system = _kinky_system()
    design = dobc_sym.derive(system)
    text = design.to_cache()
    back = from_cache(system, text)
    assert back.z_dot == design.z_dot and back.control == design.control
    assert back.z_dot.has(sp.Heaviside, sp.Min, sp.Max)
    assert back.to_cache() == text       # the node table by structure: the same bytes


def test_the_report_shows_a_step_as_theta_of_its_argument():
    """LaTeX (sympy's) and MathML both print θ(x): the value 1/2 at 0 is not an argument."""
    from dobc_sym.reporting.mathml import presentation
    assert sp.latex(sp.Heaviside(X)) == r"\theta\left(x\right)"
    assert presentation(sp.Heaviside(X)) == presentation(sp.Function("\u03b8")(X))
    assert "&#952;" in presentation(sp.Heaviside(X))


@pytest.mark.parametrize("g2, n0, n_max", [
    # n = g2[1]: 1 + H(x1)/2 takes 1, 5/4 and 3/2 over x1 in [-1, 1]
    ([0, 1 + sp.Heaviside(X1) / 2], 1.0, 1.5),
    # 1 + sat(x1, -1, 1)/4 spans [3/4, 5/4]; 2 + max(x1, x2) spans [1, 3]
    ([0, 1 + sp.Min(sp.Max(X1, -1), 1) / 4], 0.75, 1.25),
    ([0, 2 + sp.Max(X1, X2)], 1.0, 3.0),
])
def test_a_step_in_n_is_certified_by_intervals(g2, n0, n_max):
    """n = L_g2 h' is not differentiated: whether it depends on a state is decided without a
    derivative through the step, and n0, n_max are certified over the box by intervals."""
    design = dobc_sym.derive(_system(g2=g2, p0=None, bandwidth=2.0, alpha=-X1 - X2,
                                     domain={X1: (-1, 1), X2: (-1, 1)}))
    assert float(design.n0) == pytest.approx(n0, rel=0.01) and float(design.n0) <= n0
    assert float(design.n_max) == pytest.approx(n_max, rel=0.01)
    assert float(design.n_max) >= n_max


def test_a_step_in_the_vector_decoupling_matrix_is_certified():
    """D(x) = diag(1 + H(x1)/2, 1); bandwidth 2 at the nominal x̄ = 0 (H(0) = 1/2) gives
    P0 = 2 D(0)⁻¹ = diag(1.6, 2), so P0 D(x) = diag(1.6 (1 + H(x1)/2), 2): lambda0 = 1.6,
    the value for x1 < 0 (the bound about each entry's enclosure reaches it at the jump)."""
    u1, u2, d1, d2 = sp.symbols("u1 u2 d1 d2", real=True)
    design = dobc_sym.derive(dobc_sym.ControlAffineSystem(
        states=[X1, X2], f=[-X1, -X2], g1=sp.eye(2),
        g2=sp.Matrix([[1 + sp.Heaviside(X1) / 2, 0], [0, 1]]), h=[X1, X2],
        inputs=[u1, u2], disturbances=[d1, d2], bandwidth=2.0,
        domain={X1: (-1, 1), X2: (-1, 1)}, alpha=[-X1, -X2], name="v"))
    assert float(design.lambda0) == pytest.approx(1.6, rel=1e-9) and float(design.lambda0) <= 1.6


def test_a_model_written_before_the_step_functions_keeps_its_names(tmp_path):
    # parameters named step and sat (valid before #24 item 2) stay the model's: the bare name
    # is the parameter, the call the function.  By hand: x' = -step*x + u + w, h = x, so
    # n = 1, p0 = 3, z' = -p0 (p0 x + z) - p0 (-step x + u); the load step*step(t - 1) is
    # 2 for t > 1 and 0 before
    path = tmp_path / "m.toml"
    path.write_text('name = "m"\nstates = ["x"]\n[parameters]\nstep = 2.0\nsat = 0.5\n'
                    '[dynamics]\nf = ["-step*x"]\ng1 = ["1"]\ng2 = ["1"]\nh = "x"\n'
                    '[observer]\np0 = 3\n[controller]\nalpha = "-sat*x"\n'
                    '[simulation]\nt_final = 3.0\ndisturbance = "step*step(t - 1)"\n')
    design = dobc_sym.derive(dobc_sym.load_model(path))
    step, sat = design.symbols["step"], design.symbols["sat"]
    x, u, z, p0 = (design.symbols[k] for k in ("x", "u", "z", "p0"))
    assert sp.expand(design.z_dot - (-p0 * (p0 * x + z) - p0 * (-step * x + u))) == 0
    assert design.alpha == -sat * x
    run = dobc_sym.simulate(design).with_observer
    before, after = run.t < 0.999, run.t > 1.001
    assert np.all(run.w[before] == 0.0) and np.all(run.w[after] == 2.0)
