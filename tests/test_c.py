"""The C target (dobc_sym.backends.c): the generated code compiles with strict flags, matches a
Python reference of the same sampled loop to 1e-9 for every discretization (lowpass, the
default, against dobc_sym.discrete's formula), and shows the paper's behaviour; the C of vector
models on the two-link arm (below).  Hardening
(gcc and clang, sanitizers, valgrind, 1e-12 cross-checks, return flags) is in
test_c_hardening.py."""
from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from support.compilers import CLANG, GCC, GXX, PROTOTYPES, STRICT_PROTOTYPES, WARNINGS, needs_gcc

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.codegen.cprint import Output, emit
from dobc_sym.codegen.ir import Dag
from dobc_sym.design import discrete
from dobc_sym.design.discrete import observer_update, vector_step_limit
from dobc_sym.errors import CodegenError, DerivationError, ModelError

ROOT = Path(__file__).resolve().parents[1]
DUFFING = ROOT / "examples" / "duffing.toml"
ARM = ROOT / "examples" / "arm2.toml"
FLAGS = [*STRICT_PROTOTYPES, "-O2"]

# the reconstructed load of the paper's Fig. 3: a 4 N/s ramp to 40 N, flat from 10 s to 20 s, back
LOAD_C = """
static double load(double t)
{
    if (t <= 0.0) return 0.0;
    if (t <= 10.0) return 4.0*t;
    if (t <= 20.0) return 40.0;
    if (t <= 30.0) return 40.0 - 4.0*(t - 20.0);
    return 0.0;
}
"""


def load_py(t: float) -> float:
    if t <= 0.0:
        return 0.0
    if t <= 10.0:
        return 4.0 * t
    if t <= 20.0:
        return 40.0
    if t <= 30.0:
        return 40.0 - 4.0 * (t - 20.0)
    return 0.0


@pytest.fixture(scope="module")
def duffing():
    return dobc_sym.derive(dobc_sym.load_model(DUFFING))


@pytest.fixture(scope="module")
def arm():
    return dobc_sym.derive(dobc_sym.load_model(ARM))


def write(files: dict, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text)
    return folder


def build(folder: Path, name: str, driver: str, exe: str = "driver") -> Path:
    (folder / f"{exe}.c").write_text(driver)
    out = folder / exe
    cmd = [GCC, *FLAGS, "-I", str(folder), str(folder / f"{name}_dobc.c"),
           str(folder / f"{exe}.c"), "-o", str(out), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return out


def run(exe: Path, *args: str) -> np.ndarray:
    res = subprocess.run([str(exe), *args], capture_output=True, text=True, check=True)
    return np.array([[float(v) for v in line.split()] for line in res.stdout.splitlines()])


# ------------------------------------------------------------------ the Duffing closed loop

def duffing_driver(steps: int, dt: float, nsub: int, yd: float) -> str:
    return textwrap.dedent("""
        #include <stdio.h>
        #include <string.h>
        #include "duffing_dobc.h"
        %s
        static void plant(const duffing_params *p, const double x[2], double u, double w,
                          double dx[2])
        {
            dx[0] = x[1];
            dx[1] = (-p->c*x[1] - p->f1*x[0] - p->f3*x[0]*x[0]*x[0] + p->kt*u + w)/p->m;
        }

        int main(int argc, char **argv)
        {
            const long steps = %d;
            const int nsub = %d;
            const double dt = %.17g;
            const int split = argc > 1 && strcmp(argv[1], "split") == 0;
            duffing_params prm;
            duffing_state s;
            double x[2] = {0.0, 0.0};
            const double r[1] = {%.17g};
            double u = 0.0, w_hat = 0.0;
            long k;
            int j, i;
            duffing_params_default(&prm);
            duffing_init(&s, x, &prm);
            if (split) {
                if (duffing_observer_update(&s, x, 0.0, 0.0, &prm, &w_hat) != 0) return 1;
                u = duffing_control(x, w_hat, r, &prm);
            } else if (duffing_dobc_step(&s, x, r, 0.0, &prm, &u, &w_hat) != 0) {
                return 1;
            }
            printf("%%.17g %%.17g %%.17g %%.17g %%.17g\\n", 0.0, x[0], x[1], u, w_hat);
            for (k = 1; k <= steps; ++k) {
                const double t0 = (double)(k - 1)*dt;
                const double h = dt/nsub;
                for (j = 0; j < nsub; ++j) {
                    const double t = t0 + j*h;
                    double k1[2], k2[2], k3[2], k4[2], y[2];
                    plant(&prm, x, u, load(t), k1);
                    for (i = 0; i < 2; ++i) y[i] = x[i] + 0.5*h*k1[i];
                    plant(&prm, y, u, load(t + 0.5*h), k2);
                    for (i = 0; i < 2; ++i) y[i] = x[i] + 0.5*h*k2[i];
                    plant(&prm, y, u, load(t + 0.5*h), k3);
                    for (i = 0; i < 2; ++i) y[i] = x[i] + h*k3[i];
                    plant(&prm, y, u, load(t + h), k4);
                    for (i = 0; i < 2; ++i) x[i] += h/6.0*(k1[i] + 2.0*k2[i] + 2.0*k3[i] + k4[i]);
                }
                if (split) {
                    if (duffing_observer_update(&s, x, u, dt, &prm, &w_hat) != 0) return 1;
                    u = duffing_control(x, w_hat, r, &prm);
                } else if (duffing_dobc_step(&s, x, r, dt, &prm, &u, &w_hat) != 0) {
                    return 1;
                }
                printf("%%.17g %%.17g %%.17g %%.17g %%.17g\\n", (double)k*dt, x[0], x[1], u, w_hat);
            }
            return 0;
        }
        """) % (LOAD_C, steps, nsub, dt, yd)


def python_loop(design, steps: int, dt: float, nsub: int, yd: float, discretization: str):
    """The same sampled loop in Python: the plant by the same RK4, the observer (eq. 3) by the
    stated discretization (lowpass: dobc_sym.discrete's z_next, lambdified), ŵ and u (eq. 8)
    from the derivation's expressions (lambdified)."""
    s = design.system
    values = dict(zip(design.param_symbols, design.default_params()))
    X = sp.Matrix(s.states)
    f = sp.Matrix(s.f).xreplace(values)
    g1 = sp.Matrix(s.g1).xreplace(values)
    g2 = sp.Matrix(s.g2).xreplace(values)
    u_, w_ = sp.symbols("u_ w_", real=True)
    rhs = sp.lambdify([X, u_, w_], list(f + g1 * u_ + g2 * w_), "math")
    z, wh = design.z_symbol, design.w_hat_symbol
    zdot = sp.lambdify([X, z, s.input], design.z_dot.xreplace(values), "math")
    what = sp.lambdify([X, z], design.w_hat.xreplace(values), "math")
    ctrl = sp.lambdify([X, wh, s.references], design.control.xreplace(values), "math")
    if discretization == "lowpass":
        upd = observer_update(design, "lowpass")
        z_next = sp.lambdify([X, upd.previous, z, s.input, upd.dt],
                             upd.z_next.xreplace(values), "math")

    def plant(x, u, t0):
        h = dt / nsub
        x = list(x)
        for j in range(nsub):
            t = t0 + j * h
            k1 = rhs(x, u, load_py(t))
            k2 = rhs([a + 0.5 * h * b for a, b in zip(x, k1)], u, load_py(t + 0.5 * h))
            k3 = rhs([a + 0.5 * h * b for a, b in zip(x, k2)], u, load_py(t + 0.5 * h))
            k4 = rhs([a + h * b for a, b in zip(x, k3)], u, load_py(t + h))
            x = [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        return x

    x = [0.0] * len(s.states)
    zv = -what(x, 0.0)              # w_hat starts at 0: z = -p(x0)
    w = what(x, zv)
    u = ctrl(x, w, [yd])
    rows = [(0.0, *x, u, w)]
    for k in range(1, steps + 1):
        xp = x
        x = plant(x, u, (k - 1) * dt)
        if discretization == "euler":
            zv = zv + dt * zdot(xp, zv, u)
        elif discretization == "lowpass":
            zv = z_next(x, xp, zv, u, dt)
        else:
            xm = [0.5 * (a + b) for a, b in zip(xp, x)]
            k1 = zdot(xp, zv, u)
            k2 = zdot(xm, zv + 0.5 * dt * k1, u)
            k3 = zdot(xm, zv + 0.5 * dt * k2, u)
            k4 = zdot(x, zv + dt * k3, u)
            zv = zv + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        w = what(x, zv)
        u = ctrl(x, w, [yd])
        rows.append((k * dt, *x, u, w))
    return np.array(rows)


def close(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> float:
    """The largest error relative to (1 + |b|) column by column."""
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b))))


