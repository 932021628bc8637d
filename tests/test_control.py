"""The matching condition (11), solved exactly, and the composite law (8)."""
import sympy as sp

import dobc_sym
from dobc_sym.design.control import matching
from dobc_sym.symbolic.graph import Graph

R = dict(real=True)
x1, x2, a = sp.symbols("x1 x2 a", **R)


def system(g1, g2):
    return dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -x1), g1=g1, g2=g2, h=x1,
                                        parameters={a: 3}, p0=1)


def test_state_dependent_matched_gain():
    # g1 = (0, x1**2 + 1), g2 = (0, 2 x1**2 + 2): g0 = 2
    m = matching(system((0, x1**2 + 1), (0, 2 * x1**2 + 2)), Graph())
    assert m.matched and m.g0 == 2


def test_gain_that_is_a_ratio():
    # g1 = (x1, x1 x2), g2 = (a, a x2): g0 = a/x1 solves both entries
    m = matching(system((x1, x1 * x2), (a, a * x2)), Graph())
    assert m.matched and m.g0 == a / x1


def test_unmatched_names_the_entry():
    # g1 = (1, x1), g2 = (1, 1): g0 = 1 from entry 0 leaves x1 - 1 in entry 1
    m = matching(system((1, x1), (1, 1)), Graph())
    assert not m.matched and m.g0 is None and "entry 1 leaves x1 - 1" in m.reason


def test_matched_only_at_the_parameter_value():
    # g1 = (0, 1), g2 = (a - 3, 1): entry 0 is a - 3 = 0 at a = 3
    m = matching(system((0, 1), (a - 3, 1)), Graph())
    assert m.matched and m.g0 == 1


def test_composite_law():
    r = sp.Symbol("r", **R)
    s = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -x1), g1=(0, 2), g2=(0, 1), h=x1,
                                     p0=1, references=(r,), alpha=r - x1 - x2)
    d = dobc_sym.derive(s)
    assert d.beta == -sp.Rational(1, 2)
    assert d.control == r - x1 - x2 - d.w_hat_symbol / 2


# ----------------------------------------------------------------- feedback-linearising baseline

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dobc_sym.errors import DerivationError, ModelError  # noqa: E402
from dobc_sym.sim import Disturbance, Scenario, simulate  # noqa: E402

x3, yd = sp.symbols("x3 yd", **R)


def test_duffing_designed_alpha_is_eq_14(duffing_path):
    from dataclasses import replace as _r  # noqa: F401
    base = dobc_sym.load_model(duffing_path)
    m, c, f1, f3, kt, k0, k1 = base.parameters
    X1, X2 = base.states
    YD = base.references[0]
    eq14 = m * (k1 * (YD - X1) - k0 * X2) / kt + (c * X2 + f1 * X1 + f3 * X1**3) / kt

    def fl(**kw):
        return dobc_sym.ControlAffineSystem(
            states=base.states, f=base.f, g1=base.g1, g2=base.g2, h=base.h,
            parameters=base.parameters, p0=5, references=base.references,
            controller_kind="feedback_linearization", **kw)

    d = dobc_sym.derive(fl(coefficients=[k1, k0]))      # c0 = k1, c1 = k0: exactly eq. (14)
    assert d.input_relative_degree == 2 and d.beta_kind == "matched"
    assert sp.simplify(d.alpha - eq14) == 0
    d = dobc_sym.derive(fl(coefficients=[99, 16]))      # s^2 + 16 s + 99 with numbers
    assert sp.simplify(d.alpha - eq14.subs({k0: 16, k1: 99})) == 0
    d = dobc_sym.derive(fl(poles=[-9, -11]))            # (s + 9)(s + 11) = s^2 + 20 s + 99
    assert d.coefficients == (99, 20)
    d = dobc_sym.derive(fl(poles=["-8+5j", "-8-5j"]))   # s^2 + 16 s + 89
    assert d.coefficients == (89, 16)


def fl_system(f, g2, h=x1, **kw):
    return dobc_sym.ControlAffineSystem(
        states=(x1, x2), f=f, g1=(0, 1), g2=g2, h=h, p0=4, references=(yd,),
        controller_kind="feedback_linearization", coefficients=[16, 8], **kw)  # (s + 4)^2


CONST = Disturbance(table_t=(0.0, 0.5, 1.0), table_w=(0.0, 0.0, 0.5))


def offsets(design, t_final=12.0):
    res = simulate(design, Scenario(t_final=t_final, x0=(0.0, 0.0), dt=0.01,
                                    references=(sp.Integer(0),), disturbance=CONST))
    return res.summary()["final_error_with_observer"], res.without_observer.error[-1]


def test_mismatched_constant_g2():
    # x1' = x2 + w, x2' = u, h = x1: rho = 1, r = 2.  Without beta: y'' + c1 y' + c0 y = c1 w,
    # offset c1 w / c0 = 8*0.5/16; beta = -(c1 L_g2 h + L_g2 L_f h)/L_g1 L_f h = -c1 = -8
    d = dobc_sym.derive(fl_system((x2, sp.Integer(0)), (1, 0)))
    assert (d.relative_degree, d.input_relative_degree) == (1, 2)
    assert d.beta_kind == "mismatched" and d.beta == -8
    with_beta, without = offsets(d)
    assert with_beta < 1e-6
    assert without == pytest.approx(8 * 0.5 / 16, rel=1e-6)


