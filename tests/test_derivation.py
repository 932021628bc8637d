"""Further systems, derived by hand: rho = 1 and 3, a negative n, a mismatched g2, a disturbance
that never reaches h, a state-dependent n, and the choice of p0 from the bound (7); the vector
observer of several disturbances and inputs (issue #14), its model and derivation."""
import json
import math

import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.cli import main
from dobc_sym.errors import DerivationError, ModelError

R = dict(real=True)
x1, x2, x3, a, b, k = sp.symbols("x1 x2 x3 a b k", **R)
from dobc_sym.design.observer import P0 as p0, W_HAT as w_hat, Z as z  # noqa: E402 (the design's own)


def system(**kw):
    base = dict(states=(x1, x2), f=(x2 - a * x1, -x1**3), g1=(0, 1), g2=(0, 1), h=x1,
                parameters={a: 2, b: 3}, p0=4)
    base.update(kw)
    return dobc_sym.ControlAffineSystem(**base)


def test_rho_1_negative_n_mismatched():
    # x1' = x2 - a x1 - b w, x2' = -x1^3 + u, h = x1: L_g2 h = -b, so rho = 1, n = -b < 0
    d = dobc_sym.derive(system(g2=(-b, 0), p0=-4))
    assert d.relative_degree == 1 and d.output_derivative == x1
    assert d.n == -b and d.n0 == 3 and d.n_sign == -1
    assert d.p == p0 * x1 and d.l == sp.Matrix([[p0, 0]])
    # z' = -p0 n (z + p) - p0 (f1 + g1_1 u) = p0 b (z + p0 x1) - p0 (x2 - a x1)
    assert sp.expand(d.z_dot - (p0 * b * (z + p0 * x1) - p0 * (x2 - a * x1))) == 0
    # g1 = (0, 1) cannot produce g2 = (-b, 0): not matched
    assert not d.matched and d.g0 is None and d.beta is None and d.control is None


def test_remark_2_sign_of_p0():
    with pytest.raises(DerivationError, match="p0 = 4 has the wrong sign.*must be negative"):
        dobc_sym.derive(system(g2=(-b, 0), p0=4))
    with pytest.raises(DerivationError, match="must be positive"):
        dobc_sym.derive(system(p0=-1))


def test_p0_chosen_from_rate_and_bound():
    # p0 = sign(n) wd / (eps n0) = -1 * 6 / (0.5 * 3) = -4; the bound (7) is then eps
    d = dobc_sym.derive(system(g2=(-b, 0), p0=None, disturbance_rate=6, error_bound=0.5))
    assert d.p0 == -4 and "chosen" in d.p0_source
    assert d.estimation_error_bound == sp.Rational(1, 2)


def test_rho_3_with_matched_gain():
    # x1' = x2, x2' = x3 + sin(x1), x3' = -x3 + k u + k w: L_f^2 h = x3 + sin(x1), n = k
    s = dobc_sym.ControlAffineSystem(
        states=(x1, x2, x3), f=(x2, x3 + sp.sin(x1), -x3), g1=(0, 0, k), g2=(0, 0, k), h=x1,
        parameters={k: 2}, p0=1)
    d = dobc_sym.derive(s)
    assert d.relative_degree == 3
    assert d.lie_derivatives == (x1, x2, x3 + sp.sin(x1))
    assert d.n == k and d.n0 == 2
    assert d.l == sp.Matrix([[p0 * sp.cos(x1), 0, p0]])
    # l (f + g1 u) = p0 (cos(x1) x2 - x3 + k u)
    u = s.input
    want = -p0 * k * (z + p0 * (x3 + sp.sin(x1))) - p0 * (sp.cos(x1) * x2 - x3 + k * u)
    assert sp.expand(d.z_dot - want) == 0
    assert d.matched and d.g0 == 1 and d.beta == -1


def test_alpha_with_unmatched_disturbance_is_an_error():
    r = sp.Symbol("r", **R)
    with pytest.raises(DerivationError, match="not matched"):
        dobc_sym.derive(system(g2=(1, 0), references=(r,), alpha=r - x1 - x2))


def test_disturbance_that_never_reaches_h():
    # x1' = -x1, x2' = x1 + w: h = x1 never sees w
    with pytest.raises(DerivationError, match="never reaches h"):
        dobc_sym.derive(system(f=(-x1, x1)))


def test_state_dependent_n_asks_for_a_domain():
    with pytest.raises(DerivationError, match=r"depends on the state \(x1\).*\[domain\]"):
        dobc_sym.derive(system(g2=(0, 2 + sp.cos(x1))))


def test_derivation_is_frozen():
    import dataclasses
    d = dobc_sym.derive(system())
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.n = 1