def test_default_discretization_is_lowpass():
    import inspect

    assert cgen.DISCRETIZATIONS == ("lowpass", "euler", "rk4")
    default = inspect.signature(cgen.generate_files).parameters["discretization"].default
    assert default == cgen.DEFAULT_DISCRETIZATION == "lowpass"



@pytest.mark.parametrize("target", ["c", "fmu"])
def test_an_unknown_discretization_is_a_codegen_error(duffing, target):
    """#20 item 15: the README says an unknown option of generate is a CodegenError."""
    from dobc_sym.errors import CodegenError
    with pytest.raises(CodegenError, match="unknown discretization 'tustin'"):
        dobc_sym.generate(duffing, target, discretization="tustin", **(
            {"source_only": True} if target == "fmu" else {}))


@needs_gcc
@pytest.mark.parametrize("discretization", cgen.DISCRETIZATIONS)
def test_duffing_closed_loop_matches_python(duffing, tmp_path, discretization):
    files = cgen.generate_files(duffing, discretization)
    folder = write(files, tmp_path / "gen")
    steps, dt, nsub, yd = 6000, 1e-3, 4, 0.002
    exe = build(folder, "duffing", duffing_driver(steps, dt, nsub, yd))
    c_step = run(exe)
    c_split = run(exe, "split")
    ref = python_loop(duffing, steps, dt, nsub, yd, discretization)
    assert c_step.shape == ref.shape
    assert close(c_step, ref) < 1e-9
    # observer_update + control is the same loop as dobc_step
    assert close(c_split, c_step) < 1e-12
    # the estimate follows the load
    assert abs(c_step[-1, 4] - load_py(6.0)) < 1.0


@needs_gcc
def test_duffing_paper_behaviour(duffing, tmp_path):
    """p0 = 5, k1 = 99: during the 4 N/s ramp the position error settles near
    ramp rate/(p0 k1) = 8.08 mm; while the load is constant it decays to zero (Chen & Guo,
    Section 4 and Fig. 4; the load history is a reconstruction of Fig. 3)."""
    assert float(duffing.p0) == 5.0
    files = cgen.generate_files(duffing)
    folder = write(files, tmp_path / "gen")
    exe = build(folder, "duffing", duffing_driver(30000, 1e-3, 4, 0.0))
    out = run(exe)
    t, err, w_hat = out[:, 0], out[:, 1] - 0.0, out[:, 4]
    expected = 4.0 / (5.0 * 99.0)
    ramp = (t > 0.0) & (t <= 10.0)
    peak = float(np.max(np.abs(err[ramp])))
    assert abs(peak - expected) / expected < 0.10, peak
    flat = (t >= 15.0) & (t <= 20.0)
    assert float(np.max(np.abs(err[flat]))) < 1e-4
    assert abs(float(w_hat[np.searchsorted(t, 20.0)]) - 40.0) < 1e-3
    # without the observer the 40 N load would leave 40/(m k1) = 0.40 m; with it, at most the peak
    assert float(np.max(np.abs(err))) < 1.1 * expected


# ------------------------------------------------------------------ structure of the output

def test_deterministic_and_stable_across_hash_seeds(duffing, arm):
    for design in (duffing, arm):
        for disc in cgen.DISCRETIZATIONS:
            assert cgen.generate_files(design, disc) == cgen.generate_files(design, disc)
    script = ("import sys, hashlib, dobc_sym; from dobc_sym.backends import c; "
              "d = dobc_sym.derive(dobc_sym.load_model(sys.argv[1])); "
              "fs = c.generate_files(d, 'rk4'); "
              "print(hashlib.sha256(repr(sorted(fs.items())).encode()).hexdigest())")
    digests = set()
    for seed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=seed, PYTHONPATH=str(ROOT))
        res = subprocess.run([sys.executable, "-c", script, str(ARM.relative_to(ROOT))],
                             capture_output=True, text=True, env=env, cwd=ROOT, check=True)
        digests.add(res.stdout.strip())
    assert len(digests) == 1


def test_files_and_header_contract(duffing):
    files = cgen.generate_files(duffing)
    assert set(files) == {"duffing_dobc.h", "duffing_dobc.c", "README.md"}
    h, c = files["duffing_dobc.h"], files["duffing_dobc.c"]
    assert "#define duffing_NX 2" in h and "#define duffing_NR 1" in h
    fields = re.findall(r"^\s+double (\w+);", h.split("duffing_params;")[0], re.M)
    assert fields == ["m", "c", "f1", "f3", "kt", "k0", "k1", "p0"]
    for fn in ("duffing_params_default", "duffing_init", "duffing_observer_update",
               "duffing_dobc_step", "duffing_observer_rhs", "duffing_disturbance_estimate",
               "duffing_control"):
        assert fn + "(" in h and fn + "(" in c
    assert "#include <math.h>" in c and "malloc" not in c and "static double" not in c
    assert "pow(" not in c                           # small powers are multiplications
    ops = re.findall(r"/\* Total ops: \d+(?:; return flags: (\d+) comparisons)? \*/", c)
    assert len(ops) == 6
    # the int functions (#25 item 3): the domain test (2: fabs(x1) <= 0.5, fabs(x2) <= 5), the
    # new values' isfinite before the stores, of those the others' NaN or inf would reach
    # through + - * (observer_update: w_est = decay w_prev + p0 ratio (...) carries decay,
    # ratio, n_x and D, and neg_q: 2; dobc_step: u_new = alpha + beta w_est carries w_est, and
    # neg_q: 2) and, where that test fails, isfinite of x[0], x[1] and u_prev or r[0] (3):
    # every one is read by + - * only, so it is tested there rather than first
    assert [n for n in ops if n] == ["7", "7"]
    assert "(3)" in c and "(6)" in c and "(8)" in c  # the paper's equations are named
    step = c.split("int duffing_dobc_step(")[1].split("\n}\n")[0]
    # lowpass: phi = x2 is p/p0; n = 1/m and the drift's 1/m are one division per sample
    code = re.sub(r"/\*.*?\*/", "", step, flags=re.S)
    assert code.count("1.0/m") == 1 and code.count(" exp(") == 1 and code.count("expm1(") == 1
    assert "duffing_WDOMAIN" in step and "duffing_WSTEP" not in step
    # the flags are documented in the header, with their values
    assert "#define duffing_EDT (-1)" in h
    assert "#define duffing_WDOMAIN 1" in h and "#define duffing_WSTEP 2" in h
    assert "x1 in [-0.5, 0.5], x2 in [-5.0, 5.0]" in h
    readme = files["README.md"]
    assert "dobc-sym " + dobc_sym.__version__ in readme
    # the model's base name and digest, never its path (issue #12 item 6)
    assert "from `duffing.toml` (SHA-256 `" in readme and "examples/" not in readme
    assert "--discretization lowpass" in readme
    assert "`duffing_WDOMAIN` (1)" in readme and "`duffing_WSTEP` (2)" in readme
    assert "n0 = min |n(x)| = 1 and n_max = max |n(x)| = 1" in readme
    assert "2/(|p0|·n_max) = 0.4 s (`max_euler_step`)" in readme
    assert float(duffing.max_euler_step) == 0.4


