"""The two 30 s Duffing runs (with and without the observer, rtol 1e-8) and a Monte-Carlo batch.

dobc-sym: CasADi CVODES integrators of right-hand sides built once from the derivation; the
figure is the two runs after set-up.  Baseline, measured in the same run: scipy solve_ivp with a
plain-Python right-hand side written by hand for Duffing (what a user would otherwise write).
Targets: the two runs under 50 ms; 1000 Monte-Carlo runs (m and c within ±20 %) under 10 s.
"""
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path[:0] = [ROOT]

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import dobc_sym  # noqa: E402
from dobc_sym.sim.batch import parameter_samples, simulate_batch  # noqa: E402
from dobc_sym.sim.continuous import _Model, _param_vectors, _run  # noqa: E402
from dobc_sym.sim.scenario import scenario_from_table  # noqa: E402


def plain_python(rtol=1e-8):
    m, c, f1, f3, kt, k0, k1, p0 = 1.0, 5.0, 100.0, 500000.0, 1.0, 16.0, 99.0, 5.0
    tt, ww = [0.0, 10.0, 20.0, 25.0, 30.0], [0.0, 40.0, 40.0, 20.0, 20.0]

    def rhs(t, s, observer):
        x1, x2, z = s
        w = np.interp(t, tt, ww)
        w_hat = z + p0 * x2
        alpha = m * (k1 * (0.0 - x1) - k0 * x2) / kt + (c * x2 + f1 * x1 + f3 * x1**3) / kt
        u = alpha - w_hat / kt if observer else alpha
        x2d = (-c * x2 - f1 * x1 - f3 * x1**3) / m + kt / m * u + w / m
        zd = -p0 / m * (z + p0 * x2) - p0 * ((-c * x2 - f1 * x1 - f3 * x1**3) / m + kt / m * u)
        return [x2, x2d, zd]

    grid = np.linspace(0, 30, 3001)
    t = time.perf_counter()
    for obs in (True, False):
        solve_ivp(rhs, (0, 30), [0, 0, 0], t_eval=grid, rtol=rtol, atol=1e-10, args=(obs,))
    return time.perf_counter() - t


def main():
    design = dobc_sym.derive(dobc_sym.load_model(os.path.join(ROOT, "examples", "duffing.toml")))
    scenario = scenario_from_table(design.system, design.system.simulation)
    t = time.perf_counter()
    model = _Model(design, scenario)
    setup = time.perf_counter() - t
    p_plant, p_ctrl = _param_vectors(design, None)
    p = np.concatenate([p_plant, p_ctrl])
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        _run(model, "dobc", p)
        _run(model, "baseline", p)
        best = min(best, time.perf_counter() - t)
    base = plain_python()
    print(f"two 30 s Duffing runs: dobc-sym {1000 * best:.1f} ms after {1000 * setup:.1f} ms "
          f"set-up (best of 5; target 50 ms); plain-Python solve_ivp {1000 * base:.0f} ms; "
          f"speed-up {base / best:.0f}x")
    samples = parameter_samples(design, 1000, {"m": 0.2, "c": 0.2}, seed=0)
    t = time.perf_counter()
    batch = simulate_batch(design, samples, scenario, progress=False)
    mc = time.perf_counter() - t
    s = batch.spread()
    print(f"Monte Carlo, 1000 runs x 2 (m, c within ±20 %): {mc:.2f} s on 2 threads "
          f"(target 10 s; {1000 * mc / 1000:.1f} ms per pair of runs)")
    for key in ("peak_error_with_observer", "peak_error_without_observer"):
        v = s[key]
        print(f"  {key}: min {v['min']:.5f}  median {v['median']:.5f}  p95 {v['p95']:.5f}  "
              f"max {v['max']:.5f}  diverged {v['diverged']}")


if __name__ == "__main__":
    main()
