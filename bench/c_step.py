"""Speed of the generated C (issue 4): one observer-plus-controller Euler step, in one process.

For the Duffing oscillator and the two-link arm (examples/duffing.toml, examples/arm2.toml) this
generates, from the same derivation,

* dobc-sym's C (``NAME_dobc_step``, Euler; its return flags included: the [domain] test, the
  WSTEP test dt·|p0 n| >= 2 and the isfinite tests of the inputs and the new values), and the
  same step with the default "lowpass" discretization (stable for every dt; the rivals compute
  Euler; its pole is kept from the previous sample while p0 n_bar dt is unchanged, as in this
  loop's constant dt and x), with its ratios to dobc-sym's and CasADi's Euler step;
* CasADi-generated C: the sympy expressions translated to casadi SX (memoised, then
  ``casadi.cse``), ``CodeGenerator``;
* SymForce's C++ (``codegen.CppConfig``), when symforce is installed (else it says so);
* sympy ``ccode`` after ``sympy.cse`` (prints ``pow()``: the baseline), and the same with small
  powers expanded (``create_expand_pow_optimization``);

compiles each with gcc/g++ -O2 (the same flags; the generated function in its own translation
unit, called from a C driver), times the step in a loop that feeds z back (many iterations,
thread CPU time, best and median of interleaved runs, all in this process through ctypes) and
prints ns/step, operation counts, dobc-sym's compile time and the ratios.

The baselines compute the textbook step, z_new = z + dt*z_dot(x_prev, z, u_prev) (eq. 3),
w_hat = z_new + p(x) (eq. 3, 6), u = alpha + beta*w_hat (eq. 8).  dobc-sym's step keeps the
observer's rate from the previous sample with its own u folded in (see
dobc_sym/backends/c.py).  So that the comparison separates algorithm from code quality, the
CasADi and SymForce baselines are also generated for that same fused algorithm ("fused").

Operation counts are each tool's own: CasADi's instructions other than inputs, outputs and
constants (pow counts 1), SymForce's "Total ops", sympy's count_ops, dobc-sym's "Total ops"
(x**3 counts 2).

Every side is compiled with gcc -O2 -fPIC -fno-semantic-interposition (see
:data:`NO_INTERPOSITION`: without it CasADi's helpers are PLT calls; ``--interposable`` drops it).
``--split`` also times each like-for-like pair with its sin/cos calls replaced by an inlined
stand-in, which separates the libm calls' share from the rest of the step.

Usage: .venv/bin/python bench/c_step.py [--runs 31] [--keep DIR] [--cflags FLAGS]
       [--interposable] [--split]
"""
from __future__ import annotations

import argparse
import ctypes
import operator
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from functools import reduce
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT)]

import sympy as sp  # noqa: E402

import dobc_sym  # noqa: E402
from dobc_sym.backends import c as cgen  # noqa: E402

CC, CXX = shutil.which("gcc"), shutil.which("g++")
CFLAGS = ["-O2", "-fPIC"]
DT = 1e-3

MODELS = [
    ("duffing", ROOT / "examples" / "duffing.toml", [0.01, 0.1], [0.005]),
    ("arm2", ROOT / "examples" / "arm2.toml", [0.4, -0.3, 0.2, -0.1], [0.3]),
]


# ----------------------------------------------------------------------------- expressions

class Step:
    """The step's inputs (name, sympy symbols) and outputs (name, sympy expression)."""

    def __init__(self, inputs, outputs, feedback):
        self.inputs = inputs            # [(name, [symbols])]
        self.outputs = outputs          # [(name, expr)]
        self.feedback = feedback        # {output name: input name}: fed back in the loop


def textbook_step(design) -> Step:
    s = design.system
    xs = list(s.states)
    xp = [sp.Symbol(f"{x.name}_prev", real=True) for x in xs]
    z, u, dt = design.z_symbol, s.input, sp.Symbol("dt", real=True)
    z_new = z + dt * design.z_dot.xreplace(dict(zip(xs, xp)))
    w = design.w_hat.xreplace({z: z_new})
    uu = design.control.xreplace({design.w_hat_symbol: w})
    inputs = [("x_prev", xp), ("x", xs), ("z", [z]), ("u_prev", [u]),
              ("r", list(s.references)), ("dt", [dt]), ("p", list(design.param_symbols))]
    return Step(inputs, [("z_new", z_new), ("w_hat", w), ("u", uu)], {"z_new": "z"})


