"""The fmu target for vector models (#14), checked with FMPy as the importer: the FMUs of both
arm examples validate and name every signal as the model file does (tau1, tau2, d1_hat, d2_hat,
p0_11 ...); co-simulated against the two-link arm under a constant disturbance the computed
torque FMU gives the generated C's u and w_hat to 1e-12, its estimates converge to the
disturbance and its torques to G(yd) - d (computed torque minus the estimate, by hand); the
observer FMU (no [controller]: tau1, tau2 are its inputs) estimates the disturbance under a
torque it is told; the wrapper compiles with the strict flags, FMU states replay and a NaN
holds the outputs, and it runs clean under AddressSanitizer and UndefinedBehaviorSanitizer in
FMPy; hostile names (C keywords as parameters, names that clash with the FMU's outputs)."""
from __future__ import annotations

import ctypes
import io
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import dobc_sym
from conftest import EXAMPLES, ROOT
from dobc_sym.backends import fmu as fmu_target
from dobc_sym.backends.base import generate
from support.compilers import CC, SANITIZE, STRICT_PROTOTYPES
from support.fmu_cosim import callbacks

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

STRICT = STRICT_PROTOTYPES          # the name this module exported before tests/support/
VECTOR = EXAMPLES
CT, OBS = "arm2_computed_torque", "arm2_torques"
#: the arm's parameters (both example files): a, b, d [kg m^2], ga, gb [N m]
A, B, D, GA, GB = 1.6666666666666667, 0.5, 0.3333333333333333, 14.715, 4.905
H = 0.01                       # the communication step = the sample [s]
DIST = np.array([1.5, -0.8])   # the constant disturbance torques d1, d2 [N m]
YD = np.array([0.5, -0.3])     # the set points of the computed-torque example


def mass(q2: float) -> np.ndarray:
    c = np.cos(q2)
    return np.array([[A + 2 * B * c, D + B * c], [D + B * c, D]])


def bias(x) -> np.ndarray:
    """C(q, qd) qd + G(q), so that M qdd = tau + d - bias."""
    q1, q2, q1d, q2d = x
    s = np.sin(q2)
    return np.array([-B * s * (2 * q1d * q2d + q2d ** 2) + GA * np.cos(q1) + GB * np.cos(q1 + q2),
                     B * s * q1d ** 2 + GB * np.cos(q1 + q2)])


def arm_step(x, tau, h: float = H, sub: int = 4):
    """The arm over h with tau and the disturbance held: RK4 in ``sub`` substeps."""
    def rate(y):
        return np.concatenate([y[2:], np.linalg.solve(mass(y[1]), tau + DIST - bias(y))])

    k = h / sub
    for _ in range(sub):
        k1 = rate(x)
        k2 = rate(x + k / 2 * k1)
        k3 = rate(x + k / 2 * k2)
        k4 = rate(x + k * k3)
        x = x + k / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def computed_torque(x, w_hat) -> np.ndarray:
    """The example's law by hand: M v + C qd + G - w_hat, v = -16 qd - 64 (q - yd)."""
    v = -16.0 * np.asarray(x[2:]) - 64.0 * (np.asarray(x[:2]) - YD)
    return mass(x[1]) @ v + bias(x) - np.asarray(w_hat)


def unzip(data: bytes, folder):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "model.fmu").write_bytes(data)
    with zipfile.ZipFile(folder / "model.fmu") as zf:
        zf.extractall(folder / "x")
    return folder / "x"


@pytest.fixture(scope="module")
def designs():
    return {n: dobc_sym.derive(dobc_sym.load_model(VECTOR / f"{n}.toml")) for n in (CT, OBS)}


