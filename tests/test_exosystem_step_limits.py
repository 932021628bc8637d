"""The exosystem observer's certified euler and rk4 step limits are true and tight (#25 item 4;
an audit found them 8–30× below the truth, so the generated C raised false WSTEP alarms).

Each limit is checked here against the step map itself, built from the closed forms (RK4's
R(X) = I + X + X²/2 + X³/6 + X⁴/24 on X = dt (A − n K C); euler's E = e^{A dt} − n K C Γ_A):
below the limit the step's spectral radius is below 1 at every n of a dense grid of the range,
and the error of e_(k+1) = S_k e_k dies out when n jumps between samples — alternating the
ends, at random ends, at random points of the range; the limit lies within 3 % of the first dt
where a frozen n's radius reaches 1 (the truth for a constant n, an upper bound of it for a
varying one).
"""
import re

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

import dobc_sym
from dobc_sym.design import exo_discrete
from dobc_sym.design.discrete import discretization
from test_exosystem_discrete import _rk4

#: the audit's m09: n = 1 + tanh(x1)/2 over x1 in [−2, 2], so n in 1 ± tanh(2)/2 =
#: [0.51796, 1.48204]; ω = 3 and a constant mode (S = 3), every pole at −4 at the lower end
VARYING = """
name = "m09"
states = ["x1"]
[dynamics]
f = ["-x1"]
g1 = ["1"]
g2 = ["1 + 0.5*tanh(x1)"]
h = "x1"
[observer]
bandwidth = 4.0
[disturbance_model]
kind = "harmonic"
frequencies = [3.0]
constant = true
[domain]
x1 = [-2.0, 2.0]
"""

#: the audit's m10: n = 1/m = 1/2, a cubic (S = 3), every pole at −3
CUBIC = """
name = "m10"
states = ["x1", "x2"]
[parameters]
m = 2.0
[dynamics]
f = ["x2", "-x1 - x2"]
g1 = ["0", "1/m"]
g2 = ["0", "1/m"]
h = "x1"
[observer]
bandwidth = 3.0
[disturbance_model]
kind = "polynomial"
order = 3
[domain]
x1 = [-2.0, 2.0]
x2 = [-2.0, 2.0]
"""


class _Steps:
    """The euler and rk4 step matrices of a derived design at n and dt."""

    def __init__(self, design):
        g = design.exosystem
        self.A, self.KC = (np.array(m.evalf(17), dtype=float)
                           for m in (g.exo.A, sp.Matrix(g.K) * g.exo.C))

    def euler(self, n: float, dt: float) -> np.ndarray:
        S = len(self.A)
        big = np.zeros((2 * S, 2 * S))
        big[:S, :S], big[:S, S:] = self.A * dt, np.eye(S) * dt
        F = expm(big)                                  # e^{A dt} and Γ_A
        return F[:S, :S] - n * self.KC @ F[:S, S:]

    def rk4(self, n: float, dt: float) -> np.ndarray:
        return _rk4(dt * (self.A - n * self.KC))


def _radius(X: np.ndarray) -> float:
    return float(max(abs(np.linalg.eigvals(X))))


def _truth(step, ns, top: float) -> float:
    """The first dt (to 1e-4 of ``top``) where a frozen n of ``ns`` gives a radius ≥ 1."""
    return next(dt for dt in np.linspace(top * 1e-3, top, 1001)
                if max(_radius(step(n, dt)) for n in ns) >= 1)


def _dies_out(step, lo: float, hi: float, dt: float, rng) -> bool:
    """e_(k+1) = S(n_k) e_k over 3000 samples with n_k alternating the ends, at random ends and
    at random points of [lo, hi] held for 20 samples: ‖e‖ falls by 1e3 in each."""
    ends = [step(lo, dt), step(hi, dt)]
    sequences = ([ends[k % 2] for k in range(3000)],
                 [ends[rng.integers(2)] for _ in range(3000)],
                 [S for S in (step(rng.uniform(lo, hi), dt) for _ in range(150)) for _ in range(20)])
    for sequence in sequences:
        e = np.ones(len(ends[0]))
        for S in sequence:
            e = S @ e
        if not np.linalg.norm(e) < 1e-3 * np.sqrt(len(e)):
            return False
    return True


@pytest.fixture(scope="module")
def varying(tmp_path_factory):
    path = tmp_path_factory.mktemp("m09") / "m09.toml"
    path.write_text(VARYING)
    return dobc_sym.derive(dobc_sym.load_model(path))


@pytest.fixture(scope="module")
def cubic(tmp_path_factory):
    path = tmp_path_factory.mktemp("m10") / "m10.toml"
    path.write_text(CUBIC)
    return dobc_sym.derive(dobc_sym.load_model(path))


@pytest.mark.parametrize("method, top", [("euler", 0.1), ("rk4", 0.2)])
def test_a_varying_n_is_certified_near_the_truth(varying, method, top):
    lo, hi = 1 - np.tanh(2) / 2, 1 + np.tanh(2) / 2
    bounds = varying.exosystem.bounds
    assert float(bounds.n0) == pytest.approx(lo, abs=1e-5)
    assert float(bounds.n_max) == pytest.approx(hi, abs=1e-5)
    step = getattr(_Steps(varying), method)
    limit = exo_discrete.step_limit(varying, discretization(method))[0]
    ns = np.linspace(lo, hi, 41)
    truth = _truth(step, ns, top)
    # euler 0.0583, rk4 0.0911 (the pole near −30.6 at n_max: 2.785/30.6); the audit found
    # 0.0556 and 0.00327 certified
    assert 0.97 * truth < limit < truth
    rng = np.random.default_rng(7)
    for dt in (limit / 10, limit / 2, limit):
        assert max(_radius(step(n, dt)) for n in ns) < 1
        assert _dies_out(step, lo, hi, dt, rng)


@pytest.mark.parametrize("method, truth", [("euler", 0.2251), ("rk4", 0.9285)])
def test_a_constant_n_is_certified_near_the_truth(cubic, method, truth):
    """n = 1/2 and the triple pole −3: RK4's exact limit is 2.785293/3 = 0.9284 s (its disc,
    1.39·2/3 = 0.9267 s, is what von Neumann's inequality reaches); euler's radius reaches 1
    at 0.2251 s (scanned below).  The audit found 0.0809 and 0.0296 certified."""
    step = getattr(_Steps(cubic), method)
    limit = exo_discrete.step_limit(cubic, discretization(method))[0]
    assert _truth(step, [0.5], 1.0) == pytest.approx(truth, abs=2e-3)
    assert 0.97 * truth < limit < truth
    if method == "rk4":
        assert limit < 1.39 * 2 / 3
    for dt in np.linspace(limit / 100, limit, 60):
        assert _radius(step(0.5, dt)) < 1
    S = step(0.5, limit)
    k = int(60 / (1 - _radius(S)))      # e^{-60} against a triple pole's k² growth
    assert np.linalg.norm(np.linalg.matrix_power(S, k), 2) < 1e-3


def test_the_generated_c_flags_only_beyond_the_certified_step(varying):
    """The audit's driver saw WSTEP at dt = 0.005, 0.02 and 0.05 while rk4 converged: the C's
    threshold is now the certified 0.09 s."""
    files = dobc_sym.generate(varying, "c", discretization="rk4")
    source = next(text for name, text in files.items() if name.endswith(".c")).decode()
    thresholds = {float(v) for v in re.findall(r"int flags = dt >= ([0-9.e+-]+) \?", source)}
    assert len(thresholds) == 1 and 0.088 < thresholds.pop() < 0.0911
