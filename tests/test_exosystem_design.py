"""The exosystem observer through every stage (#22): derive, its JSON and text, CasADi, the
continuous simulation, python-control, the report; the stages that build only today's observer
refuse it in one line.  Values are computed by hand in the comments.

The error of the exosystem observer obeys ė = (A − K n C) e exactly when w is in the model
class (n = 1/m = 1 for the paper's Duffing), so w − ŵ = C e^{Mt} e(0) with e(0) = ξ(0) (the
observer starts at ξ̂ = 0):

* harmonic, ω = 2, poles (s + 5)²: K = [10, 21/2], M = [[−10, 2], [−25/2, 0]] = −5I + N with
  N = [[−5, 2], [−25/2, 5]], N² = 0, so e^{Mt} = e^{−5t}(I + N t); w = 10 sin 2t has
  ξ(0) = (0, 10) (ξ2 = ξ̇1/2 = 10 cos 2t), N ξ(0) = (20, 50): w − ŵ = 20 t e^{−5t};
* ramp, order 2, poles (s + 5)²: K = [10, 25], M = [[−10, 1], [−25, 0]], N = [[−5, 1], [−25, 5]],
  N² = 0; w = 4t has ξ(0) = (0, 4), N ξ(0) = (4, 20): w − ŵ = 4 t e^{−5t} (today's observer:
  ė = ẇ − 5e, e = 0.8 (1 − e^{−5t}), a steady lag of 4/5 = 0.8);
* today's observer on w = 10 sin 2t: S(s) = s/(s + 5), steady residual amplitude 10·2/√29.
"""
import json
import math
import re
import tomllib

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.errors import DerivationError
from dobc_sym.model.toml import model_from_dict

MODELS = EXAMPLES


def load(name: str, **replace):
    text = (MODELS / f"{name}.toml").read_text()
    for old, new in replace.items():
        text = text.replace(old, new)
    return model_from_dict(tomllib.loads(text), source=f"{name}.toml", default_name=name)


@pytest.fixture(scope="module")
def harmonic():
    return dobc_sym.derive(dobc_sym.load_model(MODELS / "duffing_harmonic.toml"))


@pytest.fixture(scope="module")
def ramp():
    return dobc_sym.derive(dobc_sym.load_model(MODELS / "duffing_ramp.toml"))


def test_the_harmonic_observer_by_hand(harmonic):
    d = harmonic
    assert d.exosystem.K == sp.Matrix([10, sp.Rational(21, 2)])
    assert list(d.exosystem.poles) == [-5, -5]
    # z_dot = A xi_hat - K (n C xi_hat + L_(f+g1 u) phi), phi = x2, n = 1/m, xi_hat = z + K x2
    s = d.system
    sym = {x.name: x for x in (*s.states, *s.parameters, s.input)}
    x1, x2, m, c, f1, f3, kt, u = (sym[k] for k in ("x1", "x2", "m", "c", "f1", "f3", "kt", "u"))
    z1, z2 = d.z_symbol
    xi1, xi2 = z1 + 10 * x2, z2 + sp.Rational(21, 2) * x2
    drift = (-c * x2 - f1 * x1 - f3 * x1 ** 3 + kt * u) / m
    by_hand = (2 * xi2 - 10 * (xi1 / m + drift), -2 * xi1 - sp.Rational(21, 2) * (xi1 / m + drift))
    assert all(sp.simplify(a - b) == 0 for a, b in zip(d.z_dot, by_hand))
    assert sp.simplify(d.w_hat - xi1) == 0


def test_the_json_and_text(harmonic):
    data = json.loads(harmonic.to_json())
    assert data["K"] == [[10], [10.5]] and data["p0"] is None
    assert data["observer_poles"] == [[-5.0, 0.0], [-5.0, 0.0]]
    (row,) = data["frequency_response"]
    # S(s) = (s^2 + 4)/(s + 5)^2: 0 at 2 rad/s; at 2.2 rad/s |4 - 4.84|/(25 + 4.84)
    assert row["residual"] == 0 and row["residual_high"] == pytest.approx(0.84 / 29.84)
    assert 0 < data["lambda0"] < 5 and data["exosystem"]["A"] == [[0, 2], [-2, 0]]
    # the forward-Euler limit of the double pole -5: |1 - 5 dt| < 1, dt < 2*5/25
    assert data["max_euler_step"] == pytest.approx(0.4)
    text = harmonic.to_text()
    assert re.search(r"K row 2 +: 10.5\n", text) and "poles of A - K D C" in text
    assert "|S(j2)| (w: residual fraction)" in text


