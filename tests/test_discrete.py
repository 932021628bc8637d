"""Sampled-time observers on Duffing: forward Euler's stability limit, and the low-pass form
that is stable for every dt, with its error recursion checked sample by sample."""
import warnings

import numpy as np
import pytest

import dobc_sym
from dobc_sym.design.discrete import METHODS, observer_update
from dobc_sym.errors import ModelError
from dobc_sym.sim import Disturbance, EulerStepWarning, simulate_sampled

CONST = Disturbance(table_t=(0.0,), table_w=(10.0,))
RAMP = Disturbance(table_t=(0.0, 10.0), table_w=(0.0, 40.0))   # 4 N/s


@pytest.fixture(scope="module")
def duffing():
    from conftest import EXAMPLES
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


def with_p0(design, p0):
    p = design.default_params()
    p[-1] = p0
    return p


def estimation_error(design, method, p0, dt, t_final, disturbance):
    run = simulate_sampled(design, dt, method, t_final=t_final, disturbance=disturbance,
                           params=with_p0(design, p0))
    return run, np.abs(run.w - run.w_hat)


def test_euler_limit_dt_p0_n_two(duffing):
    # n = 1/m = 1, dt = 0.01: dt p0 n = 1.9 converges, 2.1 diverges (e_k+1 = (1 - dt p0 n) e_k)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, e = estimation_error(duffing, "euler", 190.0, 0.01, 3.0, CONST)
    assert e[0] == 10.0 and e[-100:].max() < 1e-9
    with pytest.warns(EulerStepWarning, match=r"2/\(\|p0\| n_max\) = 0.00952381"):
        _, e = estimation_error(duffing, "euler", 210.0, 0.01, 3.0, CONST)
    assert e[-100:].max() > 100.0


def test_lowpass_is_stable_where_euler_is_not(duffing):
    # dt p0 n = 10: five times past Euler's limit
    _, e = estimation_error(duffing, "lowpass", 1000.0, 0.01, 3.0, CONST)
    assert e[-100:].max() < 1e-9


def test_lowpass_ramp_error_tends_to_the_continuous_bound(duffing):
    # continuous: wd/(p0 n0) = 4/5; sampled: r dt/(1 - a) - r dt/2 + O(dt^2), a = exp(-p0 dt)
    errs = {}
    for dt in (0.1, 0.02, 0.005):
        run, e = estimation_error(duffing, "lowpass", 5.0, dt, 8.0, RAMP)
        errs[dt] = (run.w - run.w_hat)[-1]
    assert abs(errs[0.1] - 0.8) > abs(errs[0.02] - 0.8) > abs(errs[0.005] - 0.8)
    assert errs[0.005] == pytest.approx(0.8, rel=1e-5)
    assert errs[0.1] == pytest.approx(4 * 0.1 / (1 - np.exp(-0.5)) - 0.2, rel=0.03)


def test_lowpass_error_recursion_sample_by_sample(duffing):
    # e_k+1 = a e_k + (w_k+1 - w_k) + (1 - a)(w_k - w~_k), with w~ computed here by hand for
    # Duffing: phi = x2, n = 1/m, D = L_(f+g1 u) phi = (-c x2 - f1 x1 - f3 x1^3)/m + kt u/m
    m, c, f1, f3, kt = 1.0, 5.0, 100.0, 500000.0, 1.0
    dt, p0 = 0.05, 5.0
    run, _ = estimation_error(duffing, "lowpass", p0, dt, 4.0, RAMP)
    x1, x2, u, w = run.x[:, 0], run.x[:, 1], run.u, run.w
    e = w - run.w_hat
    D = lambda k, j: (-c * x2[j] - f1 * x1[j] - f3 * x1[j]**3) / m + kt * u[k] / m  # noqa: E731
    a = np.exp(-p0 * dt / m)
    for k in range(len(w) - 1):
        w_tilde = m * (x2[k + 1] - x2[k]) / dt - m * (D(k, k) + D(k, k + 1)) / 2
        rhs = a * e[k] + (w[k + 1] - w[k]) + (1 - a) * (w[k] - w_tilde)
        assert e[k + 1] == pytest.approx(rhs, abs=1e-9)


def test_methods_and_errors(duffing):
    assert METHODS == ("euler", "rk4", "lowpass")
    up = observer_update(duffing, "euler")
    assert up.z_next.has(up.dt) and all(up.z_next.has(s) for s in up.previous[1:])
    with pytest.raises(ModelError, match="unknown discretization 'tustin'"):
        observer_update(duffing, "tustin")


@pytest.mark.parametrize("model, dt, said, shape", [
    # duffing: 2/(|p0| n_max) = 2/(5·1) = 0.4 s; one disturbance: one number per sample
    ("duffing.toml", 0.5, "forward Euler on the observer is unstable for dt >= 2/(|p0| n_max)",
     (3,)),
    # two arm joints: 2·lambda0/nu^2 with the certified lambda0 ≈ 6.8 and nu ≈ 302 is
    # ≈ 0.15 ms; two disturbances, two numbers per sample
    ("arm2_computed_torque.toml", 0.001,
     "forward Euler on the vector observer is certified to contract only for dt < 1·2·lambda0",
     (3, 2)),
    # w = 10 sin 2t in one disturbance, through an S = 2 exosystem: the certified 0.197 s (the
    # step's spectral radius reaches 1 at 0.1975 s: tests/test_exosystem_discrete.py)
    ("duffing_harmonic.toml", 0.5,
     "forward Euler on the exosystem observer is certified to contract only for dt < 0.197",
     (3, 1)),
])
def test_one_sampled_loop_for_every_shape(model, dt, said, shape):
    """The sampled simulation is one loop (#21): each shape's Euler limit warns at the caller's
    line, and a scalar model's run holds one number per sample, a vector or exosystem design's
    one row of q."""
    from conftest import EXAMPLES
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / model))
    with pytest.warns(EulerStepWarning) as got:
        run = simulate_sampled(design, dt, "euler", t_final=2 * dt)
    warned = [w for w in got if w.category is EulerStepWarning]
    assert len(warned) == 1 and str(warned[0].message).startswith(said)
    assert warned[0].filename == __file__
    assert run.w.shape == run.w_hat.shape == shape