def test_euler_and_rk4_structure(duffing):
    for disc, limit in (("euler", "2.0"), ("rk4", "2.785")):
        files = cgen.generate_files(duffing, disc)
        c, h = files["duffing_dobc.c"], files["duffing_dobc.h"]
        step = c.split("int duffing_dobc_step(")[1].split("\n}\n")[0]
        assert step.count("p0*x2") == 1              # p(x) once per sample
        assert f"dt*s->lam >= {limit} ? duffing_WSTEP : 0" in step
        assert ("dt*lam >= 2.785" in step) == (disc == "rk4")
        assert f"dt |p0 n(x)| >= {limit}" in h
        readme = files["README.md"]
        assert f"--discretization {disc}" in readme and f"dt·\\|p0·n(x)\\| >= {limit}" in readme
    # the benchmark's function: the flags cost one multiplication and fabs(p0 n) per sample
    c = cgen.generate_files(duffing, "euler")["duffing_dobc.c"]
    # comparisons (#25 item 3): WSTEP 1, domain 2 (fabs), isfinite of the new values rate_0,
    # rate_u, lam and u_new (u_new = -(t5 + t4 w_est) carries w_est and z_new) 4, and where
    # that fails isfinite of x[0], x[1] and r[0] 3; operations as before, 37
    assert re.search(r"int duffing_dobc_step\(.*?Total ops: 37; return flags: 10 comparisons",
                     c, re.S)


def test_unknown_discretization(duffing):
    from dobc_sym.errors import CodegenError   # the README's contract (#20 item 15)
    with pytest.raises(CodegenError, match="discretization"):
        cgen.generate_files(duffing, "trapezoid")


def _write_model(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


@needs_gcc
def test_keyword_parameter_gets_underscore(tmp_path):
    model = _write_model(tmp_path / "kw.toml", """
        name = "kw"
        states = ["x1", "x2"]
        [parameters]
        double = 2.0
        register = 3.0
        [dynamics]
        f = ["x2", "-double*x1 - register*x2"]
        g1 = ["0", "1"]
        g2 = ["0", "1"]
        h = "x1"
        [observer]
        p0 = 4.0
        [controller]
        references = ["r1"]
        alpha = "double*x1 + register*(r1 - x2)"
        """)
    design = dobc_sym.derive(dobc_sym.load_model(model))
    files = cgen.generate_files(design)
    h = files["kw_dobc.h"]
    assert "double double_;" in h and "double register_;" in h
    assert "p->double_" in files["kw_dobc.c"] and "p->register_" in files["kw_dobc.c"]
    assert "`double_`" in files["README.md"] and "a name C or C++ reserves" in files["README.md"]
    folder = write(files, tmp_path / "gen")
    exe = build(folder, "kw", textwrap.dedent("""
        #include <stdio.h>
        #include "kw_dobc.h"
        int main(void)
        {
            kw_params p;
            kw_state s;
            const double x[2] = {0.25, -0.5}, r[1] = {1.0};
            double u, w;
            kw_params_default(&p);
            kw_init(&s, x, &p);
            if (kw_dobc_step(&s, x, r, 0.0, &p, &u, &w) != 0) return 1;
            printf("%.17g %.17g %.17g %.17g\\n", p.double_, p.register_, u, w);
            return 0;
        }
        """))
    out = run(exe)[0]
    assert out[0] == 2.0 and out[1] == 3.0
    assert out[2] == pytest.approx(2.0 * 0.25 + 3.0 * (1.0 + 0.5), abs=1e-12)  # w_hat = 0
    assert out[3] == 0.0


@needs_gcc
@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_model_without_controller(tmp_path, disc):
    model = _write_model(tmp_path / "obs.toml", """
        name = "obs"
        states = ["x1", "x2"]
        [parameters]
        k = 2.0
        [dynamics]
        f = ["x2", "-k*sin(x1)"]
        g1 = ["0", "1"]
        g2 = ["0", "1"]
        h = "x1"
        [observer]
        p0 = 3.0
        """)
    design = dobc_sym.derive(dobc_sym.load_model(model))
    files = cgen.generate_files(design, disc)
    h, c = files["obs_dobc.h"], files["obs_dobc.c"]
    assert "#define obs_NR 0" in h
    assert "dobc_step" not in h and "dobc_step" not in c
    assert "obs_control" not in h and "obs_control" not in c
    assert "r[" not in h and "r[" not in c            # never an r[0] array
    folder = write(files, tmp_path / "gen")
    exe = build(folder, "obs", textwrap.dedent("""
        #include <math.h>
        #include <stdio.h>
        #include "obs_dobc.h"
        int main(void)
        {
            obs_params p;
            obs_state s;
            double x[2] = {0.3, 0.0}, w = 1.0;
            int k;
            obs_params_default(&p);
            obs_init(&s, x, &p);
            if (obs_observer_update(&s, x, 0.0, -1.0, &p, &w) != obs_EDT) return 2;
            for (k = 0; k < 3000; ++k) {   /* a constant disturbance of 0.5 at rest: x fixed */
                const double u = p.k*sin(x[0]) - 0.5;
                if (obs_observer_update(&s, x, u, 1e-3, &p, &w) != 0) return 1;
            }
            printf("%.17g\\n", w);
            return 0;
        }
        """))
    # at rest with u = k sin(x1) - 0.5 the plant is held by w = 0.5; the observer converges
    assert run(exe)[0][0] == pytest.approx(0.5, abs=1e-3)


# ------------------------------------------------------------------ the printer

def _coverage_system():
    """Every function the parser accepts, powers of every kind, pi, E, a Float."""
    x1, x2 = sp.symbols("x1 x2", real=True)
    a, b, yd = sp.symbols("a b yd", real=True)
    expr = (sp.sin(x1) * sp.cos(x2) + sp.tan(x1) / 3 + sp.exp(-x1) * sp.log(x1 + 2)
            + sp.sqrt(x1 + 1) + sp.tanh(x2) + sp.sinh(x1) - sp.cosh(x2) / 7 + sp.asin(x1 / 2)
            + sp.acos(x1 / 3) + sp.atan(x2) + sp.atan2(x2, x1 + 2) + sp.Abs(x2 - 0.25)
            + sp.sign(x2) + sp.pi * x1 ** -2 + sp.E * (x1 + 1) ** sp.Rational(3, 2)
            + (x1 + 3) ** sp.Rational(-1, 2) + a * x1 ** 5 - b * x2 ** 4
            + sp.Float("0.125") * x1 ** 3
            + (x1 + 2) ** sp.Rational(1, 3))
    system = dobc_sym.ControlAffineSystem(
        states=[x1, x2], f=[x2, expr], g1=[0, 1], g2=[0, 1], h=x1,
        parameters={a: 1.5, b: 0.5}, p0=2.0, references=[yd],
        alpha=-expr + a * (yd - x1) - b * x2, name="cover")
    return (x1, x2, a, b), system


@needs_gcc
def test_printer_covers_the_functions(tmp_path):
    (x1, x2, a, b), system = _coverage_system()
    design = dobc_sym.derive(system)
    files = cgen.generate_files(design)
    c = files["cover_dobc.c"]
    assert "pow(" in c                      # the cube root has no better C99 form
    for fn in ("sin(", "cos(", "tan(", "exp(", "log(", "sqrt(", "tanh(", "sinh(", "cosh(",
               "asin(", "acos(", "atan(", "atan2(", "fabs(", "> 0.0"):
        assert fn in c, fn
    folder = write(files, tmp_path / "gen")
    points = [(0.3, 0.7, 0.1, 1.2), (0.45, -0.2, -0.3, -0.9), (0.12, 0.05, 2.0, 0.0)]
    body = "\n".join(
        f"    {{ const double x[2] = {{{p[0]!r}, {p[1]!r}}}; const double zz = {p[2]!r}; "
        f"const double r[1] = {{{p[3]!r}}}; double zd; "
        f"cover_observer_rhs(x, &zz, 0.75, &prm, &zd); "
        f"printf(\"%.17g %.17g %.17g\\n\", zd, cover_disturbance_estimate(x, &zz, &prm), "
        f"cover_control(x, 0.4, r, &prm)); }}" for p in points)
    exe = build(folder, "cover", "#include <stdio.h>\n#include \"cover_dobc.h\"\n"
                "int main(void)\n{\n    cover_params prm;\n    cover_params_default(&prm);\n"
                + body + "\n    return 0;\n}\n")
    out = run(exe)
    values = dict(zip(design.param_symbols, design.default_params()))
    yd = design.system.references[0]
    for row, (v1, v2, zz, r) in zip(out, points):
        sub = {x1: v1, x2: v2, design.z_symbol: zz, design.system.input: 0.75,
               design.w_hat_symbol: 0.4, yd: r, **values}
        expect = [float(design.z_dot.xreplace(sub).evalf(30)),
                  float(design.w_hat.xreplace(sub).evalf(30)),
                  float(design.control.xreplace(sub).evalf(30))]
        assert np.allclose(row, expect, rtol=1e-12, atol=1e-12), (row, expect)


def test_unsupported_function_is_a_codegen_error():
    """The C backend cannot print erf: a CodegenError (#21 item 6), the CLI's exit 2."""
    x1, x2 = sp.symbols("x1 x2", real=True)
    system = dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, -sp.erf(x1)], g1=[0, 1],
                                          g2=[0, 1], h=x1, p0=1.0, name="erfy")
    design = dobc_sym.derive(system)
    with pytest.raises(CodegenError, match="erf"):
        cgen.generate_files(design)