def test_one_design_type_holds_shapes_and_shows_a_scalar_model_as_scalars():
    # #21 item 1: derive() returns one type for every shape.  By hand for system(): h = x1,
    # L_g2 h = 0, L_f h = x2 - a*x1, n = L_g2 L_f h = 1, so ρ = 2, D = [[1]], p0 = 4 (given),
    # p = p0 (x2 - a x1) and ŵ = z + p
    d = dobc_sym.derive(system())
    assert type(d) is dobc_sym.Derivation and dobc_sym.design.derivation.VectorDerivation is \
        dobc_sym.Derivation
    assert d.relative_degree == 2 and type(d.relative_degree) is int
    assert d.n == 1 and d.D == sp.ImmutableMatrix([[1]]) and d.p0 == 4
    assert d.p0_symbol is p0 and d.z_symbol is z and d.w_hat_symbol is w_hat
    assert sp.expand(d.p - p0 * (x2 - a * x1)) == 0 and d.w_hat == z + d.p
    assert d.estimator.w_hat == (d.w_hat,) and d.estimator.z_dot == (d.z_dot,)
    assert [c.rho for c in d.chains] == [2] and d.internals[1:] == ((z,), (w_hat,))
    assert d.l.shape == (1, 2) and d.observer == {"z_dot": d.z_dot, "w_hat": d.w_hat}
    assert d.param_symbols == (a, b, p0) and d.default_params() == [2.0, 3.0, 4.0]


def test_one_design_type_shows_a_vector_model_as_lists_and_matrices():
    # two inputs, two disturbances, h = x: by hand ρ = (1, 1), D = L_g2 h = I, and with P0 = 3·I
    # λ0 = 3 exactly; the same type as a scalar design, with the vector attributes
    u1, u2, w1, w2 = sp.symbols("u1 u2 w1 w2", **R)
    s = dobc_sym.ControlAffineSystem(
        states=(x1, x2), f=(-a * x1, x1 * x2), g1=sp.eye(2), g2=sp.eye(2), h=(x1, x2),
        inputs=(u1, u2), disturbances=(w1, w2), parameters={a: 2}, p0=3)
    d = dobc_sym.derive(s)
    assert type(d) is dobc_sym.Derivation
    assert d.relative_degree == [1, 1] and d.D == sp.eye(2) and d.n == sp.eye(2)
    assert d.p0 == 3 * sp.eye(2) and d.lambda0 == 3
    assert isinstance(d.z_dot, tuple) and len(d.z_dot) == 2 and d.l.shape == (2, 2)
    assert d.z_symbol.shape == (2, 1) and d.p0_symbol.shape == (2, 2)
    assert d.drift_derivative == (-a * x1 + u1, x1 * x2 + u2)
    assert repr(d).startswith("VectorDerivation(name='model', relative_degree=[1, 1], "
                              "lambda0=3,")
    with pytest.raises(AttributeError):
        d.n0                   # a vector design has no scalar bound of n(x)


# ================================================================================ vector models
# Several disturbances and inputs: the vector observer (issue #14), model and derivation.  The
# values asserted here were worked out by hand (in the comments).

ARM = EXAMPLES / "arm2_torques.toml"


@pytest.fixture(scope="module")
def arm():
    return dobc_sym.derive(dobc_sym.load_model(ARM))


def test_the_arm_model_is_read_as_vectors():
    s = dobc_sym.load_model(ARM)
    assert s.is_vector and [u.name for u in s.inputs] == ["tau1", "tau2"]
    assert [w.name for w in s.disturbances] == ["d1", "d2"]
    assert s.g1.shape == s.g2.shape == (4, 2) and s.g1 == s.g2
    assert s.h == tuple(sp.Symbol(n, real=True) for n in ("q1", "q2"))
    assert s.p0 == 20 * sp.eye(2) and s.disturbance_rate == 2


def test_the_arm_rate_is_c_over_the_largest_inertia_eigenvalue(arm):
    # D = M(q2)^-1 and P0 = 20 I: P0 D is symmetric, λ_min(20 M^-1) = 20 / λ_max(M).
    # M = [[a + 2b cos q2, d + b cos q2], [d + b cos q2, d]], a = 5/3, b = 1/2, d = 1/3:
    # tr M = a + d + 2b cos q2 and det M = ad − d² − b² cos² q2, so λ_max = tr/2 + sqrt(tr²/4 −
    # det) grows with cos q2 on [0, 1] (and is smaller for cos q2 < 0): the largest is at
    # cos q2 = 1 (q2 = 0, inside the domain), M = [[8/3, 5/6], [5/6, 1/3]]:
    # λ_max = (3 + sqrt((7/3)² + 4 (5/6)²)) / 2 = (3 + sqrt(74/9)) / 2 = 2.93374...,
    # λ0 = 20 / 2.93374 = 6.8172...
    hand = 20 / ((3 + math.sqrt(74 / 9)) / 2)
    assert abs(hand - 6.8172) < 1e-3
    assert arm.relative_degree == [2, 2]
    assert 0 < float(arm.lambda0) <= hand and float(arm.lambda0) == pytest.approx(hand, rel=0.01)
    assert float(arm.estimation_error_bound) == pytest.approx(2 / float(arm.lambda0))
    a, b, d, q2 = sp.symbols("a b d q2", real=True)
    M = sp.Matrix([[a + 2 * b * sp.cos(q2), d + b * sp.cos(q2)], [d + b * sp.cos(q2), d]])
    assert sp.simplify(arm.n - M.inv()) == sp.zeros(2, 2)      # D = M(q)^-1
    assert arm.matched and arm.g0 == sp.eye(2) and arm.beta == -sp.eye(2)


