"""Monte Carlo does not hide divergence (#13 item 5): a DC motor whose baseline loses stability
for part of the parameter spread, checked against the closed form of its closed loop.

The motor: L i' = -R i - K omega + u + w, J omega' = K i - b omega, y = omega, with a voltage
disturbance w (matched: g2 = g1, g0 = 1, beta = -1).  The baseline alpha = kp (r - omega)
+ 0.9 R i cancels 90 % of the nominal resistance, so under it the true loop is

    A = [[(0.9 R0 - R)/L, -(K + kp)/L], [K/J, -b/J]],

with trace (0.9 R0 - R)/L - b/J and det (R - 0.9 R0) b/(L J) + K (K + kp)/(L J) > 0: it is
unstable exactly when R < 0.9 R0 - L b/J (0.89 at the other values nominal), and then grows at
trace/2 (the eigenvalues are complex: det >> trace^2/4).  With the observer (p0 n = 250 per
second) the R mismatch is a matched disturbance the observer removes: the loop stays stable.
"""
import json
import warnings

import numpy as np
import pytest

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.sim import (DivergenceWarning, DomainWarning, parameter_samples, simulate,
                          simulate_batch)

MOTOR = """
name = "motor"
states = ["i", "omega"]
input = "u"
disturbance = "w"

[parameters]
R = 1.0
L = 0.01
K = 0.05
J = 0.001
b = 0.001
kp = 0.5

[dynamics]
f  = ["(-R*i - K*omega)/L", "(K*i - b*omega)/J"]
g1 = ["1/L", "0"]
g2 = ["1/L", "0"]
h  = "omega"

[observer]
p0 = 0.05
disturbance_rate = 5.0

[controller]
references = ["r"]
alpha = "kp*(r - omega) + 0.9*R*i"

[simulation]
t_final = 20.0
dt = 0.01
x0 = [0.0, 0.0]
references = { r = "10" }
[simulation.disturbance]
t = [0.0, 1.0, 1.1]
w = [0.0, 0.0, 0.5]
"""
NOMINAL = [1.0, 0.01, 0.05, 0.001, 0.001, 0.5]
SPREAD = {k: 0.2 for k in ("R", "L", "K", "J", "b")}


@pytest.fixture(scope="module")
def motor(tmp_path_factory):
    path = tmp_path_factory.mktemp("motor") / "motor.toml"
    path.write_text(MOTOR)
    return dobc_sym.derive(dobc_sym.load_model(path))


def baseline_trace(samples):
    R, L, K, J, b = (samples[:, i] for i in range(5))
    return (0.9 * 1.0 - R) / L - b / J


def observer_loop_growth(s):
    """max Re eig of the loop with the observer (states i, omega, z), built by hand from (3),
    (8) with the design's nominal values in the observer and the controller."""
    R, L, K, J, b, kp = s
    R0, L0, K0, J0, b0, _ = NOMINAL
    p0 = 0.05
    A, B = np.array([[-R / L, -K / L], [K / J, -b / J]]), np.array([1 / L, 0.0])
    A0, B0 = np.array([[-R0 / L0, -K0 / L0], [K0 / J0, -b0 / J0]]), np.array([1 / L0, 0.0])
    l = p0 * np.array([K0 / J0, -b0 / J0])                 # l = dp/dx, p = p0 (K i - b w)/J
    ku = np.concatenate([[0.9 * R0, -kp] - l, [-1.0]])    # u = alpha - (z + l x)
    M = np.zeros((3, 3))
    M[:2, :2] = A
    M[:2] += np.outer(B, ku)
    M[2, :2] = -(l @ B0) * l - l @ A0                       # z' = -l g2 (z + p) - l (f + g1 u)
    M[2, 2] = -(l @ B0)
    M[2] -= (l @ B0) * ku
    return np.linalg.eigvals(M).real.max()