def test_order_one_is_todays_observer_byte_for_byte():
    plain = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    text = ((EXAMPLES / "duffing.toml").read_text()
            + '\n[disturbance_model]\nkind = "polynomial"\norder = 1\n')
    same = dobc_sym.derive(model_from_dict(tomllib.loads(text), source="d", default_name="duffing"))
    assert same.to_text() == plain.to_text() and same.to_json() == plain.to_json()


def test_harmonic_estimate_converges_exponentially(harmonic):
    # w - w_hat = 20 t e^{-5t} (module docstring); the tracking error goes to zero
    run = dobc_sym.simulate(harmonic).with_observer
    err = run.w - run.w_hat
    for t in (0.5, 1.0, 2.0):
        i = int(np.argmin(abs(run.t - t)))
        assert err[i] == pytest.approx(20 * t * math.exp(-5 * t), rel=2e-3)
    assert abs(run.error[-1]) < 1e-6


def test_todays_observer_leaves_the_residual_of_s_over_s_plus_5():
    # p0 = 5, n = 1: |S(j2)| = 2/sqrt(29): after the transient e^{-5t} the residual's
    # amplitude is 10*2/sqrt(29) = 3.714 N (37 % of the load)
    today = dobc_sym.derive(load("duffing_harmonic", **{
        "bandwidth = 5.0": "p0 = 5.0", 'kind = "harmonic"': 'kind = "bounded_rate"',
        "frequencies = [2.0]": "", "constant = false": ""}))
    assert today.exosystem is None
    run = dobc_sym.simulate(today).with_observer
    late = run.t >= 5
    assert np.max(np.abs(run.w - run.w_hat)[late]) == pytest.approx(20 / math.sqrt(29), rel=2e-3)


def test_ramp_tracked_with_zero_steady_error(ramp):
    # w = 4t: the order-2 observer's w - w_hat = 4 t e^{-5t}; today's lags by 4/5
    run = dobc_sym.simulate(ramp, t_final=4.0, disturbance="4*t").with_observer
    err = run.w - run.w_hat
    for t in (0.5, 1.0, 2.0):
        i = int(np.argmin(abs(run.t - t)))
        assert err[i] == pytest.approx(4 * t * math.exp(-5 * t), rel=2e-3)
    assert abs(err[-1]) < 1e-6
    today = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    lag = dobc_sym.simulate(today, t_final=4.0, disturbance="4*t").with_observer
    assert (lag.w - lag.w_hat)[-1] == pytest.approx(0.8 * (1 - math.exp(-20)), rel=2e-3)


def test_constant_load_and_the_constant_mode():
    # a constant 10 N: without the constant mode the steady error is S(0) W = (4/25) 10 = 1.6;
    # with it, S(0) = 0
    without = dobc_sym.derive(dobc_sym.load_model(MODELS / "duffing_harmonic.toml"))
    run = dobc_sym.simulate(without, disturbance="10").with_observer
    assert (run.w - run.w_hat)[-1] == pytest.approx(1.6, rel=1e-3)
    with_constant = dobc_sym.derive(load("duffing_harmonic", **{"constant = false": ""}))
    assert with_constant.exosystem.K == sp.Matrix([sp.Rational(125, 4), -sp.Rational(65, 4),
                                                   sp.Rational(71, 2)])
    run = dobc_sym.simulate(with_constant, disturbance="10").with_observer
    assert abs((run.w - run.w_hat)[-1]) < 1e-5