@pytest.mark.parametrize("build, reason", [
    (lambda d, x, u: d.call("sin", [u]), "a function of it appears"),
    (lambda d, x, u: d.mul([(u, 2)]), "not affine in the variable"),
    (lambda d, x, u: d.mul([(x, 1), (u, -1)]), "not affine in the variable"),
])
def test_split_of_a_non_affine_expression_is_a_codegen_error(build, reason):
    """sin(u), u^2 and x/u are not affine in u: splitting them off is a CodegenError (#21
    item 6), while x + 3u splits into (x, 3)."""
    d = Dag()
    x, u = d.leaf("x[0]", "x1", 0), d.unknown("u")
    with pytest.raises(CodegenError, match=reason):
        d.split(build(d, x, u), u)
    free, slope = d.split(d.lin([(x, 1.0), (u, 3.0)]), u)
    assert free == x and slope == d.const(3.0)

def test_powers_and_numbers():
    d = Dag()
    x = d.leaf("x[0]", "x1", 0)
    y = d.leaf("x[1]", "x2", 1)
    blk = emit(d, [Output("a = {};", d.mul([(x, 5)])),
                   Output("b = {};", d.mul([(x, -2), (y, 1)])),
                   Output("c = {};", d.lin([(x, -1.0)])),
                   Output("e = {};", d.lin([(x, 0.1), (y, -1.0)], 2.0))], [], set())
    text = "\n".join(blk.lines)
    assert "pow" not in text
    assert "t1 = x1*x1;" in text                    # x^2 shared by x^5 and x^-2
    assert "a = t1*t1*x1;" in text and "b = x2/t1;" in text
    assert "c = -x1;" in text
    assert "0.1*x1 - x2 + 2.0" in text
    # a sum and its negation are one node
    s1 = d.lin([(x, 1.0), (y, 2.0)])
    s2 = d.lin([(x, -1.0), (y, -2.0)])
    assert d.scale_of(s2) == (s1, -1.0)
    assert cgen.c_number(1e-5) == "1e-05" and cgen.c_number(3.0) == "3.0"


