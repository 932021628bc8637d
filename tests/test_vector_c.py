"""The C target for vector models (#14) on the two-link arm with torques on both joints.

Compiled with the strict flags of tests/test_c.py (gcc c99 and gnu17, clang, the header with
g++); the C steps are compared with the registry's sympy update (dobc_sym.design.discrete)
evaluated with numpy at random points.  Values checked by hand are in the comments.
"""
import math
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from support.compilers import CLANG, GCC, GXX, PROTOTYPES, WARNINGS, needs_gcc

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.design import discrete
from dobc_sym.design.discrete import vector_step_limit

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "examples" / "arm2_torques.toml"
FLAGS = ["-O2", *WARNINGS, *PROTOTYPES]     # -std= given by each command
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
def arm():
    return dobc_sym.derive(dobc_sym.load_model(ARM))


@pytest.fixture(scope="module")
def folders(arm, tmp_path_factory):
    out = {}
    for method in discrete.METHODS:
        folder = tmp_path_factory.mktemp(f"vec_{method}")
        for name, text in cgen.generate_files(arm, method).items():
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
        _run([GCC, "-std=c99", *FLAGS, "-I", folder, folder / f"{N}_dobc.c", folder / "drv.c",
              "-o", folder / "drv", "-lm"])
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
    _run([path, f"-std={std}", *FLAGS, "-c", folder / f"{N}_dobc.c",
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

def _numeric(arm, method):
    """The registry's update as a numpy function of (x, x_prev, z, u, dt)."""
    up = discrete.observer_update(arm, method)
    params = dict(zip(arm.param_symbols, arm.default_params()))
    args = [*arm.system.states, *up.previous, *arm.z_symbol, *arm.system.inputs, up.dt]
    p_fn = sp.lambdify(arm.system.states, [e.xreplace(params) for e in arm.p], "numpy")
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
def test_the_c_step_is_the_registry_update(arm, drivers, method):
    # three updates from random samples inside the domain, random torques and periods; the
    # observer state between them is z = w_hat - p(x) (w_hat = z + p)
    rng = np.random.default_rng(14)
    w_next, p_of = _numeric(arm, method)
    limit = vector_step_limit(arm, discrete.discretization(method)) or 0.05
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

def _at_rest(arm, q, d):
    """The torques that hold the arm at rest at q against gravity and the disturbance d:
    tau + d = G(q) with G = (ga cos q1 + gb cos(q1 + q2), gb cos(q1 + q2))."""
    ga, gb = 14.715, 4.905
    G = np.array([ga * math.cos(q[0]) + gb * math.cos(q[0] + q[1]), gb * math.cos(q[0] + q[1])])
    return G - np.array(d)


@needs_gcc
def test_the_low_pass_is_a_contraction_at_dt_lambda_max_10(arm, drivers):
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
    got = steps(drivers["lowpass"], x, [[*x, *_at_rest(arm, q, d), dt]] * 60)
    assert (got[:, 0] == 0).all()
    err = np.linalg.norm(got[:, 2:] - d, axis=1)
    shrink = err[1:30] / err[:29]
    assert (shrink <= 1 / (1 + dt * float(arm.lambda0)) + 1e-12).all()  # the certified bound
    # the fast direction (factor 1/11) dies out within a few steps, then the slow one is left
    assert shrink[8:] == pytest.approx(1 / (1 + dt * lam[0]), rel=1e-6)
    assert err[-1] < 1e-6 and np.isfinite(got).all()


# ------------------------------------------------------------------ return flags

@needs_gcc
@pytest.mark.parametrize("method, radius", [("euler", 1.0), ("rk4", 1.39)])
def test_euler_and_rk4_flag_a_dt_past_their_certified_limit(arm, drivers, method, radius):
    # lambda0 = 20/2.93374 = 6.8172 by hand (test_vector.py), certified a little below; nu =
    # 20/min lambda_min(M) = 20/0.066276 = 301.77 by hand at q2 = 0 (tr M = 3, det M = 7/36,
    # lambda_min = 1.5 - sqrt(2.25 - 7/36)), certified a little above: Euler's limit
    # 2 lambda0/nu^2 = 1.4972e-4 s by hand, the certified one at most that and within 2 %;
    # RK4's is 1.39 times it
    hand = radius * 2 * (20 / 2.93374) / (20 / 0.066276) ** 2
    assert hand == pytest.approx(radius * 1.4972e-4, rel=1e-4)
    limit = vector_step_limit(arm, discrete.discretization(method))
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
    # estimate); dt = 1e308 makes dt*20*D(x) (|D| about 5 here) overflow to infinity, the pivot
    # is not finite; a NaN parameter makes every pivot NaN; both are ERANGE with nothing stored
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
    assert main(["generate", str(ARM), "--target", "c", "--discretization", "euler",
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
    # the computed-torque arm of test_vector.py: poles -8, -8 per joint, references yd_1, yd_2
    text = ARM.read_text().replace("[domain]", '[controller]\nkind = "feedback_linearization"\n'
                                   'poles = [[-8, -8], [-8, -8]]\nreferences = ["yd_1", "yd_2"]'
                                   '\n\n[domain]')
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
    _run([GCC, "-std=c99", *FLAGS, "-I", tmp_path, tmp_path / f"{N}_dobc.c", tmp_path / "ct.c",
          "-o", tmp_path / "ct", "-lm"])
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
