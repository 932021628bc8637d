"""The vector observer on the two-link arm with unknown torques on both joints (#14).

Prints, for examples/arm2_torques.toml (the observer) and the same arm with a computed-torque
baseline:

* the wall time of the full design in one fresh process (imports not counted) — derive with every certificate, then the C
  and the CasADi targets generated — against the scalar arm (examples/arm2.toml, one torque)
  measured in the same run (target: the vector arm under 10 s);
* the wall time of the three CLI commands a user runs (``derive``, ``generate --target c``,
  ``generate --target casadi``), each a fresh process;
* the certified λ0 against the true minimum of λ_min(½(P0 D + (P0 D)ᵀ)) over the domain,
  sampled on 20 001 points of q2 (the only state D depends on) (target: within 1 %), and against
  the hand result 20/λ_max(M(0)).

Run: PYTHONPATH=. python bench/vector.py
"""
from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import sympy as sp

import dobc_sym

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "examples" / "arm2_torques.toml"
SCALAR = ROOT / "examples" / "arm2.toml"
CONTROLLER = '[controller]\nkind = "feedback_linearization"\npoles = [[-8, -8], [-8, -8]]\n'


def full_design(path: Path) -> tuple[float, float, float]:
    """Seconds to derive, to generate C and to generate CasADi, in a fresh process (imports
    done first and not counted; sympy's caches start empty)."""
    out = subprocess.run([sys.executable, __file__, "--one", str(path)], check=True,
                         capture_output=True, text=True, cwd=ROOT).stdout.split()
    return tuple(float(v) for v in out[-3:])


def _one(path: Path) -> tuple[float, float, float]:
    return timed_design(path)[1:]


def timed_design(path) -> tuple:
    """(the design, seconds to derive, to generate C, to generate CasADi) in this process."""
    import dobc_sym.backends.c  # noqa: F401  (the imports are not the design's time)
    import dobc_sym.backends.casadi  # noqa: F401
    t0 = time.perf_counter()
    design = dobc_sym.derive(dobc_sym.load_model(path))
    t1 = time.perf_counter()
    dobc_sym.generate(design, "c")
    t2 = time.perf_counter()
    dobc_sym.generate(design, "casadi")
    t3 = time.perf_counter()
    return design, t1 - t0, t2 - t1, t3 - t2


def cli_seconds(path: Path) -> float:
    """The wall time of derive + generate c + generate casadi, each a fresh process."""
    total = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for args in (["derive", str(path)],
                     ["generate", str(path), "--target", "c", "--out", f"{tmp}/c"],
                     ["generate", str(path), "--target", "casadi", "--out", f"{tmp}/ca"]):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "dobc_sym", *args], check=True, cwd=ROOT,
                           stdout=subprocess.DEVNULL)
            total += time.perf_counter() - t
    return total


def sampled_minimum(design) -> float:
    """min over 20 001 points of q2 of λ_min(sym(P0 D)) at the parameter values."""
    values = dict(design.system.parameter_values)
    q2 = next(s for s in design.system.states if s.name == "q2")
    lo, hi = design.system.domain[q2]
    M = (design.p0 * design.n).xreplace(values)
    f = sp.lambdify(q2, M, "numpy")
    least = math.inf
    for x in np.linspace(float(lo), float(hi), 20001):
        A = np.array(f(x), dtype=float)
        least = min(least, float(np.linalg.eigvalsh((A + A.T) / 2)[0]))
    return least


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ct = Path(tmp) / "arm2_torques_ct.toml"
        ct.write_text(ARM.read_text().replace("[domain]", CONTROLLER + "\n[domain]"))
        rows = [("scalar arm (baseline, examples/arm2.toml)", SCALAR),
                ("vector arm, observer (examples/arm2_torques.toml)", ARM),
                ("vector arm + computed torque", ct)]
        print(f"{'full design, one process':52s} derive      C  CasADi   total  CLI (3 runs)")
        totals = {}
        for label, path in rows:
            d, c, ca = full_design(path)
            totals[label] = d + c + ca
            print(f"  {label:50s} {d:6.2f} {c:6.2f} {ca:7.2f} {d + c + ca:7.2f} "
                  f"{cli_seconds(path):8.2f} s")
        base = totals[rows[0][0]]
        for label, _ in rows[1:]:
            ok = "met" if totals[label] < 10 else "NOT met"
            print(f"  {label}: {totals[label]:.2f} s = {totals[label] / base:.2f}x the scalar "
                  f"arm (target < 10 s: {ok})")
        design = dobc_sym.derive(dobc_sym.load_model(ARM))
    lam0 = float(design.lambda0)
    true = sampled_minimum(design)
    hand = 20 / ((3 + math.sqrt(74 / 9)) / 2)
    print(f"certified lambda0 {lam0:.6f}, sampled minimum {true:.6f}, hand 20/lambda_max(M(0)) "
          f"{hand:.6f}")
    gap = (true - lam0) / true
    print(f"  lambda0 below the true minimum by {100 * gap:.3f} % (target <= 1 %: "
          f"{'met' if 0 <= gap <= 0.01 else 'NOT met'})")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--one":
        print(*_one(Path(sys.argv[2])))
    else:
        main()
