"""Hardening of the generated C (issue 8), for every model in examples/*.toml:

* it compiles with gcc and clang at ``-std=c99 -Wall -Wextra -Wpedantic -Werror -Wconversion
  -Wshadow`` for every discretization (clang is skipped, with the reason, when absent);
* the object files allocate nothing (no malloc/calloc/realloc/free) and have no writable data
  (no D/B/C symbols of nm): the functions are reentrant; they call <math.h> only;
* observer_rhs, disturbance_estimate and control agree with the CasADi Functions
  (dobc_sym.backends.casadi.to_casadi) and with a sympy-lambdify evaluation of the derivation's
  expressions to 1e-12 at 10 000 random points inside the [domain] box (states without bounds:
  [-1, 1]).  "Relative" is relative to the *magnitude* of the expression at the point (see
  :func:`value_and_magnitude`: the value with every sum replaced by the sum of its terms'
  magnitudes, recursively), the scale at which a float64 evaluation is exact up to a few ulps;
  for an expression without cancellation it is the plain relative error;
* the lowpass update equals dobc_sym.discrete.observer_update(design, "lowpass") (z_next and
  w_hat_next, evaluated in 40-digit mpmath) to 1e-12 relative to the magnitude of its terms, over
  dt·p0·n from 1e-9 to 30;
* outside the domain a step returns finite numbers wherever the formulas are finite, with the
  WDOMAIN bit; inside it does not; a bad dt is NAME_EDT and a NaN in x NAME_EINPUT, with the
  state untouched (tests/test_c_nonfinite.py has the rest of issue #12 item 11);
* the Duffing closed loop runs clean under -fsanitize=address,undefined,float-divide-by-zero and
  under valgrind for all three discretizations, and the euler WSTEP bit is set at dt·p0·n = 2.1
  and not at 1.9.

Each model is derived, generated and compiled once (module-scoped caches).
"""
from __future__ import annotations

import functools
import math
import operator
import shutil
import textwrap
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from conftest import scalar_examples
import sympy as sp
from support.compilers import GCC, SANITIZE, STRICT, compiler, needs_gcc, run, sanitizer_env

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.design.discrete import observer_update

ROOT = Path(__file__).resolve().parents[1]
MODELS = scalar_examples()       # the scalar C API (the vector C: tests/test_c.py)
DUFFING = ROOT / "examples" / "duffing.toml"
NM, VALGRIND = shutil.which("nm"), shutil.which("valgrind")
N_POINTS = 10_000
TOL = 1e-12
HEAP = {"malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign", "strdup"}
#: libm functions the compiler itself calls (gcc fuses sin(a) and cos(a) into sincos)
COMPILER_LIBM = {"sincos"}

pytestmark = needs_gcc


# ----------------------------------------------------------------------------- the models

@dataclass
class Model:
    path: Path
    design: object
    folder: Path
    name: str
    has_ctrl: bool
    nx: int
    nr: int
    objects: dict = field(default_factory=dict)     # (discretization, compiler) -> .o
    programs: dict = field(default_factory=dict)    # (kind, discretization, compiler) -> exe

    def source(self, disc: str) -> Path:
        return self.folder / disc / f"{self.name}_dobc.c"

    def obj(self, disc: str, cc: str) -> Path:
        """The generated C compiled with the strict flags (once)."""
        key = (disc, cc)
        if key not in self.objects:
            out = self.folder / disc / f"{self.name}_{cc}.o"
            res = run([compiler(cc), *STRICT, "-O2", "-c", self.source(disc), "-o", out])
            assert res.returncode == 0 and not res.stderr, \
                f"{cc} {self.path.name} ({disc}):\n{res.stderr}"
            self.objects[key] = out
        return self.objects[key]

    def program(self, kind: str, disc: str, cc: str, driver: str,
                flags: tuple = ("-O2",)) -> Path:
        """A driver linked with the generated C (built once per kind, discretization and
        compiler)."""
        key = (kind, disc, cc, flags)
        if key not in self.programs:
            folder = self.folder / disc
            src = folder / f"{kind}_{cc}.c"
            src.write_text(driver)
            exe = folder / f"{kind}_{cc}_{len(self.programs)}"
            res = run([compiler(cc), *STRICT, *flags, "-I", folder, self.source(disc), src,
                       "-o", exe, "-lm"])
            assert res.returncode == 0, f"{cc} {kind} {self.path.name} ({disc}):\n{res.stderr}"
            self.programs[key] = exe
        return self.programs[key]