def test_the_arm_json_has_lists_and_rows(arm, capsys):
    assert main(["derive", str(ARM), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["relative_degree"] == [2, 2] and data["output_derivative"] == ["q1d", "q2d"]
    assert data["p"] == ["p0_11*q1d + p0_12*q2d", "p0_21*q1d + p0_22*q2d"]
    assert data["l"] == [["0", "0", "p0_11", "p0_12"], ["0", "0", "p0_21", "p0_22"]]
    assert data["observer"]["w_hat"] == ["p0_11*q1d + p0_12*q2d + z_1",
                                         "p0_21*q1d + p0_22*q2d + z_2"]
    assert len(data["observer"]["z_dot"]) == 2 and len(data["n"]) == 2
    assert data["p0"] == [[20, 0], [0, 20]] and data["g0"] == [["1", "0"], ["0", "1"]]
    assert data["beta"] == [["-1", "0"], ["0", "-1"]] and data["control"] is None
    assert data["lambda0"] == pytest.approx(float(arm.lambda0))
    assert data["estimation_error_bound"] == pytest.approx(2 / data["lambda0"])
    text = arm.to_text()                      # what `dobc-sym derive` prints
    assert "lambda0" in text and "G0 row 1" in text and "w_hat_2" in text


def test_the_observer_error_obeys_e_dot_minus_p0_d_e(arm):
    # ŵ = z + p, ż as derived: d/dt ŵ = ż + (∂p/∂x)(f + g1 u + g2 w) must equal P0 D (w − ŵ).
    s = arm.system
    P0s, Zs = arm.p0_symbol, arm.z_symbol
    w = sp.Matrix(s.disturbances)
    xdot = sp.Matrix(s.f) + s.g1 * sp.Matrix(s.inputs) + s.g2 * w
    w_hat = sp.Matrix(arm.w_hat)
    what_dot = sp.Matrix(arm.z_dot) + arm.l * xdot
    residual = what_dot - P0s * arm.n * (w - w_hat)
    point = {arm.symbols[k]: v for k, v in       # z_k, p0_jk: the design's own (d.symbols)
             dict(q1=0.3, q2=0.7, q1d=-0.4, q2d=1.1, tau1=0.5, tau2=-2.0, d1=0.2, d2=-0.9,
                  z_1=0.1, z_2=0.4, p0_11=20, p0_12=1, p0_21=-2, p0_22=15).items()}
    point.update(s.parameter_values)
    assert all(abs(float(e.xreplace(point))) < 1e-9 for e in residual)


SINGULAR = """
states = ["x1", "x2"]
inputs = ["u1", "u2"]
disturbances = ["w1", "w2"]
[dynamics]
f = ["0", "-x2"]
g1 = [["1", "0"], ["0", "1"]]
g2 = [["1", "0"], ["0", "x1"]]
h = ["x1", "x2"]
[observer]
p0 = 5.0
[domain]
x1 = [-1.0, 1.0]
x2 = [-1.0, 1.0]
"""


def test_a_singular_d_names_the_point(write_model):
    # D = diag(1, x1) is singular at x1 = 0, the centre of [-1, 1]
    with pytest.raises(DerivationError, match=r"x1 = 0.*singular") as err:
        dobc_sym.derive(dobc_sym.load_model(write_model(SINGULAR)))
    assert "not positive" in str(err.value) or "within rounding of zero" in str(err.value)


def test_a_constant_d_needs_no_domain_and_is_exact(write_model):
    model = SINGULAR.replace('"x1"]]', '"3"]]').split("[domain]")[0]
    d = dobc_sym.derive(dobc_sym.load_model(write_model(model)))
    # P0 D = 5 diag(1, 3): λ0 = 5 exactly
    assert d.lambda0 == 5 and d.lambda0_method.startswith("exact")


THREE_INPUTS = """
states = ["x1", "x2", "x3", "x4"]
inputs = ["u1", "u2", "u3"]
disturbances = ["w1", "w2"]
[parameters]
k = 2.0
[dynamics]
f = ["x2", "-x1", "x4", "-x3"]
g1 = [["0", "0", "0"], ["1", "0", "1"], ["0", "0", "0"], ["0", "1", "0"]]
g2 = G2
h = ["x1", "x3"]
[observer]
P0 = [[4.0, 0.0], [0.0, "k"]]
"""


def test_three_inputs_two_disturbances_matched(write_model):
    # g1 G0 = g2 with g2 = [[0, 0], [k, 0], [0, 0], [0, x1]]: row 2 gives G0[0] + G0[2] = (k, 0),
    # row 4 gives G0[1] = (0, x1); G0[2] is free and set to 0: G0 = [[k, 0], [0, x1], [0, 0]].
    # Both outputs have ρ = 2 and D = [[k, 0], [0, x1]]... x1 enters D: use x1 -> 1 here
    g2 = '[["0", "0"], ["k", "0"], ["0", "0"], ["0", "1"]]'
    d = dobc_sym.derive(dobc_sym.load_model(write_model(THREE_INPUTS.replace("G2", g2))))
    k = sp.Symbol("k", real=True)
    assert d.relative_degree == [2, 2] and d.n == sp.Matrix([[k, 0], [0, 1]])
    assert d.matched and d.g0 == sp.Matrix([[k, 0], [0, 1], [0, 0]])
    assert d.beta == -d.g0
    # P0 D = diag(4 k, k) = diag(8, 2): λ0 = 2 exactly, the bound needs no domain
    assert d.lambda0 == 2
    assert d.system.p0 == sp.Matrix([[4, 0], [0, k]])


def test_three_inputs_two_disturbances_mismatched(write_model):
    # w1 enters ẋ1, where no input does: g1 G0 = g2 has no solution (row 1: 0 = (1, 0))
    # ρ1 = 1 (L_g2 x1 = (1, 0)), ρ2 = 2 (L_g2 L_f x3 = (0, 1)), D = I, λ0 = min(4, 2) = 2
    g2 = '[["1", "0"], ["0", "0"], ["0", "0"], ["0", "1"]]'
    d = dobc_sym.derive(dobc_sym.load_model(write_model(THREE_INPUTS.replace("G2", g2))))
    assert d.relative_degree == [1, 2] and d.n == sp.eye(2)
    assert not d.matched and d.beta is None and "no solution" in d.matching_reason
    assert d.lambda0 == 2 and len(d.z_dot) == 2           # the observer is still produced
    assert d.to_dict()["beta"] is None


def test_python_api_takes_matrices_and_a_scalar_stays_scalar():
    x1, x2, u1, u2, w1, w2 = sp.symbols("x1 x2 u1 u2 w1 w2", real=True)
    s = dobc_sym.ControlAffineSystem(
        states=[x1, x2], f=[x2, -x1], g1=sp.eye(2), g2=[[1, 0], [0, 2]], h=[x1, x2],
        inputs=[u1, u2], disturbances=[w1, w2], p0=[[3, 0], [0, 3]])
    assert s.is_vector and s.g2 == sp.Matrix([[1, 0], [0, 2]])
    d = dobc_sym.derive(s)
    assert d.lambda0 == 3 and d.matched and d.g0 == sp.Matrix([[1, 0], [0, 2]])
    one = dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, -x1], g1=[[0], [1]],
                                       g2=[0, 1], h=[x1], inputs=[u1], disturbances=[w1], p0=3)
    assert not one.is_vector and one.input == u1 and one.g1 == (0, 1) and one.h == x1


