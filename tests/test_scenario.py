"""The scenario of a simulation: the overrides of simulate() take the [simulation] table's forms
and are validated like it (errors name the argument); the grid size is checked before anything
is allocated (#12 item 10, #13 item 4)."""
import re

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.errors import ModelError
from dobc_sym.sim import DEFAULT_MAX_SAMPLES, Disturbance, simulate
from dobc_sym.sim.scenario import Scenario, check_size, scenario_for


@pytest.fixture(scope="module")
def duffing():
    from conftest import EXAMPLES
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


def test_overrides_take_the_tables_forms(duffing):
    t = sp.Symbol("t")                        # not the real=True symbol of the parser: by name
    s = scenario_for(duffing, None, {"references": {"yd": "0.1*t"}, "x0": np.array([0.1, 0]),
                                     "disturbance": {"t": [0, 1], "w": [0, 2]},
                                     "t_final": 3, "dt": np.float64(0.5)})
    assert s.t_final == 3.0 and s.dt == 0.5 and s.x0 == (0.1, 0.0)
    assert str(s.references[0]) == "t/10" and s.references[0].free_symbols <= {
        sp.Symbol("t", real=True)}
    assert (s.disturbance.table_t, s.disturbance.table_w) == ((0.0, 1.0), (0.0, 2.0))
    assert scenario_for(duffing, None, {"disturbance": 2 * sp.sin(t)}).disturbance.expression \
        == 2 * sp.sin(sp.Symbol("t", real=True))
    assert scenario_for(duffing, None, {"disturbance": "m*t"}).disturbance.expression \
        == next(iter(duffing.system.parameters)) * sp.Symbol("t", real=True)
    # the table's piecewise-linear load, passed as a dict, gives the table's own run
    run = simulate(duffing, t_final=2.0, disturbance={"t": [0.0, 10.0], "w": [0.0, 40.0]})
    assert np.allclose(run.with_observer.w, 4.0 * run.with_observer.t)


@pytest.mark.parametrize("overrides, words", [
    ({"references": ["0"]}, "references=: must be a table: reference name = expression of t"),
    ({"references": {"r": "0"}}, "references=: 'r' is not a reference of the controller "
                                 "(references: yd)"),
    ({"disturbance": {"t": [0, 1], "w": [0]}}, "disturbance=: t has 2 entries and w 1"),
    ({"disturbance": {"t": [0, 1], "w": [0, "a"]}}, "disturbance['w'][1] must be a number"),
    ({"disturbance": {"t": [1, 0], "w": [0, 1]}}, "disturbance['t']: t is not increasing"),
    ({"disturbance": {"noise_std": -1}}, "disturbance['noise_std']: must not be negative"),
    ({"disturbance": [0, 1]}, "disturbance=: must be a table (t, w) or (expression)"),
    ({"disturbance": "gamma(t)"}, "disturbance=: "),   # not a function of the table
    ({"x0": [0.0]}, "x0=: has 1 entries, expected 2 (one per state)"),
    ({"x0": "0,0"}, "x0=: must be a list of 2 numbers"),
    ({"t_final": -1}, "t_final=: must be positive, not -1"),
    ({"dt": "0.1"}, "dt= must be a number, not str"),
    ({"t_fnal": 2}, "unknown argument t_fnal= (known: t_final, x0, dt, references,"),
])
def test_bad_overrides_are_one_line_model_errors_naming_the_argument(duffing, overrides, words):
    with pytest.raises(ModelError) as exc:
        simulate(duffing, **overrides)
    text = str(exc.value)
    assert words in text and "\n" not in text and "simulation." not in text
    assert duffing.system.source not in text      # an argument, not the file


def test_unknown_name_in_an_override(duffing):
    with pytest.raises(ModelError, match=r"references\['yd'\]: unknown name 'q'"):
        simulate(duffing, references={"yd": "0.1*q"})


def test_the_grid_is_checked_before_anything_is_allocated(duffing):
    # 1e9 s at 1e-6 s would be 1e15 samples (8 PB a column): refused at once
    with pytest.raises(ModelError, match=r"t_final/dt = 1e\+09/1e-06 gives 1e\+15 samples, "
                                         r"more than the limit of 200000"):
        simulate(duffing, t_final=1e9, dt=1e-6)
    with pytest.raises(ModelError, match="more than the limit of 2000 "):
        simulate(duffing, max_samples=2000)              # 30 s at 0.01: 3001 samples
    assert DEFAULT_MAX_SAMPLES == 200_000
    assert check_size(Scenario(t_final=30.0, dt=0.01), 3001) == 3001
    with pytest.raises(ModelError, match="t_final/noise_dt = 30/1e-06"):
        check_size(Scenario(t_final=30.0, dt=0.01, disturbance=Disturbance(
            noise_std=1.0, noise_dt=1e-6)), 10_000)
    with pytest.raises(ModelError, match="inf samples"):
        check_size(Scenario(t_final=1e308, dt=1e-308), 10_000)
    with pytest.raises(ModelError, match="max_samples must be an integer"):
        check_size(Scenario(), 1.5e6)
    from dobc_sym.sim import simulate_sampled
    with pytest.raises(ModelError, match=r"t_final/dt = 30/1e-05 gives 3e\+06"):
        simulate_sampled(duffing, 1e-5)


