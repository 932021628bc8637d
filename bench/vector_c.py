"""Speed of the generated C for vector models (#14, #25 item 3): one observer step of the two
arm examples (examples/arm2_torques.toml, examples/arm2_computed_torque.toml), dobc-sym's C
against CasADi-generated C of the same update, like for like.

From the same derivation this generates

* dobc-sym's C ``NAME_observer_update`` with the default ``lowpass`` (the backward-Euler
  low-pass: the 2×2 system scaled by 1/(1 + dt) and solved by Cramer's rule, the finite test
  of the new values split at the first entry, which keeps gcc -O2 from packing the two entries
  into vectors; the state keeps φ, D and L at the previous sample), with ``euler`` and
  with ``rk4`` (stage 1 from the rate kept at the previous sample before P0 and the input,
  -P0 (rate_0 + drift_u u), the input entering when it is applied); their return flags
  included (the finite tests, the [domain] box, WSTEP);
* CasADi-generated C of the same updates from the same state (:func:`casadi_step`), the sympy
  expressions translated to casadi SX (memoised, then ``casadi.cse``), ``CodeGenerator``,

compiles each with gcc -O2 (the same flags; each function in its own translation unit, called
from a C driver that feeds the state back), times the step in a loop (thread CPU time, best
and median of interleaved runs, through ctypes, as bench/c_step.py does) and prints ns/step,
operation counts and the ratios (target <= 0.80 each, best and median).

Every side is compiled with gcc -O2 -fPIC -fno-semantic-interposition (bench/c_step.py's
NO_INTERPOSITION: without it CasADi's helpers are PLT calls; ``--interposable`` drops it);
``--split`` also times each pair with its sin/cos calls replaced by an inlined stand-in.

Usage: PYTHONPATH=. .venv/bin/python bench/vector_c.py [--runs 31] [--keep DIR]
       [--cflags FLAGS]  (e.g. --cflags=-fno-tree-slp-vectorize, for every side)
       [--interposable] [--split]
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

import sympy as sp  # noqa: E402

import dobc_sym  # noqa: E402
from dobc_sym.backends import c as cgen  # noqa: E402
from dobc_sym.design import discrete  # noqa: E402

MODELS = [ROOT / "examples" / "arm2_torques.toml", ROOT / "examples" / "arm2_computed_torque.toml"]
X = [0.4, -0.3, 0.2, -0.1]
U = [0.5, -0.2]
DT = 1e-4          # below the certified limits (Euler 1.49e-4 s, rk4 2.07e-4 s): all return 0


def _syms(prefix: str, count: int) -> list:
    return [sp.Symbol(f"{prefix}{i}", real=True) for i in range(count)]


class _Parts:
    """A vector design's pieces at the state ``xs`` as sympy: φ, D, p, drift_0 and drift_u
    (L_(f+g1 u) φ = drift_0 + drift_u u), P0 as its symbols, and ż with P0 kept outside."""

    def __init__(self, design):
        s = design.system
        self.design, self.xs, self.us = design, list(s.states), list(s.inputs)
        self.q, self.m = len(design.z_symbol), len(s.inputs)
        self.P0 = sp.Matrix(design.p0_symbol)
        lie = list(design.drift_derivative)
        zero = {u: 0 for u in self.us}
        self.phi = sp.Matrix(design.output_derivative)
        self.D = sp.Matrix(design.n)
        self.p = sp.Matrix(design.p)
        self.d0 = sp.Matrix([e.xreplace(zero) for e in lie])
        self.du = sp.Matrix([[sp.diff(e, u) for u in self.us] for e in lie])

    def at(self, what, xs):
        return getattr(self, what).xreplace(dict(zip(self.xs, xs)))

    def z_dot(self, xs, z, u):
        """-P0 (D(x) (z + p(x)) + drift_0(x) + drift_u(x) u) at ``xs``."""
        inner = self.at("D", xs) * (z + self.at("p", xs)) + self.at("d0", xs) \
            + self.at("du", xs) * u
        return -self.P0 * inner


def _flat(prefix, matrix) -> list:
    return [(f"{prefix}{k}", e) for k, e in enumerate(list(matrix))]


def casadi_step(design, method: str) -> c_step.Step:
    """CasADi's counterpart of dobc-sym's observer_update of ``method``, the same update from
    the same state (every array entry its own scalar, fed back into the state):

    * lowpass: the state holds w_hat, φ, D, drift_0 and drift_u at the previous sample; the new
      sample evaluates them at x only and solves (I + dt P0 D_bar) w_hat = w_prev + P0 (φ − φ_prev
      − dt (L_prev + L)/2) (sympy's LU solve of the 2×2 system);
    * euler, fused: the state holds z, rate_0 = D w_hat + drift_0 and drift_u at the previous
      sample: z_new = z − dt P0 (rate_0 + drift_u u), then the rate at the new sample;
    * rk4, fused: stage 1 as euler's, stages 2-4 at x linear between the samples (x_prev kept).
    """
    P = _Parts(design)
    q, m, xs = P.q, P.m, P.xs
    dt = sp.Symbol("dt", real=True)
    u = sp.Matrix(P.us)
    inputs = [("x", xs), ("u_prev", P.us), ("dt", [dt]), ("p", list(design.param_symbols))]
    if method == "lowpass":
        w0, phi0, d00 = (sp.Matrix(_syms(n, q)) for n in ("w_prev", "phi_prev", "drift_0_prev"))
        n0 = sp.Matrix(q, q, _syms("n_prev", q * q))
        du0 = sp.Matrix(q, m, _syms("drift_u_prev", q * m))
        innovation = P.phi - phi0 - dt * (d00 + P.d0 + (du0 + P.du) * u) / 2
        system = sp.eye(q) + dt * P.P0 * (n0 + P.D) / 2
        w = system.LUsolve(w0 + P.P0 * innovation)
        state = [("w_prev", w0, w), ("phi_prev", phi0, P.phi), ("n_prev", n0, P.D),
                 ("drift_0_prev", d00, P.d0), ("drift_u_prev", du0, P.du)]
        outputs_first = [("w_hat", w)]
    else:
        z, r0 = sp.Matrix(_syms("z", q)), sp.Matrix(_syms("rate_0", q))
        du0 = sp.Matrix(q, m, _syms("drift_u_prev", q * m))
        k1 = -P.P0 * (r0 + du0 * u)
        if method == "euler":
            z_new = z + dt * k1
        else:
            xp = _syms("x_prev", len(xs))
            mid = [(a + b) / 2 for a, b in zip(xp, xs)]
            k2 = P.z_dot(mid, z + dt / 2 * k1, u)
            k3 = P.z_dot(mid, z + dt / 2 * k2, u)
            k4 = P.z_dot(xs, z + dt * k3, u)
            z_new = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            inputs.append(("x_prev", xp))
        w = z_new + P.p
        state = [("z", z, z_new), ("rate_0", r0, P.D * w + P.d0), ("drift_u_prev", du0, P.du)]
        outputs_first = [("w_hat", w)]
    outputs, feedback = [], {}
    for name, matrix in outputs_first:
        outputs += _flat(f"{name}_out", matrix)
    for name, old, new in state:
        inputs += [(f"{name}{k}", [sym]) for k, sym in enumerate(list(old))]
        for k, e in enumerate(list(new)):
            outputs.append((f"{name}_new{k}", e))
            feedback[f"{name}_new{k}"] = f"{name}{k}"
    if method == "rk4":
        outputs += [(f"x_new{k}", x) for k, x in enumerate(xs)]
    return c_step.Step(inputs, outputs, feedback)


def build_dobc(design, folder: Path, disc: str, libm: bool = True) -> c_step.Impl:
    name = design.system.name
    folder = folder / (disc if libm else f"{disc}-no-libm")
    folder.mkdir(exist_ok=True)
    files = cgen.generate_files(design, disc)
    for fname, text in files.items():
        (folder / fname).write_text(text)
    src = folder / f"{name}_dobc.c"
    if not libm:
        c_step.without_libm(src)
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
    lib = c_step.link(folder, [folder / "dobc.o", folder / "drv.o"], "libdobc.so")
    return c_step.Impl(f"dobc-sym {disc}{'' if libm else ', no libm'}", lib, ops, compile_s)


def values(design, step: c_step.Step) -> dict:
    out = {name: [0.0] * max(len(syms), 1) for name, syms in step.inputs}
    out.update({"x_prev": X, "x": X, "u_prev": U, "dt": [DT], "p": design.default_params()})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=31)
    ap.add_argument("--keep", help="keep the generated sources in this folder")
    c_step.add_cflags_option(ap)
    args = ap.parse_args()
    flags = c_step.apply_cflags(args)
    if c_step.CC is None:
        sys.exit("gcc is not installed")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="dobc-vstep-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        for model in MODELS:
            design = dobc_sym.derive(dobc_sym.load_model(model))
            name = design.system.name
            folder = work / name
            folder.mkdir(exist_ok=True)
            impls = []
            for libm in (True, False) if args.split else (True,):
                for disc in ("lowpass", "euler", "rk4"):
                    impls.append(build_dobc(design, folder, disc, libm))
                    step = casadi_step(design, disc)
                    label = {"lowpass": "lowpass, the same state", "euler": "euler, fused",
                             "rk4": "rk4, fused"}[disc] + ("" if libm else ", no libm")
                    impls.append(c_step.build_casadi(step, folder, values(design, step),
                                                     f"CasADi {label}", f"v_{disc}", libm))
            c_step.time_all(impls, args.runs)
            print(f"{name} (4 states, 2 inputs, 2 disturbances): observer_update, dt = {DT}, "
                  f"gcc {flags}, thread CPU time, best and median of {args.runs} interleaved runs")
            print(f"  {'implementation':<32} {'ns/step':>8} {'median':>8} {'ops':>5} "
                  f"{'compile s':>10}")
            for im in impls:
                print(f"  {im.label:<32} {im.ns:8.2f} {im.median:8.2f} {im.ops:5d} "
                      f"{im.compile_s:10.3f}")
            for k in range(0, 6, 2):
                ours, cas = impls[k], impls[k + 1]
                print(f"  {ours.label} / {cas.label} (#25 item 3): "
                      f"{c_step.like_for_like(ours, cas)}")
            if args.split:
                c_step.print_split({im.label: im for im in impls},
                                   [(impls[k].label, impls[k + 1].label) for k in range(0, 6, 2)])
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
