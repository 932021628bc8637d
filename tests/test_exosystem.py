"""Disturbance models and the exosystem observer (#22): the model file's tables, the gain, the
certificate, the frequency response and e^{A dt}, against values computed by hand."""
import math
import tomllib

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.design import exosystem as ex
from dobc_sym.errors import DerivationError, ModelError
from dobc_sym.model.disturbance_model import DisturbanceModel, harmonic, polynomial
from dobc_sym.model.toml import model_from_dict

ONE = sp.Matrix([[1]])       # n = 1/m = 1 for the paper's Duffing (m = 1)


def duffing(observer: str, model: str = "", tail: str = ""):
    """The paper's Duffing with ``observer`` in place of p0 = 5 and a [disturbance_model]."""
    text = (EXAMPLES / "duffing.toml").read_text().replace("p0 = 5.0\n", observer + "\n")
    text += ("\n[disturbance_model]\n" + model + "\n" if model else "") + tail
    return model_from_dict(tomllib.loads(text), source="m.toml", default_name="duffing")


# -- the gain -------------------------------------------------------------------------------

def test_harmonic_gain_poles_at_minus_5():
    # A = [[0, w], [-w, 0]], C = [1, 0]: det(sI - A + nKC) = s^2 + n k1 s + w(w + n k2);
    # (s + 5)^2 = s^2 + 10 s + 25 with w = 2, n = 1: k1 = 10, k2 = 25/2 - 2 = 21/2
    exo = ex.exosystem([harmonic([2], constant=False)], {})
    K = ex.design_gain(exo, ONE, bandwidth=5)
    assert K == sp.Matrix([10, sp.Rational(21, 2)])
    assert ex.exact_poles(ex.error_matrix(exo, K, ONE)) == [-5, -5]


def test_ramp_gain_by_hand():
    # A = [[0, 1], [0, 0]], C = [1, 0]: det(sI - A + KC) = s^2 + k1 s + k2 = (s + 5)^2
    exo = ex.exosystem([polynomial(2)], {})
    assert ex.design_gain(exo, ONE, bandwidth=5) == sp.Matrix([10, 25])
    # n = -2 (sign(n) n0 = -2): K = [10, 25]/(-2)
    assert ex.design_gain(exo, sp.Matrix([[-2]]), bandwidth=5) == sp.Matrix(
        [-5, -sp.Rational(25, 2)])


def test_harmonic_with_constant_mode_gain_by_hand():
    # A = diag(0, [[0, 2], [-2, 0]]), C = [1, 1, 0]: expanding det(sI - A + KC) by hand gives
    # s^3 + (k1 + k2) s^2 + (2 k3 + 4) s + 4 k1 = (s + 5)^3 = s^3 + 15 s^2 + 75 s + 125,
    # so k1 = 125/4, k2 = 15 - 125/4 = -65/4, k3 = 71/2
    exo = ex.exosystem([harmonic([2])], {})
    K = ex.design_gain(exo, ONE, bandwidth=5)
    assert K == sp.Matrix([sp.Rational(125, 4), -sp.Rational(65, 4), sp.Rational(71, 2)])


def test_given_complex_poles_are_placed():
    # order 2 with poles -1 +- 2j: s^2 + 2 s + 5, so K = [2, 5]
    exo = ex.exosystem([polynomial(2)], {})
    poles = [[-1 + 2 * sp.I, -1 - 2 * sp.I]]
    assert ex.design_gain(exo, ONE, poles=poles) == sp.Matrix([2, 5])


# -- the frequency response -----------------------------------------------------------------

def test_todays_observer_residual_at_2_rad_s():
    # today's observer: S(s) = s/(s + p0 n) = s/(s + 5); w = 10 sin 2t leaves 10*2/sqrt(29)
    exo = ex.exosystem([DisturbanceModel()], {})
    K = ex.design_gain(exo, ONE, bandwidth=5)
    assert K == sp.Matrix([[5]])
    S = ex.sensitivity(exo, K, ONE, 2j)
    assert 10 * abs(S[0, 0]) == pytest.approx(10 * 2 / math.sqrt(29), rel=1e-12)   # 3.714 N


