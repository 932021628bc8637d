"""The laws a DOBC is compared with in the same scenario (#24 item 7): ``[simulation] compare``
with a PID tuned to the baseline's bandwidth and linear ADRC (Gao 2003).  Every value below is
computed by hand in the comment beside it."""
import math
import warnings

import casadi as ca
import numpy as np
import pytest
import sympy as sp

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.errors import ModelError
from dobc_sym.sim import simulate, simulate_sampled
from dobc_sym.sim.baselines import (Loop, eso_matrices, ladrc_gains, law_named, operating,
                                    pid_gains, zero_order_hold)
from dobc_sym.sim.continuous import _Model
from dobc_sym.sim.scenario import scenario_for


def _model(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\n' + text)
    return path


def _plant(states, parameters: dict, f, g1, g2, poles, simulation: str) -> str:
    """A model of one input, one disturbance and output the first state, with a
    feedback-linearising baseline of ``poles`` and the [simulation] table ``simulation``."""
    def lst(v):
        return "[" + ", ".join(f'"{e}"' for e in v) + "]"
    params = "\n".join(f"{k} = {v!r}" for k, v in parameters.items())
    return (f'states = {lst(states)}\ninput = "u"\ndisturbance = "w"\n[parameters]\n{params}\n'
            f'[dynamics]\nf = {lst(f)}\ng1 = {lst(g1)}\ng2 = {lst(g2)}\nh = "{states[0]}"\n'
            f'[observer]\np0 = 5.0\n[controller]\nkind = "feedback_linearization"\n'
            f"poles = {poles}\n[simulation]\n{simulation}\nx0 = {[0.0] * len(states)}\n")


# ÿ = b·u + w with b = 2 (b0 = 2): the plant of Gao's check; its baseline's poles (−3, −3) give
# ω_c = c0^(1/r) = √9 = 3 and the default ω_o = 4·ω_c = 12
DOUBLE_INTEGRATOR = _plant(["y", "v"], {"b": 2.0}, ["v", "0"], ["0", "b"], ["0", "1"],
                           [-3, -3], 't_final = 6.0\ndt = 0.01\ndisturbance = "1"')
# y''' = b·u + w: r = 3 (no PID; the ADRC's observer is of order 4)
TRIPLE_INTEGRATOR = _plant(["y", "v", "a"], {"b": 2.0}, ["v", "a", "0"], ["0", "0", "b"],
                           ["0", "0", "1"], [-3, -3, -3], "t_final = 1.0")
# m ẍ + c ẋ + k x = u + w with m = 2, c = 3, k = 4: ẍ = −2x − 1.5ẋ + 0.5u, so a = (−2, −1.5),
# b0 = 0.5; the baseline's poles −2, −3 (c = (6, 5), ω_c = √6)
SPRING = _plant(["x", "v"], {"m": 2.0, "c": 3.0, "k": 4.0}, ["v", "(-c*v - k*x)/m"],
                ["0", "1/m"], ["0", "1/m"], [-2, -3], "t_final = 1.0")


def _closed_loop_matrix(design, tag: str, **overrides) -> np.ndarray:
    """The Jacobian of the plant + law's right-hand side in (x, ξ) at the origin, w = 0."""
    model = _Model(design, scenario_for(design, None, overrides))
    loop = Loop(model, law_named(design, model.scenario, tag))
    state = ca.vertcat(model.sx["x"], loop.xi)
    jac = ca.Function("J", [model.sx["t"], state, loop.p, model.sx["nz"]],
                      [ca.jacobian(loop.rhs, state)])
    p = np.array(design.default_params())
    return np.array(jac(0.0, np.zeros(state.numel()), np.concatenate([p[:-1], p]),
                        np.zeros(model.nx)))


def test_ladrc_poles_are_omega_c_twice_and_omega_o_three_times():
    # Gao (2003): for ÿ = b0·u the ESO (gains of (s + ω_o)³) and u = (k0(r − ẑ1) + k1(ṙ − ẑ2)
    # − ẑ3)/b0 (gains of (s + ω_c)²) close the loop with the poles {−ω_c ×2, −ω_o ×3}
    s = sp.Symbol("s")
    wc, wo, b0 = sp.symbols("omega_c omega_o b0", positive=True)
    k, l = ladrc_gains(2, wc, wo)
    assert k == [wc ** 2, 2 * wc] and l == [3 * wo, 3 * wo ** 2, wo ** 3]
    F, G = eso_matrices(2, l, b0)
    # the state (y, ẏ, ẑ1, ẑ2, ẑ3); reference 0: u = −(k0 ẑ1 + k1 ẑ2 + ẑ3)/b0
    K = sp.Matrix([[0, 0, -k[0] / b0, -k[1] / b0, -1 / b0]])
    rows = [sp.Matrix([[0, 1, 0, 0, 0]]), b0 * K]
    for i in range(3):           # ẑ' = F ẑ + G·(y, u)
        rows.append(sp.Matrix([[G[i][0], 0, *F[i]]]) + G[i][1] * K)
    A = sp.Matrix.vstack(*rows)
    assert sp.expand(A.charpoly(s).as_expr() - (s + wc) ** 2 * (s + wo) ** 3) == 0


def test_ladrc_defaults_and_the_simulated_loop(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "dint", DOUBLE_INTEGRATOR)))
    law = law_named(design, scenario_for(design), "ladrc")
    assert law.tuning["controller_bandwidth"] == pytest.approx(3.0)      # √9
    assert law.tuning["observer_bandwidth"] == pytest.approx(12.0)       # 4·3
    assert law.tuning["b0"] == 2.0                                       # b at the origin
    # the loop dobc-sym integrates: (s + 3)²(s + 12)³ = s⁵ + 42 s⁴ + 657 s³ + 4644 s² +
    # 14256 s + 15552 (by hand: (s² + 6s + 9)(s³ + 36 s² + 432 s + 1728))
    A = _closed_loop_matrix(design, "ladrc")
    assert np.poly(A) == pytest.approx([1, 42, 657, 4644, 14256, 15552], rel=1e-9)
    # a constant w = 1: the extended state estimates the total disturbance y'' − b0·u = w = 1
    # and the output error vanishes (the ESO poles −12, the loop's −3: e^(−3·6) ≈ 1.5e-8)
    result = simulate(design, compare=["ladrc"])
    run = result.compared["ladrc"].run
    assert run.z[-1, 2] == pytest.approx(1.0, abs=1e-5)
    assert abs(run.error[-1]) < 1e-5
    # and given bandwidths and b0: k = (ω_c², 2ω_c) = (4, 4), l = (3·10, 3·100, 1000)
    tuned = law_named(design, scenario_for(design, None, {"ladrc": {
        "controller_bandwidth": 2, "observer_bandwidth": 10, "b0": 1.5}}), "ladrc").tuning
    assert tuned["controller_gains"] == [4.0, 4.0]
    assert tuned["observer_gains"] == [30.0, 300.0, 1000.0] and tuned["b0"] == 1.5


