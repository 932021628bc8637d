"""Closed-loop simulation against the paper's claims (Theorem 3, eq. 7) and by hand, for scalar
and vector models."""
import json
import math
import warnings

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.casadi_design import to_casadi
from dobc_sym.cli import main
from dobc_sym.errors import ModelError
from dobc_sym.sim import Disturbance, Scenario, parameter_samples, simulate, simulate_batch
from dobc_sym.sim.sampled import simulate_sampled
from dobc_sym.sim.scenario import scenario_for

K1, P0 = 99.0, 5.0


@pytest.fixture(scope="module")
def duffing():
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


@pytest.fixture(scope="module")
def fig3(duffing):
    return simulate(duffing)


def ramp(rate, top, t_final=30.0):
    return Disturbance(table_t=(0.0, top / rate, t_final), table_w=(0.0, top, top))


def test_fig3_load_and_the_papers_claims(fig3):
    s = fig3.summary()
    a, b = fig3.with_observer, fig3.without_observer
    # during the 4 N/s ramp the error is the ramp rate over p0 k1 (section 4 of the paper)
    assert s["peak_error_with_observer"] == pytest.approx(4.0 / (P0 * K1), rel=1e-3)
    # while the load is constant (t in [15, 20]) the error returns to ~0
    flat = (a.t >= 15) & (a.t <= 20)
    assert np.max(np.abs(a.error[flat])) < 1e-7
    # without the observer a constant 40 N load gives b/(m k1) = 0.404 m
    assert np.abs(b.error[flat]).min() == pytest.approx(40.0 / K1, rel=1e-4)
    assert s["peak_error_without_observer"] == pytest.approx(40.0 / K1, rel=2e-3)
    # eq. (7): after five time constants |w - w_hat| <= wd/(p0 n0) = 4/5 (to integration error)
    assert s["scenario_max_disturbance_rate"] == 4.0
    assert s["scenario_error_bound"] == pytest.approx(0.8)
    # the model's wd = 4 (its [observer] disturbance_rate) gives the same bound 4/5
    assert s["disturbance_rate"] == 4.0 and s["estimation_error_bound"] == pytest.approx(0.8)
    assert s["within_estimation_error_bound"] is True
    assert s["peak_estimation_error"] <= 0.8 * (1 + 1e-6)
    assert s["peak_estimation_error"] > 0.79          # the ramp reaches the bound
    assert s["final_error_with_observer"] < 1e-6
    assert s["final_error_without_observer"] == pytest.approx(20.0 / K1, rel=1e-4)


def test_theorem_3_rate_not_size(duffing):
    base = simulate(duffing, disturbance=ramp(4.0, 40.0)).summary()
    bigger = simulate(duffing, disturbance=ramp(4.0, 80.0)).summary()
    faster = simulate(duffing, disturbance=ramp(8.0, 80.0)).summary()
    # twice the size at the same rate: the same peak error; twice the rate: twice the peak
    assert bigger["peak_error_with_observer"] == pytest.approx(base["peak_error_with_observer"],
                                                               rel=1e-3)
    assert faster["peak_error_with_observer"] == pytest.approx(
        2 * base["peak_error_with_observer"], rel=1e-3)
    # without the observer the size matters
    assert bigger["peak_error_without_observer"] == pytest.approx(
        2 * base["peak_error_without_observer"], rel=0.05)


R = dict(real=True)
x1, x2, x3 = sp.symbols("x1 x2 x3", **R)


@pytest.mark.parametrize("kind", ["rho1", "rho3"])
def test_estimation_error_within_bound_for_other_systems(kind):
    if kind == "rho1":   # n = 2, matched: x1' = -2 x1 + sin(x2) + 2 u + 2 w
        s = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(-2 * x1 + sp.sin(x2), x1 - x2),
                                         g1=(2, 0), g2=(2, 0), h=x1, p0=3, alpha=sp.Integer(0))
        x0 = (0.3, -0.2)
    else:                # rho = 3, n = 1
        s = dobc_sym.ControlAffineSystem(
            states=(x1, x2, x3), f=(x2, x3, -x1 - 3 * x2 - 3 * x3 - x1**3), g1=(0, 0, 1),
            g2=(0, 0, 1), h=x1, p0=4, alpha=sp.Integer(0))
        x0 = (0.1, 0.0, 0.0)
    d = dobc_sym.derive(s)
    t = sp.Symbol("t", **R)
    res = simulate(d, Scenario(t_final=15.0, x0=x0, dt=0.005,
                               disturbance=Disturbance(expression=2 * sp.sin(t) + 1)))
    summ = res.summary()
    # wd = max |2 cos t| = 2, bound = wd/(p0 n0)
    assert summ["scenario_max_disturbance_rate"] == pytest.approx(2.0, rel=1e-4)
    bound = 2.0 / (float(d.p0) * float(d.n0))
    assert summ["scenario_error_bound"] == pytest.approx(bound, rel=1e-4)
    # the model states no disturbance_rate: no bound of its own
    assert summ["disturbance_rate"] is None and summ["estimation_error_bound"] is None
    assert summ["peak_estimation_error"] <= bound * (1 + 1e-6)
    # and the error follows e' = w' - p0 n e: at late times e ~ 2 cos(t)/(p0 n) (p0 n >> 1)
    a = res.with_observer
    late = a.t > 10
    e = a.w - a.w_hat
    k = float(d.p0) * float(d.n0)
    want = 2 * (k * np.cos(a.t) + np.sin(a.t)) / (k**2 + 1)
    assert np.max(np.abs(e[late] - want[late])) < 1e-6