def fused_step(design) -> Step:
    """dobc-sym's algorithm in sympy: the rate of the previous sample with u folded in."""
    s = design.system
    xs = list(s.states)
    z, u, wh = design.z_symbol, s.input, design.w_hat_symbol
    dt, rz, r0 = sp.symbols("dt rate_z rate_0", real=True)
    p = design.p
    zc, zu = sp.diff(design.z_dot, z), sp.diff(design.z_dot, u)
    alpha, beta = design.control.xreplace({wh: 0}), sp.diff(design.control, wh)
    rate_z = zc + zu * beta
    rate_0 = design.z_dot.xreplace({z: -p, u: alpha}) + rate_z * p
    z_new = z * (1 + dt * rz) + dt * r0
    w = z_new + p
    uu = alpha + beta * w
    inputs = [("x", xs), ("r", list(s.references)), ("z", [z]), ("rate_z", [rz]),
              ("rate_0", [r0]), ("dt", [dt]), ("p", list(design.param_symbols))]
    outputs = [("z_new", z_new), ("w_hat", w), ("u", uu), ("rate_z_new", rate_z),
               ("rate_0_new", rate_0), ("rate_u_new", zu)]
    return Step(inputs, outputs, {"z_new": "z", "rate_z_new": "rate_z", "rate_0_new": "rate_0"})


def _sym(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


def lowpass_step(design) -> Step:
    """dobc-sym's scalar low-pass in sympy, with the pole kept: the state carries w_hat, phi, n,
    D = drift_0 + drift_u u and the input u at the previous sample, and the pole a and
    ratio = expm1(-q)/(-q) kept from it (dobc-sym's cache, which every sample of this loop of
    constant x and dt hits): w_hat = a w_prev + p0 ratio (phi - phi_prev - dt (D_prev + D)/2),
    then u = alpha + beta w_hat; neg_q = -p0 n_bar dt for the next sample's cache test."""
    s = design.system
    xs, u, wh = list(s.states), s.input, design.w_hat_symbol
    dt, w0, phi0, n0, d00, du0, a, ratio = map(_sym, (
        "dt", "w_prev", "phi_prev", "n_prev", "drift_0_prev", "drift_u_prev", "decay", "ratio"))
    phi, n, drift = design.output_derivative, design.n, design.drift_derivative
    d0, du = drift.xreplace({u: 0}), sp.diff(drift, u)
    innovation = phi - phi0 - dt * (d00 + d0 + (du0 + du) * u) / 2
    w = a * w0 + design.p0_symbol * ratio * innovation
    neg_q = -design.p0_symbol * (n0 + n) / 2 * dt
    inputs = [("x", xs), ("r", list(s.references)), ("w_prev", [w0]), ("phi_prev", [phi0]),
              ("n_prev", [n0]), ("drift_0_prev", [d00]), ("drift_u_prev", [du0]), ("u", [u]),
              ("decay", [a]), ("ratio", [ratio]), ("dt", [dt]), ("p", list(design.param_symbols))]
    outputs = [("w_hat", w), ("u_new", design.control.xreplace({wh: w})), ("phi", phi),
               ("n", n), ("drift_0", d0), ("drift_u", du), ("neg_q", neg_q)]
    return Step(inputs, outputs, {"w_hat": "w_prev", "phi": "phi_prev", "n": "n_prev",
                                  "drift_0": "drift_0_prev", "drift_u": "drift_u_prev",
                                  "u_new": "u"})


def rk4_fused_step(design) -> Step:
    """dobc-sym's scalar RK4 in sympy: stage 1 from the rate kept at the previous sample
    (rate_z z + rate_0, the input the rate assumes held), stages 2-4 at x linear between the
    samples; then, at the new sample, the rates with u = alpha + beta w_hat folded in, |p0 n|
    (the WSTEP test) and x kept."""
    s = design.system
    xs = list(s.states)
    xp = [_sym(f"{x.name}_prev") for x in xs]
    z, u, wh = design.z_symbol, s.input, design.w_hat_symbol
    dt, rz, r0 = map(_sym, ("dt", "rate_z", "rate_0"))
    p = design.p
    mid = {x: (a + x) / 2 for x, a in zip(xs, xp)}

    def z_dot(at, zz):
        return design.z_dot.xreplace({**at, z: zz})

    k1 = rz * z + r0
    k2 = z_dot(mid, z + dt / 2 * k1)
    k3 = z_dot(mid, z + dt / 2 * k2)
    k4 = z_dot({}, z + dt * k3)
    z_new = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    zc, zu = sp.diff(design.z_dot, z), sp.diff(design.z_dot, u)
    alpha, beta = design.control.xreplace({wh: 0}), sp.diff(design.control, wh)
    rate_z = zc + zu * beta
    rate_0 = design.z_dot.xreplace({z: -p, u: alpha}) + rate_z * p
    w = z_new + p
    lam = sp.Abs(design.p0_symbol * design.n)
    inputs = [("x", xs), ("x_prev", xp), ("r", list(s.references)), ("z", [z]), ("u", [u]),
              ("rate_z", [rz]), ("rate_0", [r0]), ("dt", [dt]),
              ("p", list(design.param_symbols))]
    outputs = [("z_new", z_new), ("w_hat", w), ("u_new", alpha + beta * w),
               ("rate_z_new", rate_z), ("rate_0_new", rate_0), ("rate_u_new", zu), ("lam", lam)]
    outputs += [(f"x_new_{i}", x) for i, x in enumerate(xs)]
    return Step(inputs, outputs, {"z_new": "z", "rate_z_new": "rate_z", "rate_0_new": "rate_0",
                                  "u_new": "u"})


def translate(expr, leaf, number, ops):
    """sympy -> another symbolic library, memoised by node (iterative)."""
    memo = {}
    stack = [(expr, False)]
    while stack:
        e, ready = stack.pop()
        if id(e) in memo:
            continue
        if e.is_Symbol:
            memo[id(e)] = leaf(e)
            continue
        if e.is_Number or e.is_NumberSymbol:
            memo[id(e)] = number(float(e))
            continue
        if not ready:
            stack.append((e, True))
            stack.extend((a, False) for a in e.args if id(a) not in memo)
            continue
        args = [memo[id(a)] for a in e.args]
        if e.is_Add:
            out = reduce(operator.add, args)
        elif e.is_Mul:
            out = reduce(operator.mul, args)
        elif e.is_Pow:
            ex = e.args[1]
            if ex.is_Integer:
                out = args[0] ** int(ex)
            elif ex == sp.Rational(1, 2):
                out = ops["sqrt"](args[0])
            elif ex == sp.Rational(-1, 2):
                out = 1 / ops["sqrt"](args[0])
            else:
                out = args[0] ** args[1]
        else:
            out = ops[type(e).__name__](*args)
        memo[id(e)] = out
    return memo[id(expr)]


# ----------------------------------------------------------------------------- generators

def run(cmd, cwd=None):
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))}\n{res.stderr}")
    return res