def test_pid_poles_where_the_rule_puts_them(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "spring", SPRING)))
    op = operating(design, "pid")
    assert op.b0 == 0.5 and list(op.a) == pytest.approx([-2.0, -1.5])
    assert list(op.c) == pytest.approx([6.0, 5.0]) and op.bandwidth == pytest.approx(6 ** 0.5)
    # poles −2, −3, −√6: d(s) = (s² + 5s + 6)(s + √6) = s³ + (5 + √6)s² + (6 + 5√6)s + 6√6;
    # s³ + (b0 kd − a1)s² + (b0 kp − a0)s + b0 ki gives kd = (5 + √6 − 1.5)/0.5 = 7 + 2√6,
    # kp = (6 + 5√6 − 2)/0.5 = 8 + 10√6, ki = 6√6/0.5 = 12√6
    r6 = math.sqrt(6)
    law = law_named(design, scenario_for(design), "pid")
    assert law.tuning["kd"] == pytest.approx(7 + 2 * r6)
    assert law.tuning["kp"] == pytest.approx(8 + 10 * r6)
    assert law.tuning["ki"] == pytest.approx(12 * r6)
    eig = np.sort_complex(np.linalg.eigvals(_closed_loop_matrix(design, "pid")))
    assert eig == pytest.approx(np.array([-3, -r6, -2], dtype=complex), abs=1e-9)
    # the formula itself, for r = 1: ẏ = a0 y + b0 u, poles −1, −4: s² + 5s + 4, so with
    # a0 = −2, b0 = 2: kp = (5 − 2)/2 = 1.5, ki = 4/2 = 2
    assert pid_gains([-2.0], 2.0, [-1, -4]) == pytest.approx({"kp": 1.5, "ki": 2.0})