def test_python_control_path_agrees(duffing):
    ct = pytest.importorskip("control")
    from dobc_sym.interop import initial_observer_state
    res = simulate(duffing, t_final=12.0, dt=0.01)
    blocks = dobc_sym.to_control(duffing)
    assert set(blocks) == {"plant", "observer", "controller"}
    assert blocks["observer"].input_labels == ["x1", "x2", "u"]
    loop = ct.interconnect(list(blocks.values()), inplist=["w", "yd"],
                           outlist=["x1", "x2", "w_hat", "u"])
    T = res.with_observer.t
    U = np.vstack([res.with_observer.w, np.zeros_like(T)])
    out = ct.input_output_response(loop, T, U, X0=[0, 0, initial_observer_state(duffing, [0, 0])],
                                   solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12,
                                                     "method": "LSODA"})
    a = res.with_observer
    assert np.max(np.abs(out.outputs[0] - a.x[:, 0])) < 1e-6
    assert np.max(np.abs(out.outputs[2] - a.w_hat)) < 1e-6
    assert np.max(np.abs(out.outputs[3] - a.u)) < 1e-6 * np.max(np.abs(a.u))


def test_noise_is_seeded(duffing):
    noisy = Disturbance(table_t=(0.0, 10.0), table_w=(0.0, 40.0), noise_std=0.5, seed=3)
    a = simulate(duffing, t_final=2.0, disturbance=noisy)
    b = simulate(duffing, t_final=2.0, disturbance=noisy)
    assert np.array_equal(a.with_observer.w, b.with_observer.w)
    assert np.std(a.with_observer.w - 4.0 * a.with_observer.t) == pytest.approx(0.5, rel=0.15)


def test_monte_carlo_spread(duffing):
    samples = parameter_samples(duffing, 12, {"m": 0.2, "c": 0.2}, seed=1)
    assert samples.shape == (12, 7) and np.all(np.abs(samples[:, 0] - 1) <= 0.2)
    batch = simulate_batch(duffing, samples, progress=False)
    spread = batch.spread()
    assert spread["runs"] == 12
    # one sample run again on its own gives the same peak
    one = simulate(duffing, plant_params=samples[5]).summary()
    assert batch.peak_error_with_observer[5] == pytest.approx(one["peak_error_with_observer"],
                                                              rel=1e-6)
    # the observer removes the load whatever m and c are; the baseline's error scales with 1/k1
    assert spread["peak_error_with_observer"]["max"] < 0.011
    assert spread["peak_error_without_observer"]["min"] > 0.39


SIM = """
states = ["x1", "x2"]
[parameters]
m = 1.0
[dynamics]
f = ["x2", "-x1 - x2"]
g1 = ["0", "1/m"]
g2 = ["0", "1/m"]
h = "x1"
[observer]
p0 = 4.0
[controller]
references = ["r"]
alpha = "m*(9*(r - x1) - 6*x2) + x1 + x2"   # closed loop (s + 3)^2
[simulation]
t_final = 5.0
dt = 0.01
x0 = [0.0, 0.0]
references = { r = "0.1" }
[simulation.disturbance]
t = [0.0, 1.0, 5.0]
w = [0.0, 1.0, 1.0]
"""