_CACHE: dict[Path, Model] = {}


def prepared(path: Path, tmp_factory) -> Model:
    if path not in _CACHE:
        design = dobc_sym.derive(dobc_sym.load_model(path))
        name = design.system.name
        folder = tmp_factory.mktemp(name)
        for disc in cgen.DISCRETIZATIONS:
            (folder / disc).mkdir()
            for fname, text in cgen.generate_files(design, disc).items():
                (folder / disc / fname).write_text(text)
        has_ctrl = design.control is not None
        _CACHE[path] = Model(path, design, folder, name, has_ctrl, len(design.system.states),
                             len(design.system.references) if has_ctrl else 0)
    return _CACHE[path]


@pytest.fixture(scope="module", params=MODELS, ids=lambda p: p.stem)
def model(request, tmp_path_factory) -> Model:
    return prepared(request.param, tmp_path_factory)


@pytest.fixture(scope="module")
def duffing(tmp_path_factory) -> Model:
    return prepared(DUFFING, tmp_path_factory)


def test_examples_are_found():
    assert DUFFING in MODELS and len(MODELS) >= 2


# ----------------------------------------------------------------------------- compilation

@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_strict_compile(model, cc):
    for disc in cgen.DISCRETIZATIONS:
        model.obj(disc, cc)


def test_no_heap_no_globals_math_h_only(model):
    if NM is None:
        pytest.skip("nm is not on PATH")
    for disc in cgen.DISCRETIZATIONS:
        obj = model.obj(disc, "gcc")
        undefined = set(run([NM, "-u", obj]).stdout.split()) - {"U"}
        assert not undefined & HEAP, (disc, undefined & HEAP)
        assert undefined <= cgen.MATH_H | COMPILER_LIBM, (disc, undefined - cgen.MATH_H)
        symbols = [line.split() for line in run([NM, obj]).stdout.splitlines()]
        writable = [s for s in symbols if len(s) == 3 and s[1] in "DdBbCcGgSs"]
        assert not writable, (disc, writable)
        defined = {s[2] for s in symbols if len(s) == 3 and s[1] == "T"}
        assert f"{model.name}_init" in defined and f"{model.name}_observer_update" in defined


# ----------------------------------------------------------------------------- cross-checks

_DERIV = {
    sp.sin: (np.sin, np.cos), sp.cos: (np.cos, lambda a: -np.sin(a)),
    sp.tan: (np.tan, lambda a: 1.0 + np.tan(a) ** 2), sp.exp: (np.exp, np.exp),
    sp.log: (np.log, lambda a: 1.0 / a), sp.tanh: (np.tanh, lambda a: 1.0 - np.tanh(a) ** 2),
    sp.sinh: (np.sinh, np.cosh), sp.cosh: (np.cosh, np.sinh),
    sp.asin: (np.arcsin, lambda a: 1.0 / np.sqrt(1.0 - a * a)),
    sp.acos: (np.arccos, lambda a: 1.0 / np.sqrt(1.0 - a * a)),
    sp.atan: (np.arctan, lambda a: 1.0 / (1.0 + a * a)),
    sp.Abs: (np.abs, lambda a: np.ones_like(a)), sp.sign: (np.sign, lambda a: np.zeros_like(a)),
}