def test_harmonic_model_zero_at_its_frequency_and_residual_off_frequency():
    # S(s) = (s^2 + 4)/(s + 5)^2: zero at s = 2j; at 2.2 rad/s |4 - 4.84|/(25 + 4.84) and at
    # 1.8 rad/s (4 - 3.24)/(25 + 3.24) (|5 + jw|^2 = 25 + w^2)
    exo = ex.exosystem([harmonic([2], constant=False)], {})
    K = ex.design_gain(exo, ONE, bandwidth=5)
    (row,) = ex.frequency_response(exo, K, ONE, error=0.1)
    assert row["frequency"] == 2 and row["residual"] == 0
    assert row["residual_high"] == pytest.approx(0.84 / 29.84, rel=1e-12)
    assert row["residual_low"] == pytest.approx(0.76 / 28.24, rel=1e-12)


def test_constant_load_needs_the_constant_mode():
    # without the constant mode S(0) = det(-A)/det(-M) = w^2/lambda^2 = 4/25: a constant load
    # W is estimated as (1 - 4/25) W = 0.84 W; with it, S(s) = s (s^2 + 4)/(s + 5)^3, S(0) = 0
    s = sp.Integer(0)
    without = ex.exosystem([harmonic([2], constant=False)], {})
    K = ex.design_gain(without, ONE, bandwidth=5)
    assert ex.sensitivity(without, K, ONE, s) == sp.Matrix([[sp.Rational(4, 25)]])
    assert 1 - ex.sensitivity(without, K, ONE, s)[0, 0] == sp.Rational(21, 25)
    with_constant = ex.exosystem([harmonic([2])], {})
    K = ex.design_gain(with_constant, ONE, bandwidth=5)
    assert ex.sensitivity(with_constant, K, ONE, s) == sp.Matrix([[0]])


# -- the certificate ------------------------------------------------------------------------

def _holds(cert, M):
    """The certificate's inequality checked independently, in floats."""
    P = np.array(cert.P.evalf(), dtype=float)
    M = np.array(M.evalf(), dtype=float)
    Q = -(M.T @ P + P @ M) - 2 * float(cert.lambda0) * P
    return np.linalg.eigvalsh(P)[0] > 0 and np.linalg.eigvalsh(Q)[0] > -1e-9


def test_certificate_of_the_paper_case_is_bound_7():
    # s = 1, A = 0, C = 1, K = p0 = 5, n = 1: lambda0 = p0 n0 = 5 (less the margin), kappa = 1,
    # and |w - w_hat| <= wd/(p0 n0) = 4/5 (eq. 7)
    exo = ex.exosystem([DisturbanceModel()], {})
    cert = ex.certify(exo, sp.Matrix([[5]]), ONE, [ONE], ["n = 1"])
    assert float(cert.lambda0) == pytest.approx(5, rel=1e-5) and cert.lambda0 < 5
    assert cert.sqrt_kappa == pytest.approx(1, rel=1e-9)
    assert cert.error_bound(4, exo.C) == pytest.approx(0.8, rel=1e-5)


def test_certificate_over_an_interval_of_n():
    # harmonic w = 2, K from n = 1; n in [1, 3]: checked at both ends (affine in n); the
    # certified rate cannot exceed the slowest pole: at n = 1 a double pole at -5
    exo = ex.exosystem([harmonic([2], constant=False)], {})
    K = ex.design_gain(exo, ONE, bandwidth=5)
    ends = [ONE, sp.Matrix([[3]])]
    cert = ex.certify(exo, K, ONE, ends, ["n = 1", "n = 3"])
    assert 0 < cert.lambda0 < 5
    for n in (1, 2, 3):                       # the middle holds as the ends do
        assert _holds(cert, ex.error_matrix(exo, K, sp.Matrix([[n]])))