def test_a_first_order_plant_gets_a_pi(tmp_path):
    # ẋ = −x + 2u + w, the baseline's pole −4 (c0 = 4, ω_c = 4): the PI's poles −4, −4, i.e.
    # s² + 8s + 16 = s² + (b0 kp − a0)s + b0 ki with a0 = −1, b0 = 2: kp = 7/2, ki = 8; the loop
    # ẋ = −x + 2(−3.5x + 8σ), σ' = −x: [[−8, 16], [−1, 0]], eigenvalues −4 twice
    text = _plant(["x"], {"b": 2.0}, ["-x"], ["b"], ["1"], [-4], "t_final = 1.0")
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "first", text)))
    g = law_named(design, scenario_for(design), "pid").tuning
    assert (g["kp"], g["ki"]) == pytest.approx((3.5, 8.0)) and "kd" not in g
    assert _closed_loop_matrix(design, "pid") == pytest.approx(np.array([[-8, 16], [-1, 0]]))


@pytest.fixture(scope="module")
def duffing():
    from conftest import EXAMPLES
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


def test_duffing_pid_is_tuned_from_the_baselines_linearisation(duffing):
    # α (14) closes ẍ = −k1 x − k0 ẋ + w/m: c = (99, 16), poles −8 ± j√35, ω_c = √99; the plant
    # at the origin ẍ = −100x − 5ẋ + u (a = (−f1/m, −c/m), b0 = kt/m = 1), so with the poles
    # −8 ± j√35, −√99: kd = 16 + √99 − 5, kp = 99 + 16√99 − 100, ki = 99√99
    op = operating(duffing, "pid")
    assert list(op.c) == pytest.approx([99.0, 16.0]) and list(op.a) == pytest.approx([-100, -5])
    assert sorted(op.poles, key=lambda z: z.imag) == pytest.approx([-8 - 35 ** 0.5 * 1j,
                                                                    -8 + 35 ** 0.5 * 1j])
    g = law_named(duffing, scenario_for(duffing), "pid").tuning
    r99 = math.sqrt(99)
    assert (g["kd"], g["kp"], g["ki"]) == pytest.approx((11 + r99, 16 * r99 - 1, 99 * r99))


def test_duffing_step_load_the_steady_errors(duffing):
    # a 10 N step at t = 1 s: α alone settles at the load over the baseline's stiffness,
    # w/(m·k1) = 10/99 = 0.10101; the DOBC and the PID's integral remove it (their final errors
    # vanish: the slowest poles −5 (the observer) and −8, e^(−5·9) ≈ 3e-20)
    result = simulate(duffing, t_final=10.0, compare=["baseline", "pid", "ladrc"],
                      disturbance={"t": [0, 1, 1.001, 10], "w": [0, 0, 10, 10]})
    s = result.summary()
    assert s["final_error_without_observer"] == pytest.approx(10 / 99, rel=1e-6)
    assert s["final_error_with_observer"] < 1e-9
    assert s["compare"]["pid"]["final_error"] < 1e-9
    assert s["compare"]["ladrc"]["final_error"] < 1e-8
    # the DOBC's error is that of ẍ + 16ẋ + 99x = (w − ŵ)/m, w − ŵ = 10 e^(−5τ) (τ = t − 1):
    # x = K (e^(−5τ) − e^(−8τ)(cos √35τ + (3/√35) sin √35τ)), K = 10/(25 − 80 + 99) = 10/44;
    # at τ = 1: (10/44)(6.7379e-3 − 2.5065e-4) = 1.4744e-3 (the 1 ms ramp delays it 0.5 ms)
    i = int(np.searchsorted(result.with_observer.t, 2.0))
    assert abs(result.with_observer.error[i]) == pytest.approx(1.4744e-3, rel=5e-3)
    # the PID's integral removes the load too, not at once: one second after the step its error
    # is still above 1e-4 m, below 1e-6 m after four
    pid = result.compared["pid"].run
    assert abs(pid.error[int(np.searchsorted(pid.t, 2.0))]) > 1e-4
    assert abs(pid.error[int(np.searchsorted(pid.t, 5.0))]) < 1e-6
    # each law's figures are under "compare"; every key of the run without it is unchanged
    plain = simulate(duffing, t_final=10.0,
                     disturbance={"t": [0, 1, 1.001, 10], "w": [0, 0, 10, 10]}).summary()
    assert "compare" not in plain and {k: v for k, v in s.items() if k != "compare"} == plain
    assert set(s["compare"]) == {"pid", "ladrc"}
    assert s["compare"]["pid"]["peak_input"] == pytest.approx(10.0, rel=1e-3)  # holds the load