def value_and_magnitude(expr, env: dict):
    """(value, magnitude) of a sympy expression (a tree or a shared graph) at numpy arrays.

    The magnitude M is the first-order rounding scale of evaluating ``expr`` in floating point:
    M(a) = |a| for an input, M(Σ t) = Σ M(t), M(Π f) = Π M(f), and for a function or power
    M(g(a)) = |g(a)| + |g'(a)|·M(a).  It equals |value| when nothing cancels; a float64
    evaluation in any order errs by a few ulps of M.
    """
    memo: dict[int, tuple] = {}
    stack = [(expr, False)]
    with np.errstate(all="ignore"):
        while stack:
            e, ready = stack.pop()
            if id(e) in memo:
                continue
            if e.is_Symbol:
                v = env[e]
                memo[id(e)] = (v, np.abs(v))
                continue
            if e.is_Number or e.is_NumberSymbol:
                v = float(e)
                memo[id(e)] = (v, abs(v))
                continue
            if not ready:
                stack.append((e, True))
                stack.extend((a, False) for a in e.args if id(a) not in memo)
                continue
            args = [memo[id(a)] for a in e.args]
            vs, ms = [a[0] for a in args], [a[1] for a in args]
            if e.is_Add:
                v, m = functools.reduce(operator.add, vs), functools.reduce(operator.add, ms)
            elif e.is_Mul:
                v, m = functools.reduce(operator.mul, vs), functools.reduce(operator.mul, ms)
            elif e.is_Pow:
                (b, mb), (k, mk) = args
                v = np.power(b, k)
                m = np.abs(v) + np.abs(k * np.power(b, k - 1.0)) * mb
                if not e.args[1].is_Number:
                    m = m + np.abs(v * np.log(np.abs(b))) * mk
            elif type(e) in _DERIV and len(args) == 1:
                f, df = _DERIV[type(e)]
                v = f(vs[0])
                m = np.abs(v) + np.abs(df(vs[0])) * ms[0]
            elif type(e) is sp.atan2:
                (y, my), (x, mx) = args
                v = np.arctan2(y, x)
                m = np.abs(v) + (np.abs(x) * my + np.abs(y) * mx) / (x * x + y * y)
            else:
                raise AssertionError(f"value_and_magnitude: unsupported {type(e).__name__}")
            memo[id(e)] = (v, m)
    v, m = memo[id(expr)]
    return np.broadcast_to(v, np.shape(env[next(iter(env))])).astype(float), m


def box(design) -> list[tuple[float, float]]:
    dom = design.system.domain or {}
    return [tuple(map(float, dom[x])) if x in dom else (-1.0, 1.0) for x in design.system.states]


def random_points(design, n: int, seed_text: str) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(zlib.crc32(seed_text.encode()))
    lo, hi = np.array(box(design)).T
    nr = len(design.system.references) if design.control is not None else 0
    return {"x": lo + (hi - lo) * rng.random((n, len(lo))),
            "z": rng.uniform(-10.0, 10.0, n), "u": rng.uniform(-10.0, 10.0, n),
            "w_hat": rng.uniform(-10.0, 10.0, n), "r": rng.uniform(-1.0, 1.0, (n, nr))}


def numbers(a) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(a))


CROSS_DRIVER = """
#include <stdio.h>
#include "{name}_dobc.h"
int main(void)
{{
    {name}_params p;
    double x[{name}_NX], r[{name}_NR + 1], z, u, w_hat, z_dot;
    int i;
    {name}_params_default(&p);
    for (;;) {{
        for (i = 0; i < {name}_NX; ++i) if (scanf("%lf", &x[i]) != 1) return 0;
        for (i = 0; i < {name}_NR; ++i) if (scanf("%lf", &r[i]) != 1) return 2;
        if (scanf("%lf %lf %lf", &z, &u, &w_hat) != 3) return 2;
        {name}_observer_rhs(x, &z, u, &p, &z_dot);
        printf("%.17g %.17g %.17g\\n", z_dot, {name}_disturbance_estimate(x, &z, &p),
               {control});
    }}
}}
"""


