"""The simulation, the controller Functions and the python-control blocks of vector models (#14).

The arm of examples/arm2_computed_torque.toml: computed torque (poles -8, -8 per joint),
beta = -I, P0 = 20 I, lambda0 = 20/max lambda_max(M) = 6.78 (tests/test_vector.py works it out).
With w constant the observer error obeys e' = -P0 D(x) e, so |e(t)| <= |e(0)| exp(-lambda0 t);
with |w'| <= wd it stays below wd/lambda0 once the start has decayed.
"""
import json
import math

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.cli import main
from dobc_sym.casadi_design import to_casadi
from dobc_sym.errors import ModelError
from dobc_sym.sim.continuous import simulate
from dobc_sym.sim.sampled import simulate_sampled
from dobc_sym.sim.scenario import Disturbance, scenario_for

CT = EXAMPLES / "arm2_computed_torque.toml"
S = lambda name: sp.Symbol(name, real=True)          # noqa: E731


@pytest.fixture(scope="module")
def arm():
    return dobc_sym.derive(dobc_sym.load_model(CT))


def _norm(run):
    return np.linalg.norm(run.w - run.w_hat, axis=1)


def test_a_constant_disturbance_is_estimated_at_the_certified_rate(arm):
    # w = (2, -1) from t = 0 and w_hat(0) = 0: |e(0)| = sqrt(5)
    r = simulate(arm, t_final=2.0, dt=0.005, rtol=1e-10, atol=1e-12,
                 disturbance={"d1": 2.0, "d2": -1.0})
    e, t, lam0 = _norm(r.with_observer), r.with_observer.t, float(arm.lambda0)
    assert e[0] == pytest.approx(math.sqrt(5))
    assert np.all(e <= math.sqrt(5) * np.exp(-lam0 * t) + 1e-6)
    assert e[-1] < 1e-4
    # computed torque + beta = -I removes the constant disturbance from the tracking error;
    # computed torque alone leaves an offset (M^-1 w through s^2 + 16 s + 64)
    s = r.summary()
    assert max(s["final_error_with_observer"]) < 1e-6
    assert max(s["final_error_without_observer"]) > 1e-2


def test_ramps_stay_within_wd_over_lambda0(arm):
    # d1 = 1.2 t, d2 = -1.6 t: |w'| = 2 = wd, so after 5/lambda0 the error is below 2/lambda0
    r = simulate(arm, t_final=4.0, dt=0.01, disturbance={"t": [0.0, 4.0], "d1": [0.0, 4.8],
                                                         "d2": [0.0, -6.4]})
    s = r.summary()
    assert s["scenario_max_disturbance_rate"] == pytest.approx(2.0)
    assert s["estimation_settle_time"] == pytest.approx(5 / float(arm.lambda0))
    settled = r.with_observer.t >= 5 / float(arm.lambda0)
    bound = 2.0 / float(arm.lambda0)
    assert np.all(_norm(r.with_observer)[settled] <= bound * (1 + 1e-6))
    assert s["within_estimation_error_bound"] is True
    assert s["peak_estimation_error"] <= s["estimation_error_bound"] == pytest.approx(bound)
    per = s["peak_estimation_error_per_disturbance"]
    assert len(per) == 2 and math.hypot(*per) >= s["peak_estimation_error"] * (1 - 1e-9)


def test_the_vector_summary_and_csv(arm):
    r = simulate(arm, t_final=1.0)
    s = r.summary()
    assert s["outputs"] == ["q1", "q2"] and s["disturbances"] == ["d1", "d2"]
    assert s["inputs"] == ["tau1", "tau2"] and s["p0"] == [[20.0, 0.0], [0.0, 20.0]]
    assert s["lambda0"] == pytest.approx(float(arm.lambda0)) and "n0" not in s
    assert len(s["peak_error_with_observer"]) == 2 and s["samples"] == 101
    header = r.to_csv().decode().splitlines()[0].split(",")
    assert header[:3] == ["t", "d1", "d2"]
    assert {"z_1_dobc", "d2_hat_dobc", "tau1_dobc", "error_2_baseline"} <= set(header)
    assert len(header) == 3 + 2 * (4 + 2 + 2 + 2 + 2)