@pytest.fixture(scope="module")
def built(designs, tmp_path_factory):
    """Each arm's FMU (with its binary), extracted, and its generated C as a library."""
    if fmu_target.build.missing() is not None or CC is None:
        pytest.skip(f"no binary can be built here: {fmu_target.build.missing() or 'no cc'}")
    out = {}
    for name, design in designs.items():
        folder = tmp_path_factory.mktemp(name)
        data = generate(design, "fmu")[f"{name}.fmu"]
        csrc = folder / "c"
        generate(design, "c", out=csrc)
        lib = csrc / f"lib{name}.so"
        subprocess.run([CC, "-std=c99", "-O2", "-fPIC", "-shared", str(csrc / f"{name}_dobc.c"),
                        "-o", str(lib), "-lm"], check=True)
        out[name] = {"bytes": data, "fmu": folder / "model.fmu",
                     "unzip": unzip(data, folder), "lib": lib}
    return out


# ------------------------------------------------------------------ the model description

def test_validates_and_names_the_signals(built):
    for name in (CT, OBS):
        assert validate_fmu(str(built[name]["fmu"])) == []
    md = read_model_description(str(built[CT]["fmu"]))
    v = {x.name: x for x in md.modelVariables}
    assert list(v) == ["q1", "q2", "q1d", "q2d", "yd_1", "yd_2", "tau1", "tau2", "d1_hat",
                       "d2_hat", "a", "b", "d", "ga", "gb", "p0_11", "p0_12", "p0_21", "p0_22",
                       "status", "domain_warning", "step_warning"]
    assert [x.valueReference for x in md.modelVariables] == list(range(len(v)))
    for n in ("q1", "q2", "q1d", "q2d", "yd_1", "yd_2"):
        assert (v[n].causality, v[n].variability, v[n].start) == ("input", "continuous", "0.0")
    for n in ("tau1", "tau2", "d1_hat", "d2_hat"):
        assert (v[n].type, v[n].causality, v[n].variability, v[n].initial) == \
            ("Real", "output", "discrete", "calculated")
    assert "disturbance d2 (w_hat[1]" in v["d2_hat"].description
    assert v["tau1"].description.startswith("control input tau1 (u[0]) = alpha + beta w_hat")
    starts = {"a": A, "b": B, "d": D, "ga": GA, "gb": GB, "p0_11": 20.0, "p0_12": 0.0,
              "p0_21": 0.0, "p0_22": 20.0}
    for n, value in starts.items():
        assert (v[n].causality, v[n].variability, v[n].initial) == \
            ("parameter", "tunable", "exact") and float(v[n].start) == value
    assert "P0[1][0]" in v["p0_21"].description
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps["tau2"] == deps["d1_hat"] == ["q1", "q2", "q1d", "q2d", "yd_1", "yd_2"]
    assert (md.defaultExperiment.stopTime, md.defaultExperiment.stepSize) == ("10.0", "0.01")


def test_without_controller_the_inputs_are_inputs(built):
    md = read_model_description(str(built[OBS]["fmu"]))
    v = {x.name: x for x in md.modelVariables}
    assert list(v)[:8] == ["q1", "q2", "q1d", "q2d", "tau1", "tau2", "d1_hat", "d2_hat"]
    assert (v["tau1"].causality, v["tau2"].start) == ("input", "0.0")
    assert [u.variable.name for u in md.outputs] == ["d1_hat", "d2_hat", "status",
                                                     "domain_warning", "step_warning"]
    assert "yd_1" not in v and md.defaultExperiment is None


