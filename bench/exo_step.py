"""Speed of the generated C of an exosystem observer (#22 item 7): one dobc_step with S = 2 and
S = 3 against CasADi-generated C of the same update, in one process (bench/c_step.py's
machinery: the same flags, drivers and timing).

The models: examples/duffing_harmonic.toml (harmonic at 2 rad/s, no constant mode: S = 2) and
the same with its constant mode (``constant = true``: S = 3).  For ``euler`` (e^{A dt} exact)
and ``rk4`` the update is the sympy expressions of dobc_sym.design.exo_discrete, which both
tools print: z_next (S), w_hat = C ξ̂ and u = α + β ŵ.  dobc-sym's step also checks its inputs
and new values and sets its flags, and writes ξ̂.  ``lowpass`` (e^G at run time, a loop of
matrix products) has no CasADi SX form of the same update (SX has no matrix exponential): its
dobc-sym time is printed alone.

Usage: .venv/bin/python bench/exo_step.py [--runs 7]
"""
from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
import tomllib
from pathlib import Path

from c_step import CC, CFLAGS, DRIVER_HEAD, Impl, Step, build_casadi, link, run, time_all, timed


import dobc_sym
from dobc_sym.design.discrete import observer_update
from dobc_sym.design.signals import signals
from dobc_sym.model.toml import model_from_dict

ROOT = Path(__file__).resolve().parents[1]
DT = 1e-3
X, R = [0.01, 0.1], [0.005]


def designs():
    """(label, design) with S = 2 and S = 3."""
    text = (ROOT / "examples" / "duffing_harmonic.toml").read_text()
    out = [("S = 2 (harmonic)", dobc_sym.derive(model_from_dict(
        tomllib.loads(text), source="duffing_harmonic.toml", default_name="duffing_harmonic")))]
    text3 = text.replace("constant = false", "constant = true")
    out.append(("S = 3 (harmonic + constant)", dobc_sym.derive(model_from_dict(
        tomllib.loads(text3), source="duffing_harmonic.toml", default_name="duffing_harmonic"))))
    return out


def exo_step(design, method: str) -> Step:
    """The update of ``method`` with the law at its estimate: inputs x_prev, x, z_i (one input
    each, fed back), u_prev, r, dt, p; outputs z_i, w_hat, u."""
    upd = observer_update(design, method)
    sig = signals(design)
    sys_ = design.system
    law = design.control.xreplace({sig.w_hat_symbols[0]: upd.w_hat_next[0]})
    inputs = [("x_prev", list(upd.previous)), ("x", list(sys_.states))]
    inputs += [(f"z{i}", [z]) for i, z in enumerate(sig.z)]
    inputs += [("u_prev", list(sig.inputs)), ("r", list(sys_.references)), ("dt", [upd.dt]),
               ("p", list(design.param_symbols))]
    outputs = [(f"z{i}", e) for i, e in enumerate(upd.z_next)]
    outputs += [("w_hat", upd.w_hat_next[0]), ("u", law)]
    return Step(inputs, outputs, {f"z{i}": f"z{i}" for i in range(len(sig.z))})


def build_exo_dobc(design, folder: Path, method: str) -> Impl:
    """dobc-sym's dobc_step of ``method``, timed as bench/c_step.py's (x constant)."""
    name = design.system.name
    folder = folder / method
    folder.mkdir(parents=True, exist_ok=True)
    files = dobc_sym.generate(design, "c", discretization=method)
    for fname, text in files.items():
        (folder / fname).write_bytes(text if isinstance(text, bytes) else text.encode())
    src = folder / f"{name}_dobc.c"
    compile_s = min(timed([CC, "-std=c99", *CFLAGS, "-c", str(src), "-o", str(folder / "d.o")])
                    for _ in range(3))
    ops = int(re.search(r"int \w+_dobc_step\(.*?Total ops: (\d+)", src.read_text(),
                        re.S).group(1))
    driver = DRIVER_HEAD + f"""
#include "{name}_dobc.h"
double bench(long iters, double *sink)
{{
    {name}_params p;
    {name}_state s;
    const double x[{name}_NX] = {{{", ".join(map(repr, X))}}};
    const double r[{name}_NR] = {{{", ".join(map(repr, R))}}};
    double u = 0.0, w = 0.0, xi[{name}_NS], t0, t1;
    long i;
    {name}_params_default(&p);
    {name}_init(&s, x, &p);
    {name}_dobc_step(&s, x, r, 0.0, &p, &u, &w, xi);
    t0 = now();
    for (i = 0; i < iters; ++i) {{
        {name}_dobc_step(&s, x, r, {DT!r}, &p, &u, &w, xi);
    }}
    t1 = now();
    *sink = u + w + xi[0];
    return (t1 - t0)*1e9/(double)iters;
}}
"""
    (folder / "drv.c").write_text(driver)
    run([CC, "-std=c99", *CFLAGS, "-I", str(folder), "-c", str(folder / "drv.c"), "-o",
         str(folder / "drv.o")])
    return Impl(f"dobc-sym {method}", link(folder, [folder / "d.o", folder / "drv.o"],
                                           "libdobc.so"), ops, compile_s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    if CC is None:
        sys.exit("gcc is not installed")
    work = Path(tempfile.mkdtemp(prefix="dobc-exostep-"))
    print(f"gcc -O2, dobc_step of the exosystem observer, dt = {DT}, best of {args.runs} "
          "interleaved runs")
    try:
        for label, design in designs():
            folder = work / label.split()[2]
            impls, pairs = [], []
            for method in ("euler", "rk4"):
                step = exo_step(design, method)
                values = {"x_prev": X, "x": X, "u_prev": [0.5], "r": R, "dt": [DT],
                          "p": design.default_params(),
                          **{f"z{i}": [0.0] for i in range(len(signals(design).z))}}
                mine = build_exo_dobc(design, folder, method)
                theirs = build_casadi(step, folder, values, f"CasADi {method}", method)
                impls += [mine, theirs]
                pairs.append((mine, theirs))
            impls.append(build_exo_dobc(design, folder, "lowpass"))
            time_all(impls, args.runs)
            print(f"\n{label}")
            print(f"  {'implementation':<24} {'ns/step':>8} {'ops':>6} {'compile s':>10}")
            for im in impls:
                print(f"  {im.label:<24} {im.ns:8.2f} {im.ops:6d} {im.compile_s:10.3f}")
            for mine, theirs in pairs:
                print(f"  {mine.label} / {theirs.label}: {mine.ns / theirs.ns:.2f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