@functools.cache
def _reference(path: Path):
    """Points, and at them CasADi's and lambdify's values and the magnitudes, per function."""
    from dobc_sym.casadi_design import to_casadi

    design = _CACHE[path].design
    sys_ = design.system
    pts = random_points(design, N_POINTS, sys_.name)
    params = np.array(design.default_params())
    n = N_POINTS
    env = {**{x: pts["x"][:, i] for i, x in enumerate(sys_.states)},
           **{s: np.full(n, v) for s, v in zip(design.param_symbols, params)},
           design.z_symbol: pts["z"], sys_.input: pts["u"], design.w_hat_symbol: pts["w_hat"],
           **{r: pts["r"][:, i] for i, r in enumerate(sys_.references)}}
    fns = to_casadi(design)
    P = np.tile(params[:, None], (1, n))
    X = pts["x"].T
    cas = {"observer_rhs": fns["observer_rhs"].map(n)(X, pts["z"][None], pts["u"][None], P),
           "disturbance_estimate": fns["disturbance_estimate"].map(n)(X, pts["z"][None], P)}
    cas = {k: v.full() for k, v in cas.items()}
    exprs = {"observer_rhs": design.z_dot, "disturbance_estimate": design.w_hat}
    if design.control is not None:
        R = pts["r"].T if sys_.references else np.zeros((0, n))
        cas["control"] = fns["control"].map(n)(X, pts["w_hat"][None], R, P).full()
        exprs["control"] = design.control
    args = [*sys_.states, *design.param_symbols, design.z_symbol, sys_.input,
            design.w_hat_symbol, *sys_.references]
    out = {}
    for key, expr in exprs.items():
        lam = sp.lambdify(args, expr, "numpy", cse=True)
        with np.errstate(all="ignore"):
            lv = np.broadcast_to(np.asarray(lam(*[env[a] for a in args]), float), (n,))
        _, mag = value_and_magnitude(expr, env)
        out[key] = (np.asarray(cas[key]).ravel(), lv, mag)
    return pts, out


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_pieces_match_casadi_and_lambdify(model, cc):
    name = model.name
    control = f"{name}_control(x, w_hat, r, &p)" if model.has_ctrl else "0.0"
    exe = model.program("cross", "lowpass", cc, CROSS_DRIVER.format(name=name, control=control))
    pts, ref = _reference(model.path)
    lines = [numbers([*pts["x"][k], *pts["r"][k], pts["z"][k], pts["u"][k], pts["w_hat"][k]])
             for k in range(N_POINTS)]
    res = run([exe], input="\n".join(lines) + "\n")
    assert res.returncode == 0, res.stderr
    got = np.loadtxt(res.stdout.splitlines()).reshape(N_POINTS, 3)
    for col, key in enumerate(("observer_rhs", "disturbance_estimate", "control")):
        if key not in ref:
            continue
        cas, lam, mag = ref[key]
        c = got[:, col]
        assert np.all(np.isfinite(c)) and np.all(np.isfinite(mag)), key
        scale = np.maximum(mag, np.finfo(float).tiny)
        for other, label in ((cas, "CasADi"), (lam, "lambdify")):
            err = np.abs(c - other) / scale
            k = int(np.argmax(err))
            assert err[k] <= TOL, (f"{model.path.name} {key}: C vs {label} {err[k]:.3g} at "
                                   f"point {k}: {c[k]!r} vs {other[k]!r} (magnitude {mag[k]:.3g})")
        # the scale is the value itself where nothing cancels
        assert np.median(mag / np.maximum(np.abs(c), np.finfo(float).tiny)) < 1e6


# ----------------------------------------------------------------------------- lowpass

LOWPASS_DRIVER = """
#include <stdio.h>
#include "{name}_dobc.h"
int main(void)
{{
    {name}_params p;
    {name}_state s;
    double x0[{name}_NX], x[{name}_NX], z, u, dt, w = 0.0, zero = 0.0;
    int i, rc;
    {name}_params_default(&p);
    for (;;) {{
        for (i = 0; i < {name}_NX; ++i) if (scanf("%lf", &x0[i]) != 1) return 0;
        for (i = 0; i < {name}_NX; ++i) if (scanf("%lf", &x[i]) != 1) return 2;
        if (scanf("%lf %lf %lf", &z, &u, &dt) != 3) return 2;
        {name}_init(&s, x0, &p);
        s.w_hat = {name}_disturbance_estimate(x0, &z, &p);  /* the test sets z_k */
        rc = {name}_observer_update(&s, x, u, dt, &p, &w);
        printf("%d %.17g %.17g\\n", rc, w, w - {name}_disturbance_estimate(x, &zero, &p));
    }}
}}
"""


