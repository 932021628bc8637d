"""The sampled exosystem observer (#22, dobc_sym.simulate_sampled): euler (the exosystem kept
exact) and rk4 on its ż (z an S-vector), checked against the continuous observer's error computed
by hand (the low-pass: tests/test_exosystem_discrete.py).

With n = 1/m = 1 constant the error of the continuous observer obeys ė = (A − K C) e exactly,
whatever the plant does (tests/test_exosystem_design.py's docstring): for duffing_harmonic.toml
(ω = 2, poles −5, −5) and w = 10 sin 2t, w − ŵ = 20 t e^{−5t}; for duffing_ramp.toml and
w = 4t, w − ŵ = 4 t e^{−5t}.  A discretization of order k leaves an error O(dt^k) beside it.
"""
import math
import warnings

import numpy as np
import pytest

import dobc_sym
from dobc_sym.sim.sampled import EulerStepWarning
from test_exosystem_design import harmonic, ramp  # noqa: F401 (the derived examples)


def _gap(design, method: str, dt: float, t: float, **scenario) -> float:
    """|(w − ŵ)(t) − the continuous observer's (by hand)| of the sampled run."""
    run = dobc_sym.simulate_sampled(design, dt, method, t_final=t, **scenario)
    k = int(round(t / dt))
    return float(np.ravel(run.w)[k] - np.ravel(run.w_hat)[k])


def test_harmonic_sampled_agrees_with_the_continuous_observer_to_the_order(harmonic):
    exact = 20 * math.exp(-5)                      # 20 t e^{-5t} at t = 1
    euler = [abs(_gap(harmonic, "euler", dt, 1.0) - exact) for dt in (0.01, 0.005)]
    rk4 = [abs(_gap(harmonic, "rk4", dt, 1.0) - exact) for dt in (0.01, 0.005)]
    assert 1.8 < euler[0] / euler[1] < 2.5          # first order: halving dt halves the error
    # rk4 sees x only at the samples (linear between them): second order here, not fourth
    assert rk4[0] / rk4[1] > 3.0 and rk4[0] < euler[0] / 100


def test_ramp_sampled_agrees_with_the_continuous_observer(ramp):
    # duffing_ramp's own scenario is the Fig. 3 ramps; w = 4 t here, error 4 t e^{-5t}
    scenario = {"disturbance": "4*t"}
    exact = 4 * 0.5 * math.exp(-2.5)               # at t = 0.5
    euler = [abs(_gap(ramp, "euler", dt, 0.5, **scenario) - exact) for dt in (0.01, 0.005)]
    assert 1.8 < euler[0] / euler[1] < 2.5
    assert abs(_gap(ramp, "rk4", 0.005, 0.5, **scenario) - exact) < euler[1] / 100


def test_harmonic_estimate_converges_at_the_rate_of_its_poles(harmonic):
    # 20 t e^{-5t}: from t = 0.5 to t = 1 the error falls by 2 e^{-2.5} (e^{-5} per second
    # beside the factor t), while the transient is far above the sampling's own residual
    run = dobc_sym.simulate_sampled(harmonic, 0.005, "rk4", t_final=1.0)
    e = np.ravel(run.w) - np.ravel(run.w_hat)
    assert run.z.shape == (201, 2)
    assert e[200] / e[100] == pytest.approx(2 * math.exp(-2.5), rel=1e-3)


def test_euler_step_limit(harmonic):
    # the euler update keeps e^{A dt} exact (dobc_sym.design.exo_discrete): its certified limit
    # is where e^{A dt} − K n C Γ_A stops contracting, 0.197 s here (its spectral radius reaches
    # 1 at 0.1975 s: tests/test_exosystem_discrete.py checks it against the closed form); the
    # forward-Euler 0.4 of max_euler_step is no longer what it runs
    with pytest.warns(EulerStepWarning, match=r"dt < 0\.197.*; dt = 0\.2"):
        dobc_sym.simulate_sampled(harmonic, 0.2, "euler", t_final=0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("error", EulerStepWarning)
        dobc_sym.simulate_sampled(harmonic, 0.19, "euler", t_final=0.76)
