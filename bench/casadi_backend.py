"""CasADi backend on the chain benchmark (rho = n), next to the same quantities built natively in
CasADi SX, in one run.

dobc-sym: `to_casadi(derive(chain_system(n)))` (observer_rhs and disturbance_estimate; the
chain has no controller), timed, and a Function of L_f^(rho-1)h translated from the
Derivation's `output_derivative`.
Baseline: L_f^(rho-1)h built in CasADi SX from the same f with repeated
`jtimes(phi, x, f)`, and the observer rhs of eq. (3) from it,
z_dot = -p0 n (z + p0 phi) - p0 jtimes(phi, x, f + g1 u) with n = jtimes(phi, x, g2).
Instruction counts are `Function.n_instructions()` with default options, and in brackets with
CasADi's SX common-subexpression elimination (option "cse": True).
Targets (n = 10): translation under 1 s, L_f^(rho-1)h instructions at most 1.5x native.
"""
import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path[:0] = [ROOT, HERE, os.path.join(ROOT, "tests")]  # tests/support/chain.py

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

import dobc_sym  # noqa: E402
from support.chain import chain_system  # noqa: E402
from dobc_sym.casadi_design import to_casadi  # noqa: E402
from dobc_sym.codegen.casadi import Translator  # noqa: E402


def native(n):
    """L_f^(n-1)h and the observer rhs of the chain, built directly in CasADi SX."""
    x = ca.SX.sym("x", n)
    z, u, p0 = ca.SX.sym("z"), ca.SX.sym("u"), ca.SX.sym("p0")
    xs = ca.vertsplit(x)
    f = [xs[i + 1] + ca.sin(xs[i]) * (xs[i - 1] if i > 0 else 1) for i in range(n - 1)]
    f.append(-sum(xi ** 3 for xi in xs))
    f = ca.vertcat(*f)
    unit = ca.DM.zeros(n, 1)
    unit[n - 1] = 1
    phi = x[0]
    for _ in range(n - 1):
        phi = ca.jtimes(phi, x, f)
    nn = ca.jtimes(phi, x, unit)
    z_dot = -p0 * nn * (z + p0 * phi) - p0 * ca.jtimes(phi, x, f + unit * u)
    return ([x], [phi]), ([x, z, u, p0], [z_dot])


def instructions(inputs, outputs):
    plain = ca.Function("f", inputs, outputs).n_instructions()
    cse = ca.Function("f", inputs, outputs, {"cse": True}).n_instructions()
    return plain, cse


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--min", type=int, default=4)
    ap.add_argument("--max", type=int, default=12)
    ap.add_argument("--repeat", type=int, default=3, help="translation timed best of this many")
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    print(f"{'n':>3} {'translate s':>11} | {'L_f^(rho-1)h: dobc-sym':>22} {'native':>14} "
          f"{'ratio':>6} | {'observer_rhs: dobc-sym':>22} {'native':>14} {'ratio':>6}")
    report = {}
    for n in range(args.min, args.max + 1):
        design = dobc_sym.derive(chain_system(n))
        secs = float("inf")
        for _ in range(args.repeat):
            t = time.perf_counter()
            functions = to_casadi(design)
            secs = min(secs, time.perf_counter() - t)
        states = design.system.states
        x = ca.SX.sym("x", n)
        phi = Translator(dict(zip(states, ca.vertsplit(x))))(design.output_derivative)
        ours_phi = instructions([x], [phi])
        obs = functions["observer_rhs"]
        ours_obs = instructions(obs.sx_in(), obs.call(obs.sx_in()))
        (nat_phi_in, nat_phi_out), (nat_obs_in, nat_obs_out) = native(n)
        nat_phi = instructions(nat_phi_in, nat_phi_out)
        nat_obs = instructions(nat_obs_in, nat_obs_out)
        # the two agree numerically (a wrong translation would make the counts meaningless)
        xv = rng.uniform(-1, 1, n)
        zv, uv = 0.3, -0.2
        p = design.default_params()
        a = float(ca.Function("a", [x], [phi])(xv))
        b = float(ca.Function("b", nat_phi_in, nat_phi_out)(xv))
        c = float(obs(xv, zv, uv, p))
        e = float(ca.Function("e", nat_obs_in, nat_obs_out)(xv, zv, uv, p[-1]))
        assert abs(a - b) <= 1e-9 * max(1.0, abs(b)), (n, a, b)
        assert abs(c - e) <= 1e-9 * max(1.0, abs(e)), (n, c, e)
        r_phi, r_obs = ours_phi[0] / nat_phi[0], ours_obs[0] / nat_obs[0]
        print(f"{n:3d} {secs:11.3f} | {ours_phi[0]:>12d} [{ours_phi[1]:>6d}] "
              f"{nat_phi[0]:>7d} [{nat_phi[1]:>5d}] {r_phi:6.2f} | "
              f"{ours_obs[0]:>12d} [{ours_obs[1]:>6d}] {nat_obs[0]:>7d} [{nat_obs[1]:>5d}] "
              f"{r_obs:6.2f}", flush=True)
        report[n] = (secs, ours_phi, nat_phi, ours_obs, nat_obs)
    if 10 in report:
        secs, ours_phi, nat_phi, ours_obs, nat_obs = report[10]
        print(f"chain n = 10: to_casadi {secs:.3f} s (target < 1 s); "
              f"L_f^(rho-1)h n_instructions {ours_phi[0]} vs native jtimes {nat_phi[0]}, "
              f"ratio {ours_phi[0] / nat_phi[0]:.2f} (target <= 1.5); with cse {ours_phi[1]} vs "
              f"{nat_phi[1]}, ratio {ours_phi[1] / nat_phi[1]:.2f}")
        print(f"chain n = 10: observer_rhs n_instructions {ours_obs[0]} vs native jtimes "
              f"{nat_obs[0]}, ratio {ours_obs[0] / nat_obs[0]:.2f}; with cse {ours_obs[1]} vs "
              f"{nat_obs[1]}, ratio {ours_obs[1] / nat_obs[1]:.2f}")


if __name__ == "__main__":
    main()