def test_no_certificate_when_an_end_is_unstable():
    # n = -1: det(sI - A + nKC) = s^2 - 10 s + 2(2 - 10.5) has a root with positive real part
    exo = ex.exosystem([harmonic([2], constant=False)], {})
    K = ex.design_gain(exo, ONE, bandwidth=5)
    with pytest.raises(DerivationError, match=r"no Lyapunov certificate exists.*at n = -1"):
        ex.certify(exo, K, ONE, [sp.Matrix([[-1]]), ONE], ["n = -1", "n = 1"])


def test_positive_definite_exact():
    assert ex.positive_definite(sp.Matrix([[2, 1], [1, 1]]))
    assert not ex.positive_definite(sp.Matrix([[1, 1], [1, 1]]))       # singular
    assert not ex.positive_definite(sp.Matrix([[1, 2], [2, 1]]))       # eigenvalue -1


# -- e^{A dt} -------------------------------------------------------------------------------

def test_transition_exact():
    dt = sp.Symbol("dt", positive=True)
    rot = ex.transition(ex.exosystem([harmonic([2], constant=False)], {}), dt)
    assert rot == sp.Matrix([[sp.cos(2 * dt), sp.sin(2 * dt)], [-sp.sin(2 * dt), sp.cos(2 * dt)]])
    # the parabola model: I + A dt + A^2 dt^2/2 (A^3 = 0)
    par = ex.transition(ex.exosystem([polynomial(3)], {}), dt)
    assert par == sp.Matrix([[1, dt, dt ** 2 / 2], [0, 1, dt], [0, 0, 1]])
    # the rotation keeps |xi| (no drift, unlike an Euler step I + A dt)
    assert sp.simplify(rot.T * rot) == sp.eye(2)


# -- the model file and the Python API ------------------------------------------------------

@pytest.mark.parametrize("model, where, message", [
    ('kind = "harmonic"\nfrequencies = [0.0]', "disturbance_model.frequencies[0]", "positive"),
    ('kind = "harmonic"\nfrequencies = [-2.0]', "disturbance_model.frequencies[0]", "positive"),
    ('kind = "polynomial"\norder = 9', "disturbance_model.order", "from 1 to 8"),
    ('kind = "wave"', "disturbance_model.kind", "unknown kind 'wave'"),
    ('kind = "exosystem"\nA = [[0, 1], [0, 0]]\nC = [[0, 1]]', "disturbance_model",
     "not observable"),
    ('kind = "harmonic"\nfrequencies = [2, 2]', "disturbance_model.frequencies[1]",
     "not be observable"),
    ('kind = "exosystem"\nA = [["x1", 1], [0, 0]]\nC = [[1, 0]]', "disturbance_model.A[0][0]",
     "state"),
])
def test_model_errors_name_the_key(model, where, message):
    with pytest.raises(ModelError) as got:
        duffing("bandwidth = 5.0", model)
    assert f"m.toml: {where}: " in str(got.value) and message in str(got.value)
    assert "\n" not in str(got.value)


def test_poles_outside_the_left_half_plane():
    with pytest.raises(ModelError, match=r"observer.poles: pole 1 is not in the open left"):
        duffing("poles = [-5, 1]", 'kind = "polynomial"\norder = 2')
    with pytest.raises(ModelError, match=r"observer.poles: has 1 poles, expected 2"):
        duffing("poles = [-5]", 'kind = "polynomial"\norder = 2')


def test_exosystem_observer_options():
    with pytest.raises(ModelError, match=r"observer.p0: p0 is for the bounded-rate observer"):
        duffing("p0 = 5.0", 'kind = "polynomial"\norder = 2')
    with pytest.raises(ModelError, match=r"observer: give one of bandwidth"):
        duffing("bandwidth = 5.0\nK = [10, 25]", 'kind = "polynomial"\norder = 2')
    with pytest.raises(ModelError, match=r"observer.K: must be 2 numbers"):
        duffing("K = [10]", 'kind = "polynomial"\norder = 2')
    with pytest.raises(ModelError, match=r"observer.poles: poles and K choose the gain"):
        duffing("poles = [-5]")