def test_the_control_and_closed_loop_functions_equal_the_sympy_design(arm):
    fns = to_casadi(arm)
    ctl, loop = fns["control"], fns["closed_loop"]
    assert [ctl.size1_in(i) for i in range(4)] == [4, 2, 2, 9] and ctl.size1_out(0) == 2
    assert [loop.name_in(i) for i in range(5)] == ["x", "z", "r", "w", "params"]
    x, wh, ref, p = [0.3, 0.7, -0.4, 1.1], [0.2, -0.5], [0.5, -0.3], arm.default_params()
    sub = dict(arm.system.parameter_values)
    sub.update(zip(arm.p0_symbol, arm.p0))
    sub.update({S(k): v for k, v in zip(("q1", "q2", "q1d", "q2d"), x)})
    sub.update({arm.symbols["w_hat_1"]: 0.2, arm.symbols["w_hat_2"]: -0.5,   # the design's
                S("yd_1"): 0.5, S("yd_2"): -0.3})
    want = [float(e.xreplace(sub)) for e in arm.control]
    assert np.allclose(np.array(ctl(x, wh, ref, p)).ravel(), want, rtol=1e-12, atol=1e-10)
    # closed_loop at z with z + p(x) = w_hat: x' = f + g1 u + g2 w, and q1' = q1d, q2' = q2d
    z = np.array(wh) - 20 * np.array(x[2:])
    xdot, _ = loop(x, z, ref, [1.0, 2.0], p)
    xdot = np.array(xdot).ravel()
    sys_ = arm.system
    u = sp.Matrix(want)
    full = (sp.Matrix(sys_.f) + sys_.g1 * u + sys_.g2 * sp.Matrix([1.0, 2.0])).xreplace(sub)
    assert np.allclose(xdot, [float(v) for v in full], rtol=1e-10, atol=1e-10)
    assert xdot[:2] == pytest.approx([-0.4, 1.1])


def test_vector_disturbance_tables_through_the_api(arm):
    sc = scenario_for(arm, None, {"disturbance": {"t": [0, 1, 3], "d1": [0, 1, 1],
                                                  "d2": "0.5*sin(t)", "noise_std": 0.0}})
    d1, d2 = sc.disturbance
    assert d1.table_w == (0.0, 1.0, 1.0) and d2.expression == sp.sin(S("t")) / 2
    # a disturbance not named is 0; a tuple of Disturbance is taken as it is
    sc = scenario_for(arm, None, {"disturbance": {"d2": 1.5}})
    assert sc.disturbance[0] == Disturbance(stream=0)
    same = scenario_for(arm, None, {"disturbance": sc.disturbance})
    assert same.disturbance == sc.disturbance


