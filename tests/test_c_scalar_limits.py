"""A scalar model with actuator limits, sampled by a Runge-Kutta method (#20, audit 31 item 1):
dobc_step cannot fold its clamped law u = sat(α + βŵ) into the observer's rate (the clamp is
not affine in ŵ), so the rate it keeps is ż at the applied u, as observer_update's is; the
C must then step the same closed loop as a hand-written NumPy version of eq. (3), to 1e-12.

Hand derivations (Chen & Guo 2004, eqs. 3, 6, 8):

* m13: x1' = x2, x2' = -x1³ + u + w, y = x1, p0 = 10: ρ = 2, p = p0 x2, l = (0, p0), so
  ż = -p0 (z + p0 x2) - p0 (u - x1³), ŵ = z + p0 x2; feedback linearisation with poles
  (-2, -2) (s² + 4 s + 4) and β = -1 (matched): u = sat(x1³ - 4 (x1 - yd) - 4 x2 - ŵ) in
  [-1.5, 1.5].
* m36: x1' = -2 x1 + x1³/10 + u + (2 + sin x1) w, y = x1, p0 = 3: ρ = 1, p = 3 x1, l = 3,
  so ż = -3 (2 + sin x1)(z + 3 x1) - 3 (-2 x1 + x1³/10 + u), ŵ = z + 3 x1; g1 g0 = g2 gives
  g0 = 2 + sin x1, β = -g0 (Theorem 3): u = sat(-3 (x1 - r) + 2 x1 - x1³/10 - (2 + sin x1) ŵ)
  in [-2, 2].

The sampled scheme (the header's): init sets z = -p(x0) and assumes u = 0 over the first
interval; dobc_step at x_k advances z over [t_(k-1), t_k] with u_(k-1) held and x linear
between the samples (Euler: one stage at x_(k-1); RK4: c = 0, 1/2, 1/2, 1), then applies
u_k = sat(α + β ŵ_k).
"""
from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from support.compilers import GCC, needs_gcc

from dobc_sym.cli import main

HERE = Path(__file__).parent / "data" / "limits"

DT, STEPS, SUB = 0.02, 300, 10            # 6 s of samples, the plant by Euler in 10 substeps


def _m13():
    p0, lo, hi = 10.0, -1.5, 1.5

    def zdot(x, z, u):
        return -p0 * (z + p0 * x[1]) - p0 * (u - x[0] ** 3)

    def law(x, w_hat, r):
        return min(max(x[0] ** 3 - 4 * (x[0] - r) - 4 * x[1] - w_hat, lo), hi)

    def plant(x, u, w):
        return np.array([x[1], -x[0] ** 3 + u + w])

    return dict(file="m13_limits.toml", name="m13", x0=[0.0, 0.0], r=1.0, limits=(lo, hi),
                p=lambda x: p0 * x[1], zdot=zdot, law=law, plant=plant,
                w_c="1.0 + 0.5*sin(t)", w=lambda t: 1.0 + 0.5 * math.sin(t),
                f_c="dx[0] = x[1]; dx[1] = -x[0]*x[0]*x[0] + u + w;")


def _m36():
    p0, lo, hi = 3.0, -2.0, 2.0

    def zdot(x, z, u):
        return (-p0 * (2 + math.sin(x[0])) * (z + p0 * x[0])
                - p0 * (-2 * x[0] + x[0] ** 3 / 10 + u))

    def law(x, w_hat, r):
        return min(max(-3 * (x[0] - r) + 2 * x[0] - x[0] ** 3 / 10
                       - (2 + math.sin(x[0])) * w_hat, lo), hi)

    def plant(x, u, w):
        return np.array([-2 * x[0] + x[0] ** 3 / 10 + u + (2 + math.sin(x[0])) * w])

    return dict(file="m36_scalar_alpha_limits.toml", name="m01", x0=[0.5], r=1.0,
                limits=(lo, hi), p=lambda x: p0 * x[0], zdot=zdot, law=law, plant=plant,
                w_end=1.0,
                w_c="(t >= 1.0 ? 1.0 : 0.0)", w=lambda t: 1.0 if t >= 1.0 else 0.0,
                f_c="dx[0] = -2.0*x[0] + x[0]*x[0]*x[0]/10.0 + u + (2.0 + sin(x[0]))*w;")


MODELS = {"m13": _m13, "m36": _m36}


def _advance(m, method, x_prev, x_new, z, u, dt):
    """z over one interval by ``method``, u held, x linear between the samples."""
    f = m["zdot"]
    if method == "euler":
        return z + dt * f(x_prev, z, u)
    mid = 0.5 * (x_prev + x_new)
    k1 = f(x_prev, z, u)
    k2 = f(mid, z + 0.5 * dt * k1, u)
    k3 = f(mid, z + 0.5 * dt * k2, u)
    k4 = f(x_new, z + dt * k3, u)
    return z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _plant_step(m, x, u, t):
    h = DT / SUB
    for j in range(SUB):
        x = x + h * m["plant"](x, u, m["w"](t + j * h))
    return x


def _reference(m, method):
    """(x, z, ŵ, u) at each sample of the closed loop, in NumPy from the hand formulas."""
    x = np.array(m["x0"], dtype=float)
    z, u, x_prev, dt = -m["p"](x), 0.0, x.copy(), 0.0
    rows = []
    for k in range(STEPS):
        z = _advance(m, method, x_prev, x, z, u, dt)
        w_hat = z + m["p"](x)
        u = m["law"](x, w_hat, m["r"])
        rows.append([*x, z, w_hat, u])
        x_prev, dt = x.copy(), DT
        x = _plant_step(m, x, u, k * DT)
    return np.array(rows)