def test_order_one_is_todays_observer():
    # polynomial order 1 is Chen & Guo's observer: K = [5] is p0 = 5, poles [-5] bandwidth 5
    plain = dobc_sym.load_model(EXAMPLES / "duffing.toml")
    same = duffing("p0 = 5.0", 'kind = "polynomial"\norder = 1')
    assert same.disturbance_model is None and same.to_toml() == plain.to_toml()
    assert duffing("K = [5.0]", 'kind = "polynomial"\norder = 1').p0 == 5
    assert duffing("poles = [-5]", 'kind = "polynomial"\norder = 1').bandwidth == 5


def test_model_file_round_trip(tmp_path):
    system = duffing("poles = [-5, \"-1+2j\", \"-1-2j\"]", 'kind = "harmonic"\nfrequencies = [2.0]')
    text = system.to_toml()
    assert '[disturbance_model]\nkind = "harmonic"\nfrequencies = [2]\n' in text
    assert 'poles = [-5, "-1+2j", "-1-2j"]' in text
    path = tmp_path / "again.toml"
    path.write_text(text)
    again = dobc_sym.load_model(path)
    assert again.disturbance_model == system.disturbance_model
    assert again.observer_poles == system.observer_poles and again.to_toml() == text


def test_exosystem_with_parameters_round_trip(tmp_path):
    system = duffing("K = [10, 10.5]", 'kind = "exosystem"\nA = [[0, "2*m"], ["-2*m", 0]]\n'
                                       'C = [[1, 0]]')
    (model,) = system.disturbance_model
    m = sp.Symbol("m", real=True)
    assert model.A == sp.Matrix([[0, 2 * m], [-2 * m, 0]])
    path = tmp_path / "again.toml"
    path.write_text(system.to_toml())
    assert dobc_sym.load_model(path).disturbance_model == system.disturbance_model


def test_python_api():
    x1, x2 = sp.symbols("x1 x2", real=True)
    common = dict(states=[x1, x2], f=[x2, -x1], g1=[0, 1], g2=[0, 1], h=x1)
    system = dobc_sym.ControlAffineSystem(**common, bandwidth=5,
                                          disturbance_model=harmonic([2], constant=False))
    assert system.disturbance_model == (harmonic([2], constant=False),)
    system = dobc_sym.ControlAffineSystem(**common, observer_gain=[10, 25],
                                          disturbance_model={"kind": "polynomial", "order": 2})
    assert system.observer_gain == sp.Matrix([10, 25])
    with pytest.raises(ModelError, match=r"disturbance_model.frequencies\[0\]: must be positive"):
        dobc_sym.ControlAffineSystem(**common, bandwidth=5, disturbance_model=harmonic([-1]))


def test_vector_certificate_by_branch_and_bound():
    # two disturbances: a harmonic one (w = 2) and a bounded-rate one; D(x) = [[1 + x1^2/4,
    # 1/5], [0, 2]], K from D(0): A - K D(0) C = blockdiag(A_1 - K_1 C_1, -5) has every pole at
    # -5; over x1 in [-1, 1] the certificate holds (checked here at points, in floats)
    x1 = sp.Symbol("x1", real=True)
    D = sp.Matrix([[1 + x1 ** 2 / 4, sp.Rational(1, 5)], [0, 2]])
    exo = ex.exosystem([harmonic([2], constant=False), DisturbanceModel()], {})
    nominal = D.subs(x1, 0)
    K = ex.design_gain(exo, nominal, bandwidth=5)
    assert ex.exact_poles(ex.error_matrix(exo, K, nominal)) == [-5, -5, -5]
    cert = ex.certify_over_box(exo, K, nominal, D, {x1: (-1, 1)}, {},
                               [{x1: -1.0}, {x1: 0.0}, {x1: 1.0}], seconds=20)
    assert 0 < cert.lambda0 < 5
    for v in np.linspace(-1, 1, 9):
        assert _holds(cert, ex.error_matrix(exo, K, D.subs(x1, sp.Rational(v))))
    # D_11 = 1 + 3 x1 is -2 at x1 = -1: the estimate of d1 diverges there, no P exists
    bad = sp.Matrix([[1 + 3 * x1, sp.Rational(1, 5)], [0, 2]])
    with pytest.raises(DerivationError, match=r"no Lyapunov certificate exists.*x1 = -1"):
        ex.certify_over_box(exo, K, nominal, bad, {x1: (-1, 1)}, {},
                            [{x1: -1.0}, {x1: 0.0}, {x1: 1.0}], seconds=20)