def test_sources_deterministic_and_no_path(designs, built, tmp_path):
    design = designs[CT]
    c_files = generate(design, "c")
    with zipfile.ZipFile(built[CT]["fmu"]) as zf:
        for name in (f"{CT}_dobc.h", f"{CT}_dobc.c", "README.md"):
            assert zf.read(f"sources/{name}") == c_files[name]
    odd = tmp_path / "we ird*/ dir"
    odd.mkdir(parents=True)
    (odd / f"{CT}.toml").write_bytes((VECTOR / f"{CT}.toml").read_bytes())
    again = generate(dobc_sym.derive(dobc_sym.load_model(odd / f"{CT}.toml")), "fmu")
    assert again[f"{CT}.fmu"] == built[CT]["bytes"]
    assert b"we ird" not in again[f"{CT}.fmu"] and str(EXAMPLES).encode() not in built[CT]["bytes"]
    rk4 = tmp_path / "rk4.fmu"
    rk4.write_bytes(generate(design, "fmu", discretization="rk4", source_only=True)[f"{CT}.fmu"])
    assert validate_fmu(str(rk4)) == []
    assert read_model_description(str(rk4)).guid != \
        read_model_description(str(built[CT]["fmu"])).guid


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_wrappers_compile_with_strict_flags(built, tmp_path, cc):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} is not installed")
    headers = fmu_target.build.fmi_headers()
    for name in (CT, OBS):
        src = built[name]["unzip"] / "sources"
        res = subprocess.run([cc, *STRICT, "-O2", "-I", str(headers), "-I", str(src), "-c",
                              str(src / f"{name}_fmi2.c"), "-o", str(tmp_path / "w.o")],
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


# ------------------------------------------------------------------ co-simulation

def slave(unzipdir, params: dict | None = None):
    """The FMU instantiated through FMPy (the counting callbacks of fmu_cosim), ``params`` set
    before initialization, in the stepping phase; and its value references by name."""
    md = read_model_description(unzipdir)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), instanceName="arm",
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate(callbacks=callbacks())
    fmu.setupExperiment(startTime=0.0)
    if params:
        fmu.setReal([vr[k] for k in params], list(params.values()))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, vr


def c_library(path, name: str, params: dict | None = None):
    """The generated C through ctypes: the library, NAME_params as set, a state buffer."""
    lib = ctypes.CDLL(str(path))
    p = (ctypes.c_double * 9)()        # a b d ga gb p0_11 p0_12 p0_21 p0_22
    getattr(lib, f"{name}_params_default")(p)
    fields = ["a", "b", "d", "ga", "gb", "p0_11", "p0_12", "p0_21", "p0_22"]
    for key, value in (params or {}).items():
        p[fields.index(key)] = value
    return lib, p, ctypes.create_string_buffer(4096)     # larger than NAME_state


def run_ct(built, steps: int, params: dict | None = None) -> dict:
    """The computed-torque FMU and its C, each closing the loop around its own copy of the arm
    (from the set point, DIST from t = 0): rows of (tau1, tau2, d1_hat, d2_hat) and the
    FMU's states and status."""
    fmu, vr = slave(built[CT]["unzip"], params)
    lib, p, state = c_library(built[CT]["lib"], CT, params)
    dbl2, dbl4 = ctypes.c_double * 2, ctypes.c_double * 4
    u_c, w_c, r_c = dbl2(), dbl2(), dbl2(*YD)
    x_fmu = x_c = np.array([*YD, 0.0, 0.0])
    lib.arm2_computed_torque_init(state, dbl4(*x_c), p)
    out = {"fmu": [], "c": [], "x": [], "status": []}
    names = [vr[n] for n in ("tau1", "tau2", "d1_hat", "d2_hat")]
    for k in range(steps + 1):
        fmu.setReal([vr[n] for n in ("q1", "q2", "q1d", "q2d", "yd_1", "yd_2")],
                    [*x_fmu, *YD])
        row = fmu.getReal(names)
        rc = lib.arm2_computed_torque_dobc_step(state, dbl4(*x_c), r_c,
                                                ctypes.c_double(0.0 if k == 0 else H), p,
                                                u_c, w_c)
        out["fmu"].append(row)
        out["c"].append([*u_c, *w_c])
        out["x"].append(x_fmu)
        out["status"].append((fmu.getInteger([vr["status"]])[0], rc))
        x_fmu, x_c = arm_step(x_fmu, np.array(row[:2])), arm_step(x_c, np.array([*u_c]))
        fmu.doStep(k * H, H)
    fmu.terminate()
    fmu.freeInstance()
    return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def ct_run(built):
    return run_ct(built, 500)


def test_computed_torque_matches_the_c(ct_run):
    assert np.max(np.abs(ct_run["fmu"] - ct_run["c"])) <= 1e-12
    assert set(map(tuple, ct_run["status"])) == {(0, 0)}
    assert list(ct_run["fmu"][0, 2:]) == [0.0, 0.0]          # w_hat = 0 at the first sample