def c_flat_args(step: Step) -> str:
    return ", ".join(f"const double *{name}" for name, _ in step.inputs)


def driver_flat(step: Step, fn: str, values: dict, iters_name="iters") -> str:
    """A C driver for a function fn(const double *in0, ..., double *out) (flat arrays)."""
    decls = []
    for name, syms in step.inputs:
        vals = ", ".join(repr(float(values[name][i])) for i in range(len(syms))) or "0.0"
        decls.append(f"    double in_{name}[{max(len(syms), 1)}] = {{{vals}}};")
    feed = "\n".join(
        f"        in_{dst}[0] = out[{[n for n, _ in step.outputs].index(src)}];"
        for src, dst in step.feedback.items())
    args = ", ".join(f"in_{name}" for name, _ in step.inputs)
    return DRIVER_HEAD + f"""
void {fn}({c_flat_args(step)}, double *out);

double bench(long iters, double *sink)
{{
{chr(10).join(decls)}
    double out[{len(step.outputs)}];
    long i;
    double t0, t1;
    {fn}({args}, out);
    t0 = now();
    for (i = 0; i < iters; ++i) {{
        {fn}({args}, out);
{feed}
    }}
    t1 = now();
    *sink = out[0] + out[1] + out[2];
    return (t1 - t0)*1e9/(double)iters;
}}
"""


#: the drivers' clock: the calling thread's CPU time, so that the time the (shared) machine
#: gives to other processes while a burst runs is not counted
DRIVER_HEAD = """#define _POSIX_C_SOURCE 199309L
#include <time.h>
static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9*(double)ts.tv_nsec;
}
"""


def values_for(step: Step, design, x, r) -> dict:
    vals = {"x_prev": x, "x": x, "z": [0.0], "u_prev": [0.5], "r": r, "dt": [DT],
            "p": design.default_params(), "rate_z": [0.0], "rate_0": [0.0], "u": [0.0],
            "decay": [0.99], "ratio": [0.995]}
    return {**{name: [0.0] * max(len(syms), 1) for name, syms in step.inputs}, **vals}


