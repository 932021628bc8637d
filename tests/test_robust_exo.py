"""The robust analysis of exosystem observers and of models that compare laws (#31 audit items 1
and 2): the local certificate at the operating point z* = −p(x*) whatever the observer's
dimension, the operating points it tried named apart, and the sampled analysis of a model whose
[simulation] compares a PID and an ADRC."""
from __future__ import annotations

import json

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.robustness.local import certify
from support.uncertain import uncertain_model

# x1' = x2, x2' = -x1 - x2 + u/m + w/m, y = x1, w a polynomial of order 3 (the audit's m41).
POLY = """name = "m10"
states = ["x1", "x2"]
[parameters]
m = {{ value = 2.0, range = [{lo}, {hi}] }}
[dynamics]
f = ["x2", "-x1 - x2"]
g1 = ["0", "1/m"]
g2 = ["0", "1/m"]
h = "x1"
[observer]
bandwidth = 3.0
[disturbance_model]
kind = "polynomial"
order = 3
[domain]
x1 = [-2.0, 2.0]
x2 = [-2.0, 2.0]
[controller]
kind = "feedback_linearization"
poles = [-2, -3]
references = ["yd"]
[simulation]
t_final = 10.0
dt = 0.01
x0 = [0.0, 0.0]
references = {{ yd = "0" }}
[simulation.disturbance]
expression = "0.05*t**2"
"""


def _poly(tmp_path, lo, hi):
    path = tmp_path / "poly.toml"
    path.write_text(POLY.format(lo=lo, hi=hi))
    return dobc_sym.derive(dobc_sym.load_model(path))


def _poly_by_hand(m: float) -> np.ndarray:
    """The linearised closed loop of POLY at the origin by hand, states (x1, x2, ξ̂1..ξ̂3).
    The nominal m0 = 2: φ = x2, D̄ = 1/m0, K D̄ = k = (9, 27, 27) puts A − k C at (s + 3)^3;
    the law u = m0(−5 x1 − 4 x2) − ŵ (poles −2, −3 of s² + 5 s + 6 with x2' = −x1 − x2 + u/m0)
    and ŵ = ξ̂1.  On the true plant the observer sees w_eq = (2/m − 1) u (what x2' holds beyond
    the nominal model), so ξ̂' = A ξ̂ + k (w_eq − ξ̂1)."""
    u = np.array([-10.0, -8.0, -1.0, 0.0, 0.0])
    A = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0]], float)
    k = np.array([9.0, 27.0, 27.0])
    J = np.zeros((5, 5))
    J[0, 1] = 1.0
    J[1] = np.array([-1.0, -1.0, 0, 0, 0]) + u / m
    J[2:, 2:] = A - np.outer(k, [1.0, 0, 0])
    J[2:] += np.outer(k, (2 / m - 1) * u)
    return J


def _parsed(coefficients, name):
    s = sp.Symbol(name, real=True)
    return [sp.sympify(c, locals={name: s}) for c in coefficients], s


def test_a_polynomial_observer_is_certified_with_the_hand_polynomial(tmp_path):
    cert = certify(_poly(tmp_path, 1.5, 2.5))
    assert cert.status == "certified", cert.reason
    assert cert.operating_point == {"x1": 0.0, "x2": 0.0}
    # det(sI − J) of _poly_by_hand, expanded by hand: at m = 2 it is (s + 2)(s + 3)^4
    got, m = _parsed(cert.coefficients, "m")
    want = [1 + 26 / m, 1 + 154 / m, 432 / m, 594 / m, 324 / m]
    assert [sp.simplify(g - w) for g, w in zip(got, want)] == [0] * 5
    assert np.allclose(np.poly(_poly_by_hand(2.0)), np.poly([-2, -3, -3, -3, -3]))
    # an independent check of the verdict: the hand matrix's eigenvalues over the box
    worst = max(np.linalg.eigvals(_poly_by_hand(v)).real.max() for v in np.linspace(1.5, 2.5, 41))
    assert worst < -1.5


def test_a_polynomial_observer_is_refuted_where_a_hurwitz_determinant_is_negative(tmp_path):
    # Δ2 = a1 a2 − a3 = 1 − 252/m + 4004/m² < 0 for 126 − √11872 < m < 126 + √11872,
    # i.e. 17.04 < m < 234.96: inside [1.5, 30]
    cert = certify(_poly(tmp_path, 1.5, 30.0))
    assert cert.status == "refuted", cert.reason
    m = cert.witness["m"]
    assert 1.5 <= m <= 30.0
    hand = np.linalg.eigvals(_poly_by_hand(m))
    assert hand.real.max() >= -1e-9 and cert.eigenvalue.real >= -1e-9
    assert np.min(np.abs(hand - cert.eigenvalue)) < 1e-6
    assert np.linalg.eigvals(_poly_by_hand(25.0)).real.max() > 0     # Δ2(25) = −0.67 < 0