MISMATCHED = """
states = ["x1", "x2", "x3"]
inputs = ["u1", "u2"]
disturbances = ["w1", "w2"]
[dynamics]
f = ["x2", "0", "0"]
g1 = [["0", "0"], ["1", "0"], ["0", "1"]]
g2 = [["1", "0"], ["0", "0"], ["0", "1"]]
h = ["x1", "x3"]
[observer]
P0 = 3.0
"""


def test_computed_torque_for_the_arm(write_model):
    # poles -8, -8 for each joint: s^2 + 16 s + 64, so v_j = yd_j'' - 16 (qd_j - yd_j') -
    # 64 (q_j - yd_j) with the default references yd_1, yd_2 (their derivatives 0 when not
    # listed, here yd_1_ddot is listed). A = M(q2)^-1 (g1 = M^-1, r = (2, 2)), so
    # alpha = A^-1 (v - b) = M v - (c1, c2), c the -(C qd + G) of the model's definitions, and
    # beta = -I (g1 = g2): u = M v + C qd + G - w_hat.
    text = ARM.read_text().replace("[domain]", '[controller]\nkind = "feedback_linearization"\n'
                                   'poles = [[-8, -8], [-8, -8]]\nreferences = ["yd_1", "yd_2", '
                                   '"yd_1_ddot"]\n\n[domain]')
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text, "ct.toml")))
    a, b, dd, ga, gb, q1, q2, q1d, q2d = sp.symbols("a b d ga gb q1 q2 q1d q2d", real=True)
    yd1, yd2, ydd1 = sp.symbols("yd_1 yd_2 yd_1_ddot", real=True)
    w1, w2 = d.symbols["w_hat_1"], d.symbols["w_hat_2"]     # the estimates: the design's own
    M = sp.Matrix([[a + 2 * b * sp.cos(q2), dd + b * sp.cos(q2)], [dd + b * sp.cos(q2), dd]])
    c = sp.Matrix([b * sp.sin(q2) * (2 * q1d * q2d + q2d ** 2) - ga * sp.cos(q1)
                   - gb * sp.cos(q1 + q2), -b * sp.sin(q2) * q1d ** 2 - gb * sp.cos(q1 + q2)])
    v = sp.Matrix([ydd1 - 16 * q1d - 64 * (q1 - yd1), -16 * q2d - 64 * (q2 - yd2)])
    want = M * v - c
    assert d.input_relative_degree == (2, 2) and d.coefficients == ((64, 16), (64, 16))
    assert all(sp.simplify(x - y) == 0 for x, y in zip(d.alpha, want))
    assert d.beta == -sp.eye(2) and d.beta_kind == "matched"
    assert all(sp.simplify(u - (x - wh)) == 0 for u, x, wh in zip(d.control, want, (w1, w2)))
    assert sp.simplify(d.input_gain - M.inv()) == sp.zeros(2, 2)
    # det A = 1/det M, det M = ad - d^2 - b^2 cos^2 q2 <= 5/9 - 1/9 = 4/9: |det A| >= 9/4
    assert "|det A(x)| >= 2.25" in d.controller.decoupling_method
    data = d.to_dict()
    assert data["controller_kind"] == "feedback_linearization"
    assert data["references"] == ["yd_1", "yd_2", "yd_1_ddot"]
    assert data["input_relative_degree"] == [2, 2] and len(data["control"]) == 2
    assert data["coefficients"] == [["64", "16"], ["64", "16"]]
    assert data["beta"] == [["-1", "0"], ["0", "-1"]]