@needs_gcc
def test_arm_compiles_and_matches_sympy(arm, tmp_path):
    for disc in cgen.DISCRETIZATIONS:
        files = cgen.generate_files(arm, disc)
        folder = write(files, tmp_path / disc)
        res = subprocess.run([GCC, *FLAGS, "-c", str(folder / "arm2_dobc.c"), "-o",
                              str(folder / "arm2.o")], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
    # the pieces against sympy at a few states
    pts = [(0.3, -0.4, 0.7, -0.2, 0.1), (1.2, 0.9, -1.5, 0.8, -2.0)]
    body = "\n".join(
        f"    {{ const double x[4] = {{{p[0]!r}, {p[1]!r}, {p[2]!r}, {p[3]!r}}}; "
        f"const double zz = {p[4]!r}; const double r[1] = {{0.2}}; double zd; "
        f"arm2_observer_rhs(x, &zz, 1.5, &prm, &zd); "
        f"printf(\"%.17g %.17g\\n\", zd, arm2_control(x, 0.3, r, &prm)); }}" for p in pts)
    exe = build(folder, "arm2", "#include <stdio.h>\n#include \"arm2_dobc.h\"\n"
                "int main(void)\n{\n    arm2_params prm;\n    arm2_params_default(&prm);\n"
                + body + "\n    return 0;\n}\n")
    out = run(exe)
    values = dict(zip(arm.param_symbols, arm.default_params()))
    s = arm.system
    for row, p in zip(out, pts):
        sub = {**dict(zip(s.states, p[:4])), arm.z_symbol: p[4], s.input: 1.5,
               arm.w_hat_symbol: 0.3, s.references[0]: 0.2, **values}
        expect = [float(arm.z_dot.xreplace(sub)), float(arm.control.xreplace(sub))]
        assert np.allclose(row, expect, rtol=1e-12, atol=1e-12)


def test_templates_are_found():
    env = cgen.template_env()
    for name in ("NAME_dobc.h.j2", "NAME_dobc.c.j2", "README.md.j2"):
        assert env.get_template(name) is not None


def test_one_cached_jinja_environment():
    """#21 item 6: the C target, the FMU and the report render through one cached environment
    function (built once per template folder and escaping, not per file)."""
    from dobc_sym import templating
    from dobc_sym.backends import fmu
    from dobc_sym.reporting.render import environment
    assert cgen.template_env() is templating.environment("c") is cgen.template_env()
    assert fmu.template_env() is templating.environment("fmu")
    assert environment("html") is environment("html")
    assert environment("html").autoescape and not environment("md").autoescape
    # the C target's outputs, one set for every shape (no vector template any more)
    from dobc_sym.backends.c.files import OUTPUTS
    assert [t for t, _ in OUTPUTS] == ["NAME_dobc.h.j2", "NAME_dobc.c.j2", "README.md.j2"]


@needs_gcc
def test_names_that_clash_with_the_generated_code(tmp_path):
    """States, parameters and references named like the functions' own parameters, locals,
    temporaries or C keywords still give clean C (-Wshadow included)."""
    model = _write_model(tmp_path / "nasty.toml", """
        name = "nasty"
        states = ["x", "s", "t1"]
        input = "tau"
        disturbance = "d"
        [parameters]
        p = 2.0
        r = 0.5
        dt = 3.0
        u = 1.5
        int = 2.0
        [dynamics]
        f = ["s", "t1", "-p*x - r*s - dt*t1**3 - u*sin(x)"]
        g1 = ["0", "0", "int"]
        g2 = ["0", "0", "1"]
        h = "x"
        [observer]
        p0 = 3.0
        [controller]
        references = ["u_prev", "w_est"]
        alpha = "u_prev - x - s + w_est*t1"
        """)
    design = dobc_sym.derive(dobc_sym.load_model(model))
    for disc in cgen.DISCRETIZATIONS:
        folder = write(cgen.generate_files(design, disc), tmp_path / disc)
        res = subprocess.run([GCC, *FLAGS, "-c", str(folder / "nasty_dobc.c"), "-o",
                              str(folder / "n.o")], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


@needs_gcc
def test_controller_without_references(tmp_path):
    model = _write_model(tmp_path / "noref.toml", """
        name = "noref"
        states = ["x1", "x2"]
        [parameters]
        k = 3.0
        [dynamics]
        f = ["x2", "-x1"]
        g1 = ["0", "1"]
        g2 = ["0", "1"]
        h = "x1"
        [observer]
        p0 = 2.0
        [controller]
        alpha = "-k*x1 - x2"
        """)
    design = dobc_sym.derive(dobc_sym.load_model(model))
    files = cgen.generate_files(design)
    h = files["noref_dobc.h"]
    assert "#define noref_NR 0" in h and "r[" not in h and "const double *r" in h
    folder = write(files, tmp_path / "gen")
    exe = build(folder, "noref", textwrap.dedent("""
        #include <stdio.h>
        #include "noref_dobc.h"
        int main(void)
        {
            noref_params p;
            noref_state s;
            const double x[2] = {0.5, 0.25};
            double u, w;
            noref_params_default(&p);
            noref_init(&s, x, &p);
            if (noref_dobc_step(&s, x, NULL, 0.0, &p, &u, &w) != 0) return 1;
            printf("%.17g %.17g\\n", u, noref_control(x, 1.0, NULL, &p));
            return 0;
        }
        """))
    out = run(exe)[0]
    assert out[0] == pytest.approx(-3.0 * 0.5 - 0.25) and out[1] == pytest.approx(-1.75 - 1.0)


# ================================================================================ vector models
# The C target for vector models (#14) on the two-link arm with torques on both joints.  Compiled
# with the strict flags of this file (gcc c99 and gnu17, clang, the header with g++); the C
# steps are compared with the registry's sympy update (dobc_sym.design.discrete) evaluated with
# numpy at random points.  Values checked by hand are in the comments.

ARM_TORQUES = ROOT / "examples" / "arm2_torques.toml"
VECTOR_FLAGS = ["-O2", *WARNINGS, *PROTOTYPES]     # -std= given by each command
N = "arm2_torques"
EINPUT, ERANGE, WDOMAIN, WSTEP = -2, -3, 1, 2

#: a driver: the first line of stdin is x0, each further line "x[4] u_prev[2] dt" one update;
#: it prints the return value and w_hat after each, and whether a failed call changed the state
DRIVER = textwrap.dedent("""
    #include <stdio.h>
    #include <string.h>
    #include <math.h>
    #include "arm2_torques_dobc.h"
    int main(int argc, char **argv)
    {
        arm2_torques_params p;
        arm2_torques_state s, before;
        double x[arm2_torques_NX], u[arm2_torques_NU], w[arm2_torques_NW] = {0.0, 0.0}, dt;
        arm2_torques_params_default(&p);
        if (argc > 1 && argv[1][0] == 'n') {
            p.b = NAN;
        }
        if (scanf("%lf %lf %lf %lf", &x[0], &x[1], &x[2], &x[3]) != 4) {
            return 1;
        }
        arm2_torques_init(&s, x, &p);
        while (scanf("%lf %lf %lf %lf %lf %lf %lf", &x[0], &x[1], &x[2], &x[3], &u[0], &u[1],
                     &dt) == 7) {
            double w_old[arm2_torques_NW];
            memcpy(&before, &s, sizeof s);
            memcpy(w_old, w, sizeof w);
            const int rc = arm2_torques_observer_update(&s, x, u, dt, &p, w);
            const int same = memcmp(&before, &s, sizeof s) == 0 && memcmp(w_old, w, sizeof w) == 0;
            printf("%d %d %.17g %.17g\\n", rc, same, w[0], w[1]);
        }
        return 0;
    }
""")


@pytest.fixture(scope="module")
def arm_torques():
    return dobc_sym.derive(dobc_sym.load_model(ARM_TORQUES))


@pytest.fixture(scope="module")
def folders(arm_torques, tmp_path_factory):
    out = {}
    for method in discrete.METHODS:
        folder = tmp_path_factory.mktemp(f"vec_{method}")
        for name, text in cgen.generate_files(arm_torques, method).items():
            (folder / name).write_text(text)
        out[method] = folder
    return out


def _run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert res.returncode == 0, res.stderr
    return res


@pytest.fixture(scope="module")
def drivers(folders):
    if GCC is None:
        pytest.skip("gcc is not installed")
    out = {}
    for method, folder in folders.items():
        (folder / "drv.c").write_text(DRIVER)
        _run([GCC, "-std=c99", *VECTOR_FLAGS, "-I", folder, folder / f"{N}_dobc.c",
              folder / "drv.c", "-o", folder / "drv", "-lm"])
        out[method] = folder / "drv"
    return out


def steps(exe, x0, rows, *args) -> np.ndarray:
    text = " ".join(repr(float(v)) for v in x0) + "\n"
    text += "\n".join(" ".join(repr(float(v)) for v in r) for r in rows) + "\n"
    res = _run([exe, *args], input=text)
    return np.array([[float(v) for v in line.split()] for line in res.stdout.splitlines()])


# ------------------------------------------------------------------ compiling

@pytest.mark.parametrize("method", discrete.METHODS)
@pytest.mark.parametrize("cc, std", [("gcc", "c99"), ("gcc", "gnu17"), ("clang", "c99"),
                                     ("clang", "gnu17")])
def test_compiles_with_the_strict_flags(folders, method, cc, std):
    path = GCC if cc == "gcc" else CLANG
    if path is None:
        pytest.skip(f"{cc} is not on PATH")
    folder = folders[method]
    _run([path, f"-std={std}", *VECTOR_FLAGS, "-c", folder / f"{N}_dobc.c",
          "-o", folder / f"{cc}_{std}.o"])


def test_the_header_compiles_in_cxx(folders):
    if GXX is None:
        pytest.skip("g++ is not on PATH")
    folder = folders["lowpass"]
    (folder / "h.cpp").write_text(f'#include "{N}_dobc.h"\nint main() {{ {N}_state s; '
                                  f'{N}_params p; {N}_params_default(&p); (void)s; '
                                  f'return {N}_NU + {N}_NW == 4 ? 0 : 1; }}\n')
    _run([GXX, "-std=c++17", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-I", folder,
          "-c", folder / "h.cpp", "-o", folder / "h.o"])


def test_the_header_has_the_sizes_and_arrays(folders):
    header = (folders["lowpass"] / f"{N}_dobc.h").read_text()
    assert f"#define {N}_NU 2  /* inputs: u[0] = tau1, u[1] = tau2 */" in header
    assert f"#define {N}_NW 2" in header and f"#define {N}_NX 4" in header
    assert f"const double u_prev[{N}_NU]" in header and f"double w_hat[{N}_NW])" in header
    assert "double p0_12;" in header            # P0's entries after the parameters
    assert "malloc" not in (folders["lowpass"] / f"{N}_dobc.c").read_text()


# ------------------------------------------------------------------ the registry's update

def _numeric(design, method):
    """The registry's update as a numpy function of (x, x_prev, z, u, dt)."""
    up = discrete.observer_update(design, method)
    params = dict(zip(design.param_symbols, design.default_params()))
    args = [*design.system.states, *up.previous, *design.z_symbol, *design.system.inputs, up.dt]
    p_fn = sp.lambdify(design.system.states, [e.xreplace(params) for e in design.p], "numpy")
    if up.matrix is not None:
        A = sp.lambdify(args, up.matrix.xreplace(params), "numpy")
        b = sp.lambdify(args, up.rhs.xreplace(params), "numpy")

        def w_next(*a):
            return np.linalg.solve(np.array(A(*a), float), np.array(b(*a), float).ravel())
    else:
        f = sp.lambdify(args, [e.xreplace(params) for e in up.w_hat_next], "numpy")

        def w_next(*a):
            return np.array(f(*a), float)
    return w_next, lambda x: np.array(p_fn(*x), float)


@needs_gcc
@pytest.mark.parametrize("method", discrete.METHODS)
def test_the_c_step_is_the_registry_update(arm_torques, drivers, method):
    # three updates from random samples inside the domain, random torques and periods; the
    # observer state between them is z = w_hat - p(x) (w_hat = z + p)
    rng = np.random.default_rng(14)
    w_next, p_of = _numeric(arm_torques, method)
    limit = vector_step_limit(arm_torques, discrete.discretization(method)) or 0.05
    xs = [rng.uniform([-1, -1, -2, -2], [1, 1, 2, 2]) for _ in range(4)]
    rows = [[*xs[k + 1], *rng.uniform(-3, 3, 2), rng.uniform(0.2, 0.9) * limit]
            for k in range(3)]
    got = steps(drivers[method], xs[0], rows)
    z = -p_of(xs[0])                         # init: w_hat = 0
    for k, row in enumerate(rows):
        w = w_next(*row[:4], *xs[k], *z, *row[4:6], row[6])
        assert got[k][0] == 0 and got[k][1] == 0       # success, and the state changed
        assert np.allclose(got[k][2:], w, rtol=1e-10, atol=1e-10), (k, got[k], w)
        z = w - p_of(row[:4])


def test_the_rk4_disc_radius_is_inside_its_stability_region():
    # R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24; the largest disc D(-r, r) with |R| <= 1 has
    # r = 1.39264678... (bisection; it touches the real-axis limit -2.785293... = -2r), so the
    # registry's 1.39 leaves a margin of 0.0026, and a disc 0.01 wider leaves the region
    def worst(r):
        z = -r + r * np.exp(1j * np.linspace(0, 2 * np.pi, 100_001))
        return np.max(np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24))
    r = discrete.discretization("rk4").disc_radius
    assert r == 1.39 and worst(r) <= 1.0 and worst(1.3926467) <= 1.0 + 1e-12
    assert worst(1.40) > 1.0
    assert discrete.discretization("euler").disc_radius == 1.0     # Euler's region is D(-1, 1)
    assert discrete.discretization("lowpass").disc_radius is None


# ------------------------------------------------------------------ the low-pass at large dt

def _at_rest(arm_torques, q, d):
    """The torques that hold the arm at rest at q against gravity and the disturbance d:
    tau + d = G(q) with G = (ga cos q1 + gb cos(q1 + q2), gb cos(q1 + q2))."""
    ga, gb = 14.715, 4.905
    G = np.array([ga * math.cos(q[0]) + gb * math.cos(q[0] + q[1]), gb * math.cos(q[0] + q[1])])
    return G - np.array(d)


@needs_gcc
def test_the_low_pass_is_a_contraction_at_dt_lambda_max_10(arm_torques, drivers):
    # At rest at q = (0.3, 0.5) under tau = G(q) - d the samples do not move: phi(x) = phi(x_prev)
    # = 0, L = M^-1 (tau - G) = -M^-1 d, so the system is (I + dt P0 D) w = w_prev + dt P0 D d,
    # whose fixed point is w = d: e_k = (I + dt M)^-1 e_(k-1), M = 20 M(q)^-1 (symmetric).  Its
    # eigenvalues at cos(0.5) = 0.877583: M(q) = [[2.544249, 0.772125], [0.772125, 0.333333]],
    # tr = 2.877583, det = 0.251906, lambda(M(q)) = 1.438791 -+ sqrt(2.070120 - 0.251906) =
    # 0.090379 and 2.787203, so lambda(P0 D) = 7.1757 and 221.29; dt lambda_max = 10 gives
    # dt = 0.045190 s (305 times Euler's limit), and the slow direction shrinks by
    # 1/(1 + dt 7.1757) = 0.75514 per step (a symmetric M: exactly), never less than the
    # certified 1/(1 + dt lambda0)
    q = (0.3, 0.5)
    d = (1.5, -0.7)
    Mq = np.array([[5 / 3 + math.cos(q[1]), 1 / 3 + 0.5 * math.cos(q[1])],
                   [1 / 3 + 0.5 * math.cos(q[1]), 1 / 3]])
    lam = np.linalg.eigvalsh(20 * np.linalg.inv(Mq))
    assert lam == pytest.approx([7.1757, 221.29], rel=1e-4)
    dt = 10 / lam[-1]
    x = [q[0], q[1], 0.0, 0.0]
    got = steps(drivers["lowpass"], x, [[*x, *_at_rest(arm_torques, q, d), dt]] * 60)
    assert (got[:, 0] == 0).all()
    err = np.linalg.norm(got[:, 2:] - d, axis=1)
    shrink = err[1:30] / err[:29]
    # the certified bound
    assert (shrink <= 1 / (1 + dt * float(arm_torques.lambda0)) + 1e-12).all()
    # the fast direction (factor 1/11) dies out within a few steps, then the slow one is left
    assert shrink[8:] == pytest.approx(1 / (1 + dt * lam[0]), rel=1e-6)
    assert err[-1] < 1e-6 and np.isfinite(got).all()


# ------------------------------------------------------------------ return flags

@needs_gcc
@pytest.mark.parametrize("method, radius", [("euler", 1.0), ("rk4", 1.39)])
def test_euler_and_rk4_flag_a_dt_past_their_certified_limit(arm_torques, drivers, method, radius):
    # lambda0 = 20/2.93374 = 6.8172 by hand (test_derivation.py), certified a little below; nu =
    # 20/min lambda_min(M) = 20/0.066276 = 301.77 by hand at q2 = 0 (tr M = 3, det M = 7/36,
    # lambda_min = 1.5 - sqrt(2.25 - 7/36)), certified a little above: Euler's limit
    # 2 lambda0/nu^2 = 1.4972e-4 s by hand, the certified one at most that and within 2 %;
    # RK4's is 1.39 times it
    hand = radius * 2 * (20 / 2.93374) / (20 / 0.066276) ** 2
    assert hand == pytest.approx(radius * 1.4972e-4, rel=1e-4)
    limit = vector_step_limit(arm_torques, discrete.discretization(method))
    assert 0.98 * hand <= limit <= hand
    x = [0.2, -0.4, 0.1, 0.3]
    got = steps(drivers[method], x, [[*x, 0.5, -0.5, 0.99 * limit],
                                      [*x, 0.5, -0.5, 1.01 * limit],
                                      [4.0, -0.4, 0.1, 0.3, 0.5, -0.5, 0.5 * limit]])
    assert got[0][0] == 0 and got[1][0] == WSTEP and got[2][0] == WDOMAIN   # q1 = 4 > 3.2
    assert np.isfinite(got[:, 2:]).all()


@needs_gcc
@pytest.mark.parametrize("method", discrete.METHODS)
def test_a_non_finite_x_leaves_the_state_unchanged(drivers, method):
    x = [0.2, -0.4, 0.1, 0.3]
    rows = [[*x, 0.5, -0.5, 1e-4], [0.2, math.nan, 0.1, 0.3, 0.5, -0.5, 1e-4],
            [0.2, -0.4, math.inf, 0.3, 0.5, -0.5, 1e-4], [*x, 0.5, math.nan, 1e-4],
            [*x, 0.5, -0.5, -1.0]]
    got = steps(drivers[method], x, rows)
    assert got[0][:2].tolist() == [0, 0]
    assert got[1][:2].tolist() == [EINPUT, 1] and got[2][:2].tolist() == [EINPUT, 1]
    assert got[3][:2].tolist() == [EINPUT, 1] and got[4][:2].tolist() == [-1, 1]   # EDT


@needs_gcc
def test_a_non_finite_or_singular_solve_is_erange_and_changes_nothing(drivers):
    # dt = 1e300 is fine (the low-pass is stable for every dt: ŵ → the model-inverse
    # estimate; the 2×2 system, of entries about dt*20*|D(x)| = 1e302 here, is scaled by
    # 1/(1 + dt) before Cramer's rule, whose products would overflow without); dt = 1e308 makes
    # dt*L(x) (gravity torques through D, |L| > 2) overflow to infinity in the right-hand side; a
    # NaN parameter makes the system NaN; both are ERANGE with nothing stored
    x = [0.2, -0.4, 0.1, 0.3]
    got = steps(drivers["lowpass"], x, [[*x, 0.5, -0.5, 1e300], [*x, 0.5, -0.5, 1e308],
                                        [0.21, -0.4, 0.1, 0.3, 0.5, -0.5, 1e-3]])
    assert got[0][:2].tolist() == [0, 0] and np.isfinite(got[0]).all()
    assert got[1][:2].tolist() == [ERANGE, 1] and got[2][:2].tolist() == [0, 0]
    got = steps(drivers["lowpass"], x, [[*x, 0.5, -0.5, 1e-3]], "nan")
    assert got[0][:2].tolist() == [ERANGE, 1]


@needs_gcc
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_a_non_finite_runge_kutta_update_is_erange_and_changes_nothing(drivers, method):
    # dt = 1e308 overflows z + dt*z_dot (WSTEP is a warning, the update is computed): ERANGE
    # with nothing stored, and the next update goes on from the kept state; a NaN parameter
    # makes every new value NaN
    x = [0.2, -0.4, 0.1, 0.3]
    got = steps(drivers[method], x, [[*x, 0.5, -0.5, 1e308], [0.21, -0.4, 0.1, 0.3, 0.5, -0.5,
                                                               1e-4]])
    assert got[0][:2].tolist() == [ERANGE, 1] and got[1][:2].tolist() == [0, 0]
    assert np.isfinite(got[1]).all()
    got = steps(drivers[method], x, [[*x, 0.5, -0.5, 1e-4]], "nan")
    assert got[0][:2].tolist() == [ERANGE, 1]


def test_the_one_finite_test_is_the_test_of_each_value():
    # isfinite((v1 - v1) + (v2 - v2) + ...) == isfinite(v1) && isfinite(v2) && ..., in doubles
    # (numpy float64, round to nearest), for the values where a sum could go wrong
    from itertools import product

    from dobc_sym.backends.c.flags import all_finite
    big = np.finfo(float).max
    special = [0.0, -0.0, 1.0, -3.5, big, -big, 5e-324, math.inf, -math.inf, math.nan]
    lines, ops = all_finite(["v0", "v1", "v2"], "return 1;")
    test = " ".join(lines)
    assert test.startswith("if (!isfinite(") and ops == 5
    expr = test[test.index("isfinite(") + 9:test.rindex(")) {")]
    with np.errstate(all="ignore"):
        for vals in product(special, repeat=3):
            env = {f"v{i}": np.float64(v) for i, v in enumerate(vals)}
            got = bool(np.isfinite(eval(expr.replace("    ", ""), {}, env)))
            assert got == all(math.isfinite(v) for v in vals), vals


def test_the_command_writes_the_vector_c(tmp_path, capsys):
    from dobc_sym.cli import main
    out = tmp_path / "c"
    assert main(["generate", str(ARM_TORQUES), "--target", "c", "--discretization", "euler",
                 "--out", str(out)]) == 0
    assert (out / f"{N}_dobc.h").is_file() and "WSTEP" in (out / "README.md").read_text()


# ------------------------------------------------------------------ with the controller

CT_DRIVER = textwrap.dedent("""
    #include <stdio.h>
    #include "arm2_torques_dobc.h"
    int main(void)
    {
        arm2_torques_params p;
        arm2_torques_state s;
        double x[arm2_torques_NX], r[arm2_torques_NR], u[arm2_torques_NU], w[arm2_torques_NW];
        double dt, uc[arm2_torques_NU];
        arm2_torques_params_default(&p);
        if (scanf("%lf %lf %lf %lf", &x[0], &x[1], &x[2], &x[3]) != 4) {
            return 1;
        }
        arm2_torques_init(&s, x, &p);
        while (scanf("%lf %lf %lf %lf %lf %lf %lf", &x[0], &x[1], &x[2], &x[3], &r[0], &r[1],
                     &dt) == 7) {
            const int rc = arm2_torques_dobc_step(&s, x, r, dt, &p, u, w);
            arm2_torques_control(x, w, r, &p, uc);
            printf("%d %.17g %.17g %.17g %.17g %.17g %.17g\\n", rc, w[0], w[1], u[0], u[1],
                   uc[0], uc[1]);
        }
        return 0;
    }
""")


@pytest.fixture(scope="module")
def computed_torque(tmp_path_factory):
    # the computed-torque arm of test_derivation.py: poles -8, -8 per joint, references yd_1,
    # yd_2
    text = ARM_TORQUES.read_text().replace(
        "[domain]", '[controller]\nkind = "feedback_linearization"\n'
        'poles = [[-8, -8], [-8, -8]]\nreferences = ["yd_1", "yd_2"]\n\n[domain]')
    path = tmp_path_factory.mktemp("ct") / "ct.toml"
    path.write_text(text)
    return dobc_sym.derive(dobc_sym.load_model(path))


@needs_gcc
@pytest.mark.parametrize("method", discrete.METHODS)
def test_dobc_step_is_the_update_then_the_law(computed_torque, method, tmp_path):
    # dobc_step = the registry's update under the last u it returned (0 after init), then
    # u = alpha(x, r) + beta w_hat at the new sample (beta = -I: u = alpha - w_hat); control()
    # gives the same u from w_hat
    d = computed_torque
    for name, text in cgen.generate_files(d, method).items():
        (tmp_path / name).write_text(text)
    (tmp_path / "ct.c").write_text(CT_DRIVER)
    _run([GCC, "-std=c99", *VECTOR_FLAGS, "-I", tmp_path, tmp_path / f"{N}_dobc.c",
          tmp_path / "ct.c", "-o", tmp_path / "ct", "-lm"])
    w_next, p_of = _numeric(d, method)
    params = dict(zip(d.param_symbols, d.default_params()))
    law = sp.lambdify([*d.system.states, *d.system.references, *d.w_hat_symbol],
                      [e.xreplace(params) for e in d.control], "numpy")
    rng = np.random.default_rng(8)
    limit = vector_step_limit(d, discrete.discretization(method)) or 0.02
    xs = [rng.uniform([-1, -1, -2, -2], [1, 1, 2, 2]) for _ in range(4)]
    rows = [[*xs[k + 1], *rng.uniform(-1, 1, 2), rng.uniform(0.2, 0.9) * limit]
            for k in range(3)]
    got = steps(tmp_path / "ct", xs[0], rows)
    z, u = -p_of(xs[0]), np.zeros(2)
    for k, row in enumerate(rows):
        w = w_next(*row[:4], *xs[k], *z, *u, row[6])
        u = np.array(law(*row[:4], *row[4:6], *w), float)
        assert got[k][0] == 0
        assert np.allclose(got[k][1:3], w, rtol=1e-10, atol=1e-10)
        assert np.allclose(got[k][3:5], u, rtol=1e-10, atol=1e-9)
        assert np.allclose(got[k][5:7], got[k][3:5], rtol=1e-14, atol=1e-12)
        z = w - p_of(row[:4])


def test_one_table_of_step_builders_covers_every_kind_and_shape():
    """#21 item 3: the C step builders are registered by (kind, shape) in one table, and
    every kind of the discretization registry has a builder for the scalar and the vector
    shape."""
    from dobc_sym.backends.c.steps import BUILDERS
    from dobc_sym.design.discrete import DISCRETIZATIONS
    kinds = {m.kind for m in DISCRETIZATIONS.values()}
    assert set(BUILDERS) == {(k, vector) for k in kinds for vector in (False, True)}


DIAGONAL = """
name = "diag{q}"
states = [{states}]
inputs = [{inputs}]
disturbances = [{dists}]
[dynamics]
f = [{f}]
g1 = [{eye}]
g2 = [{eye}]
h = [{states}]
[observer]
P0 = [{p0}]
"""


@needs_gcc
@pytest.mark.parametrize("q", [2, 3])
def test_the_low_pass_solve_of_each_size_by_hand(write_model, tmp_path, q):
    # x' = -x + u + w, h = x (q states, inputs, disturbances): rho = 1, phi = x, D = I,
    # L = L_(f+g1 u) phi = -x + u, P0 = diag(4, 5, 6)[:q]; from init at x0 = 0 (w_hat = 0) one
    # update to x under u: (1 + dt p_i) w_i = p_i (x_i - dt (-x0_i + u_i - x_i + u_i)/2), so
    # w_i = p_i (x_i (1 + dt/2) - dt u_i)/(1 + dt p_i): w_1 = 4 (1.05 - 0.05)/1.4 = 2.857142...
    # q = 2: Cramer's rule on the scaled system; q = 3: the pivoting solve on stack arrays
    names = [f"x{i + 1}" for i in range(q)]
    rows = ", ".join("[" + ", ".join('"1"' if i == j else '"0"' for j in range(q)) + "]"
                     for i in range(q))
    p0 = ", ".join("[" + ", ".join(str(4.0 + i) if i == j else "0.0" for j in range(q)) + "]"
                   for i in range(q))
    text = DIAGONAL.format(q=q, states=", ".join(f'"{n}"' for n in names),
                           inputs=", ".join(f'"u{i + 1}"' for i in range(q)),
                           dists=", ".join(f'"w{i + 1}"' for i in range(q)),
                           f=", ".join(f'"-{n}"' for n in names), eye=rows, p0=p0)
    design = dobc_sym.derive(dobc_sym.load_model(write_model(text, f"diag{q}.toml")))
    folder = write(cgen.generate_files(design, "lowpass"), tmp_path / "gen")
    name = f"diag{q}"
    x, u, dt = [1.0, 2.0, 3.0][:q], [0.5, -0.5, 0.25][:q], 0.1
    values = lambda v: ", ".join(repr(e) for e in v)  # noqa: E731
    driver = textwrap.dedent(f"""
        #include <stdio.h>
        #include "{name}_dobc.h"
        int main(void)
        {{
            {name}_params p;
            {name}_state s;
            const double x0[{q}] = {{0.0}}, x[{q}] = {{{values(x)}}}, u[{q}] = {{{values(u)}}};
            double w[{q}];
            int i;
            {name}_params_default(&p);
            {name}_init(&s, x0, &p);
            if ({name}_observer_update(&s, x, u, {dt!r}, &p, w) != 0) return 1;
            for (i = 0; i < {q}; ++i) printf("%.17g\\n", w[i]);
            return 0;
        }}
        """)
    got = run(build(folder, name, driver)).ravel()
    want = [(4.0 + i) * (x[i] * (1 + dt / 2) - dt * u[i]) / (1 + dt * (4.0 + i)) for i in range(q)]
    assert want[0] == pytest.approx(4 / 1.4, rel=1e-15)
    assert np.allclose(got, want, rtol=1e-14, atol=0)
    c = folder / f"{name}_dobc.c"
    assert ("Gaussian elimination" in c.read_text()) == (q == 3)
