"""Actuator limits (#24 item 4): ``[controller] u_min``/``u_max`` read and checked for every
shape, shown by derive, and applied by the simulations, the CasADi Functions, the C and the FMU,
the observer fed the applied (clamped) input.  Hand values: the Duffing example (m = kt = 1,
p0 = 5, n = 1/m = 1, so the estimation error obeys e' = -5 e + w' whatever u is, when the
observer is fed the input the plant got)."""
from __future__ import annotations

import ctypes
import json
import subprocess

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from support.compilers import GCC, STRICT, needs_gcc

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.errors import ModelError

from conftest import EXAMPLES

DUFFING = (EXAMPLES / "duffing.toml").read_text()
ALPHA = 'alpha = "m*(k1*(yd - x1) - k0*x2)/kt + (c*x2 + f1*x1 + f3*x1**3)/kt"\n'
def duffing_with(limits: str, tmp_path, name: str = "duffing.toml"):
    path = tmp_path / name
    path.write_text(DUFFING.replace(ALPHA, ALPHA + limits))
    return dobc_sym.load_model(path)


def two(**limits):
    """x' = -x + u + d with two inputs and two disturbances, y = x, P0 = diag(2, 3) and
    alpha = (-x1, -2 x2): beta = -I, so u = (-x1 - w1, -2 x2 - w2) before the limits."""
    x1, x2, u1, u2, d1, d2 = sp.symbols("x1 x2 u1 u2 d1 d2", real=True)
    return dobc_sym.ControlAffineSystem(
        states=[x1, x2], f=[-x1, -x2], g1=sp.eye(2), g2=sp.eye(2), h=[x1, x2],
        inputs=[u1, u2], disturbances=[d1, d2], p0=sp.Matrix([[2, 0], [0, 3]]),
        alpha=[-x1, -2 * x2], name="two", **limits)


def arm_with(limits: str, tmp_path):
    """The two-joint arm of the examples (inputs tau1, tau2) with ``limits`` in [controller]."""
    text = (EXAMPLES / "arm2_computed_torque.toml").read_text()
    kind = 'kind = "feedback_linearization"\n'
    path = tmp_path / "arm.toml"
    path.write_text(text.replace(kind, kind + limits, 1))
    return dobc_sym.load_model(path)


# ----------------------------------------------------------------- reading and checking

def test_scalar_limits_are_read_and_written_back(tmp_path):
    system = duffing_with("u_min = -30.0\nu_max = 30\n", tmp_path)
    assert system.u_min == (-30.0,) and system.u_max == (30.0,)
    assert "u_min = -30.0\nu_max = 30.0\n" in system.to_toml()
    one = duffing_with("u_max = 25.5\n", tmp_path)            # one side only
    assert one.u_min is None and one.u_max == (25.5,)