def test_steady_states_by_hand(motor):
    # at rest i = b omega/K; u = kp (r - omega) + 0.9 R i (+ w without the observer, which
    # removes it): omega (0.1 R b/K + K + kp) = kp r (+ w), so 5/0.552 and 5.5/0.552
    s = simulate(motor).summary()
    assert s["final_error_with_observer"] == pytest.approx(10 - 5 / 0.552, rel=1e-6)
    assert s["final_error_without_observer"] == pytest.approx(10 - 5.5 / 0.552, rel=1e-6)
    # the default settle time (#24 item 5) is the 2 % settling time of the slowest mode: the
    # observer's p0 n = 0.05*5000 = 250 per second, the baseline loop A = [[-10, -55], [50, -1]]
    # (module docstring, nominal) has trace -11, det 2760: poles -5.5 +- 52.3j, a single mode
    # of rate 5.5, settled when e^(-5.5 t) = 0.02: t = ln(50)/5.5
    assert s["settle_time"] == pytest.approx(np.log(50) / 5.5, rel=1e-9)
    assert s["settle_time_rule"]["closed_loop_poles"] == [
        [pytest.approx(-5.5), pytest.approx(-(2760 - 5.5**2) ** 0.5)],
        [pytest.approx(-5.5), pytest.approx((2760 - 5.5**2) ** 0.5)]]
    assert s["peak_error_with_observer"] == 10.0       # the start, before the motor moves
    # after it the error is the steady 10 - 5/0.552 = 0.942 plus at most 2 % of the initial
    # deviation 10 - 0.942 (times |lambda|/omega_d = 52.6/52.3 for the oscillation's envelope)
    assert 0.942 < s["peak_error_after_settle_with_observer"] < 0.942 + 0.02 * 9.058 * 1.006
    # the model's wd and bound (7), and the scenario's (a 0.5 V step over 0.1 s: 5 V/s)
    assert (s["disturbance_rate"], s["estimation_error_bound"]) == (5.0, pytest.approx(0.02))
    assert s["scenario_max_disturbance_rate"] == pytest.approx(5.0)
    assert s["scenario_error_bound"] == pytest.approx(5.0 / (0.05 * 5000))
    assert not s["diverged_with_observer"] and not s["diverged_without_observer"]


def test_a_divergent_single_run_warns_and_grows_at_the_closed_form_rate(motor):
    # R = 0.8: trace = (0.9 - 0.8)/0.01 - 1 = 9, growth 4.5 per second
    plant = [0.8, *NOMINAL[1:]]
    with pytest.warns(DivergenceWarning, match=r"under the baseline alone diverged: \|i\| "
                                               r"reached .* more than 100 times"):
        res = simulate(motor, plant_params=plant)
    s = res.summary()
    assert s["diverged_without_observer"] and not s["diverged_with_observer"]
    run = res.without_observer
    amp = [np.abs(run.x[(run.t >= a) & (run.t < a + 1), 1]).max() for a in (5.0, 15.0)]
    assert np.log(amp[1] / amp[0]) / 10.0 == pytest.approx(4.5, rel=0.01)
    # with the observer the R mismatch is part of what it estimates: at rest
    # w_hat = w + (R0 - R) i, and the loop settles where the nominal one does (5/0.552)
    assert s["final_error_with_observer"] == pytest.approx(10 - 5 / 0.552, rel=1e-6)
    a = res.with_observer
    i_rest = 0.001 * (5 / 0.552) / 0.05
    assert a.w_hat[-1] - a.w[-1] == pytest.approx(0.2 * i_rest, rel=1e-6)


def test_monte_carlo_counts_and_lists_the_divergent_runs(motor):
    samples = parameter_samples(motor, 200, SPREAD, seed=0)
    with pytest.warns(DivergenceWarning, match="of 200 runs, 0 diverged with the observer and "
                                               "37 under the baseline alone"):
        batch = simulate_batch(motor, samples, progress=False)
    trace = baseline_trace(samples)
    # the closed form decides every run: no sample is near the boundary (|growth| t_final > 1.8)
    assert np.abs(trace / 2).min() * 20.0 > 1.8
    assert np.array_equal(batch.diverged["baseline"], trace > 0) and (trace > 0).sum() == 37
    assert max(observer_loop_growth(s) for s in samples) < 0
    assert not batch.diverged["dobc"].any()
    spread = batch.spread()
    base = spread["without_observer"]
    assert base["diverged"] == 37 and base["left_domain"] is None
    listed = base["diverged_runs"]
    assert [r["run"] for r in listed] == list(np.flatnonzero(trace > 0))
    assert listed[0]["R"] == samples[listed[0]["run"], 0] and set(listed[0]) == {
        "run", "R", "L", "K", "J", "b", "kp"}
    # the statistics are over the runs that did not diverge: nothing astronomical
    assert spread["peak_error_without_observer"]["diverged"] == 37
    assert spread["peak_error_without_observer"]["max"] < 20
    assert base["peak_error_after_settle"]["max"] < 20
    # the bound (7) is for the nominal plant: a mismatched plant adds to what the observer
    # estimates ((R0 - R) i and the like), so |w - w_hat| leaves it in most runs
    obs = spread["with_observer"]
    assert spread["estimation_error_bound"] == pytest.approx(0.02)
    est = batch.measures["dobc"]["peak_estimation_error"]
    assert obs["within_estimation_error_bound"] == np.mean(est <= 0.02 * (1 + 1e-6)) < 0.2
    nominal = simulate_batch(motor, [NOMINAL], progress=False).spread()
    assert nominal["with_observer"]["within_estimation_error_bound"] == 1.0
    # each run measured in the batch is the run simulate() gives for that sample
    i = int(np.flatnonzero(trace < 0)[0])
    one = simulate(motor, plant_params=samples[i]).summary()
    for key in ("peak_error", "peak_error_after_settle", "rms_error_after_settle",
                "peak_estimation_error"):
        assert batch.measures["dobc"][key][i] == pytest.approx(
            one[f"{key}_with_observer" if key != "peak_estimation_error" else key], rel=1e-6)
    # the envelope: over the runs kept, min <= median <= max at every time
    env = batch.envelope["baseline"]
    assert env["t"][0] == 0 and env["t"][-1] == 20.0 and env["t"].size == 301
    assert np.all(env["min"] <= env["median"]) and np.all(env["median"] <= env["max"])


