"""The zero dynamics' stability decided exactly (issue #20 item 2): stable, marginal (roots on
the imaginary axis, none in the right half-plane), unstable, or undecided with the reason.

The values asserted here were worked out by hand (in the comments)."""
import json
import math

import pytest
import sympy as sp

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.design.zero_stability import S_, _classify, _hurwitz

QUARTER_CAR = """\
name = "quarter_car"
states = ["zs", "zs_dot", "zu", "zu_dot"]
input = "u"
disturbance = "w"

[parameters]
ms = 290.0
mu = 59.0
ks = 16000.0
cs = 1000.0
kt = 190000.0

[dynamics]
f = ["zs_dot", "(-ks*(zs - zu) - cs*(zs_dot - zu_dot))/ms", "zu_dot",
     "(ks*(zs - zu) + cs*(zs_dot - zu_dot) - kt*zu)/mu"]
g1 = ["0", "1/ms", "0", "-1/mu"]
g2 = ["0", "0", "0", "kt/mu"]
h = "zs - zu"

[observer]
p0 = -0.01

[controller]
kind = "feedback_linearization"
poles = [-10, -10]
"""


def test_the_quarter_cars_zeros_are_marginal(write_model):
    """Active suspension between sprung mass ms and unsprung mass mu, tyre stiffness kt, the
    actuator force u between them, output the suspension stroke y = zs − zu:
        ms zs'' = −ks y − cs y' + u,   mu zu'' = ks y + cs y' − kt zu − u.
    y'' = zs'' − zu'' holds u with the gain 1/ms + 1/mu ≠ 0, so r = 2 < n = 4.  Holding y ≡ 0
    (zs = zu, zs' = zu'): the spring and damper forces vanish, zs'' = u/ms and zu'' = −kt zu/mu
    − u/mu are equal, so u = ms zu'' and (ms + mu) zu'' = −kt zu: the zero dynamics are an
    undamped oscillator with eigenvalues ±j·sqrt(kt/(ms + mu)) = ±j·sqrt(190000/349)
    = ±23.3327j — exactly on the imaginary axis: marginal, not asymptotically stable."""
    d = dobc_sym.derive(dobc_sym.load_model(write_model(QUARTER_CAR)))
    zd = d.zero_dynamics
    omega = math.sqrt(190000 / 349)
    assert abs(omega - 23.3327) < 1e-4
    assert d.input_relative_degree == 2 and zd["computed"]
    assert zd["stable"] is False and zd["stability"] == "marginal"
    assert zd["eigenvalues"] == [[0.0, pytest.approx(-omega)], [0.0, pytest.approx(omega)]]
    assert "s**2 + 190000/349" in zd["reason"] and "±23.33j" in zd["reason"]
    warning, = [w for w in d.warnings if "zero dynamics" in w]
    assert "only marginally stable" in warning and "±23.33j" in warning
    text = dobc_sym.report(d, "md", simulation=False)
    assert "marginally stable: zeros on the imaginary axis (±23.33j" in text