def test_a_harmonic_observer_with_a_constant_mode_is_certified(tmp_path):
    # the audit's m40: x1' = −x1 + u + (1 + b tanh x1) w, w = constant + harmonic at 3 rad/s;
    # z has three states, ŵ one.  At x1 = 0, z = −p(0) = 0 the loop rests for every b, and
    # tanh(0) = 0 hides b from the linearisation: u = −x1 − ŵ, x1' = −2 x1 − C ξ̂ and, with
    # w = 0, ξ̂' = (A − K·n(0)·C) ξ̂, n(0) = 1.  The roots are −2 and those of A − K C.
    text = """name = "m09"
states = ["x1"]
[parameters]
b = { value = 0.5, range = [0.2, 0.8] }
[dynamics]
f = ["-x1"]
g1 = ["1"]
g2 = ["1 + b*tanh(x1)"]
h = "x1"
[observer]
bandwidth = 4.0
[disturbance_model]
kind = "harmonic"
frequencies = [3.0]
constant = true
[domain]
x1 = [-2.0, 2.0]
[controller]
references = ["r"]
alpha = "-2*(x1 - r) + x1"
"""
    path = tmp_path / "harmonic.toml"
    path.write_text(text)
    design = dobc_sym.derive(dobc_sym.load_model(path))
    cert = certify(design)
    assert cert.status == "certified", cert.reason
    assert cert.operating_point == {"x1": 0.0}
    got, _ = _parsed(cert.coefficients, "b")
    assert all(not g.free_symbols for g in got)
    A = np.array([[0, 0, 0], [0, 0, 3], [0, -3, 0]], float)
    C = np.array([[1.0, 1.0, 0.0]])
    K = np.array(design.gain.K, dtype=float).reshape(3, 1)
    J = np.block([[np.array([[-2.0]]), -C], [np.zeros((3, 1)), A - K @ C]])
    assert np.allclose([1.0, *map(float, got)], np.poly(J), rtol=1e-9)


# x1' = b u1 + d1, x2' = u2 + d2, y = (x1, x2); d1 a polynomial of order 2 (ramp), d2 of order 1:
# three observer states, two disturbances.  φ = h, D = g2 = I; bandwidth 2 places the ramp
# block's k = (4, 4) ((s + 2)²) and the constant's k = 2; β = −g1⁻¹g2 at b = 1 is −I.
VECTOR = """name = "vexo"
states = ["x1", "x2"]
inputs = ["u1", "u2"]
disturbances = ["d1", "d2"]
[parameters]
b = {{ value = 1.0, range = [{lo}, {hi}] }}
[dynamics]
f = ["0", "0"]
g1 = [["b", "0"], ["0", "1"]]
g2 = [["1", "0"], ["0", "1"]]
h = ["x1", "x2"]
[observer]
bandwidth = 2.0
[disturbance_model.d1]
kind = "polynomial"
order = 2
[disturbance_model.d2]
kind = "polynomial"
order = 1
[controller]
alpha = ["-x1", "-2*x2"]
"""


def _vector(tmp_path, lo, hi):
    path = tmp_path / "vexo.toml"
    path.write_text(VECTOR.format(lo=lo, hi=hi))
    return dobc_sym.derive(dobc_sym.load_model(path))


def _cubic(b: float) -> np.ndarray:
    """Channel 1 by hand, states (x1, ξ̂11, ξ̂12): u1 = −x1 − ξ̂11, w_eq1 = (b − 1) u1,
    ξ̂11' = ξ̂12 + 4 (w_eq1 − ξ̂11), ξ̂12' = 4 (w_eq1 − ξ̂11): det(sI − J) = s³ + 5b s² + 8b s + 4b
    (expanded along the first row), Hurwitz iff b > 1/10.  Channel 2 gives (s + 2)²."""
    return np.roots([1.0, 5 * b, 8 * b, 4 * b])


def test_a_vector_exosystem_observer_is_certified_with_the_hand_polynomial(tmp_path):
    cert = certify(_vector(tmp_path, 0.5, 2.0))
    assert cert.status == "certified", cert.reason
    assert cert.operating_point == {"x1": 0.0, "x2": 0.0}
    got, b = _parsed(cert.coefficients, "b")
    s = sp.Symbol("s")
    want = sp.Poly((s + 2) ** 2 * (s ** 3 + 5 * b * s ** 2 + 8 * b * s + 4 * b), s).all_coeffs()
    assert [sp.expand(g - w) for g, w in zip(got, want[1:])] == [0] * 5


def test_a_vector_exosystem_observer_is_refuted_below_a_tenth(tmp_path):
    cert = certify(_vector(tmp_path, 0.05, 2.0))
    assert cert.status == "refuted", cert.reason
    b = cert.witness["b"]
    assert 0.05 <= b <= 0.1 + 1e-9                   # 40 b² > 4 b fails only for b ≤ 1/10
    assert _cubic(b).real.max() >= -1e-9
    assert np.min(np.abs(_cubic(b) - cert.eigenvalue)) < 1e-6