class Impl:
    def __init__(self, label, lib, ops, compile_s, note=""):
        self.label, self.lib, self.ops, self.compile_s, self.note = label, lib, ops, compile_s, note
        self.samples: list[float] = []   # ns/step of each timed burst

    @property
    def ns(self) -> float:
        """The best burst's ns/step."""
        return min(self.samples, default=float("inf"))

    @property
    def median(self) -> float:
        """The median burst's ns/step."""
        s = sorted(self.samples)
        return (s[(len(s) - 1) // 2] + s[len(s) // 2]) / 2 if s else float("inf")


def like_for_like(mine: Impl, theirs: Impl, target: float = 0.8) -> str:
    """``best b (median m): met`` for mine/theirs, met when both ratios are at most target."""
    best, med = mine.ns / theirs.ns, mine.median / theirs.median
    return (f"{best:.2f} (median {med:.2f}; target <= {target:.2f}: "
            f"{'met' if max(best, med) <= target else 'MISSED'})")


def timed(cmd, cwd=None) -> float:
    t = time.perf_counter()
    run(cmd, cwd)
    return time.perf_counter() - t


def link(folder: Path, objs, lib: str, cxx=False) -> Path:
    out = folder / lib
    run([CXX if cxx else CC, "-shared", "-o", str(out), *map(str, objs), "-lm"])
    return out


def build_dobc(design, folder: Path, x, r, disc: str = "euler",
               label: str = "dobc-sym", libm: bool = True) -> Impl:
    name = design.system.name
    folder = folder / (disc if libm else f"{disc}-no-libm")
    folder.mkdir(exist_ok=True)
    files = cgen.generate_files(design, disc)
    for fname, text in files.items():
        (folder / fname).write_text(text)
    src = folder / f"{name}_dobc.c"
    if not libm:
        without_libm(src)
    compile_s = min(timed([CC, "-std=c99", *CFLAGS, "-c", str(src), "-o", str(folder / "dobc.o")])
                    for _ in range(3))
    ops = int(re.search(r"int \w+_dobc_step\(.*?Total ops: (\d+)", files[f"{name}_dobc.c"],
                        re.S).group(1))
    xs = ", ".join(map(repr, x))
    rs = ", ".join(map(repr, r))
    driver = DRIVER_HEAD + f"""
#include "{name}_dobc.h"
double bench(long iters, double *sink)
{{
    {name}_params p;
    {name}_state s;
    const double x[{name}_NX] = {{{xs}}};
    const double r[{name}_NR] = {{{rs}}};
    double u = 0.0, w = 0.0, t0, t1;
    long i;
    {name}_params_default(&p);
    {name}_init(&s, x, &p);
    {name}_dobc_step(&s, x, r, 0.0, &p, &u, &w);
    t0 = now();
    for (i = 0; i < iters; ++i) {{
        {name}_dobc_step(&s, x, r, {DT!r}, &p, &u, &w);
    }}
    t1 = now();
    *sink = u + w;
    return (t1 - t0)*1e9/(double)iters;
}}
"""
    (folder / "drv.c").write_text(driver)
    run([CC, "-std=c99", *CFLAGS, "-I", str(folder), "-c", str(folder / "drv.c"), "-o",
         str(folder / "drv.o")])
    return Impl(label, link(folder, [folder / "dobc.o", folder / "drv.o"], "libdobc.so"),
                ops, compile_s)


def casadi_ops(f) -> int:
    import casadi as ca

    skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}
    return sum(1 for k in range(f.n_instructions()) if f.instruction_id(k) not in skip)


def build_casadi(step: Step, folder: Path, values, label: str, tag: str,
                 libm: bool = True) -> Impl:
    import casadi as ca

    tag = tag if libm else f"{tag}_nolibm"

    env = {}
    ins = []
    for name, syms in step.inputs:
        v = ca.SX.sym(name, max(len(syms), 1))
        for i, s in enumerate(syms):
            env[s] = v[i]
        ins.append(v)
    ops = {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log,
           "sqrt": ca.sqrt, "tanh": ca.tanh, "sinh": ca.sinh, "cosh": ca.cosh, "asin": ca.asin,
           "acos": ca.acos, "atan": ca.atan, "atan2": ca.atan2, "Abs": ca.fabs, "sign": ca.sign}
    outs = [translate(e, env.__getitem__, lambda v: ca.SX(v), ops) for _, e in step.outputs]
    outs = ca.cse(ca.vertcat(*outs))
    f = ca.Function(f"cas_{tag}", ins, [outs[i] for i in range(len(step.outputs))])
    gen = ca.CodeGenerator(f"cas_{tag}.c", {"with_header": False})
    gen.add(f)
    gen.generate(str(folder) + os.sep)
    src = folder / f"cas_{tag}.c"
    if not libm:
        without_libm(src)
    compile_s = timed([CC, "-std=c99", *CFLAGS, "-c", str(src), "-o", str(folder / f"cas_{tag}.o")])
    sz_w, sz_iw = f.sz_w(), f.sz_iw()
    decls, setargs = [], []
    for i, (name, syms) in enumerate(step.inputs):
        vals = ", ".join(repr(float(values[name][k])) for k in range(len(syms))) or "0.0"
        decls.append(f"    double in_{name}[{max(len(syms), 1)}] = {{{vals}}};")
        setargs.append(f"    arg[{i}] = in_{name};")
    names = [n for n, _ in step.outputs]
    feed = "\n".join(f"        in_{dst}[0] = out[{names.index(src)}];"
                      for src, dst in step.feedback.items())
    driver = DRIVER_HEAD + f"""
typedef long long int casadi_int;
int cas_{tag}(const double **arg, double **res, casadi_int *iw, double *w, int mem);

double bench(long iters, double *sink)
{{
{chr(10).join(decls)}
    double out[{len(names)}];
    const double *arg[{len(step.inputs)}];
    double *res[{len(names)}];
    casadi_int iw[{max(sz_iw, 1)}];
    double w[{max(sz_w, 1)}];
    long i;
    double t0, t1;
{chr(10).join(setargs)}
{chr(10).join(f"    res[{k}] = out + {k};" for k in range(len(names)))}
    cas_{tag}(arg, res, iw, w, 0);
    t0 = now();
    for (i = 0; i < iters; ++i) {{
        cas_{tag}(arg, res, iw, w, 0);
{feed}
    }}
    t1 = now();
    *sink = out[0] + out[1] + out[2];
    return (t1 - t0)*1e9/(double)iters;
}}
"""
    (folder / f"cas_{tag}_drv.c").write_text(driver)
    objs = [folder / f"cas_{tag}.o", folder / f"cas_{tag}_drv.o"]
    run([CC, "-std=c99", *CFLAGS, "-c", str(folder / f"cas_{tag}_drv.c"), "-o", str(objs[1])])
    return Impl(label, link(folder, objs, f"libcas_{tag}.so"), casadi_ops(f), compile_s)


def symforce_available() -> str | None:
    try:
        import symforce  # noqa: F401
    except ImportError as exc:
        return f"symforce is not installed ({exc}); pip install symforce to include it"
    if CXX is None:
        return "g++ is not installed"
    return None


def build_symforce(step: Step, folder: Path, values, label: str, tag: str) -> Impl:
    import symforce

    try:
        symforce.set_epsilon_to_number()
    except Exception:  # already set in this process
        pass
    import symforce.symbolic as sf
    from symforce import codegen
    from symforce.values import Values

    env = {}
    inputs = Values()
    flat_names = []
    for name, syms in step.inputs:
        for i, s in enumerate(syms):
            nm = f"{name}{i}"
            env[s] = sf.Symbol(nm)
            inputs[nm] = env[s]
            flat_names.append((name, i, nm))
    ops = {"sin": sf.sin, "cos": sf.cos, "tan": sf.tan, "exp": sf.exp, "log": sf.log,
           "sqrt": sf.sqrt, "tanh": sf.tanh, "sinh": sf.sinh, "cosh": sf.cosh, "asin": sf.asin,
           "acos": sf.acos, "atan": sf.atan, "atan2": sf.atan2, "Abs": sf.Abs, "sign": sf.sign}
    outputs = Values()
    for name, e in step.outputs:
        outputs[name] = translate(e, env.__getitem__, lambda v: sf.S(v), ops)
    cg = codegen.Codegen(inputs, outputs, codegen.CppConfig(), name=f"sf_{tag}", return_key=None)
    out_dir = folder / f"sf_{tag}"
    res = cg.generate_function(output_dir=str(out_dir), skip_directory_nesting=True)
    header = next(p for p in res.generated_files if str(p).endswith(".h"))
    text = Path(header).read_text()
    fn = re.search(r"template <typename Scalar>\s*void (\w+)\(", text).group(1)
    ops_n = int(re.search(r"Total ops: (\d+)", text).group(1))
    eigen = []
    if os.path.isdir("/usr/include/eigen3"):
        eigen = ["-I/usr/include/eigen3"]
    else:  # the scalar function uses nothing of Eigen: compile it without
        Path(header).write_text(text.replace("#include <Eigen/Core>", "#include <cmath>"))
        print("  (Eigen is not installed: SymForce's #include <Eigen/Core> replaced by <cmath>)")
    args = ", ".join(f"const double *{name}" for name, _ in step.inputs)
    call_args = ", ".join([f"{name}[{i}]" for name, i, _ in flat_names]
                          + [f"out + {k}" for k in range(len(step.outputs))])
    wrap = f"""#include "{Path(header).name}"
extern "C" void sf_{tag}_flat({args}, double *out);
void sf_{tag}_flat({args}, double *out)
{{
    sym::{fn}<double>({call_args});
}}
"""
    (out_dir / "wrap.cc").write_text(wrap)
    compile_s = timed([CXX, "-std=c++14", *CFLAGS, *eigen, "-I", str(out_dir), "-c",
                       str(out_dir / "wrap.cc"), "-o", str(out_dir / "wrap.o")])
    (out_dir / "drv.c").write_text(driver_flat(step, f"sf_{tag}_flat", values))
    run([CC, "-std=c99", *CFLAGS, "-c", str(out_dir / "drv.c"), "-o", str(out_dir / "drv.o")])
    return Impl(label, link(out_dir, [out_dir / "wrap.o", out_dir / "drv.o"], f"libsf_{tag}.so",
                            cxx=True), ops_n, compile_s)


def build_sympy(step: Step, folder: Path, values, label: str, tag: str, expand: bool) -> Impl:
    from sympy.codegen.rewriting import create_expand_pow_optimization, optimize

    rename = {}
    for name, syms in step.inputs:
        for i, s in enumerate(syms):
            rename[s] = sp.Symbol(f"{name}_{i}", real=True)
    exprs = [e.xreplace(rename) for _, e in step.outputs]
    symbols = sp.numbered_symbols("t", real=True)
    reps, reduced = sp.cse(exprs, symbols=symbols)
    expand_pow = create_expand_pow_optimization(4)

    def show(e):
        if expand:
            e = optimize(e, [expand_pow])
        return sp.ccode(e, standard="C99")

    n_ops = sum(sp.count_ops(optimize(e, [expand_pow]) if expand else e)
                for e in [v for _, v in reps] + reduced)
    lines = []
    for name, syms in step.inputs:
        for i, _ in enumerate(syms):
            lines.append(f"    const double {name}_{i} = {name}[{i}];")
    lines += [f"    const double {s} = {show(v)};" for s, v in reps]
    lines += [f"    out[{k}] = {show(v)};" for k, v in enumerate(reduced)]
    args = ", ".join(f"const double *{name}" for name, _ in step.inputs)
    src = folder / f"sym_{tag}.c"
    src.write_text(f"#include <math.h>\nvoid sym_{tag}({args}, double *out);\n"
                   f"void sym_{tag}({args}, double *out)\n{{\n" + "\n".join(lines) + "\n}\n")
    compile_s = timed([CC, "-std=c99", *CFLAGS, "-c", str(src), "-o", str(folder / f"sym_{tag}.o")])
    (folder / f"sym_{tag}_drv.c").write_text(driver_flat(step, f"sym_{tag}", values))
    run([CC, "-std=c99", *CFLAGS, "-c", str(folder / f"sym_{tag}_drv.c"), "-o",
         str(folder / f"sym_{tag}_drv.o")])
    return Impl(label, link(folder, [folder / f"sym_{tag}.o", folder / f"sym_{tag}_drv.o"],
                            f"libsym_{tag}.so"), n_ops, compile_s)


# ----------------------------------------------------------------------------- timing

def time_all(impls, runs: int, target_s: float = 0.02):
    """Time each implementation in ``runs`` bursts of about ``target_s`` of CPU time,
    interleaved (one burst of each in turn), so that a slow spell of the machine hits all."""
    libs = []
    for im in impls:
        lib = ctypes.CDLL(str(im.lib))
        lib.bench.restype = ctypes.c_double
        lib.bench.argtypes = [ctypes.c_long, ctypes.POINTER(ctypes.c_double)]
        libs.append(lib)
    sink = ctypes.c_double()
    iters = []
    for lib in libs:  # calibrate: about target_s per run
        ns = lib.bench(200_000, ctypes.byref(sink))
        iters.append(max(100_000, int(target_s / (ns * 1e-9))))
    for _ in range(runs):
        for im, lib, n in zip(impls, libs, iters):
            im.samples.append(lib.bench(n, ctypes.byref(sink)))


#: added to CFLAGS for every implementation unless ``--interposable``: under -fPIC gcc takes
#: every function with external linkage as replaceable at load time (ELF interposition), so it
#: neither inlines nor calls directly CasADi's helpers (``casadi_sq``), which its CodeGenerator
#: writes with external linkage and has no option to make static (CasADi 3.8's options: verbose,
#: mex, cpp, main, casadi_real/int, codegen_scalars, with_header/mem/export/import, include_math,
#: infinity, nan, real_min, indent, avoid_stack, prefix, force_canonical, ...): each sq is a call
#: through the PLT.  dobc-sym's steps call no function of their own file (their machine code is
#: the same with and without the flag), so without it the comparison would credit dobc-sym with
#: CasADi's linkage, not with its code.
NO_INTERPOSITION = "-fno-semantic-interposition"


def add_cflags_option(ap: argparse.ArgumentParser) -> None:
    """``--cflags``: extra compiler flags for every implementation alike (appended to CFLAGS),
    so that a code-generation effect (e.g. ``-fno-tree-slp-vectorize``, gcc's straight-line
    vectorizer, on at -O2 since gcc 12) is measured on both sides in one run; ``--interposable``
    leaves out :data:`NO_INTERPOSITION` (gcc's default under -fPIC); ``--split`` also times
    each like-for-like pair without its libm calls (:func:`without_libm`)."""
    ap.add_argument("--cflags", default="", help="extra flags for every compile, the same for "
                    f"all implementations (appended to -O2 -fPIC {NO_INTERPOSITION})")
    ap.add_argument("--interposable", action="store_true", help=f"compile without "
                    f"{NO_INTERPOSITION} (CasADi's helpers then called through the PLT)")
    ap.add_argument("--split", action="store_true", help="also time each like-for-like pair "
                    "with its sin/cos calls replaced by an inlined stand-in: the libm share")


def apply_cflags(args) -> str:
    """Append :data:`NO_INTERPOSITION` (unless ``--interposable``) and ``--cflags`` to CFLAGS
    (in place: every importer sees them); the flags used."""
    CFLAGS.extend(([] if args.interposable else [NO_INTERPOSITION]) + args.cflags.split())
    return " ".join(CFLAGS)


#: the libm calls ``--split`` replaces (the ones the examples' steps make), and their stand-in
LIBM_CALL = re.compile(r"\b(sin|cos)\(")
STAND_IN = "static double bench_stand_in(double v) { return 0.25*v + 0.5; }\n"


def without_libm(path: Path) -> None:
    """Rewrite the C file at ``path`` with every sin/cos call replaced by an inlined affine
    stand-in (``--split``): what is left is the step's own arithmetic, tests and memory traffic,
    so the libm calls' share of a step is the difference of the two times (the values differ
    from the real step's; only the time is read)."""
    path.write_text(STAND_IN + LIBM_CALL.sub("bench_stand_in(", path.read_text()))


def print_split(by: dict, pairs) -> None:
    """For each (mine, theirs) pair timed with and without libm (labels + ", no libm"): the
    ratio of the arithmetic alone and each side's libm time (best bursts)."""
    print("  without the libm calls (--split: sin/cos replaced by an inlined stand-in):")
    for mine, theirs in pairs:
        a, b = by[f"{mine}, no libm"], by[f"{theirs}, no libm"]
        print(f"    {mine} / {theirs}: {a.ns / b.ns:.2f} (median {a.median / b.median:.2f}); "
              f"libm {by[mine].ns - a.ns:.1f} vs {by[theirs].ns - b.ns:.1f} ns/step, "
              f"the rest {a.ns:.1f} vs {b.ns:.1f}")


#: the like-for-like pairs of #25 item 3: dobc-sym's step and CasADi's C of the same update
PAIRS = {"dobc-sym lowpass": "CasADi lowpass, the pole kept",
         "dobc-sym": "CasADi, fused (dobc-sym's algorithm)",
         "dobc-sym rk4": "CasADi rk4, fused"}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=31)
    ap.add_argument("--keep", help="keep the generated sources in this folder")
    add_cflags_option(ap)
    args = ap.parse_args()
    flags = apply_cflags(args)
    if CC is None:
        sys.exit("gcc is not installed")
    sf_skip = symforce_available()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="dobc-cstep-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"gcc {flags} (the same flags for every implementation), Euler step, dt = {DT}, "
          f"thread CPU time, best and median of {args.runs} interleaved runs")
    if sf_skip:
        print(f"SymForce skipped: {sf_skip}")
    summary = []
    try:
        for name, path, x, r in MODELS:
            design = dobc_sym.derive(dobc_sym.load_model(path))
            folder = work / name
            folder.mkdir(exist_ok=True)
            plain, fused = textbook_step(design), fused_step(design)
            impls = [build_dobc(design, folder, x, r)]
            vp, vf = values_for(plain, design, x, r), values_for(fused, design, x, r)
            impls.append(build_casadi(plain, folder, vp, "CasADi SX codegen", "plain"))
            if not sf_skip:
                impls.append(build_symforce(plain, folder, vp, "SymForce C++", "plain"))
            impls.append(build_sympy(plain, folder, vp, "sympy cse + ccode (pow)", "plain", False))
            impls.append(build_sympy(plain, folder, vp, "sympy cse, powers expanded", "exp", True))
            impls.append(build_casadi(fused, folder, vf, "CasADi, fused (dobc-sym's algorithm)",
                                      "fused"))
            if not sf_skip:
                impls.append(build_symforce(fused, folder, vf,
                                            "SymForce, fused (dobc-sym's algorithm)", "fused"))
            impls.append(build_dobc(design, folder, x, r, "lowpass", "dobc-sym lowpass"))
            low = lowpass_step(design)
            impls.append(build_casadi(low, folder, values_for(low, design, x, r),
                                      "CasADi lowpass, the pole kept", "low"))
            impls.append(build_dobc(design, folder, x, r, "rk4", "dobc-sym rk4"))
            rk4 = rk4_fused_step(design)
            impls.append(build_casadi(rk4, folder, values_for(rk4, design, x, r),
                                      "CasADi rk4, fused", "rk4"))
            split = []      # --split: the like-for-like pairs without their libm calls
            for disc, label, step, tag in (("lowpass", "lowpass", low, "low"),
                                           ("euler", "", fused, "fused"),
                                           ("rk4", "rk4", rk4, "rk4")) if args.split else ():
                mine = f"dobc-sym {label}".strip()
                split.append(build_dobc(design, folder, x, r, disc, f"{mine}, no libm",
                                        libm=False))
                split.append(build_casadi(step, folder, values_for(step, design, x, r),
                                          f"{PAIRS[mine]}, no libm", tag, libm=False))
            time_all(impls + split, args.runs)
            print(f"\n{name} ({len(design.system.states)} states)")
            print(f"  {'implementation':<40} {'ns/step':>8} {'median':>8} {'ops':>5} "
                  f"{'compile s':>10}")
            for im in impls + split:
                print(f"  {im.label:<40} {im.ns:8.2f} {im.median:8.2f} {im.ops:5d} "
                      f"{im.compile_s:10.3f}")
            ours = impls[0]
            rivals = [im for im in impls if im.label in ("CasADi SX codegen", "SymForce C++")]
            best = min(rivals, key=lambda im: im.ns)
            cas = next(im for im in impls if im.label == "CasADi SX codegen")
            fused_rivals = [im for im in impls if "fused" in im.label]
            best_fused = min(fused_rivals, key=lambda im: im.ns)
            ratio = ours.ns / best.ns
            print(f"  dobc-sym / {best.label} (the faster rival): {ratio:.2f}  (target <= 0.90)")
            print(f"  dobc-sym / {best_fused.label}: {ours.ns / best_fused.ns:.2f}")
            base = next(im for im in impls if im.label == "sympy cse + ccode (pow)")
            print(f"  dobc-sym / sympy cse + ccode (pow): {ours.ns / base.ns:.2f}")
            print(f"  operations: dobc-sym {ours.ops}, CasADi {cas.ops}  (target: no more)")
            print(f"  dobc-sym compile (whole design, gcc -O2 -c): {ours.compile_s:.3f} s  "
                  f"(target < 0.2 s)")
            by = {im.label: im for im in impls + split}
            print("  like for like (#25 item 3: each at most 0.80 of CasADi's C of the same "
                  "update):")
            for mine, theirs in PAIRS.items():
                print(f"    {mine} / {theirs}: {like_for_like(by[mine], by[theirs])}")
            if args.split:
                print_split(by, PAIRS.items())
            summary.append((name, ratio <= 0.9, ours.ops <= cas.ops, ours.compile_s < 0.2))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print()
    for name, fast, few, quick in summary:
        print(f"{name}: speed {'met' if fast else 'MISSED'}, operations "
              f"{'met' if few else 'MISSED'}, compile {'met' if quick else 'MISSED'}")


if __name__ == "__main__":
    main()