def test_sampled_laws_use_the_exact_zero_order_hold(tmp_path):
    # the ESO's zero-order hold: Φ = e^((A − LC)T) has its eigenvalues at e^(−ω_o T) (three
    # times): det(zI − Φ) = (z − β)³, β = e^(−12·0.01); the PID's integral: Φ = 1, Γ = T
    k, l = ladrc_gains(2, 3.0, 12.0)
    F, G = eso_matrices(2, l, 2.0)
    phi, gamma = zero_order_hold(np.array(F, float), np.array(G, float), 0.01)
    beta = math.exp(-0.12)
    assert np.poly(phi) == pytest.approx([1, -3 * beta, 3 * beta ** 2, -beta ** 3], rel=1e-9)
    phi, gamma = zero_order_hold(np.zeros((1, 1)), np.ones((1, 1)), 0.25)
    assert (phi[0, 0], gamma[0, 0]) == pytest.approx((1.0, 0.25))
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "dint", DOUBLE_INTEGRATOR)))
    # the constant w = 1 sampled at 10 ms: the extended state estimates it, the error vanishes
    run = simulate_sampled(design, 0.01, law="ladrc")
    assert run.z[-1, 2] == pytest.approx(1.0, abs=1e-5) and abs(run.error[-1]) < 1e-5
    pid = simulate_sampled(design, 0.01, law="pid")
    # the integral holds the load: at rest b0·(ki·σ) = −w, so σ = −1/(2 ki), ki = 27/2
    # (poles −3, −3, −3: d0 = 27, b0 = 2)
    assert pid.z[-1, 0] == pytest.approx(-1 / 27, rel=1e-4) and abs(pid.error[-1]) < 1e-5
    with pytest.raises(ModelError, match="law must be 'pid' or 'ladrc'"):
        simulate_sampled(design, 0.01, law="lqr")


def test_refusals_are_one_line(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "dint", DOUBLE_INTEGRATOR)))
    cases = [({"compare": "pid"}, "must be a list of laws"),
             ({"compare": ["pid", "lqr"]}, "'lqr' is not a law to compare"),
             ({"compare": ["pid", "pid"]}, "'pid' is listed twice"),
             ({"ladrc": {"observer_bandwidth": -1}}, "must be positive"),
             ({"ladrc": {"b0": 0}}, "must not be zero"),
             ({"ladrc": {"gain": 1}}, "unknown key 'gain'"),
             ({"ladrc": 3}, "must be a table")]
    for over, message in cases:
        with pytest.raises(ModelError, match=message) as exc:
            simulate(design, **over)
        assert "\n" not in str(exc.value)
    # a triple integrator: r = 3, no PID (ADRC takes it)
    triple = TRIPLE_INTEGRATOR
    d3 = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "triple", triple)))
    with pytest.raises(ModelError, match="compare: pid: the input relative degree is 3"):
        simulate(d3, compare=["pid"])
    assert law_named(d3, scenario_for(d3), "ladrc").tuning["observer_gains"] == \
        pytest.approx([48.0, 864.0, 6912.0, 20736.0])      # (s + 12)⁴: 4·12, 6·144, 4·1728, 12⁴


