"""The figures of a run and their windows (#24 item 5), on a loop whose answer is known in
closed form: x' = u + w, y = x, alpha = -2 (x - r), r = 0, x0 = 1, w = 0.  The error is
e = e^(-2t); the observer (p0 = 10, n = 1) sees no disturbance, so ŵ = 0 and both runs agree."""
import math

import numpy as np
import pytest

import dobc_sym
from dobc_sym.sim import parameter_samples, simulate_batch
from dobc_sym.sim.metrics import settling_multiple
from support.integrator import INTEGRATOR, derive_text

FIRST_ORDER = 'name = "first"\n' + INTEGRATOR + """\
[parameters]
k = 2.0
[controller]
references = ["r"]
alpha = "-k*(x - r)"
[simulation]
t_final = 10.0
dt = 0.001
x0 = [1.0]
references = { r = "0" }
[simulation.disturbance]
expression = "0"
"""


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    return derive_text(tmp_path_factory.mktemp("metrics"), FIRST_ORDER)


def test_the_settling_multiples_by_hand():
    # e^-s = 0.02: s = ln 50; (1 + s) e^-s = 0.02 at s = 5.8339 (6.8339 * 0.0029268 = 0.0200)
    assert settling_multiple(1) == pytest.approx(math.log(50), rel=1e-12)
    assert settling_multiple(2) == pytest.approx(5.8339, rel=1e-4)
    assert (1 + 5.8339) * math.exp(-5.8339) == pytest.approx(0.02, rel=1e-4)


def test_figures_of_a_first_order_loop_by_hand(first):
    s = dobc_sym.simulate(first).summary()
    rule = s["settle_time_rule"]
    # modes: the loop's pole -2 and the observer's -10: the slowest, -2, alone: T = ln(50)/2
    T = math.log(50) / 2
    assert rule["closed_loop_poles"] == [[pytest.approx(-2.0), 0.0]]
    assert (rule["observer_rate"], rule["slowest_rate"], rule["slowest_multiplicity"]) == (
        10.0, pytest.approx(2.0), 1)
    assert s["settle_time"] == pytest.approx(T, rel=1e-12)
    for which in ("with_observer", "without_observer"):
        assert s[f"peak_error_{which}"] == pytest.approx(1.0)           # the start
        # the first sample at t >= T is within dt = 1 ms of it: e^(-2T) = 0.02 to 0.2 %
        assert s[f"peak_error_after_settle_{which}"] == pytest.approx(0.02, rel=3e-3)
        # int_T^10 e^-2t dt = (0.02 - e^-20)/2, int e^-4t dt = (0.0004 - e^-40)/4
        assert s[f"iae_after_settle_{which}"] == pytest.approx(0.01, rel=3e-3)
        assert s[f"ise_after_settle_{which}"] == pytest.approx(1e-4, rel=5e-3)
        # the last tenth [9, 10]: e^-18
        assert s[f"steady_state_error_{which}"] == pytest.approx(math.exp(-18), rel=1e-3)
        assert s[f"peak_input_{which}"] == pytest.approx(2.0)            # |alpha(x0)| = k
    w = s["windows"]
    assert w["peak_error"] == [0.0, 10.0] and w["final_error"] == [10.0, 10.0]
    assert w["iae_after_settle"] == w["peak_error_after_settle"] == [pytest.approx(T), 10.0]
    assert w["steady_state_error"] == [9.0, 10.0]
    assert w["peak_estimation_error"] == [0.5, 10.0]                     # 5/(|p0| n0)
    assert w["peak_input"] == [0.0, 10.0]


def test_a_double_mode_settles_later(tmp_path):
    # k = 10 makes the loop's pole -10, the observer's rate: one mode repeated twice, settled
    # when (1 + 10 t) e^(-10 t) = 0.02
    d = derive_text(tmp_path, FIRST_ORDER.replace("k = 2.0", "k = 10.0"))
    s = dobc_sym.simulate(d).summary()
    assert s["settle_time_rule"]["slowest_multiplicity"] == 2
    assert s["settle_time"] == pytest.approx(settling_multiple(2) / 10, rel=1e-9)


def test_a_transient_longer_than_the_run_leaves_the_figures_null(first):
    s = dobc_sym.simulate(first, t_final=1.5).summary()            # T = 1.956 > 1.5
    assert s["settle_time"] > 1.5
    for key in ("peak_error_after_settle", "rms_error_after_settle", "iae_after_settle",
                "steady_state_error"):
        assert s[f"{key}_with_observer"] is None
        assert s["windows"][key] is None
    assert s["peak_error_with_observer"] == pytest.approx(1.0)


def test_a_given_settle_time_is_said_so(first):
    s = dobc_sym.simulate(first, settle_time=5.0).summary()
    assert s["settle_time"] == 5.0 and "given" in s["settle_time_rule"]["source"]
    assert s["iae_after_settle_with_observer"] == pytest.approx(math.exp(-10) / 2, rel=3e-3)


def test_monte_carlo_uses_the_same_windows(first):
    single = dobc_sym.simulate(first).summary()
    # two nominal runs (k, a controller gain, is no plant parameter to spread: #23 item 3)
    spread = simulate_batch(first, parameter_samples(first, 2, {}), progress=False
                            ).spread()
    assert spread["settle_time"] == single["settle_time"]
    assert spread["windows"]["iae_after_settle"] == single["windows"]["iae_after_settle"]
    assert spread["with_observer"]["iae_after_settle"]["max"] == pytest.approx(
        single["iae_after_settle_with_observer"], rel=1e-6)