def test_a_mismatched_disturbance_gets_beta_row_by_row(write_model):
    # y1 = x1: y1' = x2 + w1, y1'' = u1 (rho_1 = 1, r_1 = 2); y2 = x3: y2' = u2 + w2
    # (rho_2 = r_2 = 1); A = I; g2's first column is not in g1's range: not matched.
    # Poles (-2, -3) give c_1 = (6, 5), pole -4 gives c_2 = (4,). E row 1 =
    # c_11 L_g2 h1 + 1·L_g2 L_f h1 = 5 (1, 0) + (0, 0); row 2 = 1·L_g2 h2 = (0, 1):
    # beta = -E = [[-5, 0], [0, -1]]. Check: y1'' = -5 x2 - 6 e1 - 5 w1 = -5 y1' - 6 e1.
    text = MISMATCHED + ('[controller]\nkind = "feedback_linearization"\n'
                         'poles = [[-2, -3], [-4]]\n')
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    assert not d.matched and d.beta_kind == "mismatched"
    assert d.beta == sp.Matrix([[-5, 0], [0, -1]])
    x1, x2, x3, y1, y2 = sp.symbols("x1 x2 x3 yd_1 yd_2", real=True)
    assert d.alpha == (-5 * x2 - 6 * (x1 - y1), -4 * (x3 - y2))
    # a given alpha and no matching: beta = none, the law is alpha alone, with a warning
    given = dobc_sym.derive(dobc_sym.load_model(write_model(
        MISMATCHED + '[controller]\nalpha = ["-x1 - x2", "-x3"]\n', "given.toml")))
    assert given.beta is None and given.beta_kind == "none"
    assert given.control == (-x1 - x2, -x3) and len(given.z_dot) == 2
    assert any("beta = none" in w for w in given.warnings)


def test_a_given_vector_alpha_with_matching(write_model):
    text = SINGULAR.replace('"x1"]]', '"3"]]').split("[domain]")[0]
    d = dobc_sym.derive(dobc_sym.load_model(write_model(
        text + '[controller]\nalpha = ["-x1", "-2*x2"]\n')))
    x1, x2 = sp.symbols("x1 x2", real=True)
    w1, w2 = d.w_hat_symbol
    # g1 = I, g2 = diag(1, 3): G0 = diag(1, 3), u = alpha - G0 w_hat
    assert d.g0 == sp.diag(1, 3) and d.control == (-x1 - w1, -2 * x2 - 3 * w2)
    with pytest.raises(ModelError, match=r"controller.alpha: must be a list of 2 expressions"):
        dobc_sym.load_model(write_model(text + '[controller]\nalpha = ["-x1"]\n', "one.toml"))


@pytest.mark.parametrize("extra, words", [
    ('kind = "feedback_linearization"\npoles = [[-1], [-1], [-1]]\n',
     r"controller.poles: has 3 lists; the model has 2 outputs"),
    ('kind = "feedback_linearization"\ncoefficients = [1, 2]\n',
     r"controller.coefficients: must be a list of 2 lists"),
    ('kind = "feedback_linearization"\npoles = [-1]\nreferences = ["r1"]\n',
     r"needs one reference per output \(2\)"),
])
def test_vector_controller_errors(write_model, extra, words):
    text = SINGULAR.replace('"x1"]]', '"3"]]').split("[domain]")[0] + "[controller]\n" + extra
    with pytest.raises(ModelError, match=words):
        dobc_sym.load_model(write_model(text))