DRIVER = """#include <math.h>
#include <stdio.h>
#include "{n}_dobc.h"
static void plant(const double *x, double u, double t, double *dx)
{{
    const double w = {w_c};
    {f_c}
}}
int main(void)
{{
    {n}_params p;
    {n}_state s;
    {n}_params_default(&p);
    double x[{n}_NX] = {{{x0}}}, dx[{n}_NX];
    const double r[1] = {{{r!r}}};
    double u = 0.0, w_hat = 0.0, dt = 0.0;
    const double h = {dt!r} / {sub};
    {n}_init(&s, x, &p);
    for (int k = 0; k < {steps}; ++k) {{
        const int rc = {n}_dobc_step(&s, x, r, dt, &p, &u, &w_hat);
        for (int i = 0; i < {n}_NX; ++i) {{
            printf("%.17g ", x[i]);
        }}
        printf("%.17g %.17g %.17g %d\\n", s.z, w_hat, u, rc);
        dt = {dt!r};
        for (int j = 0; j < {sub}; ++j) {{
            plant(x, u, k * {dt!r} + j * h, dx);
            for (int i = 0; i < {n}_NX; ++i) {{
                x[i] += h * dx[i];
            }}
        }}
    }}
    return 0;
}}
"""


def _run_c(m, method, tmp_path):
    out = tmp_path / "c"
    model = tmp_path / m["file"]
    shutil.copy(HERE / m["file"], model)
    assert main(["generate", str(model), "--target", "c", "--discretization", method,
                 "--out", str(out)]) == 0
    n = m["name"]
    (out / "main.c").write_text(DRIVER.format(
        n=n, w_c=m["w_c"], f_c=m["f_c"], x0=", ".join(repr(v) for v in m["x0"]), r=m["r"],
        dt=DT, sub=SUB, steps=STEPS))
    exe = out / "main"
    subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-I", str(out),
                    str(out / f"{n}_dobc.c"), str(out / "main.c"), "-o", str(exe), "-lm"],
                   check=True)
    text = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return np.array([[float(v) for v in line.split()] for line in text.splitlines()])


@needs_gcc
@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("model", sorted(MODELS))
def test_scalar_limits_c_steps_the_hand_closed_loop(model, method, tmp_path):
    m = MODELS[model]()
    got = _run_c(m, method, tmp_path)
    want = _reference(m, method)
    nx = len(m["x0"])
    rc = got[:, -1].astype(int)
    got = got[:, :-1]
    assert got.shape == want.shape
    lo, hi = m["limits"]
    u = want[:, -1]
    # the limits are active: the loop starts saturated and stays so for a while
    assert np.sum(u == hi) >= 5 and np.all((u >= lo) & (u <= hi)) and 0 < np.sum(u < hi)
    np.testing.assert_allclose(got[:, :nx], want[:, :nx], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[:, nx:], want[:, nx:], rtol=0, atol=1e-12)
    if "w_end" in m:        # a constant disturbance: the estimate converges to it (eq. 10)
        assert abs(want[-1, -2] - m["w_end"]) < 1e-3
    # WSAT exactly where u is at a limit; no error
    assert np.array_equal((rc & 4) != 0, (got[:, -1] == lo) | (got[:, -1] == hi))
    assert np.all(rc >= 0)


@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("name", ["m13_limits.toml", "m36_scalar_alpha_limits.toml",
                                  "m37_fl_limits.toml", "m48_coulomb.toml"])
def test_scalar_limits_generate_with_every_runge_kutta_method(name, method, tmp_path):
    """The audit's scalar models with limits: the C is written (it was refused with "the
    observer is not affine in the input"), and dobc_step keeps the rate at the clamped u."""
    model = tmp_path / name
    shutil.copy(HERE / name, model)
    out = tmp_path / "c"
    assert main(["generate", str(model), "--target", "c", "--discretization", method,
                 "--out", str(out)]) == 0
    code = next(out.glob("*_dobc.c")).read_text()
    assert "at this u (clamped to the actuator limits)" in code


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_scalar_limits_fmu_steps_the_hand_closed_loop(method, tmp_path):
    """The FMU wraps the same C: co-simulated with the plant above (x set, u and ŵ read at each
    communication point, then fmi2DoStep over DT), it gives the NumPy loop's ŵ and u."""
    pytest.importorskip("fmpy")
    import zipfile
    from dobc_sym.backends import fmu as fmu_target
    from support.fmu_cosim import started
    if fmu_target.build.missing() is not None:
        pytest.skip(f"no binary can be built here: {fmu_target.build.missing()}")
    m = _m13()
    model = tmp_path / m["file"]
    shutil.copy(HERE / m["file"], model)
    out = tmp_path / "fmu"
    assert main(["generate", str(model), "--target", "fmu", "--discretization", method,
                 "--out", str(out)]) == 0
    with zipfile.ZipFile(out / "m13.fmu") as zf:
        zf.extractall(tmp_path / "unzipped")
    fmu, vr = started(tmp_path / "unzipped", "lim")
    fmu.setReal([vr["yd"]], [m["r"]])
    x, rows = np.array(m["x0"], dtype=float), []
    for k in range(STEPS):
        fmu.setReal([vr["x1"], vr["x2"]], list(x))
        u, w_hat = fmu.getReal([vr["u"], vr["w_hat"]])
        rows.append([*x, w_hat, u])
        fmu.doStep(k * DT, DT)
        x = _plant_step(m, x, u, k * DT)
    fmu.terminate()
    fmu.freeInstance()
    want = _reference(m, method)[:, [0, 1, 3, 4]]
    assert np.sum(want[:, -1] == 1.5) >= 5 and np.sum(want[:, -1] == -1.5) >= 5
    np.testing.assert_allclose(np.array(rows), want, rtol=0, atol=1e-12)