def test_casadi_functions_and_python_control(harmonic):
    fns = dobc_sym.to_casadi(harmonic)
    assert fns["observer_rhs"].size_in("z") == (2, 1)
    # at x = (0, 1), z = (1, 2), u = 0 with the model's parameters (m = kt = 1, c = 5):
    # xi = (11, 12.5), drift = -5, n C xi + drift = 6: z_dot = (2*12.5 - 60, -22 - 63)
    z_dot = fns["observer_rhs"]([0, 1], [1, 2], [0], harmonic.default_params())
    assert np.allclose(np.array(z_dot).ravel(), [-35, -85])
    control = pytest.importorskip("control")
    blocks = dobc_sym.to_control(harmonic)
    assert blocks.observer.nstates == 2
    T = np.linspace(0, 2, 2001)     # python-control interpolates w linearly between samples
    w = 10 * np.sin(2 * T)
    r = control.input_output_response(blocks.closed_loop, T, [w, 0 * T],
                                      X0=blocks.initial_state(),
                                      solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-9})
    estimate = r.outputs[blocks.closed_loop.output_labels.index("w_hat")]
    assert (w - estimate)[1000] == pytest.approx(20 * math.exp(-5), rel=1e-3)     # t = 1


def test_report_has_the_exosystem_section(harmonic, tmp_path):
    out = tmp_path / "r.md"
    dobc_sym.report(harmonic, out, simulation=False)
    text = out.read_text()
    assert "## The exosystem disturbance observer" in text and "√κ(P)" in text


def test_vector_model_with_one_harmonic_disturbance():
    # arm2_torques with d1 harmonic at 2 rad/s, q2 in [-0.5, 0.5]: K placed at D(x̄) puts
    # every pole of A - K D(x̄) C at -5; over the domain the rate is certified by branch and
    # bound, below 5
    text = (EXAMPLES / "arm2_torques.toml").read_text().replace(
        "P0 = [[20.0, 0.0], [0.0, 20.0]]", "bandwidth = 5.0")
    text = re.sub(r"q2 = \[[^\]]*\]", "q2 = [-0.5, 0.5]", text)
    text += '\n[disturbance_model.d1]\nkind = "harmonic"\nfrequencies = [2.0]\nconstant = false\n'
    d = dobc_sym.derive(model_from_dict(tomllib.loads(text), source="v", default_name="v"))
    g = d.exosystem
    from dobc_sym.design import exosystem as ex
    assert ex.exact_poles(ex.error_matrix(g.exo, g.K, g.nominal)) == [-5, -5, -5]
    assert 0 < g.lambda0 < 5 and "branch and bound" in g.lambda0_method
    assert len(d.z_dot) == 3 and len(d.w_hat) == 2


def test_ramp_kinks_by_hand(ramp):
    # at each change of slope by 4 N/s the error restarts as 4 t e^{-5t} (a jump of 4 in the
    # slope state), whose peak is at t = 1/5: 4/(5e) = 0.2943 N; today's design lags by 0.8 N
    summary = dobc_sym.simulate(ramp).summary()
    assert summary["peak_estimation_error"] == pytest.approx(4 / (5 * math.e), rel=1e-3)
    assert summary["final_error_with_observer"] < 1e-9


def test_monte_carlo_runs_the_exosystem_observer(harmonic):
    # two rows at the nominal plant: each run's peak |w - w_hat| is the single run's
    nominal = [float(v) for v in harmonic.system.parameters.values()]
    batch = dobc_sym.simulate_batch(harmonic, [nominal, nominal], t_final=2.0)
    single = dobc_sym.simulate(harmonic, t_final=2.0).summary()
    assert not batch.diverged["dobc"].any()
    assert np.allclose(batch.measures["dobc"]["peak_estimation_error"],
                       single["peak_estimation_error"], rtol=1e-6)


def test_vector_model_needs_the_domain_of_the_states_d_depends_on():
    text = (EXAMPLES / "arm2_torques.toml").read_text().replace(
        "P0 = [[20.0, 0.0], [0.0, 20.0]]", "bandwidth = 5.0")
    text = re.sub(r"q2 = \[[^\]]*\]\n", "", text)
    text += '\n[disturbance_model.d1]\nkind = "polynomial"\norder = 2\n'
    with pytest.raises(DerivationError, match=r"D\(x\) depends on the state \(q2\): the "
                                              r"exosystem observer is certified over a box; "
                                              r"add a \[domain\] table with q2 = \[lower, upper\]"):
        dobc_sym.derive(model_from_dict(tomllib.loads(text), source="v", default_name="v"))