def test_computed_torque_removes_the_constant_disturbance(ct_run):
    """u = alpha - w_hat (beta = -I) at every sample; the estimate converges to DIST at the
    certified rate; at rest the torques are G(yd) - d and the arm is at yd (by hand)."""
    fmu, xs = ct_run["fmu"], ct_run["x"]
    for row, x in zip(fmu, xs):
        assert row[:2] == pytest.approx(computed_torque(x, row[2:]), abs=1e-9)
    err = np.linalg.norm(fmu[:, 2:] - DIST, axis=1)
    assert err[0] == pytest.approx(np.linalg.norm(DIST))
    assert err[-1] < 1e-8                                     # t = 5 s
    # the certified rate: lambda0 = 20/max lambda_max(M) = 6.80 /s, so after 1 s the error is
    # below exp(-6.8) |DIST| = 1.9e-3 (plus the trapezoid's sampling error, small at dt = 0.01)
    assert err[100] < np.exp(-6.8) * np.linalg.norm(DIST) * 1.05
    g = np.array([GA * np.cos(YD[0]) + GB * np.cos(YD.sum()), GB * np.cos(YD.sum())])
    assert fmu[-1, :2] == pytest.approx(g - DIST, abs=1e-7)    # [16.22, 5.61] N m
    assert xs[-1] == pytest.approx([*YD, 0.0, 0.0], abs=1e-6)


def test_p0_through_the_parameters(built, ct_run):
    """P0 = 5 I set through p0_11, p0_22: the same as the C with those values, and slower."""
    slow = run_ct(built, 100, {"p0_11": 5.0, "p0_22": 5.0})
    assert np.max(np.abs(slow["fmu"] - slow["c"])) <= 1e-12
    err = np.linalg.norm(slow["fmu"][:, 2:] - DIST, axis=1)
    fast = np.linalg.norm(ct_run["fmu"][:101, 2:] - DIST, axis=1)
    assert err[-1] > 20 * fast[-1] and err[-1] < np.linalg.norm(DIST)


def test_observer_fmu_estimates_under_a_given_torque(built):
    """No [controller]: the torque applied (here a PD law with gravity compensation, computed
    by the test) is the FMU's input; its estimates equal the C's observer_update under the
    same inputs and converge to the constant disturbance."""
    fmu, vr = slave(built[OBS]["unzip"])
    lib, p, state = c_library(built[OBS]["lib"], OBS)
    dbl2, dbl4 = ctypes.c_double * 2, ctypes.c_double * 4
    x = np.array([0.2, 0.4, 0.0, 0.0])
    u_prev, w_c = dbl2(), dbl2()
    lib.arm2_torques_init(state, dbl4(*x), p)
    est, diff = [], 0.0
    for k in range(401):
        tau = bias(x) - 30.0 * (x[:2] - [0.3, 0.2]) - 8.0 * x[2:]
        fmu.setReal([vr[n] for n in ("q1", "q2", "q1d", "q2d", "tau1", "tau2")], [*x, *tau])
        w_fmu = fmu.getReal([vr["d1_hat"], vr["d2_hat"]])
        rc = lib.arm2_torques_observer_update(state, dbl4(*x), u_prev,
                                              ctypes.c_double(0.0 if k == 0 else H), p, w_c)
        assert rc == 0 and fmu.getInteger([vr["status"]]) == [0]
        diff = max(diff, float(np.max(np.abs(np.array(w_fmu) - [*w_c]))))
        est.append(w_fmu)
        u_prev[0], u_prev[1] = tau
        x = arm_step(x, tau)
        fmu.doStep(k * H, H)
    fmu.terminate()
    fmu.freeInstance()
    err = np.linalg.norm(np.array(est) - DIST, axis=1)
    assert diff <= 1e-12
    assert err[0] == pytest.approx(np.linalg.norm(DIST)) and err[-1] < 1e-6   # t = 4 s
    assert err[100] < np.exp(-6.8) * np.linalg.norm(DIST) * 1.05      # the certified rate, 1 s