def test_lowpass_equals_discrete_formula(model):
    """The generated lowpass update is dobc_sym.discrete's, to 1e-12 relative to the
    magnitude of its terms (mpmath reference), from dt·p0·n = 1e-9 (expm1) to 30."""
    import mpmath

    design, sys_ = model.design, model.design.system
    exe = model.program("lowpass", "lowpass", "gcc", LOWPASS_DRIVER.format(name=model.name))
    upd = observer_update(design, "lowpass")
    n_pts = 300
    rng = np.random.default_rng(zlib.crc32(b"lowpass" + sys_.name.encode()))
    lo, hi = np.array(box(design)).T
    xp = lo + (hi - lo) * rng.random((n_pts, model.nx))
    x = lo + (hi - lo) * rng.random((n_pts, model.nx))
    z = rng.uniform(-10.0, 10.0, n_pts)
    u = rng.uniform(-10.0, 10.0, n_pts)
    rate = abs(float(design.p0)) * float(design.n_max)
    dt = 10.0 ** rng.uniform(-9.0, math.log10(30.0), n_pts) / rate
    lines = [numbers([*xp[k], *x[k], z[k], u[k], dt[k]]) for k in range(n_pts)]
    res = run([exe], input="\n".join(lines) + "\n")
    assert res.returncode == 0, res.stderr
    got = np.loadtxt(res.stdout.splitlines()).reshape(n_pts, 3)
    assert np.all(got[:, 0] == 0)          # inside the box; lowpass never sets WSTEP

    params = design.default_params()
    args = [*sys_.states, *upd.previous, design.z_symbol, sys_.input, upd.dt,
            *design.param_symbols]
    f_z = sp.lambdify(args, upd.z_next, "mpmath")
    f_w = sp.lambdify(args, upd.w_hat_next, "mpmath")
    # the scale: |a w_hat_k| + |G| (M(phi(x)) + M(phi(x_k)) + dt/2 (M(D(x_k)) + M(D(x)))),
    # G = (1 - a)/(n_bar dt), times the conditioning of n_bar; z adds M(p(x))
    def env(xs):
        return {**{s: xs[:, i] for i, s in enumerate(sys_.states)},
                **{s: np.full(n_pts, v) for s, v in zip(design.param_symbols, params)},
                sys_.input: u, design.z_symbol: z}

    def mag(expr, xs):
        return value_and_magnitude(expr, env(xs))[1]

    n1, n0 = (value_and_magnitude(design.n, env(xs))[0] for xs in (x, xp))
    m_n1, m_n0 = mag(design.n, x), mag(design.n, xp)
    m_phi1, m_phi0 = mag(design.output_derivative, x), mag(design.output_derivative, xp)
    m_d1, m_d0 = mag(design.drift_derivative, x), mag(design.drift_derivative, xp)
    m_p1 = mag(design.p, x)
    p0 = float(design.p0)
    n_bar = (n0 + n1) / 2
    q = p0 * n_bar * dt
    a, gain = np.exp(-q), -np.expm1(-q) / (n_bar * dt)
    w0 = value_and_magnitude(design.w_hat, env(xp))[0]
    cond_n = (m_n0 + m_n1) / np.abs(n0 + n1)
    scale_w = (np.abs(a * w0) + np.abs(gain) * (m_phi1 + m_phi0 + dt / 2 * (m_d0 + m_d1))) * cond_n
    scale_z = scale_w + m_p1
    mpmath.mp.dps = 40
    worst = plain = 0.0
    for k in range(n_pts):
        vals = [mpmath.mpf(float(v)) for v in (*x[k], *xp[k], z[k], u[k], dt[k], *params)]
        ref_w, ref_z = float(f_w(*vals)), float(f_z(*vals))
        ew = abs(got[k, 1] - ref_w) / scale_w[k]
        ez = abs(got[k, 2] - ref_z) / scale_z[k]
        worst = max(worst, ew, ez)
        assert ew <= TOL and ez <= TOL, (k, dt[k] * rate, got[k], ref_w, ref_z, ew, ez)
        plain = max(plain, abs(got[k, 1] - ref_w) / abs(ref_w),
                    abs(got[k, 2] - ref_z) / abs(ref_z))
    ratio = float(np.median(scale_w / np.abs(got[:, 1])))
    print(f"{model.name}: lowpass vs discrete.observer_update: {worst:.2g} of the magnitude, "
          f"{plain:.2g} of the value; median magnitude/value {ratio:.3g}")
    assert ratio < 1e4          # the scale is the formula's conditioning, not a blanket


def test_lowpass_dt_zero(model):
    """dt = 0 (the start-up call): no division by zero; z is unchanged (the limit dt -> 0 of
    the formula), so w_hat is unchanged when x is the previous sample."""
    exe = model.program("lowpass", "lowpass", "gcc", LOWPASS_DRIVER.format(name=model.name))
    design = model.design
    pts = random_points(design, 20, "dt0" + model.name)
    xs = pts["x"]
    lines = [numbers([*xs[k], *xs[k], pts["z"][k], pts["u"][k], 0.0]) for k in range(10)]
    lines += [numbers([*xs[k], *xs[k + 10], pts["z"][k + 10], pts["u"][k + 10], 0.0])
              for k in range(10)]
    res = run([exe], input="\n".join(lines) + "\n")
    got = np.loadtxt(res.stdout.splitlines()).reshape(20, 3)
    assert np.all(np.isfinite(got))
    # z unchanged in both cases (relative to the magnitude of z and p(x))
    params = dict(zip(design.param_symbols, design.default_params()))
    for k in range(20):
        x_new = xs[k]
        p_x = float(design.p.xreplace({**dict(zip(design.system.states, x_new)), **params}))
        p_prev = float(design.p.xreplace({**dict(zip(design.system.states, xs[k % 10])),
                                          **params}))
        tol = 1e-13 * (abs(pts["z"][k]) + abs(p_x) + abs(p_prev))
        assert abs(got[k, 2] - pts["z"][k]) <= tol, (k, got[k], pts["z"][k])
    for k in range(10):   # x = x_prev: w_hat = z + p(x) unchanged
        p_x = float(design.p.xreplace({**dict(zip(design.system.states, xs[k])), **params}))
        assert got[k, 1] == pytest.approx(pts["z"][k] + p_x, rel=1e-13, abs=1e-13 * abs(p_x))


