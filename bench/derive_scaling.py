"""Derivation time and size on the chain benchmark (rho = n), next to plain sympy, in one run.

dobc-sym: the whole Derivation (rho, L_f^(rho-1)h, n, l, observer) for n = 4..12.
Baseline: plain sympy Jacobian-times-vector Lie derivatives L_f^(n-1)h (what a hand derivation
in sympy does), for n up to --baseline-max (default 8; at n = 10 it takes minutes).
Also: `dobc-sym derive examples/duffing.toml --json` wall time, interpreter start included,
next to `python -c "import sympy"`.
"""
import argparse
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path[:0] = [ROOT, HERE, os.path.join(ROOT, "tests")]  # tests/support/chain.py

import sympy as sp  # noqa: E402

import dobc_sym  # noqa: E402
from support.chain import chain_system  # noqa: E402
from dobc_sym.symbolic.graph import Graph, distinct_ops  # noqa: E402


def plain_sympy(n):
    s = chain_system(n)
    xs = sp.Matrix(s.states)
    f = sp.Matrix(s.f)
    phi = s.h
    t = time.perf_counter()
    for _ in range(n - 1):
        phi = (sp.Matrix([phi]).jacobian(xs) * f)[0]
    return time.perf_counter() - t, sp.count_ops(phi)


def wall(cmd, repeat=5):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
        best = min(best, time.perf_counter() - t)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max", type=int, default=12)
    ap.add_argument("--baseline-max", type=int, default=8)
    args = ap.parse_args()
    print(f"{'n':>3} {'dobc-sym s':>11} {'graph ops':>10} {'tree ops':>12} "
          f"{'sympy s':>9} {'sympy ops':>10} {'speed-up':>9}")
    for n in range(4, args.max + 1):
        system = chain_system(n)
        t = time.perf_counter()
        d = dobc_sym.derive(system)
        secs = time.perf_counter() - t
        assert d.relative_degree == n and d.n == 1
        graph_ops = distinct_ops([d.output_derivative])
        tree_ops = Graph().tree_ops(d.output_derivative)
        if n <= args.baseline_max:
            base, base_ops = plain_sympy(n)
            extra = f"{base:9.3f} {base_ops:10d} {base / secs:8.1f}x"
        else:
            extra = f"{'-':>9} {'-':>10} {'-':>9}"
        print(f"{n:3d} {secs:11.3f} {graph_ops:10d} {tree_ops:12d} {extra}", flush=True)
    print("targets: n = 10 under 2 s, n = 12 under 10 s (whole Derivation)")
    cli = wall([sys.executable, "-m", "dobc_sym", "derive", "examples/duffing.toml", "--json"])
    imp = wall([sys.executable, "-c", "import sympy"])
    print(f"dobc-sym derive examples/duffing.toml --json: {cli:.3f} s wall (best of 5; target 1 s); "
          f"python -c 'import sympy': {imp:.3f} s; ratio {cli / imp:.2f}")


if __name__ == "__main__":
    main()