def test_vector_limits_per_input_with_an_open_side(tmp_path):
    system = arm_with("u_min = [-1.0, -inf]\nu_max = [1.0, 2.0]\n", tmp_path)
    assert system.u_min == (-1.0, -np.inf) and system.u_max == (1.0, 2.0)
    again = dobc_sym.load_model(_write(tmp_path / "again.toml", system.to_toml()))
    assert again.u_min == system.u_min and again.u_max == system.u_max
    every = arm_with("u_max = 3.0\n", tmp_path)                 # a number: every input
    assert every.u_max == (3.0, 3.0)
    assert two(u_min=np.array([-1.0, -2.0])).u_min == (-1.0, -2.0)   # from Python


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("limits, words", [
    ("u_min = 30.0\nu_max = 30.0\n", "controller.u_min: u_min = 30 is not below u_max = 30"),
    ("u_min = 40\nu_max = -40\n", "u_min = 40 is not below u_max = -40"),
    ("u_min = [-1.0]\n", "controller.u_min: must be a number (the model has one input)"),
    ('u_max = "big"\n', "controller.u_max"),
    ("u_max = -inf\n", "controller.u_max"),                   # only u_min may be -inf
    ("u_max = nan\n", "controller.u_max"),
])
def test_bad_scalar_limits_are_one_line_errors(tmp_path, capsys, limits, words):
    path = tmp_path / "bad.toml"
    path.write_text(DUFFING.replace(ALPHA, ALPHA + limits))
    assert main(["derive", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "internal" not in err


@pytest.mark.parametrize("limits, words", [
    ("u_min = [-1.0, 2.0]\nu_max = [1.0, 2.0]\n",
     "controller.u_min[1]: u_min[1] = 2 is not below u_max[1] = 2"),
    ("u_max = [1.0, 2.0, 3.0]\n", "has 3 entries; the model has 2 inputs, one limit each"),
])
def test_bad_vector_limits_are_one_line_errors(tmp_path, limits, words):
    with pytest.raises(ModelError, match=words.replace("[", r"\[").replace("]", r"\]")):
        arm_with(limits, tmp_path)


def test_limits_without_a_controller_are_refused():
    x1, x2 = sp.symbols("x1 x2", real=True)
    with pytest.raises(ModelError, match="u_max limit the controller's input, but there is no "
                                         "controller"):
        dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, -x1], g1=[0, 1], g2=[0, 1], h=x1,
                                     p0=1.0, u_max=2.0)