# ----------------------------------------------------------------------------- return flags

STEP_DRIVER = """
#include <stdio.h>
#include <string.h>
#include "{name}_dobc.h"
int main(void)
{{
    {name}_params p;
    {name}_state s, before;
    double x0[{name}_NX], x[{name}_NX], r[{name}_NR + 1], u_prev, dt;
    int i;
    {name}_params_default(&p);
    for (;;) {{
        double w1 = 0.0, w2 = 0.0, u2 = 0.0;
        int rc1, rc2 = 0, same1, same2 = 1;
        for (i = 0; i < {name}_NX; ++i) if (scanf("%lf", &x0[i]) != 1) return 0;
        for (i = 0; i < {name}_NX; ++i) if (scanf("%lf", &x[i]) != 1) return 2;
        for (i = 0; i < {name}_NR; ++i) if (scanf("%lf", &r[i]) != 1) return 2;
        if (scanf("%lf %lf", &u_prev, &dt) != 2) return 2;
        {name}_init(&s, x0, &p);
        before = s;
        rc1 = {name}_observer_update(&s, x, u_prev, dt, &p, &w1);
        same1 = memcmp(&s, &before, sizeof s) == 0;
{step}
        printf("%d %.17g %d %d %.17g %.17g %d\\n", rc1, w1, same1, rc2, u2, w2, same2);
    }}
}}
"""
STEP_CALL = """        {name}_init(&s, x0, &p);
        before = s;
        rc2 = {name}_dobc_step(&s, x, r, dt, &p, &u2, &w2);
        same2 = memcmp(&s, &before, sizeof s) == 0;"""


def step_program(m: Model, disc: str) -> Path:
    step = STEP_CALL.format(name=m.name) if m.has_ctrl else ""
    return m.program("step", disc, "gcc", STEP_DRIVER.format(name=m.name, step=step))


def run_steps(m: Model, disc: str, rows: list[tuple]) -> np.ndarray:
    """rows of (x0, x, r, u_prev, dt) -> (rc1, w1, same1, rc2, u2, w2, same2) per row."""
    exe = step_program(m, disc)
    text = "\n".join(f"{numbers(x0)} {numbers(x)} {numbers(r)} {float(u)!r} {float(dt)!r}"
                     for x0, x, r, u, dt in rows)
    res = run([exe], input=text + "\n")
    assert res.returncode == 0, res.stderr
    return np.loadtxt(res.stdout.splitlines(), ndmin=2)


def formulas_finite(design, x) -> bool:
    """Are w_hat's and u's formulas finite at x (z = 0, u = 0, w_hat = 0, r = 0)?"""
    sub = {**dict(zip(design.system.states, x)),
           **dict(zip(design.param_symbols, design.default_params())),
           design.z_symbol: 0.0, design.system.input: 0.0, design.w_hat_symbol: 0.0,
           **{r: 0.0 for r in design.system.references}}
    exprs = [design.z_dot, design.w_hat, design.output_derivative, design.n,
             design.drift_derivative] + ([design.control] if design.control is not None else [])
    try:
        return all(math.isfinite(complex(sp.N(e.xreplace(sub))).real)
                   and abs(complex(sp.N(e.xreplace(sub))).imag) == 0 for e in exprs)
    except (TypeError, ValueError, ZeroDivisionError):
        return False


