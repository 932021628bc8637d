"""Speed of the generated C for a vector model (#14): one observer step of the two-link arm with
torques on both joints (examples/arm2_torques.toml), dobc-sym's C against CasADi's.

From the same derivation this generates

* dobc-sym's C ``NAME_observer_update`` with the default ``lowpass`` (the backward-Euler
  low-pass, a 2×2 solve by Gaussian elimination with partial pivoting; the state keeps φ, D and
  L at the previous sample), with ``euler`` and with ``rk4`` (stage 1 from the rate kept at the
  previous sample before P0 and the input, -P0 (rate_0 + drift_u u), the input entering when it
  is applied); their return flags included (the finite tests, the [domain] box, WSTEP);
* CasADi-generated C of the same steps, the sympy expressions translated to casadi SX
  (memoised, then ``casadi.cse``), ``CodeGenerator``: for euler the textbook step
  z_new = z + dt·ż(x_prev, z, u_prev), ŵ = z_new + p(x); for lowpass and rk4 the registry's
  update (dobc_sym.design.discrete, the low-pass solved symbolically) from x_prev, x, z, u_prev
  and dt,

compiles each with gcc -O2 (the same flags; each function in its own translation unit, called
from a C driver), times the step in a loop that feeds z back (best of several interleaved runs,
through ctypes, as bench/c_step.py does) and prints ns/step, operation counts and the ratios
(target <= 0.9).

Usage: PYTHONPATH=. .venv/bin/python bench/vector_c.py [--runs 7] [--keep DIR]
"""
from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT), str(HERE)]

import c_step  # noqa: E402  (bench/c_step.py: the CasADi builder, the drivers, the timing)

import dobc_sym  # noqa: E402
from dobc_sym.backends import c as cgen  # noqa: E402
from dobc_sym.design import discrete  # noqa: E402

MODEL = ROOT / "examples" / "arm2_torques.toml"
X = [0.4, -0.3, 0.2, -0.1]
U = [0.5, -0.2]
DT = 1e-4          # below the certified limits (Euler 1.49e-4 s, rk4 2.07e-4 s): all return 0


def casadi_step(design, method: str) -> c_step.Step:
    """The observer step of ``method`` as a flat function: x_prev, x, z_1.., u_prev, dt, p in;
    z_new_1.., w_hat_1.. out; z_new fed back into z."""
    up = discrete.observer_update(design, method)
    q = len(design.z_symbol)
    if method == "euler":
        prev = dict(zip(design.system.states, up.previous))
        z_new = [z + up.dt * e.xreplace(prev) for z, e in zip(design.z_symbol, design.z_dot)]
        w_new = [zn + p for zn, p in zip(z_new, design.p)]
    else:
        z_new, w_new = list(up.z_next), list(up.w_hat_next)
    inputs = [("x_prev", list(up.previous)), ("x", list(design.system.states))]
    inputs += [(f"z{i}", [design.z_symbol[i]]) for i in range(q)]
    inputs += [("u_prev", list(design.system.inputs)), ("dt", [up.dt]),
               ("p", list(design.param_symbols))]
    outputs = [(f"z_new_{i}", e) for i, e in enumerate(z_new)]
    outputs += [(f"w_hat_{i}", e) for i, e in enumerate(w_new)]
    return c_step.Step(inputs, outputs, {f"z_new_{i}": f"z{i}" for i in range(q)})


def build_dobc(design, folder: Path, disc: str) -> c_step.Impl:
    name = design.system.name
    folder = folder / disc
    folder.mkdir(exist_ok=True)
    files = cgen.generate_files(design, disc)
    for fname, text in files.items():
        (folder / fname).write_text(text)
    src = folder / f"{name}_dobc.c"
    cc = c_step.CC
    compile_s = min(c_step.timed([cc, "-std=c99", *c_step.CFLAGS, "-c", str(src), "-o",
                                  str(folder / "dobc.o")]) for _ in range(3))
    ops = int(re.search(r"int \w+_observer_update\(.*?Total ops: (\d+)",
                        files[f"{name}_dobc.c"], re.S).group(1))
    xs, us = ", ".join(map(repr, X)), ", ".join(map(repr, U))
    driver = c_step.DRIVER_HEAD + f"""
#include "{name}_dobc.h"
double bench(long iters, double *sink)
{{
    {name}_params p;
    {name}_state s;
    const double x[{name}_NX] = {{{xs}}};
    const double u[{name}_NU] = {{{us}}};
    double w[{name}_NW] = {{0.0}}, t0, t1;
    long i;
    int rc = 0;
    {name}_params_default(&p);
    {name}_init(&s, x, &p);
    t0 = now();
    for (i = 0; i < iters; ++i) {{
        rc |= {name}_observer_update(&s, x, u, {DT!r}, &p, w);
    }}
    t1 = now();
    *sink = w[0] + w[1] + (double)rc;
    return (t1 - t0)*1e9/(double)iters;
}}
"""
    (folder / "drv.c").write_text(driver)
    c_step.run([cc, "-std=c99", *c_step.CFLAGS, "-I", str(folder), "-c", str(folder / "drv.c"),
                "-o", str(folder / "drv.o")])
    return c_step.Impl(f"dobc-sym {disc}", c_step.link(folder, [folder / "dobc.o",
                                                                  folder / "drv.o"],
                                                         "libdobc.so"), ops, compile_s)


def values(design, step: c_step.Step) -> dict:
    out = {"x_prev": X, "x": X, "u_prev": U, "dt": [DT], "p": design.default_params()}
    out.update({name: [0.0] for name, _ in step.inputs if name.startswith("z")})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--keep", help="keep the generated sources in this folder")
    args = ap.parse_args()
    if c_step.CC is None:
        sys.exit("gcc is not installed")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="dobc-vstep-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        design = dobc_sym.derive(dobc_sym.load_model(MODEL))
        impls = []
        for disc in ("lowpass", "euler", "rk4"):
            impls.append(build_dobc(design, work, disc))
            step = casadi_step(design, disc)
            impls.append(c_step.build_casadi(step, work, values(design, step),
                                             f"CasADi SX codegen {disc}", f"v_{disc}"))
        c_step.time_all(impls, args.runs)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print(f"arm2_torques (4 states, 2 inputs, 2 disturbances): observer step, dt = {DT}, "
          f"gcc -O2, best of {args.runs} interleaved runs")
    print(f"  {'implementation':<32} {'ns/step':>8} {'ops':>5} {'compile s':>10}")
    for im in impls:
        print(f"  {im.label:<32} {im.ns:8.2f} {im.ops:5d} {im.compile_s:10.3f}")
    for k in range(0, len(impls), 2):
        ours, cas = impls[k], impls[k + 1]
        ratio = ours.ns / cas.ns
        print(f"  {ours.label} / {cas.label}: {ratio:.2f}  (target <= 0.90: "
              f"{'met' if ratio <= 0.9 else 'MISSED'})")


if __name__ == "__main__":
    main()
