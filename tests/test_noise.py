"""Measurement noise (#24 item 3): the observer and the controller read x + n, n white Gaussian
noise held at the sample period, seeded; its cost on ŵ and u is reported."""
import json
import math
import os
from pathlib import Path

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


def test_each_monte_carlo_run_draws_its_own_noise(linear):
    # Two runs of the same plant (no parameter): before #24's leftover 1 they read the same
    # noise, so their measures were equal to the last digit.  ŵ's noise has a standard
    # deviation of P σ sqrt(2/(1 + e^-0.1)) = 0.0102 (test_the_noise_on_w_hat_by_hand), and
    # w = 0: once settled the estimation error is that noise, whose peak over ~500 samples
    # (1000, correlated over 10) lies between 2 and 6 standard deviations.
    kw = dict(t_final=10.0, progress=False)
    one = simulate_batch(linear, np.zeros((4, 0)), jobs=1, **kw)
    peaks = one.measures["dobc"]["peak_estimation_error"]
    sigma = 10 * 1e-3 * math.sqrt(2 / (1 + math.exp(-0.1)))
    assert len(set(map(float, peaks))) == 4
    assert all(2 * sigma < v < 6 * sigma for v in peaks)
    again = simulate_batch(linear, np.zeros((4, 0)), jobs=1, **kw)
    two = simulate_batch(linear, np.zeros((4, 0)), jobs=2, **kw)
    for other in (again, two):
        assert np.array_equal(other.measures["dobc"]["peak_estimation_error"], peaks)
    seeded = simulate_batch(linear, np.zeros((4, 0)), jobs=1, seed=1, **kw)
    assert not np.array_equal(seeded.measures["dobc"]["peak_estimation_error"], peaks)


# the loop above with f = x² from x(0) = 1 over 2 s
ESCAPE = (LINEAR.replace('name = "lin"', 'name = "esc"').replace('f = ["0"]', 'f = ["x**2"]')
          .replace("t_final = 200.0", "t_final = 2.0").replace("x0 = [0.0]", "x0 = [1.0]"))


def test_a_noisy_run_that_escapes_is_reported_diverged_where_it_stopped(tmp_path):
    # x' = x² from x(0) = 1 (alpha = 0 reads no noise): x = 1/(1 − t) escapes at t = 1.  The
    # noisy run integrates interval by interval (noise.reached): the samples before t = 1 are
    # the run (x(0.98) = 50, x(0.99) = 100), from t = 1 on NaN; both loops are said to have
    # diverged (the DOBC's u = −ŵ does not cancel x², the model's f).
    from dobc_sym.sim import DivergenceWarning
    design = derive_text(tmp_path, ESCAPE)
    with pytest.warns(DivergenceWarning, match="diverged: its integration failed"):
        r = dobc_sym.simulate(design)
    s = r.summary()
    assert s["diverged_without_observer"] is True and s["diverged_with_observer"] is True
    x = r.without_observer.x[:, 0]
    k = int(np.isfinite(x).sum())
    assert r.without_observer.t[k - 1] == pytest.approx(0.99) and np.isnan(x[k:]).all()
    assert x[k - 2:k] == pytest.approx([50.0, 100.0], rel=1e-3)
    noisy = s["measurement_noise"]
    assert noisy["std"] == {"x": 1e-3} and noisy["w_hat_std_with_observer"] is None
    assert noisy["u_std_without_observer"] == 0.0           # alpha = 0: u is 0 throughout
    json.dumps(s, allow_nan=False)                           # valid JSON: its NaN are null


def test_a_noisy_run_that_escapes_prints_only_the_warnings(tmp_path):
    # the command on the model above: exit 0, the two warnings and nothing else on stderr
    # (CasADi printed the inputs of every nested Function the failing interval passed through;
    # in a separate process: CasADi writes through Python's sys.stderr, which pytest replaces)
    import subprocess
    import sys
    (tmp_path / "esc.toml").write_text(ESCAPE)
    done = subprocess.run([sys.executable, "-m", "dobc_sym", "simulate", "esc.toml", "--json",
                           "s.json"], cwd=tmp_path, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(Path(dobc_sym.__file__).parents[1])})
    assert done.returncode == 0
    lines = done.stderr.splitlines()
    assert len(lines) == 2 and all(line.startswith("warning: esc.toml: the closed loop ")
                                   and "diverged" in line for line in lines)
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["diverged_with_observer"] is True and s["diverged_without_observer"] is True


def test_the_report_shows_the_noise_on_w_hat_against_the_gain(linear):
    # #24 item 3: the price of a higher p0.  By the hand formula above with P = k·10:
    # std(k) = kPσ sqrt(2/(1 + e^(-kPΔ))), e.g. 0.0051 at k = 1/2 and 0.0427 at k = 4; the
    # certified rate is |k p0|·n0 = 10 k
    from dobc_sym.reporting import noise_gain
    result = dobc_sym.simulate(linear, t_final=50.0)
    points = noise_gain.sweep(linear, result)
    assert [p[0] for p in points] == [0.5, 1.0, 2.0, 4.0]
    for k, gain, rate, (std,) in points:
        P = 10 * k
        hand = P * 1e-3 * math.sqrt(2 / (1 + math.exp(-P * 0.01)))
        assert rate == pytest.approx(P) and gain == f"p0 = {P:g}"
        assert std == pytest.approx(hand, rel=0.06)        # 5 000 samples, correlated
    assert noise_gain.scaled(linear, 2.0).p0 == 2 * linear.p0 and linear.p0 == 10
    from dobc_sym import plot
    fig = plot.figure(result, noise_gain=points)
    panel, = [ax for ax in fig.axes if ax.get_title().startswith("Measurement noise")]
    assert panel.get_xscale() == "log" and len(panel.lines) == 1


def test_the_report_lists_the_noise_at_each_gain(tmp_path):
    short = derive_text(tmp_path, LINEAR.replace("t_final = 200.0", "t_final = 20.0"))
    text = dobc_sym.report(short, "md")
    for gain in ("p0 = 5", "p0 = 10", "p0 = 20", "p0 = 40"):
        assert f"std of the noise on the estimate at {gain}" in text
    assert "certified rate 40 1/s" in text


def test_a_vector_gain_scales_with_its_certified_rates():
    # P0 → k·P0: λ_min(sym(k P0 D)) = k λ0 and ‖k P0 D‖ = k ν exactly (k > 0)
    from conftest import EXAMPLES
    from dobc_sym.reporting import noise_gain
    arm = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_torques.toml"))
    twice = noise_gain.scaled(arm, 2.0)
    assert twice.p0 == 2 * arm.p0 and twice.lambda0 == 2 * arm.lambda0
    assert twice.rate_max == 2 * arm.rate_max