def test_vector_model_file_per_disturbance(tmp_path):
    # [disturbance_model.d1] for one of arm2_torques' two disturbances; d2 keeps bounded rate
    text = (EXAMPLES / "arm2_torques.toml").read_text().replace(
        "P0 = [[20.0, 0.0], [0.0, 20.0]]", "poles = [[-5, -6], [-7]]")
    text += '\n[disturbance_model.d1]\nkind = "harmonic"\nfrequencies = [2.0]\nconstant = false\n'
    system = model_from_dict(tomllib.loads(text), source="v.toml", default_name="v")
    assert system.disturbance_model == (harmonic([2], constant=False), DisturbanceModel())
    assert system.observer_poles == ((-5, -6), (-7,))
    path = tmp_path / "again.toml"
    path.write_text(system.to_toml())
    again = dobc_sym.load_model(path)
    assert again.disturbance_model == system.disturbance_model
    assert again.observer_poles == system.observer_poles
    with pytest.raises(ModelError, match=r"v.toml: observer.poles\[1\]: has 2 poles, expected 1"):
        model_from_dict(tomllib.loads(text.replace("[[-5, -6], [-7]]", "[[-5, -6], [-7, -8]]")),
                        source="v.toml", default_name="v")
    with pytest.raises(ModelError, match=r"v.toml: disturbance_model: 'd3' is not a disturbance"):
        model_from_dict(tomllib.loads(text + '[disturbance_model.d3]\nkind = "polynomial"\n'),
                        source="v.toml", default_name="v")


def test_gain_written_in_the_shape_it_is_given():
    # one K writer for both shapes (#21 item 2): the scalar's S×1 K is the list of its S entries
    # (as written in the file), a vector model's the S rows of q; each reads back as itself
    scalar = duffing("K = [10, 10.5]", 'kind = "polynomial"\norder = 2')
    assert scalar.observer_gain == sp.Matrix([10, sp.Rational(21, 2)])
    assert "\nK = [10, 10.5]\n" in scalar.to_toml()
    # arm2_torques with a ramp on d1 (S = 2 + 1 = 3 exosystem states, q = 2 disturbances)
    text = (EXAMPLES / "arm2_torques.toml").read_text().replace(
        "P0 = [[20.0, 0.0], [0.0, 20.0]]", "K = [[10, 0], [25, 0], [0, 5]]")
    text += '\n[disturbance_model.d1]\nkind = "polynomial"\norder = 2\n'
    vector = model_from_dict(tomllib.loads(text), source="v.toml", default_name="v")
    assert vector.observer_gain == sp.Matrix([[10, 0], [25, 0], [0, 5]])
    written = vector.to_toml()
    assert "\nK = [[10, 0], [25, 0], [0, 5]]\n" in written
    again = model_from_dict(tomllib.loads(written), source="v.toml", default_name="v")
    assert again.observer_gain == vector.observer_gain and again.to_toml() == written


def test_order_one_takes_one_gain():
    # K = [5] is p0 = 5: giving p0 too is two gains
    with pytest.raises(ModelError, match=r"observer: give one of p0, bandwidth, poles and K, "
                                         r"not p0 and K"):
        duffing("p0 = 5.0\nK = [5.0]", 'kind = "polynomial"\norder = 1')