def test_cli_prints_the_warning_and_plots_the_envelope(write_model, tmp_path, capsys):
    path = write_model(MOTOR)
    js, png = tmp_path / "o.json", tmp_path / "o.png"
    assert main(["simulate", str(path), "--monte-carlo", "40", "--json", str(js),
                 "--plot", str(png)]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"warning: {path}: of 40 runs, 0 diverged with the observer and ")
    mc = json.loads(js.read_text())["monte_carlo"]
    samples = parameter_samples(dobc_sym.derive(dobc_sym.load_model(path)), 40, SPREAD)
    assert mc["without_observer"]["diverged"] == int((baseline_trace(samples) > 0).sum()) > 0
    for key in ("runs", "peak_error_with_observer", "peak_error_without_observer", "spread",
                "seed", "settle_time", "with_observer", "without_observer"):
        assert key in mc
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_settle_time_is_the_users(motor):
    s = simulate(motor, settle_time=5.0).summary()
    assert s["settle_time"] == 5.0
    # by 5 s the with-observer error is the steady 0.942 (the loop decays at 5.5 per second)
    assert s["peak_error_after_settle_with_observer"] == pytest.approx(10 - 5 / 0.552, rel=1e-4)
    assert s["rms_error_after_settle_with_observer"] == pytest.approx(10 - 5 / 0.552, rel=1e-4)
    with pytest.raises(dobc_sym.ModelError, match=r"settle_time must be in \[0, t_final = 20\)"):
        simulate(motor, settle_time=25.0)


def test_leaving_the_domain_is_counted_and_warned_when_the_design_relies_on_it(write_model):
    # n = K/(J L) does not depend on the state: a box the runs leave is reported, not warned
    path = write_model(MOTOR + "\n[domain]\nomega = [-1.0, 12.0]\ni = [-100.0, 100.0]\n")
    d = dobc_sym.derive(dobc_sym.load_model(path))
    with warnings.catch_warnings():
        warnings.simplefilter("error", DomainWarning)
        res = simulate(d)
    s = res.summary()
    # the nominal step response overshoots 12 rad/s (damping 5.5/52: about 70 %)
    assert res.with_observer.x[:, 1].max() > 12.0 and s["left_domain_with_observer"] is True
    batch = simulate_batch(d, [NOMINAL], progress=False)
    assert batch.spread()["with_observer"]["left_domain"] == 1


def test_after_settling_the_configurations_differ():
    # arm2_angles: a 0.5 rad reference step at t = 0 gives both configurations the same peak
    # (0.5, the start); after the transient they differ by an order.  The transient (#24 item
    # 5): the double pole -6 of the model's [controller] and the observer's |p0| n0 = 5.97 are
    # within 5 %, one mode of rate 5.97 repeated three times, settled (2 %) when
    # (1 + s + s^2/2) e^(-s) = 0.02, s = 7.5166 (checked: 36.77 * e^-7.5166 = 0.0200)
    from conftest import EXAMPLES
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_angles.toml"))
    spread = simulate_batch(d, parameter_samples(d, 3, {"a": 0.2, "b": 0.2}), progress=False).spread()
    obs, base = spread["with_observer"], spread["without_observer"]
    assert spread["settle_time"] == pytest.approx(7.5166 / (abs(float(d.p0)) * float(d.n0)),
                                                  rel=1e-4)
    assert obs["peak_error"]["max"] == base["peak_error"]["min"] == 0.5
    assert obs["peak_error_after_settle"]["max"] * 10 < base["peak_error_after_settle"]["min"]