def test_a_decoupling_matrix_singular_inside_the_domain_is_an_error_with_the_point(write_model):
    # g1 = diag(x1, 1): A = diag(x1, 1), det A = x1 vanishes at x1 = 0 inside [-1, 1]
    text = SINGULAR.replace('g1 = [["1", "0"], ["0", "1"]]', 'g1 = [["x1", "0"], ["0", "1"]]')
    text = text.replace('"x1"]]', '"1"]]') + ('[controller]\nkind = "feedback_linearization"\n'
                                               "poles = [-1]\n")
    with pytest.raises(DerivationError, match=r"A\(x\) is singular inside the domain: .*x1 = 0"):
        dobc_sym.derive(dobc_sym.load_model(write_model(text)))


def test_vector_model_errors(write_model):
    base = SINGULAR.split("[domain]")[0]
    with pytest.raises(ModelError, match=r"dynamics.h: has 1 outputs, expected 2"):
        dobc_sym.load_model(write_model(base.replace('h = ["x1", "x2"]', 'h = "x1"')))
    with pytest.raises(ModelError, match=r"nominal is the point where bandwidth designs P0"):
        dobc_sym.load_model(write_model(base.replace("p0 = 5.0", "p0 = 5.0\nnominal = [0, 0]")))
    with pytest.raises(ModelError, match=r"g2 is zero in column 1: the disturbance w2"):
        dobc_sym.load_model(write_model(base.replace('["0", "x1"]]', '["0", "0"]]')))
    with pytest.raises(DerivationError, match=r"add a \[domain\] table with x1"):
        dobc_sym.derive(dobc_sym.load_model(write_model(base)))


def test_the_vector_design_in_a_notebook(arm):
    assert repr(arm).startswith("VectorDerivation(name='arm2_torques', relative_degree=[2, 2]")
    html, latex = arm._repr_html_(), arm._repr_latex_()
    assert "<table" in html and "6.796" in html and latex.startswith("$")


def test_bandwidth_designs_p0_at_the_nominal_point(write_model):
    # the arm with bandwidth 10 at the domain's centre (q2 = 0, cos q2 = 1): P0 = 10 M(0), since
    # D = M^-1; with a = 5/3, b = 1/2, d = 1/3, M(0) = [[8/3, 5/6], [5/6, 1/3]], so
    # P0 = [[80/3, 25/3], [25/3, 10/3]] and P0 D(0) = 10 I: lambda0 <= 10, certified over q2 in
    # [-1, 1]; over the whole turn P0 D(x) loses definiteness, and the error names the point
    text = ARM.read_text().replace("P0 = [[20.0, 0.0], [0.0, 20.0]]", "bandwidth = 10.0")
    near = text.replace("q2 = [-3.2, 3.2]", "q2 = [-1.0, 1.0]")
    d = dobc_sym.derive(dobc_sym.load_model(write_model(near, "bw.toml")))
    want = sp.Matrix([[sp.Rational(80, 3), sp.Rational(25, 3)], [sp.Rational(25, 3),
                                                                 sp.Rational(10, 3)]])
    assert all(abs(float(a - b)) < 1e-12 for a, b in zip(d.p0, want))
    assert 0 < d.lambda0 <= 10
    assert any("below half the bandwidth 10" in w for w in d.warnings) == (d.lambda0 < 5)
    with pytest.raises(DerivationError, match=r"the symmetric part of P0·D\(x\) is not positive "
                                              r"at q2 = "):
        dobc_sym.derive(dobc_sym.load_model(write_model(text, "bw_all.toml")))
    # at a nominal q2 = pi, cos q2 = -1: M = [[2/3, -1/6], [-1/6, 1/3]] and P0 = 10 M there
    off = near.replace("q2 = [-1.0, 1.0]", "q2 = [2.9, 3.3]").replace(
        "bandwidth = 10.0", "bandwidth = 10.0\nnominal = [0, 3.141592653589793, 0, 0]")
    d2 = dobc_sym.derive(dobc_sym.load_model(write_model(off, "bw2.toml")))
    want2 = sp.Matrix([[sp.Rational(20, 3), -sp.Rational(5, 3)], [-sp.Rational(5, 3),
                                                                   sp.Rational(10, 3)]])
    assert all(abs(float(a - b)) < 1e-9 for a, b in zip(d2.p0, want2))
    assert 0 < d2.lambda0 <= 10


