"""Certifying n0 = min |n(x)| for the two-link arm, n(x) = (M^-1(q))_22 over q2 in [-pi, pi].

Prints the certified n0 and n_max, the true extremes (dense sampling, 10^6 points: an estimate,
not a certificate), the gap, and the seconds of the certification next to the sampling baseline
measured in the same run.  Target: within 1 % in under 5 s.
"""
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.dirname(HERE), HERE]

import numpy as np  # noqa: E402

import dobc_sym  # noqa: E402
from arm import arm_system  # noqa: E402
from dobc_sym.symbolic.certify import bound_abs  # noqa: E402
from dobc_sym.symbolic.graph import canonical  # noqa: E402


def main():
    t = time.perf_counter()
    d = dobc_sym.derive(arm_system())
    whole = time.perf_counter() - t
    system = d.system
    q2 = system.states[1]
    n = d.n
    t = time.perf_counter()
    b = bound_abs(n, {q2: system.domain[q2]}, dict(system.parameters), what="n")
    cert = time.perf_counter() - t
    import sympy as sp
    fn = sp.lambdify(q2, canonical(n).xreplace(dict(system.parameters)), "numpy")
    t = time.perf_counter()
    grid = np.abs(fn(np.linspace(-np.pi, np.pi, 1_000_001)))
    true_min, true_max = float(grid.min()), float(grid.max())
    sample = time.perf_counter() - t
    print(f"n(q2) = {n}")
    print(f"certified n0    = {b.lower:.8g}   sampled min = {true_min:.8g}   "
          f"gap {100 * (true_min - b.lower) / true_min:.3f} %")
    print(f"certified n_max = {b.upper:.8g}   sampled max = {true_max:.8g}   "
          f"gap {100 * (b.upper - true_max) / true_max:.3f} %")
    print(f"certification: {cert:.3f} s ({b.boxes} boxes); whole derive: {whole:.3f} s; "
          f"baseline 10^6-point sampling (no certificate): {sample:.3f} s; "
          f"ratio {cert / sample:.1f}x   target: within 1 % in under 5 s")


if __name__ == "__main__":
    main()