def test_mismatched_state_dependent_g2():
    # g2 = (1 + x1^2, 0): beta = -c1 (1 + x1^2); without beta the offset e solves
    # c0 e = c1 w (1 + e^2), e = (c0 - sqrt(c0^2 - 4 c1^2 w^2)) / (2 c1 w)
    d = dobc_sym.derive(fl_system((x2, sp.Integer(0)), (1 + x1**2, 0),
                                  domain={x1: (-2, 2)}))
    assert d.beta_kind == "mismatched" and sp.expand(d.beta + 8 * (1 + x1**2)) == 0
    with_beta, without = offsets(d)
    c0, c1, w = 16.0, 8.0, 0.5
    assert with_beta < 1e-6
    assert without == pytest.approx((c0 - np.sqrt(c0**2 - 4 * c1**2 * w**2)) / (2 * c1 * w),
                                    rel=1e-6)


def test_maglev_force_disturbance():
    from conftest import EXAMPLES
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "maglev.toml"))
    m, g, k, L, Rr = d.system.parameters
    X1, X2, X3 = d.system.states
    assert (d.relative_degree, d.input_relative_degree) == (2, 3)
    assert d.coefficients == (30000, 2800, 90)          # (s + 30)((s + 30)^2 + 100)
    assert d.input_gain == -2 * k * X3 / (L * m * X1**2)
    # beta = -(c2 L_g2 L_f h + L_g2 L_f^2 h)/(L_g1 L_f^2 h) = c2 L x1^2/(2 k x3)
    assert sp.simplify(d.beta - 90 * L * X1**2 / (2 * k * X3)) == 0
    s = simulate(d).summary()
    # constant 0.05 N push: without beta the gap settles c2 w/(m c0) = 3 mm off
    assert s["final_error_without_observer"] == pytest.approx(90 * 0.05 / (0.05 * 30000),
                                                             rel=1e-6)
    assert s["final_error_with_observer"] < 1e-9


def test_disturbance_after_the_input_gets_no_gain():
    # x1' = x2 + u, x2' = w: r = 1 < rho = 2
    s = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, sp.Integer(0)), g1=(1, 0),
                                     g2=(0, 1), h=x1, p0=1, controller_kind="feedback_linearization",
                                     coefficients=[3])
    d = dobc_sym.derive(s)
    assert d.beta_kind == "none" and d.beta == 0 and "rho = 2 > r = 1" in d.beta_reason
    assert d.to_dict()["beta_kind"] == "none"


def test_zero_dynamics_at_the_equilibrium():
    # A = [[0, 1], [-2, -3]], B = (1, b2), C = (1, 0): one zero at s = -3 - b2
    def design(b2):
        return dobc_sym.derive(dobc_sym.ControlAffineSystem(
            states=(x1, x2), f=(x2, -2 * x1 - 3 * x2), g1=(1, b2), g2=(1, b2), h=x1, p0=1))
    d = design(1)
    assert d.input_relative_degree == 1
    assert d.zero_dynamics["eigenvalues"] == [pytest.approx([-4.0, 0.0])]
    assert d.zero_dynamics["stable"] and not d.warnings
    d = design(-5)
    assert d.zero_dynamics["eigenvalues"] == [pytest.approx([2.0, 0.0])]
    assert not d.zero_dynamics["stable"]
    assert "zero dynamics are not asymptotically stable" in d.warnings[0]


def test_feedback_linearization_errors(write_model, duffing_path):
    text = duffing_path.read_text()
    fl = text.replace('alpha = "m*(k1*(yd - x1) - k0*x2)/kt + (c*x2 + f1*x1 + f3*x1**3)/kt"',
                      'kind = "feedback_linearization"\n{}')
    cases = [
        ('poles = [-1]', DerivationError, "2 poles are needed"),
        ('coefficients = [99, -16]', DerivationError, "not Hurwitz"),
        ('poles = ["-1+2j", "-1+3j"]', ModelError, "needs its complex conjugate"),
        ('poles = [1, -2]', ModelError, "open left half-plane"),
        ('poles = ["-1+2x"]', ModelError, "not a number like"),
        ('poles = [-1, -2]\nalpha = "x1"', ModelError, "do not give it"),
        ('', ModelError, "give poles or coefficients"),
    ]
    for extra, err, words in cases:
        path = write_model(fl.replace("{}", extra))
        with pytest.raises(err, match=words):
            dobc_sym.derive(dobc_sym.load_model(path))
    ok = dobc_sym.derive(dobc_sym.load_model(write_model(fl.replace("{}", 'poles = ["-9", -11]'))))
    assert ok.coefficients == (99, 20)
    unmatched = text.replace('g2 = ["0", "1/m"]', 'g2 = ["1", "0"]')
    with pytest.raises(DerivationError, match='kind = "feedback_linearization"'):
        dobc_sym.derive(dobc_sym.load_model(write_model(unmatched)))


def test_designed_law_reaches_the_backends_and_json():
    from conftest import EXAMPLES
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "maglev.toml"))
    j = d.to_dict()
    assert j["input_relative_degree"] == 3 and j["beta_kind"] == "mismatched"
    assert j["controller_kind"] == "feedback_linearization" and j["coefficients"] == [
        "30000", "2800", "90"]
    fn = dobc_sym.to_casadi(d)["control"]
    X = d.system.states
    point = {X[0]: 0.012, X[1]: 0.1, X[2]: 1.7, d.system.references[0]: 0.01,
             d.w_hat_symbol: 0.02, **d.system.parameters}
    want = float(d.control.xreplace(point))
    got = float(fn([0.012, 0.1, 1.7], 0.02, [0.01], d.default_params()))
    assert got == pytest.approx(want, rel=1e-12)
