"""The C target (dobc_sym.backends.c): the generated code compiles with strict flags, matches a
Python reference of the same sampled loop to 1e-9 for every discretization (lowpass, the
default, against dobc_sym.discrete's formula), and shows the paper's behaviour.  Hardening
(gcc and clang, sanitizers, valgrind, 1e-12 cross-checks, return flags) is in
test_c_hardening.py."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from support.compilers import GCC, STRICT_PROTOTYPES, needs_gcc

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.codegen.cprint import Output, emit
from dobc_sym.codegen.ir import Dag
from dobc_sym.design.discrete import observer_update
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
    # the int functions: the domain test (4), the inputs' isfinite (x and u_prev or r: 3) and
    # the new values' before the stores (observer_update: w_est, the pole's neg_q, decay and
    # ratio, n_x, D split in u: 7; dobc_step: those and u_new: 8)
    assert [n for n in ops if n] == ["14", "15"]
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
    # comparisons: WSTEP 1, domain 4, isfinite of x and r 3 and of the six new values
    # (z_new, rate_0, rate_u, lam, u_new, w_est) before the stores 6
    assert re.search(r"int duffing_dobc_step\(.*?Total ops: 37; return flags: 14 comparisons",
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