def test_what_the_chain_does_not_see_is_refused_for_the_pid(tmp_path):
    # x' = v, v' = −x + z + u, z' = −z: y'' = −x + z + u depends on z, outside the chain (x, v),
    # so no PID is tuned on the chain; the ADRC needs only b0 = 1 and takes it
    text = _plant(["x", "v", "z"], {"b": 1.0}, ["v", "-x + z", "-z"], ["0", "b", "0"],
                  ["0", "1", "0"], [-2, -2], "t_final = 1.0")
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "zd", text)))
    with pytest.raises(ModelError, match="compare: pid: the plant's y\\^\\(r\\) depends at the "
                                         "operating point on states outside the output chain"):
        simulate(design, compare=["pid"])
    assert law_named(design, scenario_for(design), "ladrc").tuning["b0"] == 1.0
    # an operating point no input holds: at x0 = (0, 1) the double integrator moves (y' = 1)
    dint = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "dint", DOUBLE_INTEGRATOR)))
    with pytest.raises(ModelError, match=r"the operating point x = \(0, 1\) .* is not an "
                                         "equilibrium"):
        simulate(dint, compare=["ladrc"], x0=[0.0, 1.0])


def test_vector_models_are_refused():
    from conftest import EXAMPLES
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_computed_torque.toml"))
    with pytest.raises(ModelError, match="pid/ladrc need one input and one output"):
        simulate(design, compare=["ladrc"], t_final=0.1)


def test_the_model_file_key_and_the_command(tmp_path, capsys):
    import json
    path = _model(tmp_path, "dint", DOUBLE_INTEGRATOR.replace(
        "[simulation]\n", '[simulation]\ncompare = ["baseline", "pid", "ladrc"]\n'
                          "ladrc = { observer_bandwidth = 15 }\n"))
    out = tmp_path / "s.json"
    assert main(["simulate", str(path), "--json", str(out), "--t-final", "2"]) == 0
    s = json.loads(out.read_text())
    assert s["compare"]["ladrc"]["observer_bandwidth"] == 15.0
    # α alone is always run (the *_without_observer keys): listing it alone adds nothing
    design = dobc_sym.derive(dobc_sym.load_model(path))
    assert "compare" not in simulate(design, compare=["baseline"], t_final=0.5).summary()
    csv = tmp_path / "s.csv"
    assert main(["simulate", str(path), "--csv", str(csv), "--t-final", "2"]) == 0
    header = csv.read_text().splitlines()[0].split(",")
    assert header[-8:] == ["y_pid", "v_pid", "u_pid", "error_pid",
                           "y_ladrc", "v_ladrc", "u_ladrc", "error_ladrc"]
    assert s["compare"]["pid"]["rule"].startswith("the linearised plant's output chain")
    bad = _model(tmp_path, "bad", DOUBLE_INTEGRATOR.replace(
        "[simulation]\n", '[simulation]\ncompare = ["pid", "h_inf"]\n'))
    assert main(["simulate", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "'h_inf' is not a law to compare" in err \
        and "\n" not in err


def test_figure_and_report_show_each_law(tmp_path):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure
    from dobc_sym.plot import SHARED_RATIO, _figure, _nearer_baseline
    from dobc_sym.reporting.document import compared_items
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "dint", DOUBLE_INTEGRATOR)))
    result = simulate(design, compare=["pid", "ladrc"], t_final=2.0)
    fig = _figure(Figure, result, None, 72)
    labels = [t.get_text() for ax in fig.axes if ax.get_legend() for t in
              ax.get_legend().get_texts()]
    # each on the axis whose curve's peak is nearer its own (in ratio): 0.5 is nearer 1 than
    # 0.01 (a factor 2 against 50), 0.02 nearer 0.01 than 1 (2 against 50)
    # (one axis for all when the baseline's and the DOBC's peaks are within SHARED_RATIO)
    peaks = sorted(float(np.max(np.abs(r.error))) for r in (result.with_observer,
                                                            result.without_observer))
    side = {law: "" if peaks[1] <= SHARED_RATIO * peaks[0] else
            " (left axis)" if _nearer_baseline(result.compared[law].run.error,
                                               result.without_observer.error,
                                               result.with_observer.error) else " (right axis)"
            for law in ("pid", "ladrc")}
    assert f"PID{side['pid']}" in labels and f"linear ADRC{side['ladrc']}" in labels
    assert _nearer_baseline(np.array([0.5]), np.array([1.0]), np.array([0.01]))
    assert not _nearer_baseline(np.array([0.02]), np.array([1.0]), np.array([0.01]))
    items = {i.key: i.text for i in compared_items(result.summary())}
    assert set(items) == {"summary.compare.pid", "summary.compare.ladrc"}
    assert "omega_c = 3, omega_o = 12, b0 = 2" in items["summary.compare.ladrc"]