@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_domain_flag_and_finite_outside(model, disc):
    design = model.design
    dom = design.system.domain or {}
    bx = box(design)
    inside = random_points(design, 6, "in" + model.name)
    x0 = inside["x"][0]
    r = inside["r"][0]
    dt = 0.1 / (abs(float(design.p0)) * float(design.n_max))   # well inside every step limit
    rows, expect = [], []
    for x in inside["x"][1:]:
        rows.append((x0, x, r, 0.5, dt))
        expect.append(0)
    einput, erange = cgen.RETURN_CODES["EINPUT"], cgen.RETURN_CODES["ERANGE"]
    for i, s in enumerate(design.system.states):
        lo, hi = bx[i]
        for v in (hi + 0.5 * (hi - lo), lo - 0.5 * (hi - lo), float("nan")):
            x = x0.copy()
            x[i] = v
            rows.append((x0, x, r, 0.5, dt))
            # a NaN is an error before any work (issue #12 item 11), no longer "outside"
            expect.append(einput if v != v else cgen.RETURN_CODES["WDOMAIN"] if s in dom else 0)
    out = run_steps(model, disc, rows)
    wdomain = cgen.RETURN_CODES["WDOMAIN"]
    for (_x0, x, *_), want, row in zip(rows, expect, out):
        rc1, w1, same1, rc2, u2, w2, same2 = row
        if want == einput:
            assert int(rc1) == einput and same1 == 1 and w1 == 0.0, (disc, x, row)
            if model.has_ctrl:
                assert int(rc2) == einput and same2 == 1 and u2 == w2 == 0.0, (disc, x, row)
            continue
        if not formulas_finite(design, x):   # nothing is stored rather than an inf or a NaN
            assert int(rc1) in (erange, want, want | 2), (disc, x, row)
            continue
        # (outside the domain n(x) may exceed n_max: rk4 may add WSTEP there)
        assert int(rc1) >= 0 and int(rc1) & wdomain == want, (disc, x, row)
        if model.has_ctrl:
            assert int(rc2) >= 0 and int(rc2) & wdomain == want, (disc, x, row)
        if want == 0:
            assert int(rc1) == 0 == int(rc2), (disc, x, row)
        finite = np.isfinite(w1) and (not model.has_ctrl or np.isfinite([u2, w2]).all())
        assert finite, (disc, x, row)


@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_bad_dt_is_an_error_and_changes_nothing(model, disc):
    pts = random_points(model.design, 2, "dt" + model.name)
    x0, x, r = pts["x"][0], pts["x"][1], pts["r"][0]
    rows = [(x0, x, r, 0.5, dt) for dt in (-1.0, -1e-300, float("nan"), float("inf"),
                                           float("-inf"))]
    out = run_steps(model, disc, rows)
    for row in out:
        rc1, w1, same1, rc2, u2, w2, same2 = row
        assert int(rc1) == cgen.RETURN_CODES["EDT"] and same1 == 1 and w1 == 0.0
        if model.has_ctrl:
            assert int(rc2) == cgen.RETURN_CODES["EDT"] and same2 == 1 and u2 == w2 == 0.0


def test_duffing_step_flag(duffing):
    """euler: WSTEP at dt·p0·n = 2.1, not at 1.9 (p0 = 5, n = 1); rk4 at 2.8, not 2.7;
    lowpass never, even at 100, and its estimate stays finite."""
    assert float(duffing.design.p0) == 5.0 and float(duffing.design.n_max) == 1.0
    x0, x, r = np.array([0.01, 0.1]), np.array([0.012, 0.09]), np.array([0.0])
    wstep = cgen.RETURN_CODES["WSTEP"]
    cases = {"euler": ((1.9, 0), (2.1, wstep)), "rk4": ((2.7, 0), (2.8, wstep)),
             "lowpass": ((1.9, 0), (2.1, 0), (10.0, 0), (100.0, 0))}
    for disc, pairs in cases.items():
        out = run_steps(duffing, disc, [(x0, x, r, 0.5, h / 5.0) for h, _ in pairs])
        for (h, want), row in zip(pairs, out):
            assert int(row[0]) == want and int(row[3]) == want, (disc, h, row)
            assert np.all(np.isfinite(row)), (disc, h, row)


# ----------------------------------------------------------------------------- sanitizers