def test_derive_shows_the_limits_only_when_given(tmp_path, capsys):
    path = tmp_path / "duffing.toml"
    path.write_text(DUFFING.replace(ALPHA, ALPHA + "u_min = -30.0\nu_max = 30.0\n"))
    assert main(["derive", "--json", str(path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["u_min"] == -30.0 and data["u_max"] == 30.0
    assert main(["derive", str(path)]) == 0
    assert "u applied: clamped to" in capsys.readouterr().out
    assert main(["derive", "--json", str(EXAMPLES / "duffing.toml")]) == 0
    assert "u_min" not in json.loads(capsys.readouterr().out)
    data = dobc_sym.derive(two(u_min=[-1.0, -np.inf], u_max=[1.0, 2.0])).to_dict()
    assert data["u_min"] == [-1.0, None] and data["u_max"] == [1.0, 2.0]


# ----------------------------------------------------------------- CasADi

def _law(x1, x2, w_hat, yd=0.0):
    """Duffing's u = alpha - w_hat/kt (eq. 14 and beta = -1/kt), with the example's values."""
    m, c, f1, f3, kt, k0, k1 = 1.0, 5.0, 100.0, 5e5, 1.0, 16.0, 99.0
    return m * (k1 * (yd - x1) - k0 * x2) / kt + (c * x2 + f1 * x1 + f3 * x1 ** 3) / kt - w_hat / kt


@pytest.mark.parametrize("x1, x2, w_hat", [(0.0, 0.0, 60.0), (0.0, 0.0, -45.0),
                                           (0.01, -0.2, 3.0), (0.05, 0.0, 0.0)])
def test_casadi_control_clamps_and_closed_loop_feeds_the_applied_input(tmp_path, x1, x2, w_hat):
    design = dobc_sym.derive(duffing_with("u_min = -30.0\nu_max = 30.0\n", tmp_path))
    fns = dobc_sym.to_casadi(design)
    params = design.default_params()
    applied = min(max(_law(x1, x2, w_hat), -30.0), 30.0)
    assert float(fns["control"]([x1, x2], w_hat, 0.0, params)) == pytest.approx(applied)
    # closed_loop: z with w_hat = z + p0 x2; x2' = f + kt u + w and z' = observer_rhs(u)
    z = w_hat - 5.0 * x2
    x_dot, z_dot = fns["closed_loop"]([x1, x2], z, 0.0, 7.0, params)
    f = -5.0 * x2 - 100.0 * x1 - 5e5 * x1 ** 3
    assert float(x_dot[1]) == pytest.approx(f + applied + 7.0)
    assert float(z_dot) == pytest.approx(float(fns["observer_rhs"]([x1, x2], z, applied, params)))


def test_vector_casadi_control_clamps_each_input(tmp_path):
    design = dobc_sym.derive(two(u_min=[-1.0, -np.inf], u_max=[1.0, 2.0]))
    control = dobc_sym.to_casadi(design)["control"]
    # u = alpha - w_hat = (-x1 - w1, -2 x2 - w2), clamped to [-1, 1] and (-inf, 2]
    for x, w, want in (([0.5, 0.5], [2.0, -5.0], [-1.0, 2.0]),
                       ([0.2, 0.5], [0.1, 10.0], [-0.3, -11.0]),
                       ([-3.0, -1.0], [0.0, -0.5], [1.0, 2.0])):
        got = np.array(control(x, w, np.zeros(0), design.default_params())).ravel()
        assert np.allclose(got, want, rtol=0, atol=1e-15), (x, w, got)


# ----------------------------------------------------------------- simulation

def test_estimate_unaffected_by_saturation(tmp_path):
    """A 60 N step load at t = 1 s against limits of ±30 V (kt = 1 N/V): u saturates at -30, and
    the estimation error is still e(t) = 60 exp(-5 (t - 1)) after the step (e' = -p0 n e, n = 1,
    with the observer fed the applied input), 0 before it: as if there were no limits."""
    design = dobc_sym.derive(duffing_with("u_min = -30.0\nu_max = 30.0\n", tmp_path))
    free = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    common = dict(disturbance="60*Heaviside(t - 1)", t_final=4.0, dt=0.01, rtol=1e-10,
                  atol=1e-12)
    run = dobc_sym.simulate(design, **common).with_observer
    assert np.all(np.abs(run.u) <= 30.0)
    saturated = run.u == -30.0
    assert saturated[(run.t > 2.0) & (run.t <= 4.0)].all()          # held at the limit
    after = run.t > 1.0
    hand = 60.0 * np.exp(-5.0 * (run.t[after] - 1.0))
    assert np.max(np.abs((run.w - run.w_hat)[after] - hand)) < 1e-5
    assert np.max(np.abs((run.w - run.w_hat)[run.t < 1.0])) < 1e-9
    unlimited = dobc_sym.simulate(free, **common).with_observer
    assert np.min(unlimited.u[run.t > 2.0]) < -33.0                # it would ask for more
    assert np.max(np.abs(run.w_hat - unlimited.w_hat)) < 1e-5       # the same estimate
    assert np.max(np.abs(run.x[:, 0] - unlimited.x[:, 0])) > 0.03   # a different plant path


def _open_loop(fed: float, applied: float = -30.0):
    """The Duffing plant under the applied input -30 V (the clamp of a command of -50 V) and a
    60 N step at t = 1 s, its observer (the design's CasADi observer_rhs) fed ``fed``."""
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    fns = dobc_sym.to_casadi(d)
    params = d.default_params()

    def rhs(t, s):
        x1, x2, z = s
        w = 60.0 if t > 1.0 else 0.0
        zd = float(fns["observer_rhs"]([x1, x2], z, fed, params))
        return [x2, -5.0 * x2 - 100.0 * x1 - 5e5 * x1 ** 3 + applied + w, zd]
    ts = np.linspace(0.0, 4.0, 401)
    sol = solve_ivp(rhs, (0.0, 4.0), [0.0, 0.0, 0.0], t_eval=ts, rtol=1e-10, atol=1e-12,
                    max_step=1e-3)
    w_hat = np.array([float(fns["disturbance_estimate"]([a, b], z, params))
                      for a, b, z in sol.y.T])
    return ts, w_hat


def test_an_observer_fed_the_command_is_wrong_by_the_difference():
    """w_hat' = p0 (w + kt (u_applied - u_fed) - w_hat) (m = 1): fed the applied -30 V the
    estimate is 60 (1 - exp(-5 (t - 1))) after the step; fed the command -50 V it converges to
    w + kt (u_applied - u_command) = 60 + 20 instead, 20 (1 - exp(-5 t)) off."""
    ts, right = _open_loop(fed=-30.0)
    _, wrong = _open_loop(fed=-50.0)
    step = np.where(ts > 1.0, 60.0 * (1.0 - np.exp(-5.0 * (ts - 1.0))), 0.0)
    assert np.max(np.abs(right - step)) < 1e-6
    assert np.max(np.abs(wrong - step - 20.0 * (1.0 - np.exp(-5.0 * ts)))) < 1e-6
    assert wrong[-1] - right[-1] == pytest.approx(20.0, abs=1e-6)   # 20 N wrong, steadily


def test_sampled_simulation_clamps_too(tmp_path):
    design = dobc_sym.derive(duffing_with("u_min = -30.0\nu_max = 30.0\n", tmp_path))
    run = dobc_sym.simulate_sampled(design, 0.01, disturbance="60*Heaviside(t - 1)",
                                    t_final=4.0)
    assert np.all(np.abs(run.u) <= 30.0) and np.sum(run.u == -30.0) > 100
    # the sampled low-pass observer, fed the applied input, settles on the 60 N load: its
    # error decays by exp(-p0 n dt) a sample, 60 exp(-5 (4 - 1.01)) = 1.9e-5 N at the end
    assert abs(run.w[-1] - run.w_hat[-1]) < 3e-5


# ----------------------------------------------------------------- C

def _control(lib):
    """duffing_control(x, w_hat, r) of the compiled ``lib`` at the default parameters."""
    c_lib = ctypes.CDLL(str(lib))
    c_lib.duffing_control.restype = ctypes.c_double
    c_lib.duffing_control.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p,
                                      ctypes.c_void_p]
    params = (ctypes.c_double * 8)()
    c_lib.duffing_params_default(params)
    return lambda xs, w_hat, r: c_lib.duffing_control(xs, w_hat, r, params)


@needs_gcc
def test_c_clamps_flags_and_feeds_the_observer_the_applied_input(tmp_path):
    from support.fmu_cosim import run_c
    design = dobc_sym.derive(duffing_with("u_min = -30.0\nu_max = 30.0\n", tmp_path))
    folder = tmp_path / "c"
    dobc_sym.generate(design, "c", out=folder)
    header = (folder / "duffing_dobc.h").read_text()
    assert "#define duffing_WSAT 4" in header
    lib = folder / "libduffing.so"
    for flags in (STRICT, ("-O2",)):
        subprocess.run([GCC, *flags, "-fPIC", "-shared", str(folder / "duffing_dobc.c"),
                        "-o", str(lib), "-lm"], check=True)
    rows = run_c(lib)      # the 40 N load of the example's table, with dobc_step at 10 ms
    t, u, w_hat, w, rc = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 5].astype(int)
    assert np.all(np.abs(u) <= 30.0)
    at_limit = np.abs(u) == 30.0
    assert at_limit.sum() > 100                                   # the 40 N plateau
    assert np.array_equal((rc & 4) != 0, at_limit) and np.all(rc >= 0)
    flat = (t >= 19.0) & (t <= 20.0) & at_limit                   # saturated, load flat
    assert flat.any() and np.max(np.abs(w[flat] - w_hat[flat])) < 1e-6
    # the control function clamps the same law
    control = _control(lib)
    for x1, x2, wh in ((0.0, 0.0, 60.0), (0.0, 0.0, -45.0), (0.01, -0.2, 3.0)):
        xs, r = (ctypes.c_double * 2)(x1, x2), (ctypes.c_double * 1)(0.0)
        got = control(xs, wh, r)
        assert got == pytest.approx(min(max(_law(x1, x2, wh), -30.0), 30.0), abs=1e-12)


@needs_gcc
@pytest.mark.parametrize("discretization", ["lowpass", "euler", "rk4"])
def test_vector_c_clamps_each_input(tmp_path, discretization):
    """Each step strategy: the clamp is printed where u is computed, after the new estimate it
    reads (not hoisted with the libm calls), and the C compiles clean."""
    design = dobc_sym.derive(two(u_min=[-1.0, -np.inf], u_max=[1.0, 2.0]))
    folder = tmp_path / "c"
    dobc_sym.generate(design, "c", out=folder, discretization=discretization)
    (folder / "main.c").write_text(
        '#include <stdio.h>\n#include "two_dobc.h"\nint main(void)\n{\n'
        "    two_params p;\n    two_state s;\n    two_params_default(&p);\n"
        "    const double x0[2] = {0.5, 0.5};\n    const double wh[2] = {2.0, -5.0};\n"
        "    double u[2], w[2];\n    two_control(x0, wh, NULL, &p, u);\n"
        '    printf("%.17g %.17g\\n", u[0], u[1]);\n'
        "    two_init(&s, x0, &p);\n    int rc = two_dobc_step(&s, x0, NULL, 0.0, &p, u, w);\n"
        '    printf("%d %.17g %.17g\\n", rc, u[0], u[1]);\n    return 0;\n}\n')
    exe = folder / "main"
    subprocess.run([GCC, *STRICT, "-I", str(folder), str(folder / "two_dobc.c"),
                    str(folder / "main.c"), "-o", str(exe), "-lm"], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    # u = (-x1 - w1, -2 x2 - w2) = (-2.5, 4) clamped to (-1, 2); at init w_hat = 0: (-0.5, -1)
    assert [float(v) for v in out[:2]] == [-1.0, 2.0]
    assert int(out[2]) == 0 and [float(v) for v in out[3:]] == [-0.5, -1.0]


# ----------------------------------------------------------------- FMU

def test_fmu_applies_the_limits_and_flags_saturation(tmp_path):
    pytest.importorskip("fmpy")
    import zipfile
    from fmpy import read_model_description
    from dobc_sym.backends import fmu as fmu_target
    from support.fmu_cosim import run_fmu, started
    if fmu_target.build.missing() is not None:
        pytest.skip(f"no binary can be built here: {fmu_target.build.missing()}")
    design = dobc_sym.derive(duffing_with("u_min = -30.0\nu_max = 30.0\n", tmp_path))
    path = tmp_path / "duffing.fmu"
    path.write_bytes(dobc_sym.generate(design, "fmu")["duffing.fmu"])
    unzip = tmp_path / "unzipped"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(unzip)
    names = {v.name: v for v in read_model_description(unzip).modelVariables}
    assert names["saturation_warning"].type == "Boolean"
    rows = run_fmu(unzip)       # the example's 40 N plateau against the -30 V limit
    u, status = rows[:, 1], rows[:, 5].astype(int)
    assert np.all(np.abs(u) <= 30.0) and np.sum(u == -30.0) > 100
    # the status read at a communication point is that of the sample that computed its u
    assert np.array_equal((status & 4) != 0, np.abs(u) == 30.0)
    # the Boolean: at x = (0.05, 0) alpha = -99*0.05 + 100*0.05 + 5e5*0.05**3 = 62.55 > 30
    fmu, vr = started(unzip, "sat")
    flags = [vr["saturation_warning"], vr["domain_warning"]]
    fmu.setReal([vr["x1"], vr["x2"], vr["yd"]], [0.0, 0.0, 0.0])
    assert fmu.getReal([vr["u"]]) == [0.0] and fmu.getBoolean(flags) == [False, False]
    fmu.doStep(0.0, 0.01)
    fmu.setReal([vr["x1"], vr["x2"]], [0.05, 0.0])
    assert fmu.getReal([vr["u"]]) == [30.0] and fmu.getBoolean(flags) == [True, False]
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_the_limits_hold_when_the_simulation_feeds_reference_derivatives():
    """A feedback-linearising law that lists only yd: the simulation adds the exact derivatives
    of yd = sin(t) to the law (a feedforward), and the limit applies to the sum."""
    x1, x2, yd = sp.symbols("x1 x2 yd", real=True)
    system = dobc_sym.ControlAffineSystem(
        states=[x1, x2], f=[x2, -x1], g1=[0, 1], g2=[0, 1], h=x1, p0=5.0,
        controller_kind="feedback_linearization", poles=[-2, -3], references=[yd],
        u_max=0.5, name="fl")
    design = dobc_sym.derive(system)
    run = dobc_sym.simulate(design, references={"yd": "sin(t)"}, t_final=6.0,
                            dt=0.01).with_observer
    assert run.u.max() == 0.5 and np.sum(run.u == 0.5) > 10
    sampled = dobc_sym.simulate_sampled(design, 0.01, references={"yd": "sin(t)"}, t_final=6.0)
    assert sampled.u.max() == 0.5 and np.sum(sampled.u == 0.5) > 10


@needs_gcc
def test_a_nan_law_stays_nan_through_the_clamp(tmp_path):
    # C's fmin(NaN, 30) is 30: a clamp printed as fmin/fmax would turn a NaN law (a NaN
    # estimate) into the limit 30 and hide it behind WSAT.  The clamp keeps NaN a NaN, and a
    # finite law is clamped as before (60 N estimate: the law asks for about -60 V -> -30)
    design = dobc_sym.derive(duffing_with("u_min = -30.0\nu_max = 30.0\n", tmp_path))
    folder = tmp_path / "c"
    dobc_sym.generate(design, "c", out=folder)
    lib = folder / "libduffing.so"
    subprocess.run([GCC, *STRICT, "-fPIC", "-shared", str(folder / "duffing_dobc.c"),
                    "-o", str(lib), "-lm"], check=True)
    control = _control(lib)
    xs, r = (ctypes.c_double * 2)(0.0, 0.0), (ctypes.c_double * 1)(0.0)
    assert np.isnan(control(xs, float("nan"), r))
    assert control(xs, 60.0, r) == -30.0


def test_the_report_lists_the_limits_in_the_control_law_section(tmp_path):
    """The composite control law section lists each input's interval (an open side left out),
    in every format, the input's name escaped as every model name is; none without limits."""
    design = dobc_sym.derive(duffing_with("u_min = -30.0\nu_max = 25.5\n", tmp_path))
    md = dobc_sym.report(design, "md", simulation=False)
    law = md[md.index("The composite control law"):]
    assert "-30 ≤ u ≤ 25.5: the plant receives the saturated input" in law
    tex = dobc_sym.report(design, "tex", simulation=False)
    assert r"-30 $\le$ u $\le$ 25.5" in tex
    plain = dobc_sym.derive(duffing_with("", tmp_path, "plain.toml"))
    assert "actuator limits" not in dobc_sym.report(plain, "md", simulation=False)
    x1, x2, d1, d2 = sp.symbols("x1 x2 d1 d2", real=True)
    ua, ub = sp.Symbol("u_a", real=True), sp.Symbol("u_b", real=True)
    vector = dobc_sym.derive(dobc_sym.ControlAffineSystem(
        states=[x1, x2], f=[-x1, -x2], g1=sp.eye(2), g2=sp.eye(2), h=[x1, x2],
        inputs=[ua, ub], disturbances=[d1, d2], p0=sp.Matrix([[2, 0], [0, 3]]),
        alpha=[-x1, -2 * x2], name="two", u_max=[1.0, 2.0], u_min=[-0.5, -np.inf]))
    tex = dobc_sym.report(vector, "tex", simulation=False)
    assert r"-0.5 $\le$ u\_a $\le$ 1; u\_b $\le$ 2: the plant" in tex
    html = dobc_sym.report(vector, "html", simulation=False)
    assert "-0.5 ≤ u_a ≤ 1; u_b ≤ 2: the plant" in html
