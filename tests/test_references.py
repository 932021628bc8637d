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

# th'' = -a sin th + b u + w, tracked with poles (-2, -2): c0 = 4, c1 = 4; only theta_ref listed
PENDULUM = """\
name = "pend"
states = ["th", "om"]
[parameters]
a = 9.81
b = 2.0
[dynamics]
f = ["om", "-a*sin(th)"]
g1 = ["0", "b"]
g2 = ["0", "1"]
h = "th"
[observer]
p0 = 10
[controller]
kind = "feedback_linearization"
poles = [-2, -2]
references = ["theta_ref"]
[simulation]
t_final = 10.0
dt = 0.01
x0 = [0.0, 0.5]
references = { theta_ref = "0.5*sin(t)" }
[simulation.disturbance]
expression = "0.3"
"""


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "pend.toml"
    path.write_text(PENDULUM)
    return dobc_sym.derive(dobc_sym.load_model(path))


def test_the_law_gets_the_exact_derivatives_the_model_does_not_list(pendulum):
    # the missing terms: Δv = c1·yd' + yd'' = 4·0.5 cos t − 0.5 sin t
    (base, dv, names), = missing_terms(pendulum, scenario_for(pendulum))
    assert (base, names) == ("theta_ref", ["theta_ref_dot", "theta_ref_ddot"])
    t = next(iter(dv.free_symbols))
    assert float(dv.subs(t, 0.7)) == pytest.approx(2 * np.cos(0.7) - 0.5 * np.sin(0.7))
    with pytest.warns(ReferenceDerivativeWarning, match="theta_ref_dot, theta_ref_ddot of "
                                                        "theta_ref"):
        s = dobc_sym.simulate(pendulum).summary()
    # with exact derivatives e = th − yd obeys e'' + 4e' + 4e = w − ŵ from e(0) = e'(0) = 0:
    # the observer (|p0| n0 = 10) removes w = 0.3, so e -> 0.  Taken as 0 (before), the
    # forcing −(yd'' + c1 yd') = 0.5 sin t − 2 cos t left a steady amplitude of
    # 0.5·√17/|4 − 1 + 4j| = 0.412 rad.
    assert s["final_error_with_observer"] < 1e-6
    # without the observer the constant load stays: e_ss = w/c0 = 0.3/4 (the sine is tracked)
    assert s["final_error_without_observer"] == pytest.approx(0.075, rel=1e-4)


def test_derivatives_listed_and_given_by_hand_give_the_same_run(pendulum, tmp_path):
    listed = tmp_path / "listed.toml"
    listed.write_text(PENDULUM.replace('references = ["theta_ref"]', 'references = ["theta_ref",'
                                       ' "theta_ref_dot", "theta_ref_ddot"]'))
    d = dobc_sym.derive(dobc_sym.load_model(listed))
    assert missing_terms(d, scenario_for(d)) == []
    by_hand = dobc_sym.simulate(d, references={"theta_ref": "0.5*sin(t)",
                                               "theta_ref_dot": "0.5*cos(t)",
                                               "theta_ref_ddot": "-0.5*sin(t)"})
    with pytest.warns(ReferenceDerivativeWarning):
        derived = dobc_sym.simulate(pendulum)
    assert np.max(np.abs(derived.with_observer.x - by_hand.with_observer.x)) < 1e-8
    assert np.max(np.abs(derived.without_observer.u - by_hand.without_observer.u)) < 1e-7


def test_sampled_run_gets_them_too(pendulum):
    with pytest.warns(ReferenceDerivativeWarning):
        run = dobc_sym.simulate_sampled(pendulum, 0.01)
    # zero-order hold at 10 ms lags the sine by about dt/2: the error stays at the order of
    # 0.5·dt·|yd'| ~ 2.5e-3 rad, far below the 0.412 rad of the derivatives taken as 0
    assert np.max(np.abs(run.error[500:])) < 0.01


def test_a_constant_reference_adds_nothing(pendulum):
    s = scenario_for(pendulum, None, {"references": {"theta_ref": "0.2"}})
    assert missing_terms(pendulum, s) == []


def test_a_table_reference_is_refused_with_the_reason(pendulum, tmp_path, capsys):
    with pytest.raises(ModelError, match=re.escape("a reference is an expression of t, not a "
                                                   "table: a tracking law needs its derivatives")):
        scenario_for(pendulum, None, {"references": {"theta_ref": {"t": [0, 1]}}})
    path = tmp_path / "table.toml"
    path.write_text(PENDULUM.replace('{ theta_ref = "0.5*sin(t)" }',
                                     '{ theta_ref = [0.0, 1.0] }'))
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulation.references.theta_ref" in err and "table" in err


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