def test_a_nominal_point_outside_the_domain_is_an_error(write_model, capsys):
    # x2 = 5 where the domain says x2 in [-1, 1]: P0 would be designed where lambda0 is not
    # certified; one line naming the state, exit 2, nothing derived (audit 31 item 3)
    text = """
    name = "m07"
    states = ["x1", "x2", "x3"]
    inputs = ["u1", "u2", "u3"]
    disturbances = ["d1", "d2"]
    [dynamics]
    f = ["-x1 + x2*x3", "-x2 + x1", "-2*x3"]
    g1 = [["1", "0", "0"], ["0", "1", "0"], ["0", "0", "1"]]
    g2 = [["1 + x2**2", "0"], ["0.5", "2"], ["0", "0"]]
    h = ["x1", "x2"]
    [observer]
    bandwidth = 3.0
    nominal = [0.0, 5.0, 0.0]
    [domain]
    x1 = [-1.0, 1.0]
    x2 = [-1.0, 1.0]
    x3 = [-1.0, 1.0]
    """
    path = write_model(text)
    assert main(["derive", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "observer.nominal: x2 = 5 is outside its domain [-1, 1]" in err
    # on the domain's edge it is inside (the closed box), and x1 has no bound to meet there
    edge = text.replace("5.0, 0.0]", "1.0, 0.0]").replace('x1 = [-1.0, 1.0]\n', "")
    assert float(dobc_sym.load_model(write_model(edge, "edge.toml")).nominal[1]) == 1.0
    free = edge.replace("nominal = [0.0,", "nominal = [7.0,")
    assert float(dobc_sym.load_model(write_model(free, "free.toml")).nominal[0]) == 7.0


def test_error_bound_designs_p0_for_the_arm(write_model):
    # error_bound 0.1 with wd = 2: P0 = c·M(0) (D(x̄)^-1 at the centre q2 = 0) scaled so that
    # wd/lambda0 <= 0.1, i.e. lambda0 >= 20; lambda0 = c·lambda_1 with lambda_1 the certified
    # rate of M(0)·M(q2)^-1, so the bound is met within rounding
    text = ARM.read_text().replace("P0 = [[20.0, 0.0], [0.0, 20.0]]", "error_bound = 0.1")
    text = text.replace("q2 = [-3.2, 3.2]", "q2 = [-1.0, 1.0]")
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text, "eb.toml")))
    assert float(d.estimation_error_bound) <= 0.1 and float(d.lambda0) >= 20
    assert float(d.estimation_error_bound) == pytest.approx(0.1, rel=1e-9)
    assert "scaled by c" in d.lambda0_method
    # P0 is a multiple of M(0) = [[8/3, 5/6], [5/6, 1/3]]
    assert float(d.p0[0, 1] / d.p0[1, 1]) == pytest.approx(2.5, rel=1e-12)
    assert float(d.p0[0, 0] / d.p0[1, 1]) == pytest.approx(8, rel=1e-12)
    with pytest.raises(ModelError, match="error_bound chooses P0 from disturbance_rate"):
        dobc_sym.load_model(write_model(text.replace("disturbance_rate = 2.0", ""), "no.toml"))


def test_a_vector_design_is_saved_and_loaded_without_deriving(tmp_path):
    # the arm with computed torque: every part (chains, D, P0, lambda0, l, the controller with A,
    # its certificate, the coefficients, alpha, beta and u) read back equal, and the C generated
    # from the loaded design is byte for byte the C of the derived one
    model = EXAMPLES / "arm2_computed_torque.toml"
    d = dobc_sym.derive(dobc_sym.load_model(model))
    d.save(tmp_path / "arm.design")
    again = dobc_sym.load_design(model, tmp_path / "arm.design")
    assert again.to_json() == d.to_json()
    assert again.control == d.control and again.input_gain == d.input_gain
    assert dobc_sym.generate(again, "c") == dobc_sym.generate(d, "c")
    text = (tmp_path / "arm.design").read_text()
    bad = text.replace('"chains":[', '"chains":[{"rho":1},', 1)
    (tmp_path / "bad.design").write_text(bad)
    with pytest.raises(ModelError, match=r"design.chains: must have the keys"):
        dobc_sym.load_design(model, tmp_path / "bad.design")


def test_zero_dynamics_of_a_square_system_with_fewer_relative_degrees_than_states(write_model):
    # MISMATCHED with a fourth state x4' = -2 x4 + x1 that no output sees: r = (2, 1), so
    # sum r_j = 3 < n = 4 and the zero dynamics are x4' = -2 x4 (x1 = 0 on the zero set): the
    # one invariant zero of the linearisation at the origin is -2, stable
    text = MISMATCHED.replace('states = ["x1", "x2", "x3"]', 'states = ["x1", "x2", "x3", "x4"]')
    text = text.replace('f = ["x2", "0", "0"]', 'f = ["x2", "0", "0", "-2*x4 + x1"]')
    text = text.replace('g1 = [["0", "0"], ["1", "0"], ["0", "1"]]',
                        'g1 = [["0", "0"], ["1", "0"], ["0", "1"], ["0", "0"]]')
    text = text.replace('g2 = [["1", "0"], ["0", "0"], ["0", "1"]]',
                        'g2 = [["1", "0"], ["0", "0"], ["0", "1"], ["0", "0"]]')
    text += '[controller]\nkind = "feedback_linearization"\npoles = [[-2, -3], [-4]]\n'
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    zd = d.zero_dynamics
    assert d.input_relative_degree == (2, 1) and zd["computed"] and zd["stable"]
    assert len(zd["eigenvalues"]) == 1 and zd["eigenvalues"][0] == pytest.approx([-2.0, 0.0])
    assert zd["input"] == [0.0, 0.0]