def test_fmu_states_and_a_nan_input(built):
    """getFMUstate/setFMUstate and the serialised state replay five samples exactly (the
    arrays of the observer state are in the FMU state); a NaN state holds every output and
    says -2 (EINPUT); outside [domain] (q1d = 6 > 5) domain_warning is set."""
    fmu, vr = slave(built[CT]["unzip"])
    outs = [vr[n] for n in ("tau1", "tau2", "d1_hat", "d2_hat")]
    t = 0.0

    def steps(n, q2d=0.0):
        nonlocal t
        rows = []
        for _ in range(n):
            fmu.setReal([vr["q2d"], vr["yd_1"]], [q2d, 0.5])
            rows.append(tuple(fmu.getReal(outs)))
            fmu.doStep(t, H)
            t += H
        return rows

    steps(10, q2d=0.1)
    saved, t_saved = fmu.getFMUstate(), t
    ahead = steps(5, q2d=0.2)
    fmu.setFMUstate(saved)
    t = t_saved
    assert steps(5, q2d=0.2) == ahead
    restored = fmu.deSerializeFMUstate(fmu.serializeFMUstate(saved))
    fmu.setFMUstate(restored)
    t = t_saved
    assert steps(5, q2d=0.2) == ahead
    fmu.freeFMUstate(saved)
    fmu.freeFMUstate(restored)
    held = fmu.getReal(outs)
    fmu.setReal([vr["q2"]], [float("nan")])
    assert fmu.getInteger([vr["status"]]) == [-2] and fmu.getReal(outs) == held
    fmu.setReal([vr["q2"], vr["q1d"]], [0.0, 6.0])
    assert fmu.getInteger([vr["status"]]) == [1]
    assert fmu.getBoolean([vr["domain_warning"], vr["step_warning"]]) == [True, False]
    fmu.terminate()
    fmu.freeInstance()


# ------------------------------------------------------------------ hostile names

HOSTILE = """
name = "two"
states = ["x1", "x2"]
inputs = ["u1", "u2"]
disturbances = ["w1", "w2"]
parameters = {int = 2.0, switch = 0.5}
[dynamics]
f = ["-int*x1", "-switch*x2"]
g1 = [["1", "0"], ["0", "1"]]
g2 = [["1", "0"], ["0", "1"]]
h = ["x1", "x2"]
[observer]
P0 = 3.0
"""


def test_c_keywords_as_parameters(tmp_path):
    """Parameters the C renames (int -> int_, switch -> switch_) keep the model's names in the
    FMU and set the C's fields: with the FMU's int = 2.5 against a plant with 2, the estimate
    of w1 settles at w1 + 0.5 x1 (the model inverse x1' + int x1 - u1, by hand)."""
    model = tmp_path / "two.toml"
    model.write_text(HOSTILE)
    data = generate(dobc_sym.derive(dobc_sym.load_model(model)), "fmu")["two.fmu"]
    folder = unzip(data, tmp_path / "fmu")
    assert validate_fmu(str(tmp_path / "fmu" / "model.fmu")) == []
    wrapper = (folder / "sources" / "two_fmi2.c").read_text()
    assert "p->int_ = d->real[VR_P_int];" in wrapper and "p->switch_ =" in wrapper
    if fmu_target.build.missing() is not None:
        return
    fmu, vr = slave(folder, {"int": 2.5})
    x, u, w = np.array([0.0, 0.0]), np.array([1.0, -0.5]), np.array([0.4, 0.3])
    for k in range(1000):              # 10 s; the plant is linear: its exact step
        fmu.setReal([vr["x1"], vr["x2"], vr["u1"], vr["u2"]], [*x, *u])
        w_hat = fmu.getReal([vr["w1_hat"], vr["w2_hat"]])
        rate = np.array([2.0, 0.5])
        x = (x - (u + w) / rate) * np.exp(-rate * H) + (u + w) / rate
        fmu.doStep(k * H, H)
    fmu.terminate()
    fmu.freeInstance()
    x1 = (u[0] + w[0]) / 2.0
    assert w_hat == pytest.approx([w[0] + 0.5 * x1, w[1]], abs=1e-6)