def test_the_operating_points_tried_are_named_apart(tmp_path):
    # x2' = a + u + w with a in [0.5, 1.5]: neither the origin with r = 0 (x2' = a) nor the
    # scenario's start, x = 0 with r = 0.5 (u = 0.5, x2' = a + 0.5 b), rests for every a; the
    # observer (nominal a = 1, b = 1) sees w_eq = a − 1 + (b − 1) u there, not 0 either
    text = """name = "drift"
states = ["x1", "x2"]
[parameters]
a = { value = 1.0, range = [0.5, 1.5] }
b = { value = 1.0, range = [0.5, 2.0] }
[dynamics]
f  = ["x2", "a"]
g1 = ["0", "b"]
g2 = ["0", "1"]
h  = "x1"
[observer]
p0 = 1.0
[controller]
references = ["r"]
alpha = "-(x1 - r) - 2*x2"
[simulation]
t_final = 1.0
x0 = [0.0, 0.0]
references = { r = "0.5" }
"""
    path = tmp_path / "drift.toml"
    path.write_text(text)
    cert = certify(dobc_sym.derive(dobc_sym.load_model(path)))
    assert cert.status == "skipped"
    assert cert.reason.endswith("(at x1 = 0, x2 = 0: x2, z move; "
                                "at x1 = 0, x2 = 0, r = 0.5: x2, z move)")


# the audit's m12: two uncertain parameters, measurement noise, a true plant, and compare
COMPARED = uncertain_model("m12", 8.0, domain=True, more=(
    'compare = ["baseline", "pid", "ladrc"]\n'
    'noise = { x1 = 0.001, x2 = 0.01 }\n'
    'seed = 7\n'))


@pytest.fixture
def compared(tmp_path):
    path = tmp_path / "m12.toml"
    path.write_text(COMPARED)
    alone = tmp_path / "m12_alone.toml"
    alone.write_text(COMPARED.replace('compare = ["baseline", "pid", "ladrc"]\n', ""))
    return path, alone


def test_robust_runs_the_dobc_of_a_model_that_compares_laws(compared, capsys):
    path, alone = compared
    assert main(["robust", str(path), "--samples", "0", "--no-local", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["sampled"]
    assert doc["runs"] == 4 and doc["corners"] == 4 and doc["diverged"] == 0
    assert doc["compare_not_sampled"] == ["pid", "ladrc"]
    # the step to yd = 0.3 from x1 = 0: the peak error is the reference itself
    assert doc["worst_peak_error"] == pytest.approx(0.3)
    # the DOBC's runs are those of the same model without compare
    assert main(["robust", str(alone), "--samples", "0", "--no-local", "--json"]) == 0
    other = json.loads(capsys.readouterr().out)["sampled"]
    assert other["compare_not_sampled"] == []
    assert {k: v for k, v in doc.items() if k != "compare_not_sampled"} == \
        {k: v for k, v in other.items() if k != "compare_not_sampled"}
    assert main(["robust", str(path), "--samples", "0", "--no-local"]) == 0
    out = capsys.readouterr().out
    assert ("the compared laws (pid, ladrc) are not part of the sampled analysis, which runs "
            "the DOBC and α alone") in out


def test_the_report_of_a_model_with_ranges_and_compare(compared, tmp_path, capsys):
    path, _ = compared
    out = tmp_path / "rep.md"
    assert main(["report", str(path), "-o", str(out)]) == 0, capsys.readouterr().err
    text = out.read_text()
    assert "Robustness over the parameter box" in text and "**compared: PID**" in text
    assert "the compared laws (pid, ladrc) are not part of the sampled analysis" in text


def test_the_report_of_a_scenario_shorter_than_the_settle_time(tmp_path, capsys):
    """The naming helper's find: a range, a harmonic disturbance model and a 2 s scenario
    whose runs end before the settle time had no steady error, and the report's sentence
    formatted None (exit 1).  Now it says there is none, and why."""
    path = tmp_path / "brief.toml"
    path.write_text("""name = "brief"
states = ["x1", "x2"]
[parameters]
a = { value = 2.0, range = [1.5, 2.5] }
[dynamics]
f = ["x2", "-a*x1 - 3*x2"]
g1 = ["0", "1"]
g2 = ["0", "1 + x1**2/2"]
h = "x1"
[observer]
bandwidth = 4.0
[domain]
x1 = [-1.0, 1.0]
x2 = [-2.0, 2.0]
[controller]
references = ["r"]
alpha = "a*x1 + 3*x2 - 4*(x1 - r) - 4*x2"
[simulation]
t_final = 2.0
dt = 0.01
x0 = [0.1, 0.0]
references = { r = "0.5" }
[disturbance_model]
kind = "harmonic"
frequencies = [2.0]
""")
    assert main(["robust", str(path), "--samples", "0", "--no-local", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["sampled"]
    assert doc["settle_time"] > 2.0 and doc["worst_steady_error"] is None
    out = tmp_path / "short.md"
    assert main(["report", str(path), "-o", str(out)]) == 0, capsys.readouterr().err
    assert ("(no steady error: no run lasts past the settle time t = "
            f"{doc['settle_time']:.4g})") in out.read_text()
