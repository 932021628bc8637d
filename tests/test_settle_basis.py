"""The default settle time says when it cannot account for a mode the output sees (#31 item 2).

A saturated double integrator: x1'' = -x1^3 + u + w, y = x1, the feedback-linearising law with
poles -2, -2 toward yd = 1 from x0 = 0 asks v = 4 (yd - x1) - 4 x2 = 4 while |u| <= 1.5, so at
x0 the applied u is constant: the loop linearises to A = [[0, 1], [0, 0]] (-3 x1^2 = 0), poles
0, 0, both seen by y = x1 (C = [1, 0], CA = [0, 1]).  The default settle time then comes from
the observer alone: ln(50)/(p0 n0) = 3.912/10 = 0.391 s, long before x1 gets near 1.
"""
import json
import math
import warnings

import numpy as np
import pytest

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.sim import SettleTimeWarning
from dobc_sym.sim.metrics import output_modes, settling_multiple

SATURATED = """\
name = "saturated"
states = ["x1", "x2"]
[dynamics]
f = ["x2", "-x1**3"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = "x1"
[observer]
p0 = 10.0
disturbance_rate = 2.0
[controller]
kind = "feedback_linearization"
poles = [-2, -2]
references = ["yd"]
u_min = -1.5
u_max = 1.5
[simulation]
t_final = 6.0
dt = 0.01
x0 = [0.0, 0.0]
references = { yd = "1" }
"""
#: x3' = x1 added: an integrator y = x1 does not see (a zero dynamics' mode at 0), no limits:
#: poles -2, -2 (seen) and 0 (not seen)
HIDDEN = SATURATED.replace('states = ["x1", "x2"]', 'states = ["x1", "x2", "x3"]').replace(
    'f = ["x2", "-x1**3"]', 'f = ["x2", "-x1**3", "x1"]').replace(
    'g1 = ["0", "1"]', 'g1 = ["0", "1", "0"]').replace(
    'g2 = ["0", "1"]', 'g2 = ["0", "1", "0"]').replace("u_min = -1.5\nu_max = 1.5\n", "").replace(
    "x0 = [0.0, 0.0]", "x0 = [0.0, 0.0, 0.0]")


def test_the_modes_the_output_sees_by_hand():
    a = np.array([[0.0, 1.0, 0.0], [-4.0, -4.0, 0.0], [1.0, 0.0, 0.0]])
    # y = x1: x3 (eigenvalue 0) is unobservable, the seen modes are the double pole -2
    assert np.allclose(np.sort_complex(output_modes(a, np.array([[1.0, 0.0, 0.0]]))), [-2, -2])
    # y = x3 sees all three: 0, -2, -2
    assert np.allclose(np.sort_complex(output_modes(a, np.array([[0.0, 0.0, 1.0]]))),
                       [-2, -2, 0])
    assert output_modes(a, np.zeros((1, 3))).size == 0


def test_a_saturated_start_warns_and_says_its_basis(write_model, tmp_path, capsys):
    path, out = write_model(SATURATED), tmp_path / "s.json"
    assert main(["simulate", str(path), "--json", str(out)]) == 0
    err = capsys.readouterr().err
    rule = json.loads(out.read_text())["settle_time_rule"]
    assert rule["closed_loop_poles"] == [[0.0, 0.0], [0.0, 0.0]] and rule["not_decaying"] == 2
    assert rule["settle_time"] == pytest.approx(math.log(50) / 10, rel=1e-12)    # 0.391 s
    assert rule["incomplete"].startswith("2 modes of the baseline loop linearised at x0 that "
                                         "the output sees do not decay (poles 0, 0")
    assert "--settle-time" in rule["incomplete"]
    lines = [ln for ln in err.splitlines() if "settle time" in ln]
    assert len(lines) == 1 and lines[0].startswith(f"warning: {path}: the default settle "
                                                   "time 0.391 s: 2 modes")
    # given, nothing is incomplete and nothing warns
    assert main(["simulate", str(path), "--json", str(out), "--settle-time", "4"]) == 0
    assert "settle time" not in capsys.readouterr().err
    assert "incomplete" not in json.loads(out.read_text())["settle_time_rule"]


def test_a_batch_warns_once_and_says_it_too(write_model, capsys):
    path = write_model(SATURATED)
    assert main(["simulate", str(path), "--monte-carlo", "2", "--jobs", "1"]) == 0
    out, err = capsys.readouterr()
    assert sum("settle time" in ln for ln in err.splitlines()) == 1   # the run's and batch's
    assert json.loads(out)["monte_carlo"]["settle_time_incomplete"].startswith("2 modes")


def test_a_mode_the_output_does_not_see_leaves_the_rule_complete(write_model):
    design = dobc_sym.derive(dobc_sym.load_model(write_model(HIDDEN)))
    with warnings.catch_warnings():
        warnings.simplefilter("error", SettleTimeWarning)
        s = dobc_sym.simulate(design).summary()
    rule = s["settle_time_rule"]
    assert rule["not_decaying"] == 1 and "incomplete" not in rule
    # the double pole -2 is the slowest: (1 + s) e^-s = 0.02 at s = 5.834, over 2
    assert rule["slowest_multiplicity"] == 2
    assert s["settle_time"] == pytest.approx(settling_multiple(2) / 2, rel=1e-9)
    with pytest.warns(SettleTimeWarning, match="the default settle time 0.391 s"):
        dobc_sym.simulate(dobc_sym.derive(dobc_sym.load_model(write_model(SATURATED))))