LOOP_DRIVER = textwrap.dedent("""
    #include <math.h>
    #include <stdio.h>
    #include <string.h>
    #include "duffing_dobc.h"

    static double load(double t)
    {
        if (t <= 0.0) return 0.0;
        if (t <= 1.0) return 40.0*t;
        return 40.0;
    }

    static void plant(const duffing_params *p, const double x[2], double u, double w,
                      double dx[2])
    {
        dx[0] = x[1];
        dx[1] = (-p->c*x[1] - p->f1*x[0] - p->f3*x[0]*x[0]*x[0] + p->kt*u + w)/p->m;
    }

    int main(void)
    {
        const double dt = 1e-3;
        const double r[1] = {0.002};
        const double far[2] = {2.0, -30.0};
        const double bad[5] = {-1.0, -1e-300, NAN, INFINITY, -INFINITY};
        duffing_params prm;
        duffing_state s, copy;
        double x[2] = {0.0, 0.0}, u = 0.0, w_hat = 0.0, sum = 0.0;
        long k;
        int i, rc, flags = 0;
        duffing_params_default(&prm);
        duffing_init(&s, x, &prm);
        if (duffing_dobc_step(&s, x, r, 0.0, &prm, &u, &w_hat) != 0 || w_hat != 0.0) return 1;
        for (k = 0; k < 2000; ++k) {
            const double t = (double)k*dt;
            const double h = dt/4.0;
            int j;
            for (j = 0; j < 4; ++j) {
                double k1[2], k2[2], k3[2], k4[2], y[2];
                const double tj = t + (double)j*h;
                plant(&prm, x, u, load(tj), k1);
                for (i = 0; i < 2; ++i) y[i] = x[i] + 0.5*h*k1[i];
                plant(&prm, y, u, load(tj + 0.5*h), k2);
                for (i = 0; i < 2; ++i) y[i] = x[i] + 0.5*h*k2[i];
                plant(&prm, y, u, load(tj + 0.5*h), k3);
                for (i = 0; i < 2; ++i) y[i] = x[i] + h*k3[i];
                plant(&prm, y, u, load(tj + h), k4);
                for (i = 0; i < 2; ++i) x[i] += h/6.0*(k1[i] + 2.0*k2[i] + 2.0*k3[i] + k4[i]);
            }
            rc = duffing_dobc_step(&s, x, r, dt, &prm, &u, &w_hat);
            if (rc != 0 || !isfinite(u) || !isfinite(w_hat)) return 2;
            sum += u + w_hat;
        }
        /* bad dt: an error, the state untouched */
        copy = s;
        for (i = 0; i < 5; ++i) {
            if (duffing_dobc_step(&s, x, r, bad[i], &prm, &u, &w_hat) != duffing_EDT) return 3;
            if (duffing_observer_update(&s, x, u, bad[i], &prm, &w_hat) != duffing_EDT) return 3;
            if (memcmp(&s, &copy, sizeof s) != 0) return 3;
        }
        /* far outside the domain, tiny and long steps, the split interface */
        flags |= duffing_dobc_step(&s, far, r, dt, &prm, &u, &w_hat);
        if (!(flags & duffing_WDOMAIN) || !isfinite(u) || !isfinite(w_hat)) return 4;
        duffing_init(&s, x, &prm);
        for (i = 0; i < 3; ++i) {
            static const double steps[3] = {1e-300, 5e-324, 1e-9};
            rc = duffing_dobc_step(&s, x, r, steps[i], &prm, &u, &w_hat);
            if ((rc & ~duffing_WSTEP) != 0 || !isfinite(u) || !isfinite(w_hat)) return 5;
        }
        rc = duffing_observer_update(&s, x, u, 0.05, &prm, &w_hat);
        u = duffing_control(x, w_hat, r, &prm);
        if (rc != 0 || !isfinite(u)) return 6;
        {
            double zz = 0.25, zd;
            duffing_observer_rhs(x, &zz, u, &prm, &zd);
            sum += zd + duffing_disturbance_estimate(x, &zz, &prm);
        }
        printf("%.17g %.17g %.17g %.17g\\n", x[0], u, w_hat, sum);
        return isfinite(sum) ? 0 : 7;
    }
    """)


@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_duffing_loop_under_sanitizers(duffing, disc):
    exe = duffing.program("loop_asan", disc, "gcc", LOOP_DRIVER, flags=SANITIZE)
    env = sanitizer_env()
    res = run([exe], env=env)
    assert res.returncode == 0 and "runtime error" not in res.stderr, \
        f"exit {res.returncode}\n{res.stderr}"
    assert np.all(np.isfinite([float(v) for v in res.stdout.split()]))


@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_duffing_loop_under_valgrind(duffing, disc):
    if VALGRIND is None:
        pytest.skip("valgrind is not on PATH (apt-get install -y valgrind)")
    exe = duffing.program("loop", disc, "gcc", LOOP_DRIVER, flags=("-O2", "-g"))
    res = run([VALGRIND, "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=all",
               "-q", exe])
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stderr}"
    assert res.stderr.strip() == "", res.stderr
