"""Measurement noise (#24 item 3): the observer and the controller read x + n, n white Gaussian
noise held at the sample period, seeded; its cost on ŵ and u is reported."""
import math

import numpy as np
import pytest

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.errors import ModelError
from dobc_sym.sim import simulate_batch
from support.integrator import INTEGRATOR, derive_text

# x' = u + w, y = x, p0 = P = 10 (n = 1), alpha = 0 (so the baseline's x never sees the noise)
LINEAR = 'name = "lin"\n' + INTEGRATOR + """\
[controller]
alpha = "0"
[simulation]
t_final = 200.0
dt = 0.01
x0 = [0.0]
noise = { x = 1e-3 }
"""


@pytest.fixture(scope="module")
def linear(tmp_path_factory):
    return derive_text(tmp_path_factory.mktemp("noise"), LINEAR)


@pytest.fixture(scope="module")
def duffing():
    from conftest import EXAMPLES
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


def test_the_noise_on_w_hat_by_hand(linear):
    # ŵ = z + P x_m, z' = -P (z + P x_m) - P u: the noise reaches ŵ through P s/(s + P), a
    # high pass.  Held at Δ = 0.01 (a = e^(-PΔ)), just after each jump ŵ's noise is
    # v_k = a v_(k-1) + P (n_k - n_(k-1)), of variance P² σ² (1 + (1-a)²/(1-a²)) = 2P²σ²/(1+a),
    # and the samples read it there: std = P σ sqrt(2/(1 + e^-0.1)) = 0.0102467
    s = dobc_sym.simulate(linear).summary()["measurement_noise"]
    hand = 10 * 1e-3 * math.sqrt(2 / (1 + math.exp(-0.1)))
    # 20 000 samples: the standard deviation is estimated to about 1 % (1/sqrt(2N) per sample,
    # the samples correlated over 1/(PΔ) = 10 of them)
    assert s["w_hat_std_without_observer"] == pytest.approx(hand, rel=0.03)
    assert s["u_std_without_observer"] == 0.0                  # alpha = 0 reads nothing
    assert s["u_std_with_observer"] == pytest.approx(s["w_hat_std_with_observer"])  # u = -ŵ
    assert s["std"] == {"x": 1e-3} and s["seed"] == 0 and s["hold_period"] == 0.01
    assert s["window"] == [pytest.approx(math.log(50) / 10), 200.0]


def test_the_noise_scales_linearly_and_is_seeded(linear):
    one = dobc_sym.simulate(linear, t_final=20.0).summary()["measurement_noise"]
    two = dobc_sym.simulate(linear, t_final=20.0, noise={"x": 2e-3}).summary()[
        "measurement_noise"]
    # a linear loop: twice the noise, twice its effect on ŵ and u (to the integration's 1e-8)
    for key in ("w_hat_std_with_observer", "u_std_with_observer", "w_hat_std_without_observer"):
        assert two[key] == pytest.approx(2 * one[key], rel=1e-6)
    again = dobc_sym.simulate(linear, t_final=20.0).summary()["measurement_noise"]
    other = dobc_sym.simulate(linear, t_final=20.0, seed=1).summary()["measurement_noise"]
    assert again == one and other["w_hat_std_with_observer"] != one["w_hat_std_with_observer"]


def test_zero_noise_is_todays_run_exactly(duffing):
    plain = dobc_sym.simulate(duffing, t_final=5.0)
    zero = dobc_sym.simulate(duffing, t_final=5.0, noise={"x1": 0.0})
    for a, b in ((plain.with_observer, zero.with_observer),
                 (plain.without_observer, zero.without_observer)):
        for k in ("x", "z", "w_hat", "u", "error"):
            assert np.array_equal(getattr(a, k), getattr(b, k))
    assert plain.summary() == zero.summary() and "measurement_noise" not in plain.summary()


def test_noise_moves_what_the_loop_reads_not_the_plant(duffing):
    run = dobc_sym.simulate(duffing, t_final=5.0, noise={"x1": 1e-4})
    clean = dobc_sym.simulate(duffing, t_final=5.0)
    # the truth still starts at x0, and differs only through the noisy input
    assert np.array_equal(run.with_observer.x[0], clean.with_observer.x[0])
    assert not np.array_equal(run.with_observer.u, clean.with_observer.u)
    s = run.summary()["measurement_noise"]
    assert s["w_hat_std_with_observer"] > 0 and s["u_std_without_observer"] > 0


def test_sampled_run_reads_the_noise(linear):
    clean = dobc_sym.simulate_sampled(linear, 0.01, t_final=20.0, noise={})
    one = dobc_sym.simulate_sampled(linear, 0.01, t_final=20.0)
    two = dobc_sym.simulate_sampled(linear, 0.01, t_final=20.0, noise={"x": 2e-3})
    d1, d2 = one.w_hat - clean.w_hat, two.w_hat - clean.w_hat
    assert np.std(d1) > 0 and np.allclose(d2, 2 * d1, rtol=1e-6, atol=1e-12)


def test_monte_carlo_runs_with_the_noise(linear):
    spread = simulate_batch(linear, np.zeros((2, 0)), t_final=20.0, progress=False).spread()
    clean = simulate_batch(linear, np.zeros((2, 0)), t_final=20.0, noise={}, progress=False
                           ).spread()
    assert spread["with_observer"]["peak_estimation_error"]["max"] > 1e-3 > \
        clean["with_observer"]["peak_estimation_error"]["max"]


@pytest.mark.parametrize("noise, words", [
    ({"y": 1e-3}, "'y' is not a measured signal (the observer and the controller read the "
                  "states: x)"),
    ({"x": -1.0}, "the standard deviation of x must not be negative"),
    ({"x": float("inf")}, "must be finite"),
    ([1e-3], "must be a table: measured state = standard deviation"),
])
def test_bad_noise_is_a_one_line_error(linear, noise, words):
    with pytest.raises(ModelError, match=words.replace("(", r"\(").replace(")", r"\)")):
        dobc_sym.simulate(linear, noise=noise)


def test_bad_noise_in_the_file_exits_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(LINEAR.replace("noise = { x = 1e-3 }", "noise = { x = -1e-3 }"))
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulation.noise" in err and "negative" in err