def test_cli_writes_csv_json_and_plot(write_model, tmp_path, capsys):
    path = write_model(SIM)
    out = {k: tmp_path / f"o.{k}" for k in ("csv", "json", "png")}
    assert main(["simulate", str(path), "--csv", str(out["csv"]), "--json", str(out["json"]),
                 "--plot", str(out["png"])]) == 0
    summary = json.loads(out["json"].read_text())
    for key in ("peak_error_with_observer", "peak_error_without_observer",
                "final_error_with_observer", "final_error_without_observer",
                "peak_estimation_error", "scenario_error_bound"):
        assert isinstance(summary[key], float)
    # the scenario's w ramps 1 per second: wd/(p0 n0) = 1/(4*1); the model states no wd
    assert summary["scenario_error_bound"] == pytest.approx(1.0 / 4.0)
    assert summary["estimation_error_bound"] is None
    lines = out["csv"].read_text().splitlines()
    assert lines[0].split(",") == ["t", "w", "x1_dobc", "x2_dobc", "z_dobc", "w_hat_dobc",
                                   "u_dobc", "error_dobc", "x1_baseline", "x2_baseline",
                                   "z_baseline", "w_hat_baseline", "u_baseline",
                                   "error_baseline"]
    assert len(lines) == 502
    assert out["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the reference is tracked: the error is h(x) - r
    last = [float(v) for v in lines[-1].split(",")]
    assert abs(last[7]) < 1e-4 and last[2] == pytest.approx(0.1, abs=1e-4)


@pytest.mark.parametrize("edit, args, words", [
    (("t_final = 5.0", "t_final = -1.0"), [], "t_final: must be positive"),
    (("x0 = [0.0, 0.0]", "x0 = [0.0]"), [], "x0: has 1 entries, expected 2"),
    (("t = [0.0, 1.0, 5.0]", "t = [0.0, 1.0, 1.0]"), [], "not increasing"),
    (('{ r = "0.1" }', '{ r = "0.1*q" }'), [], "unknown name 'q'"),
    (("", ""), ["--x0", "1,2,3"], "--x0 has 3 values"),
    (("", ""), ["--t-final", "-2"], "--t-final must be positive"),
])
def test_cli_bad_input_exit_2_and_no_files(write_model, tmp_path, capsys, edit, args, words):
    path = write_model(SIM.replace(*edit))
    csv, js = tmp_path / "o.csv", tmp_path / "o.json"
    assert main(["simulate", str(path), "--csv", str(csv), "--json", str(js), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and words in err and err.count("\n") == 1
    assert not csv.exists() and not js.exists()
    assert list(tmp_path.iterdir()) == [path]          # no temporary files left behind


# --- outputs that cannot be trusted are refused (#20 items 16, 17) ---------------------------

@pytest.mark.parametrize("dt", [100.0, 1e300, 1.01])
def test_an_output_step_that_undersamples_the_run_is_refused(duffing, dt):
    # p0 n0 = 5 (p0 = 5, n = 1/m = 1): the estimate settles in 5/(p0 n0) = 1 s; at dt = 100 the
    # 30 s run had 2 samples and a peak |h − yd| of 1e-11 where the true one is 0.008
    with pytest.raises(dobc_sym.ModelError, match=r"undersamples the run.*give dt <= 1\b"):
        simulate(duffing, dt=dt)


def test_an_output_step_at_the_settling_time_still_sees_the_peak(duffing):
    # dt = 1 s (= 5/(p0 n0), the largest step taken) is not refused, and on this slow ramp it
    # still sees the peak |h − yd| with the observer that a 1000 times finer grid sees
    coarse = simulate(duffing, dt=1.0).summary()["peak_error_with_observer"]
    fine = simulate(duffing, dt=0.001).summary()["peak_error_with_observer"]
    assert coarse == pytest.approx(fine, rel=1e-6)


@pytest.mark.parametrize("x0", ["nan,0", "0,inf", "-inf,1"])
def test_cli_non_finite_x0_is_named(duffing_path, capsys, x0):
    assert main(["simulate", str(duffing_path), f"--x0={x0}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--x0 must be finite numbers" in err


def test_cli_vary_without_monte_carlo_and_a_negative_seed_are_errors(duffing_path, capsys):
    assert main(["simulate", str(duffing_path), "--vary", "m=0.1"]) == 2
    assert "give --monte-carlo N too" in capsys.readouterr().err
    assert main(["simulate", str(duffing_path), "--monte-carlo", "2", "--seed", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--seed must be a non-negative integer, not -1" in err
    with pytest.raises(dobc_sym.ModelError, match="the seed must be a non-negative integer"):
        parameter_samples(dobc_sym.derive(dobc_sym.load_model(duffing_path)), 2, {}, seed=-1)


def test_cli_a_negative_seed_is_an_error_without_monte_carlo_too(duffing_path, tmp_path, capsys):
    """#20 item 4: `--seed -1` alone was accepted (exit 0) while with --monte-carlo it is an
    error; it is refused before any work, and nothing is written."""
    out = tmp_path / "s.json"
    assert main(["simulate", str(duffing_path), "--seed", "-1", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--seed must be a non-negative integer, not -1" in err
    assert not out.exists()


@pytest.mark.parametrize("dt", ["inf", "1e300", "100"])
def test_cli_an_undersampling_dt_is_refused(duffing_path, capsys, dt):
    # (dt= inf in the API is refused as not finite; the command's --dt inf reaches this check)
    assert main(["simulate", str(duffing_path), "--dt", dt]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "undersamples the run" in err


def test_a_run_whose_integration_failed_is_returned_as_diverged(duffing):
    """#20 item 7, README "A run diverged when its integration failed": with the plant's cubic
    stiffness f3 = 422307 (the design keeps f3's model value) the baseline loop escapes and
    CVODES gives up (CV_TOO_MUCH_WORK); the run was a DerivationError.  It is returned with a
    DivergenceWarning: the samples up to the last one reached, NaN after, its figures null."""
    from dobc_sym.sim import DivergenceWarning
    with pytest.warns(DivergenceWarning, match="under the baseline alone diverged: its "
                                               "integration failed"):
        r = simulate(duffing, plant_params={"f3": 422307}, t_final=2)
    s = r.summary()
    assert s["diverged_without_observer"] is True and s["diverged_with_observer"] is False
    assert s["peak_error_without_observer"] is None and s["final_error_without_observer"] is None
    json.dumps(s, allow_nan=False)                              # valid JSON: no NaN
    x = r.without_observer.x
    reached = np.isfinite(x).all(axis=1)
    k = int(reached.sum())
    assert 1 < k < x.shape[0] and reached[:k].all() and np.isnan(x[k:]).all()
    # the samples reached are the run itself: the same as a run that stops at the last of them
    last = float(r.with_observer.t[k - 1])
    short = simulate(duffing, plant_params={"f3": 422307}, t_final=last)
    np.testing.assert_allclose(short.without_observer.x, x[:k], rtol=1e-6, atol=1e-9)
    assert np.isfinite(r.with_observer.x).all()                 # the DOBC loop holds


# ================================================================================ vector models
# The simulation, the controller Functions and the python-control blocks of vector models (#14).
# The arm of examples/arm2_computed_torque.toml: computed torque (poles -8, -8 per joint), beta =
# -I, P0 = 20 I, lambda0 = 20/max lambda_max(M) = 6.78 (tests/test_derivation.py works it out).
# With w constant the observer error obeys e' = -P0 D(x) e, so |e(t)| <= |e(0)| exp(-lambda0 t);
# with |w'| <= wd it stays below wd/lambda0 once the start has decayed.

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


# --- a single nominal run that blows up (audit finding 2) ----------------------------------

def _integrator_loop(alpha: str, extra: str = ""):
    """x1' = x1 + u + w, h = x1, p0 = 5, x0 = 0.01, 60 s (/tmp/audit/div2.toml)."""
    x1, yd = sp.symbols("x1 yd", real=True)
    table = {"t_final": 60.0, "dt": 0.1, "x0": [0.01]}
    if extra:
        table["disturbance"] = {"expression": extra}
    system = dobc_sym.ControlAffineSystem(
        states=[x1], f=[x1], g1=[1], g2=[1], h=x1, p0=5.0, references=[yd],
        alpha={"-x1/2": -x1 / 2, "-2*x1": -2 * x1}[alpha], simulation=table)
    return dobc_sym.derive(system)


def test_a_single_nominal_run_that_blows_up_is_diverged():
    # alpha = -x1/2: the closed loop is x1' = x1/2 (w = 0, so w_hat stays 0 with the observer):
    # x1 = 0.01 e^(t/2), 0.01 e^30 = 1.0686e11 at 60 s, 1e13 times the scale 0.01 (x0, the
    # largest size the scenario states).  Before, the run was its own scale: never diverged.
    from dobc_sym.sim import DivergenceWarning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = simulate(_integrator_loop("-x1/2"))
    said = [str(w.message) for w in caught if issubclass(w.category, DivergenceWarning)]
    assert [m[:m.index(" diverged")] for m in said] == [
        "the closed loop with the observer", "the closed loop under the baseline alone"]
    assert all("|x1| reached 1.07e+11, more than 100 times its scale 0.01 " in m for m in said)
    s = r.summary()
    assert s["diverged_with_observer"] is True and s["diverged_without_observer"] is True
    for run in (r.with_observer, r.without_observer):
        assert run.x[-1, 0] == pytest.approx(0.01 * math.exp(30), rel=1e-3)


def test_a_stable_run_driven_far_from_x0_by_its_disturbance_is_not_diverged():
    # alpha = -2 x1: x1' = -x1 + w; under w = 50 the baseline settles at x1 = 50, 5000 times
    # x0 = 0.01 but the disturbance's own size: not a divergence (the scale is 50)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = simulate(_integrator_loop("-2*x1", "50")).summary()
    assert s["diverged_with_observer"] is False and s["diverged_without_observer"] is False
    assert s["final_error_without_observer"] == pytest.approx(50.0, rel=1e-6)