@pytest.mark.parametrize("text, args, words", [
    ("t_final = 30.0", [], "gives 1e+08 samples, more than the limit of 200000"),
    ("", ["--max-samples", "1000"], "gives 3001 samples, more than the limit of 1000"),
    ("", ["--t-final", "1e9", "--dt", "1e-6"], "gives 1e+15 samples"),
    ("", ["--monte-carlo", "100000000"], "100000000 runs are more than the limit of 10000"),
    ("", ["--monte-carlo", "20", "--max-runs", "10"], "20 runs are more than the limit of 10"),
    ("", ["--settle-time", "40"], "--settle-time must be in [0, t_final = 30)"),
    ("", ["--max-samples", "0"], "--max-samples must be a positive number"),
])
def test_cli_limits_exit_2_before_work(write_model, tmp_path, capsys, duffing_path, text, args,
                                       words):
    model = duffing_path.read_text()
    path = write_model(model.replace("t_final = 30.0", "t_final = 1e6") if text else model)
    js = tmp_path / "o.json"
    assert main(["simulate", str(path), "--json", str(js), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and words in err and err.count("\n") == 1
    assert not js.exists()


def test_cli_raised_limit_runs(tmp_path, capsys, duffing_path):
    js = tmp_path / "o.json"
    assert main(["simulate", str(duffing_path), "--t-final", "3", "--dt", "1e-4",
                 "--max-samples", "40000", "--json", str(js)]) == 0
    assert '"samples": 30001' in js.read_text()


PENDULUM = """\
name = "pendulum"
states = ["th", "om"]
input = "u"
disturbance = "w"

[parameters]
g = 9.81
l = 1.0
m = 1.0
b = 0.2

[dynamics]
f = ["om", "-g/l*sin(th) - b*om"]
g1 = ["0", "1/(m*l**2)"]
g2 = ["0", "1/(m*l**2)"]
h = "th"

[observer]
p0 = 10.0

[controller]
kind = "feedback_linearization"
poles = [-3, -3]
references = ["yd", "yd_dot", "yd_ddot"]

[simulation]
t_final = 10.0
dt = 0.01
x0 = [0.0, 0.5]
references = { yd = "0.5*sin(t)" }

[simulation.disturbance]
t = [0.0, 4.0, 4.001, 10.0]
w = [0.0, 0.0, 1.0, 1.0]
"""


def test_reference_derivatives_not_given_are_the_references_own(write_model):
    # (#20 item 1) alpha = m l^2 (yd'' - 6 (om - yd') - 9 (th - yd) + g/l sin th + b om): with
    # x0 = (yd(0), yd'(0)) = (0, 0.5) the error e = th - yd obeys e'' + 6 e' + 9 e = 0 from
    # e(0) = e'(0) = 0 until the step load at 4 s, which the observer removes: e -> 0.  With the
    # derivatives taken as 0 (the old default) th'' + 6 th' + 9 th = 9 yd instead: at s = j the
    # error yd - th is (1 - 9/(8 + 6j)) yd, an amplitude of |-1 + 6j|/|8 + 6j| * 0.5 = 0.304 rad.
    model = dobc_sym.load_model(write_model(PENDULUM))
    d = dobc_sym.derive(model)
    s = scenario_for(d)
    t = sp.Symbol("t", real=True)
    assert s.references == (sp.sin(t) / 2, sp.cos(t) / 2, -sp.sin(t) / 2)
    derived = simulate(d)
    by_hand = simulate(d, references={"yd": "0.5*sin(t)", "yd_dot": "0.5*cos(t)",
                                      "yd_ddot": "-0.5*sin(t)"})
    assert np.max(np.abs(derived.with_observer.x - by_hand.with_observer.x)) < 1e-9
    assert derived.summary()["final_error_with_observer"] < 1e-4
    assert simulate(d, references={"yd": "0.5*sin(t)", "yd_dot": "0", "yd_ddot": "0"}
                    ).summary()["peak_error_after_settle_with_observer"] == pytest.approx(
                        0.5 * 37**0.5 / 10, rel=0.02)


def test_a_reference_that_cannot_be_derived_is_an_error(write_model):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(PENDULUM)))
    t = sp.Symbol("t", real=True)
    # from the nearest one given: yd_ddot = d/dt yd_dot, not d^2/dt^2 yd
    s = scenario_for(d, None, {"references": {"yd": "sin(t)", "yd_dot": "2*t"}})
    assert s.references == (sp.sin(t), 2 * t, sp.Integer(2))
    assert scenario_for(d, None, {"references": {}}).references == (0, 0, 0)
    cases = [({"yd_dot": "1"}, "gives yd_dot but not yd: give yd"),
             ({"yd": "sign(t - 1)"}, "yd_dot is not given, and the derivative of yd = sign(t - 1)"),
             ({"yd": [0.0, 1.0]}, "expected an expression string, not list")]
    for refs, words in cases:
        with pytest.raises(ModelError, match=re.escape(words)):
            scenario_for(d, None, {"references": refs})
    path = write_model(PENDULUM.replace('yd = "0.5*sin(t)"', 'yd = [0.0, 0.5]'))
    assert main(["simulate", str(path)]) == 2