def test_derive_says_marginal_in_its_json_and_warns(write_model, capsys):
    path = write_model(QUARTER_CAR)
    assert main(["derive", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    zd = json.loads(captured.out)["zero_dynamics"]
    assert zd["stable"] is False and zd["stability"] == "marginal"
    assert "only marginally stable" in captured.err
    # a saved design keeps the verdict
    d = dobc_sym.derive(dobc_sym.load_model(path))
    d.save(path.with_suffix(".design"))
    again = dobc_sym.load_design(path, path.with_suffix(".design"))
    assert again.zero_dynamics == d.zero_dynamics


def test_an_irrational_linearisation_is_undecided_not_stable(write_model):
    # the quarter-car with an exponential tyre kt*(exp(zu) - exp(z0)), held at zs = zu = z0 =
    # 1/2 (u = 0): the Jacobian holds kt*exp(1/2), not a rational number, so there is no exact
    # verdict (the zeros are ±j sqrt(kt e^(1/2)/(ms + mu)), on the axis) — and no claim of
    # stability
    text = QUARTER_CAR.replace("- kt*zu)/mu", "- kt*(exp(zu) - exp(z0)))/mu")
    text = text.replace("kt = 190000.0\n", "kt = 190000.0\nz0 = 0.5\n") + (
        "equilibrium = [0.5, 0.0, 0.5, 0.0]\n")
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    zd = d.zero_dynamics
    assert zd["computed"] and zd["stable"] is False and zd["stability"] == "undecided"
    assert "exp(1/2)" in zd["reason"] and "not a rational number" in zd["reason"]
    assert any(zd["reason"] in w for w in d.warnings)


def test_a_square_vector_system_with_an_undamped_pair_of_zeros(write_model):
    # y = (x1, x3), x1' = x2, x2' = u1, x3' = u2 (r = (2, 1)) and an oscillator the outputs do
    # not see, x4' = x5 + x1, x5' = -4 x4: on y = 0 the zero dynamics are x4' = x5, x5' = -4 x4,
    # eigenvalues ±2j exactly
    text = """
    states = ["x1", "x2", "x3", "x4", "x5"]
    inputs = ["u1", "u2"]
    disturbances = ["w1", "w2"]
    [dynamics]
    f = ["x2", "0", "0", "x5 + x1", "-4*x4"]
    g1 = [["0", "0"], ["1", "0"], ["0", "1"], ["0", "0"], ["0", "0"]]
    g2 = [["1", "0"], ["0", "0"], ["0", "1"], ["0", "0"], ["0", "0"]]
    h = ["x1", "x3"]
    [observer]
    P0 = 3.0
    [controller]
    kind = "feedback_linearization"
    poles = [[-2, -3], [-4]]
    """
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    zd = d.zero_dynamics
    assert d.input_relative_degree == (2, 1)
    assert zd["stability"] == "marginal" and not zd["stable"]
    assert zd["eigenvalues"] == [[0.0, pytest.approx(-2.0)], [0.0, pytest.approx(2.0)]]
    assert any("only marginally stable" in w and "±2j" in w for w in d.warnings)


@pytest.mark.parametrize("Q, verdict", [
    ([[0, 1], [-544, 0]], "marginal"),     # s^2 + 544: ±sqrt(544) j
    ([[0, 0], [0, 0]], "marginal"),        # two independent modes at 0: bounded
    ([[0, 1], [0, 0]], "unstable"),        # a Jordan block at 0: x1 = x1(0) + t x2(0)
    # two oscillators at ±2j coupled in a Jordan chain: t sin(2t) grows
    ([[0, 1, 0, 0], [-4, 0, 1, 0], [0, 0, 0, 1], [0, 0, -4, 0]], "unstable"),
    ([[0, 1, 0], [0, 0, 1], [-2, -1, -2]], "marginal"),   # s^3 + 2s^2 + s + 2 = (s + 2)(s^2 + 1)
    ([[0, 1, 0], [0, 0, 1], [2, -1, 2]], "unstable"),     # s^3 - 2s^2 + s - 2 = (s - 2)(s^2 + 1)
    ([[-1, 0, 0], [0, 0, 1], [0, -1, 0]], "marginal"),    # (s + 1)(s^2 + 1)
    ([[0, 1], [-2, -3]], "stable"),        # (s + 1)(s + 2)
    ([[1, 0, 0], [0, 0, 1], [0, -1, 0]], "unstable"),     # (s - 1)(s^2 + 1)
])
def test_verdicts_of_small_zero_dynamics(Q, verdict):
    assert _classify(sp.Matrix(Q)).stability == verdict


def test_the_routh_test_is_exact():
    # s^3 + a2 s^2 + a1 s + a0 is Hurwitz iff all a > 0 and a2 a1 > a0
    assert _hurwitz(sp.Poly([1, 2, 3, 4], S_))          # 6 > 4
    assert not _hurwitz(sp.Poly([1, 2, 2, 4], S_))      # 4 = 4: roots ±sqrt(2) j and -2
    assert not _hurwitz(sp.Poly([1, 2, 1, 4], S_))      # 2 < 4: a pair in the right half-plane
    # a margin far below double precision is still decided
    tiny = sp.Rational(1, 10**30)
    assert _hurwitz(sp.Poly([1, tiny, 1], S_)) and not _hurwitz(sp.Poly([1, -tiny, 1], S_))


def test_an_exact_equilibrium_from_python_is_decided():
    # x1' = x2, x2' = u, x3' = sin(x3) + x1, h = x1: r = 2 < 3 and the zero dynamics are
    # x3' = sin(x3); linearised at x3 = pi the eigenvalue is cos(pi) = -1 (stable), at 0 it is
    # cos(0) = 1 (unstable); at the double nearest pi, sin and cos are not rational: undecided
    x1, x2, x3 = sp.symbols("x1 x2 x3", real=True)

    def zd(x3e):
        s = dobc_sym.ControlAffineSystem(states=(x1, x2, x3), f=(x2, 0, sp.sin(x3) + x1),
                                         g1=(0, 1, 0), g2=(0, 1, 0), h=x1, p0=1,
                                         equilibrium=(0, 0, x3e))
        return dobc_sym.derive(s).zero_dynamics
    assert zd(sp.pi)["stable"] and "stability" not in zd(sp.pi)
    assert zd(sp.pi)["eigenvalues"] == [pytest.approx([-1.0, 0.0])]
    assert not zd(0)["stable"] and "stability" not in zd(0)
    assert zd(math.pi)["stability"] == "undecided" and "sympy.pi" in zd(math.pi)["reason"]


# x1' = x2, x2' = -x1 - x2 + u, h = x1 (r = 2) and a third state the output does not see: the
# zero dynamics (y ≡ 0: x1 = x2 = 0) are that state's own equation with x1 = 0
HIDDEN = """
states = ["x1", "x2", "x3"]
[dynamics]
f = ["x2", "-x1 - x2", "{x3}"]
g1 = ["0", "1", "0"]
g2 = ["0", "1", "0"]
h = "x1"
[observer]
p0 = 2.0
[controller]
kind = "feedback_linearization"
poles = [-2, -3]
"""


@pytest.mark.parametrize("x3", ["x3**3 + x1", "-x3**3 + x1"])
def test_cubic_zero_dynamics_are_inconclusive_not_bounded(write_model, x3):
    """On y ≡ 0 the zero dynamics are x3' = ±x3³, linearised x3' = 0 (eigenvalue 0) either way;
    yet x3' = x3³ escapes in finite time (x3(t) = x0/sqrt(1 − 2 x0² t)) and x3' = −x3³ is
    globally asymptotically stable (V = x3², V' = −2 x3⁴): the linearisation decides nothing,
    and neither "bounded" nor "not asymptotically stable" may be claimed."""
    path = write_model(HIDDEN.replace("{x3}", x3))
    d = dobc_sym.derive(dobc_sym.load_model(path))
    zd = d.zero_dynamics
    d.save(path.with_suffix(".design"))             # a saved design keeps the verdict
    assert dobc_sym.load_design(path, path.with_suffix(".design")).zero_dynamics == zd
    assert zd["computed"] and zd["eigenvalues"] == [[0.0, 0.0]]
    assert zd["stable"] is False and zd["stability"] == "inconclusive"
    assert zd["reason"].startswith("inconclusive: the linearisation at x = [0.0, 0.0, 0.0] has "
                                   "eigenvalues on the imaginary axis (0: the roots of s)")
    assert "nonlinear terms decide" in zd["reason"] and "bounded" not in zd["reason"]
    warning, = [w for w in d.warnings if "zero dynamics" in w]
    assert "inconclusive" in warning and "marginally" not in warning
    assert "not asymptotically stable" not in warning and "bounded" not in warning
    text = dobc_sym.report(d, "md", simulation=False)
    assert "zero dynamics (linearised)" in text and "inconclusive: the linearisation" in text
    assert "not asymptotically stable" not in text and "marginally stable" not in text


def test_a_repeated_axis_zero_of_nonlinear_zero_dynamics_is_inconclusive(write_model):
    # x3' = x4 + x1, x4' = -x3³: on y ≡ 0, x3'' = -x3³, linearised a double zero at 0 with a
    # Jordan block (x3'' = 0 grows like t), yet the energy x4²/2 + x3⁴/4 is conserved, so every
    # solution is bounded: the Jordan block of the linearisation proves no instability here
    text = HIDDEN.replace('"x1", "x2", "x3"', '"x1", "x2", "x3", "x4"').replace(
        '"{x3}"', '"x4 + x1", "-x3**3"').replace('"0", "1", "0"', '"0", "1", "0", "0"')
    zd = dobc_sym.derive(dobc_sym.load_model(write_model(text))).zero_dynamics
    assert zd["stable"] is False and zd["stability"] == "inconclusive"
    assert "a repeated eigenvalue on the imaginary axis (0: the roots of s) with a Jordan " \
           "block" in zd["reason"]


def _four_states(x3, x4, x2="-x1 - x2"):
    return HIDDEN.replace('"x1", "x2", "x3"', '"x1", "x2", "x3", "x4"').replace(
        '"-x1 - x2", "{x3}"', f'"{x2}", "{x3}", "{x4}"').replace('"0", "1", "0"',
                                                                  '"0", "1", "0", "0"')


def test_linear_zero_dynamics_with_a_simple_pair_are_marginal(write_model):
    # x3' = x4 + x1, x4' = -9 x3: on y ≡ 0 an undamped oscillator x3'' = -9 x3, eigenvalues ±3j,
    # semisimple: bounded, not asymptotically stable — exactly linear, so the linearisation
    # decides.  Nonlinear terms off the zero manifold (x2' = sin(x1) - x2, x4' with x1²) do not
    # change that: on x1 = x2 = 0 they vanish.
    for text in (_four_states("x4 + x1", "-9*x3"),
                 _four_states("x4 + x1**2", "-9*x3 + x1*x3", x2="sin(x1) - x2")):
        zd = dobc_sym.derive(dobc_sym.load_model(write_model(text))).zero_dynamics
        assert zd["stable"] is False and zd["stability"] == "marginal"
        assert zd["eigenvalues"] == [[0.0, pytest.approx(-3.0)], [0.0, pytest.approx(3.0)]]
        assert "±3j" in zd["reason"] and "bounded" in zd["reason"]


def test_linear_zero_dynamics_with_a_jordan_block_are_unbounded(write_model):
    # x3' = x4 + x1, x4' = x1: on y ≡ 0, x3' = x4, x4' = 0, so x3 = x3(0) + t x4(0) grows: a
    # double zero at 0 with a Jordan block, exactly linear: unstable (no "stability" key)
    d = dobc_sym.derive(dobc_sym.load_model(write_model(_four_states("x4 + x1", "x1"))))
    zd = d.zero_dynamics
    assert zd["stable"] is False and "stability" not in zd
    assert zd["eigenvalues"] == [[0.0, 0.0], [0.0, 0.0]]
    assert any("not asymptotically stable" in w for w in d.warnings)