def test_a_matched_gain_undefined_inside_the_domain_is_a_warning(write_model):
    # g1 = diag(x1, 1), g2 = I: G0 = diag(1/x1, 1), beta = -G0 has no value at x1 = 0 inside
    # x1 in [-1, 1]: the observer and the law stand, with a warning naming the point
    text = SINGULAR.replace('g1 = [["1", "0"], ["0", "1"]]', 'g1 = [["x1", "0"], ["0", "1"]]')
    text = text.replace('"x1"]]', '"1"]]') + '[controller]\nalpha = ["-x1", "-x2"]\n'
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    x1 = sp.Symbol("x1", real=True)
    assert d.matched and d.beta[0, 0] == -1 / x1
    assert any("beta[0][0]" in w and "x1 = 0" in w and "not defined there" in w
               for w in d.warnings)


#: ρ = 1 for both outputs (h = x), D = L_g2 h = I, P0 = 3·I: λ0 = ν = 3 exactly; by hand the
#: drift L_(f+g1 u) φ = f + u = (−a·x1 + u1, x1·x2 + u2)
DRIFT_MODEL = """
name = "drift"
states = ["x1", "x2"]
inputs = ["u1", "u2"]
disturbances = ["w1", "w2"]
[parameters]
a = 2.0
[dynamics]
f = ["-a*x1", "x1*x2"]
g1 = [["1", "0"], ["0", "1"]]
g2 = [["1", "0"], ["0", "1"]]
h = ["x1", "x2"]
[observer]
p0 = [[3, 0], [0, 3]]
"""


@pytest.fixture
def drift_design(write_model):
    return dobc_sym.derive(dobc_sym.load_model(write_model(DRIFT_MODEL)))


def test_a_vector_design_stores_its_drift(drift_design):
    # the drift is derived with the design (#21 item 4), not at generation time
    x1, x2, a, u1, u2 = sp.symbols("x1 x2 a u1 u2", real=True)
    assert drift_design.drift_derivative == (-a * x1 + u1, x1 * x2 + u2)


def test_the_registry_gives_the_vector_step_limits(drift_design):
    # one step-limit rule (#21 item 3): r·2λ0/ν² with λ0 = ν = 3: Euler (r = 1) 2/3, RK4
    # 1.39·2/3; ν is a certified upper bound (a hair above 3), so each limit is at most that
    from dobc_sym.design.discrete import DISCRETIZATIONS
    for name, radius in (("euler", 1), ("rk4", 1.39)):
        limit = float(DISCRETIZATIONS[name].dt_limit(drift_design))
        assert limit == pytest.approx(radius * 2 / 3, rel=1e-9) and limit <= radius * 2 / 3
    assert DISCRETIZATIONS["lowpass"].dt_limit(drift_design) is None
    assert drift_design.max_euler_step == DISCRETIZATIONS["euler"].dt_limit(drift_design)


def test_generation_and_the_sampled_update_do_no_lie_differentiation(drift_design,
                                                                   monkeypatch):
    # data flows one way (#21 item 4): with Lie differentiation made to fail after derive, the
    # C of every discretization and the registry's sympy updates are still built
    from dobc_sym.design.discrete import METHODS, observer_update
    from dobc_sym.symbolic import lie

    def refuse(*args, **kwargs):
        raise AssertionError("Lie differentiation after derive")
    monkeypatch.setattr(lie, "directional_derivative", refuse)
    for method in METHODS:
        assert dobc_sym.generate(drift_design, "c", discretization=method)
        assert len(observer_update(drift_design, method).w_hat_next) == 2


def test_the_cache_keeps_the_drift_and_reads_an_older_cache_without_it(drift_design,
                                                                      write_model, tmp_path):
    import json
    from dobc_sym.design.cache_checks import content_sha256
    path = write_model(DRIFT_MODEL)
    drift_design.save(tmp_path / "d.json")
    assert dobc_sym.load_design(path, tmp_path / "d.json").drift_derivative == \
        drift_design.drift_derivative
    doc = json.loads((tmp_path / "d.json").read_text())
    del doc["design"]["drift_derivative"]      # as a cache of an earlier dobc-sym
    doc["design_sha256"] = content_sha256(doc["nodes"], doc["design"])
    (tmp_path / "old.json").write_text(json.dumps(doc))
    x1, x2, a, u1, u2 = sp.symbols("x1 x2 a u1 u2", real=True)
    assert dobc_sym.load_design(path, tmp_path / "old.json").drift_derivative == \
        (-a * x1 + u1, x1 * x2 + u2)


def test_one_printer_serves_every_shape(drift_design, duffing_path):
    # one entry point in design/printing.py (#21 item 1), the shape read from the data: a vector
    # design's JSON has its lists (λ0 = 3 exactly, P0 = 3·I) and a scalar one its scalar keys
    from dobc_sym.design import printing
    data = printing.to_dict(drift_design)
    assert data == drift_design.to_dict() and data["lambda0"] == 3
    assert data["p0"] == [[3, 0], [0, 3]] and data["inputs"] == ["u1", "u2"]
    assert printing.to_text(drift_design) == drift_design.to_text()
    duffing = dobc_sym.derive(dobc_sym.load_model(duffing_path))
    assert printing.to_dict(duffing)["input"] == "u" and "lambda0" not in printing.to_dict(duffing)
