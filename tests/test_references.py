"""A feedback-linearising law's reference derivatives when the model lists none (#24 item 1):
the simulation differentiates the expression reference itself, never a silent zero, and says
so; a table reference is refused with the reason."""
import re

import numpy as np
import pytest

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.errors import ModelError
from dobc_sym.sim.references import ReferenceDerivativeWarning, missing_terms
from dobc_sym.sim.scenario import scenario_for
from support.integrator import derive_text
from test_scenario import PENDULUM as LISTED

# test_scenario's pendulum (th'' = -g/l sin th - b om + (u + w)/(m l^2), poles (-3, -3): c0 = 9,
# c1 = 6, p0 = 10, yd = 0.5 sin t, x0 = (0, 0.5), a 1 N m step load at 4 s) with only yd listed
PENDULUM = LISTED.replace('references = ["yd", "yd_dot", "yd_ddot"]', 'references = ["yd"]')
assert PENDULUM != LISTED


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    return derive_text(tmp_path_factory.mktemp("ref"), PENDULUM, "pend.toml")


def test_the_law_gets_the_exact_derivatives_the_model_does_not_list(pendulum):
    # the missing terms: Δv = c1·yd' + yd'' = 6·0.5 cos t − 0.5 sin t
    (base, dv, names), = missing_terms(pendulum, scenario_for(pendulum))
    assert (base, names) == ("yd", ["yd_dot", "yd_ddot"])
    t = next(iter(dv.free_symbols))
    assert float(dv.subs(t, 0.7)) == pytest.approx(3 * np.cos(0.7) - 0.5 * np.sin(0.7))
    with pytest.warns(ReferenceDerivativeWarning, match="yd_dot, yd_ddot of yd"):
        s = dobc_sym.simulate(pendulum).summary()
    # with exact derivatives e = th − yd obeys e'' + 6e' + 9e = (w − ŵ)/(m l²) from
    # e(0) = e'(0) = 0: the observer (|p0| n0 = 10) removes the step, so e -> 0.  Taken as 0
    # (before), the error kept an amplitude of 0.5·|−1 + 6j|/|8 + 6j| = 0.304 rad (test_scenario)
    assert s["final_error_with_observer"] < 1e-6
    # without the observer the 1 N m load stays: e_ss = w/(m l² c0) = 1/9 (the sine is tracked)
    assert s["final_error_without_observer"] == pytest.approx(1 / 9, rel=1e-4)


def test_derivatives_listed_and_given_by_hand_give_the_same_run(pendulum, tmp_path):
    d = derive_text(tmp_path, LISTED)
    assert missing_terms(d, scenario_for(d)) == []
    by_hand = dobc_sym.simulate(d, references={"yd": "0.5*sin(t)", "yd_dot": "0.5*cos(t)",
                                               "yd_ddot": "-0.5*sin(t)"})
    with pytest.warns(ReferenceDerivativeWarning):
        derived = dobc_sym.simulate(pendulum)
    # the same law written two ways: equal to the integrator's tolerance (rtol 1e-8; the step
    # load at 4 s restarts its steps), far below the 0.3 rad the derivatives taken as 0 cost
    assert np.max(np.abs(derived.with_observer.x - by_hand.with_observer.x)) < 1e-6
    assert np.max(np.abs(derived.without_observer.u - by_hand.without_observer.u)) < 1e-5


def test_sampled_run_gets_them_too(pendulum):
    with pytest.warns(ReferenceDerivativeWarning):
        run = dobc_sym.simulate_sampled(pendulum, 0.01)
    # zero-order hold at 10 ms lags the sine by about dt/2: the error stays at the order of
    # 0.5·dt·|yd'| ~ 2.5e-3 rad, far below the 0.412 rad of the derivatives taken as 0
    assert np.max(np.abs(run.error[500:])) < 0.01


def test_a_constant_reference_adds_nothing(pendulum):
    s = scenario_for(pendulum, None, {"references": {"yd": "0.2"}})
    assert missing_terms(pendulum, s) == []


def test_a_table_reference_is_refused_with_the_reason(pendulum, tmp_path, capsys):
    with pytest.raises(ModelError, match=re.escape("a reference is an expression of t, not a "
                                                   "table: a tracking law needs its derivatives")):
        scenario_for(pendulum, None, {"references": {"yd": {"t": [0, 1]}}})
    path = tmp_path / "table.toml"
    path.write_text(PENDULUM.replace('{ yd = "0.5*sin(t)" }', '{ yd = [0.0, 1.0] }'))
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulation.references.yd" in err and "table" in err


def test_a_vector_law_gets_them_through_the_decoupling_matrix():
    # computed torque on the two-link arm: α = A(x)⁻¹(v − b), Δα = A(x)⁻¹ Δv; with the exact
    # derivatives each joint error obeys e'' + c1 e' + c0 e = (what ŵ misses) -> 0
    from conftest import EXAMPLES
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_computed_torque.toml"))
    with pytest.warns(ReferenceDerivativeWarning, match="yd_1_dot, yd_1_ddot of yd_1; "
                                                        "yd_2_dot, yd_2_ddot of yd_2"):
        s = dobc_sym.simulate(d, references={"yd_1": "0.5*sin(t)", "yd_2": "0.3*cos(t)"},
                              x0=[0.0, 0.3, 0.5, 0.0]).summary()
    assert max(s["final_error_with_observer"]) < 1e-6