def test_tracking_a_sine_with_and_without_the_reference_chain(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "dint", DOUBLE_INTEGRATOR)))
    from dobc_sym.sim.references import ReferenceDerivativeWarning
    with pytest.warns(ReferenceDerivativeWarning):      # the DOBC's law: yd'' fed, not listed
        result = simulate(design, compare=["pid", "ladrc"], t_final=12.0,
                          references={"yd": "sin(t)"})
    late = result.with_observer.t >= 12.0 - 2 * math.pi      # the last period
    # the ADRC feeds y_d'' = −sin t forward (the reference's derivatives, taken exactly): its
    # error vanishes (the loop's poles −3, −12; e^(−3·5.7)·(a polynomial) < 1e-5)
    assert np.max(np.abs(result.compared["ladrc"].run.error[late])) < 1e-5
    # the PID has none: E/R = (s³ + b0 kd s²)/(s³ + b0 kd s² + b0 kp s + b0 ki) with
    # (s + 3)³ = s³ + 9s² + 27s + 27, at s = j: |−9 − j|/|18 + 26j| = √82/√1000 = 0.28636
    assert np.max(np.abs(result.compared["pid"].run.error[late])) == pytest.approx(
        math.sqrt(82 / 1000), rel=2e-3)


def test_the_figure_puts_each_law_on_the_nearer_axis(duffing):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure
    from dobc_sym.plot import _figure
    # the Fig. 3 load: α alone errs by up to 40/99 = 0.404 m, the DOBC by 4/(5·99) = 0.0081 m
    # (50 times less: two axes); a law whose peak is within a factor 7 of 0.0081 (√50 ≈ 7.1)
    # is nearer the DOBC's in ratio, so on its axis, the right one
    result = simulate(duffing, compare=["pid", "ladrc"])
    labels = {t.get_text() for ax in _figure(Figure, result, None, 72).axes if ax.get_legend()
              for t in ax.get_legend().get_texts()}
    for law, label in (("pid", "PID"), ("ladrc", "linear ADRC")):
        peak = result.summary()["compare"][law]["peak_error"]
        expected = "right" if 0.0081 / 7.1 < peak < 0.0081 * 7.1 else "left"
        assert f"{label} ({expected} axis)" in labels


def test_the_laws_read_the_measured_state(tmp_path):
    # noise on v alone: the ADRC reads only y = h(x + n) = y (n_y = 0); the noise enters it
    # once, through its start on the measured chain (ẑ2(0) = v(0) + n_v(0)), and that offset
    # decays with the linear loop's poles −3 (×2), −12 (×3): after 6 s e^(−18)·(a polynomial)
    # of 0.01, below 1e-6; the PID reads v + n_v through kd = 9/2 at every sample, so its input
    # keeps differing by about 4.5·0.01
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, "dint", DOUBLE_INTEGRATOR)))
    clean = simulate(design, compare=["pid", "ladrc"]).compared
    noisy = simulate(design, compare=["pid", "ladrc"], noise={"v": 0.01}).compared
    assert abs(noisy["ladrc"].run.u[-1] - clean["ladrc"].run.u[-1]) < 1e-6
    last = clean["pid"].run.t >= 5.0
    assert np.max(np.abs(noisy["pid"].run.u - clean["pid"].run.u)[last]) > 1e-2
