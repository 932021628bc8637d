"""A two-link planar arm (horizontal plane, no gravity), shared by the benchmarks; run as a
script, the n-link arms of #25 item 1 against the number of links.

``arm_system``: states q1, q2, q1d, q2d; the input and the disturbance are torques on joint 2;
h = q2, so rho = 2 and n(x) = (M^-1(q))_22, which depends on q2.

``python bench/arm.py`` prints, for the planar arms of tests/support/arm.py with 2, 3 and 4 links
(torques and disturbance torques on every joint, D = M⁻¹ written as adj M/det M, P0 = 20·I,
gravity): the seconds of derive, of the C target and of the CasADi target in one fresh process
each (imports not counted) at the default budget, against the targets (3 links < 10 s,
4 links < 60 s), and the certified λ0 against the minimum of λ_min(20·M(q)⁻¹) on a dense grid of
the angles q2..qn (target: within 1 %).
"""
import os
import subprocess
import sys
import tempfile

import numpy as np
import sympy as sp

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path[:0] = [ROOT, HERE, os.path.join(ROOT, "tests")]   # tests/support/arm.py

import dobc_sym  # noqa: E402

TARGETS = {3: 10.0, 4: 60.0}
GRID = {2: 20001, 3: 401, 4: 81}      # points per angle of the dense sampling (0 among them)

VALUES = dict(m1=1.0, m2=1.0, l1=1.0, r1=0.5, r2=0.5, I1=1 / 12, I2=1 / 12)


def arm_system(domain=True, p0=20.0):
    R = dict(real=True)
    q1, q2, q1d, q2d = sp.symbols("q1 q2 q1d q2d", **R)
    m1, m2, l1, r1, r2, I1, I2 = sp.symbols("m1 m2 l1 r1 r2 I1 I2", **R)
    a = I1 + I2 + m1 * r1**2 + m2 * (l1**2 + r2**2)
    b = m2 * l1 * r2
    d = I2 + m2 * r2**2
    c = sp.cos(q2)
    M = sp.Matrix([[a + 2 * b * c, d + b * c], [d + b * c, d]])
    Minv = M.inv()
    coriolis = sp.Matrix([-b * sp.sin(q2) * (2 * q1d * q2d + q2d**2), b * sp.sin(q2) * q1d**2])
    acc = -Minv * coriolis
    f = [q1d, q2d, acc[0], acc[1]]
    g = [0, 0, Minv[0, 1], Minv[1, 1]]
    params = {s: VALUES[s.name] for s in (m1, m2, l1, r1, r2, I1, I2)}
    dom = {q2: (-3.141592653589793, 3.141592653589793)} if domain else {}
    return dobc_sym.ControlAffineSystem(states=(q1, q2, q1d, q2d), f=f, g1=g, g2=g, h=q2,
                                        parameters=params, p0=p0, domain=dom, name="arm2")


def _one(path: str) -> None:
    """In a fresh process: derive, C, CasADi seconds, λ0 and the branch and bound's sample."""
    from vector import timed_design
    design, *seconds = timed_design(path)
    print(*seconds, float(design.lambda0), float(design.gain.lambda0_sampled))


def dense_minimum(n: int) -> float:
    """min of λ_min(20·M(q)⁻¹) over a grid of q2..qn in [-3.2, 3.2] (q1 does not enter M)."""
    from support.arm import mass_matrix
    M, q = mass_matrix(n, values=True)
    axes = np.meshgrid(*[np.linspace(-3.2, 3.2, GRID[n])] * (n - 1), indexing="ij")
    flat = [a.ravel() for a in axes]
    A = np.empty((flat[0].size, n, n))
    for i in range(n):
        for j in range(n):
            value = sp.lambdify(q[1:], M[i, j], "numpy")(*flat)
            A[:, i, j] = np.broadcast_to(np.asarray(value, dtype=float), flat[0].shape)
    return float(20.0 / np.linalg.eigvalsh(A)[:, -1].max())


def main() -> None:
    from support.arm import arm_toml
    print("links  derive      C  CasADi   total   target   lambda0   sampled(B&B)  dense grid"
          "   lambda0/dense")
    with tempfile.TemporaryDirectory() as tmp:
        for n in (2, 3, 4):
            path = os.path.join(tmp, f"arm{n}.toml")
            with open(path, "w") as fh:
                fh.write(arm_toml(n))
            run = subprocess.run([sys.executable, __file__, "--one", path], capture_output=True,
                                 text=True, cwd=ROOT)
            if run.returncode:
                print(f"{n:5d}  failed: {run.stderr.strip().splitlines()[-1]}")
                continue
            d, c, ca, lam0, seen = (float(v) for v in run.stdout.split()[-5:])
            total = d + c + ca
            target = TARGETS.get(n)
            verdict = "" if target is None else (f"< {target:g} s " +
                                                 ("met" if total < target else "NOT met"))
            dense = dense_minimum(n)
            ratio = lam0 / dense
            print(f"{n:5d} {d:7.2f} {c:6.2f} {ca:7.2f} {total:7.2f}   {verdict:12s} {lam0:.6f}"
                  f"   {seen:.6f}     {dense:.6f}   {ratio:.4f} "
                  f"({'met' if 0.99 <= ratio <= 1 else 'NOT met'}: within 1 %)")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--one":
        _one(sys.argv[2])
    else:
        main()