def test_a_parameter_named_like_an_estimate_keeps_its_name(tmp_path):
    # #20 item 5: the model's name is the model's; the FMU's estimate is renamed w1_hat_
    model = tmp_path / "two.toml"
    model.write_text(HOSTILE.replace("switch", "w1_hat"))
    design = dobc_sym.derive(dobc_sym.load_model(model))
    blob = next(iter(generate(design, "fmu", source_only=True).values()))
    text = zipfile.ZipFile(io.BytesIO(blob)).read("modelDescription.xml").decode()
    assert 'name="w1_hat"\n' in text and 'name="w1_hat_"\n' in text
    assert 'description="model parameter w1_hat"' in text


@pytest.mark.parametrize("old, new, name", [
    ("x2", "status", "status"),                         # a state named like a flag
])
def test_a_name_that_clashes_with_an_output(tmp_path, old, new, name):
    model = tmp_path / "two.toml"
    model.write_text(HOSTILE.replace(old, new))
    design = dobc_sym.derive(dobc_sym.load_model(model))
    with pytest.raises(dobc_sym.CodegenError) as err:
        generate(design, "fmu", source_only=True)
    assert str(err.value) == (f"the model's name {name!r} is also an output of the FMU (w1_hat, "
                              f"w2_hat, status, domain_warning, step_warning): rename it in the "
                              f"model")


@pytest.mark.skipif(shutil.which("gcc") is None or not sys.platform.startswith("linux"),
                    reason="gcc and LD_PRELOAD of libasan")
def test_under_sanitizers_in_fmpy(designs, tmp_path):
    """The computed-torque FMU's wrapper and C built with -fsanitize=address,undefined and run
    in a fresh Python with libasan preloaded (as test_fmu_hardening does for Duffing): the
    co-simulation of this file's __main__, clean, and the C's numbers."""
    libasan = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True,
                             text=True).stdout.strip()
    if not os.path.isfile(libasan):
        pytest.skip("libasan is not installed")
    folder = unzip(generate(designs[CT], "fmu", source_only=True)[f"{CT}.fmu"], tmp_path)
    src, binaries = folder / "sources", folder / "binaries" / "linux64"
    binaries.mkdir(parents=True)
    subprocess.run(["gcc", "-std=c99", *SANITIZE, "-fPIC", "-shared", "-I",
                    str(fmu_target.build.fmi_headers()), "-I", str(src), str(src / f"{CT}_dobc.c"),
                    str(src / f"{CT}_fmi2.c"), "-o", str(binaries / f"{CT}.so"), "-lm"],
                   check=True)
    lib = tmp_path / f"lib{CT}.so"
    subprocess.run(["gcc", "-std=c99", "-O1", "-fPIC", "-shared", str(src / f"{CT}_dobc.c"),
                    "-o", str(lib), "-lm"], check=True)
    env = dict(os.environ, LD_PRELOAD=libasan, PYTHONPATH=os.pathsep.join(
        [str(ROOT), str(ROOT / "tests")]), ASAN_OPTIONS="detect_leaks=0:abort_on_error=1",
        UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    res = subprocess.run([sys.executable, __file__, str(folder), str(lib)], capture_output=True,
                         text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "ERROR: AddressSanitizer" not in res.stderr and "runtime error" not in res.stderr
    assert res.stdout.split() == ["0.0", "0"]       # FMU - C, and the blocks left allocated


if __name__ == "__main__":      # the sanitizer run: FMU folder, C library
    from support.fmu_cosim import LIVE

    run = run_ct({CT: {"unzip": Path(sys.argv[1]), "lib": Path(sys.argv[2])}}, 200)
    print(float(np.max(np.abs(run["fmu"] - run["c"]))), len(LIVE))