# --- the divergence scale, simulate's overrides, parameters by name (#20 items 15, 16) ----------

def test_divergence_scale_has_a_floor_by_hand():
    from dobc_sym.sim.measure import divergence_scale
    # no design (no domain): a state that barely moves is judged against 1 % of the largest
    # nominal peak, 0.01 * 0.5 = 0.005; the others against their own peak
    peaks = np.array([[0.5, 1e-9, 0.2], [0.4, 2e-9, 0.3]])
    assert divergence_scale(peaks).tolist() == [0.5, 0.005, 0.3]
    assert divergence_scale(np.zeros((2, 2))).tolist() == [1.0, 1.0]


def test_a_short_monte_carlo_of_the_arm_does_not_call_every_run_diverged():
    from conftest import EXAMPLES
    from dobc_sym.sim.measure import divergence_scale
    arm = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_computed_torque.toml"))
    # held at rest the joint rates' nominal peaks are ~0: their scale is the domain's 5 rad/s,
    # the angles' the domain's 3.2 rad (above their peaks 0.5 and 0.3)
    assert divergence_scale(np.array([[0.5, 0.3, 1e-12, 1e-12]]), arm).tolist() == [
        3.2, 3.2, 5.0, 5.0]
    samples = parameter_samples(arm, 4, {"a": 0.2, "ga": 0.2}, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DivergenceWarning)
        batch = simulate_batch(arm, samples, progress=False, t_final=0.5)
    # every run stayed inside the [domain] box: none can have diverged
    for tag in ("dobc", "baseline"):
        assert not batch.left_domain[tag].any() and not batch.diverged[tag].any()
    assert batch.envelope["dobc"]["t"][-1] == 0.5          # the override reached the runs


def test_plant_parameters_by_name(motor):
    with pytest.warns(DivergenceWarning):        # R = 0.8: the baseline loses stability
        by_name = simulate(motor, plant_params={"R": 0.8}, t_final=2.0)
        by_order = simulate(motor, plant_params=[0.8, *NOMINAL[1:]], t_final=2.0)
        rows = simulate_batch(motor, [{"R": 0.8}, {}], progress=False, t_final=2.0)
    assert np.array_equal(by_name.without_observer.x, by_order.without_observer.x)
    assert rows.plant_params.tolist() == [[0.8, *NOMINAL[1:]], NOMINAL]
    with pytest.raises(dobc_sym.ModelError, match="'Rx' is not a parameter of the model"):
        simulate(motor, plant_params={"Rx": 0.8})
    with pytest.raises(dobc_sym.ModelError, match="plant parameters must be numbers"):
        simulate(motor, plant_params={"R": "big"})


def test_a_monte_carlo_refuses_compare_rather_than_ignore_it(tmp_path, capsys):
    """[simulation] compare = ["baseline", "pid"] under --monte-carlo: the PID is not run by
    a Monte Carlo, so the command says so (exit 2, one line, nothing written) instead of
    summarising the DOBC and α alone as if nothing had been asked."""
    from conftest import EXAMPLES
    text = (EXAMPLES / "duffing.toml").read_text().replace(
        "[simulation]\n", '[simulation]\ncompare = ["baseline", "pid"]\n', 1)
    path = tmp_path / "duffing.toml"
    path.write_text(text)
    js = tmp_path / "mc.json"
    assert main(["simulate", str(path), "--monte-carlo", "2", "--json", str(js)]) == 2
    err = capsys.readouterr().err
    assert err == (f"error: {path}: simulation.compare: compare is not run in a Monte Carlo "
                   "(run simulate without --monte-carlo)\n")
    assert not js.exists()
    design = dobc_sym.derive(dobc_sym.load_model(path))
    with pytest.raises(dobc_sym.ModelError, match="compare is not run in a Monte Carlo"):
        dobc_sym.sim.simulate_batch(design, np.zeros((2, 0)), progress=False)