@pytest.mark.parametrize("table, words", [
    ("t = [0.0, 1.0]\nd1 = [0.0]\n", "simulation.disturbance: t has 2 entries and d1 1"),
    ("d1 = [0.0, 1.0]\n", "simulation.disturbance: d1 is a list: give t = [...] too"),
    ("t = [0.0, 1.0]\nw = [0.0, 1.0]\n", "unknown key 'w' (known: t, d1, d2, noise_std"),
    ("t = [0.0, 1.0]\n", "t is given but no disturbance has a list"),
    ("t = [1.0, 0.0]\nd2 = [0.0, 1.0]\n", "simulation.disturbance.t: t is not increasing"),
    ('d1 = "gamma(t)"\n', "simulation.disturbance.d1"),   # not in the table
    ("d1 = true\n", "simulation.disturbance.d1: must be a list of numbers"),
])
def test_bad_vector_tables_are_one_line_errors(tmp_path, capsys, table, words):
    text = CT.read_text().split("[simulation.disturbance]")[0]
    model = tmp_path / "bad.toml"
    model.write_text(text + "[simulation.disturbance]\n" + table)
    assert main(["simulate", str(model)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "internal error" not in err


def test_simulate_writes_csv_figure_and_summary(tmp_path, capsys):
    out = {k: tmp_path / f"run.{k}" for k in ("csv", "json", "png")}
    assert main(["simulate", str(CT), "--t-final", "2", "--csv", str(out["csv"]),
                 "--json", str(out["json"]), "--plot", str(out["png"])]) == 0
    summary = json.loads(out["json"].read_text())
    assert summary["model"] == "arm2_computed_torque" and summary["t_final"] == 2.0
    assert len(summary["peak_error_with_observer"]) == 2
    # the step on joint 1 at t = 1 s: the observer's loop is far closer than computed torque
    assert max(summary["peak_error_with_observer"]) < 0.1 * max(
        summary["peak_error_without_observer"])
    assert out["csv"].read_text().count("\n") == 1 + 201           # the header, 201 samples
    assert out["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_vector_model_without_controller_and_the_sampled_simulation(arm, tmp_path, capsys):
    assert main(["simulate", str(EXAMPLES / "arm2_torques.toml")]) == 2
    assert "simulation needs a [controller]" in capsys.readouterr().err
    observer_only = dobc_sym.derive(dobc_sym.load_model(EXAMPLES /
                                                        "arm2_torques.toml"))
    with pytest.raises(ModelError, match=r"simulation needs a \[controller\]"):
        simulate_sampled(observer_only, 0.01)


def test_the_sampled_vector_loop_with_the_low_pass_at_a_long_period():
    # computed torque on the arm, the default backward-Euler low-pass at dt = 0.05 s: dt times
    # the fastest rate (nu ~ 302 1/s) is ~15, seventy times forward Euler's limit 2 lambda0/nu^2
    # = 1.5e-4 s, yet the low-pass contracts (by 1/(1 + dt lambda0) at least) and the estimate
    # settles on the 2 N m step of d1 (d2 is 0 up to t = 3 s); the joints stay on their set
    # points within the transient of the step
    from dobc_sym.sim.sampled import EulerStepWarning
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_computed_torque.toml"))
    run = simulate_sampled(d, 0.05, t_final=3.0)
    assert run.w_hat.shape == (61, 2) and run.u.shape == (61, 2)
    assert abs(run.w_hat[-1, 0] - 2.0) < 1e-3 and abs(run.w_hat[-1, 1]) < 1e-3
    assert np.abs(run.error[-1]).max() < 1e-3 and np.abs(run.error).max() < 0.05
    limit = 2 * float(d.lambda0) / float(d.rate_max) ** 2
    with pytest.warns(EulerStepWarning, match=r"forward Euler on the vector observer is "
                                              r"certified to contract only for dt < 1·2"):
        simulate_sampled(d, 1.5 * limit, "euler", t_final=20 * limit)


def test_monte_carlo_of_a_vector_model(arm):
    from dobc_sym.sim.batch import parameter_samples, simulate_batch
    samples = parameter_samples(arm, 3, {"a": 0.1}, seed=1)
    assert samples.shape == (3, 5)
    batch = simulate_batch(arm, samples, scenario_for(arm, None, {"t_final": 2.0}))
    single = simulate(arm, t_final=2.0)
    # a sample at the nominal values would be the single run; the spread is around it
    assert batch.peak_error_with_observer.shape == (3,)
    nominal = max(single.summary()["peak_error_with_observer"])
    assert np.all(batch.peak_error_with_observer < 10 * nominal)
    with pytest.raises(ModelError, match="each sample needs 5 plant parameters"):
        simulate_batch(arm, np.ones((2, 4)))


def test_python_control_blocks_of_the_arm(arm):
    ct = pytest.importorskip("control")
    b = dobc_sym.to_control(arm)
    assert b.plant.input_labels == ["tau1", "tau2", "d1", "d2"]
    assert b.plant.output_labels[:2] == ["y[0]", "y[1]"]
    assert b.observer.output_labels == ["w_hat[0]", "w_hat[1]"]
    assert b.observer.state_labels == ["zeta[0]", "zeta[1]"]
    assert b.controller.input_labels[4:] == ["w_hat[0]", "w_hat[1]", "yd_1", "yd_2"]
    assert b.closed_loop.input_labels == ["d1", "d2", "yd_1", "yd_2"]
    # the observer state with w_hat(0) = 0 at another start: -P0 (q1d, q2d) = -(4, 6)
    assert b.initial_state([0.1, 0.0, 0.2, 0.3])[4:] == pytest.approx([-4.0, -6.0])
    assert dobc_sym.interop.initial_observer_state(arm, [0, 0, 0.2, 0.3]) == \
        pytest.approx([-4.0, -6.0])
    # a constant w = (2, -1): python-control's run and simulate() agree on w_hat
    T = np.linspace(0.0, 1.5, 151)
    U = np.vstack([np.full(T.size, 2.0), np.full(T.size, -1.0), np.full(T.size, 0.5),
                   np.full(T.size, -0.3)])
    resp = ct.input_output_response(b.closed_loop, T, U, X0=b.initial_state(),
                                    solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-11})
    w_hat = resp.outputs[6:8, -1]
    ours = simulate(arm, t_final=1.5, dt=0.01, disturbance={"d1": 2.0, "d2": -1.0})
    assert w_hat == pytest.approx(ours.with_observer.w_hat[-1], abs=1e-5)
    assert w_hat == pytest.approx([2.0, -1.0], abs=1e-3)
