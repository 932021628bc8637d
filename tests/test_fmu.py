"""The fmu target (dobc_sym.backends.fmu), checked with FMPy as the importer: the FMU validates,
shows the model's variables, is deterministic and carries no path; co-simulated against the
Duffing plant it gives the generated C's u and w_hat to 1e-12 and the paper's steady ramp error
r/(p0 n) (eqs. 7, 10), also after p0 is changed through its parameter; the command's options and
errors; the same for vector models (the two arm examples, below).  Hardening (strict flags,
sanitizers, FMI call errors, FMU states) of the scalar FMU is in test_fmu_hardening.py."""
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
from dobc_sym.cli import main
from support.compilers import CC, GCC, SANITIZE, STRICT_PROTOTYPES, needs_gcc
from support.fmu_cosim import (  # noqa: F401  (plant_step: docs)
    callbacks, plant_step, ramp_error, run_c, run_fmu)

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

DUFFING = EXAMPLES / "duffing.toml"

# the hand value of eqs. (7)/(10) for examples/duffing.toml: n = L_g2 L_f h = 1/m = 1, the
# load ramps at r = 4 N/s (0 to 40 N over 10 s), so e = w - w_hat settles at r/(p0 n)
RATE, N = 4.0, 1.0
#: relative tolerance on it: the sampled lowpass lags by r dt (a/(1 - a) + 1/2) with
#: a = exp(-p0 n dt), which is r/(p0 n) (1 + O((p0 n dt)^2)); 0.1 % covers dt = 0.01
RAMP_RTOL = 1e-3


@pytest.fixture(scope="module")
def duffing():
    return dobc_sym.derive(dobc_sym.load_model(DUFFING))


@pytest.fixture(scope="module")
def built(duffing, tmp_path_factory):
    """The Duffing FMU (with its binary), extracted, and the generated C as a library."""
    if fmu_target.build.missing() is not None:
        pytest.skip(f"no binary can be built here: {fmu_target.build.missing()}")
    folder = tmp_path_factory.mktemp("fmu")
    data = generate(duffing, "fmu")["duffing.fmu"]
    path = folder / "duffing.fmu"
    path.write_bytes(data)
    unzip = folder / "unzipped"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(unzip)
    csrc = folder / "c"
    generate(duffing, "c", out=csrc)
    lib = csrc / "libduffing.so"
    subprocess.run([GCC or "cc", "-std=c99", "-O2", "-fPIC", "-shared",
                    str(csrc / "duffing_dobc.c"), "-o", str(lib), "-lm"], check=True)
    return {"fmu": path, "bytes": data, "unzip": unzip, "lib": lib}


# ------------------------------------------------------------------ the FMU's own checks

def test_validates_with_fmpy(built):
    assert validate_fmu(str(built["fmu"])) == []


def test_zip_layout(built):
    with zipfile.ZipFile(built["fmu"]) as zf:
        names = zf.namelist()
        infos = zf.infolist()
    assert names == ["modelDescription.xml", "sources/duffing_dobc.h",
                     "sources/duffing_dobc.c", "sources/duffing_fmi2.c", "sources/README.md",
                     "binaries/linux64/duffing.so"]
    assert {i.date_time for i in infos} == {fmu_target.ZIP_TIME}


def test_sources_are_the_c_target(built, duffing):
    c_files = generate(duffing, "c")
    with zipfile.ZipFile(built["fmu"]) as zf:
        for name in ("duffing_dobc.h", "duffing_dobc.c", "README.md"):
            assert zf.read(f"sources/{name}") == c_files[name]


def test_variables(built):
    md = read_model_description(str(built["fmu"]))
    assert md.fmiVersion == "2.0" and md.modelName == "duffing"
    assert md.coSimulation.modelIdentifier == "duffing"
    (build,) = md.buildConfigurations        # FMPy reads <SourceFiles> into one of these
    assert build.sourceFileSets[0].sourceFiles == ["duffing_dobc.c", "duffing_fmi2.c"]
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.modelExchange is None
    v = {x.name: x for x in md.modelVariables}
    assert list(v) == ["x1", "x2", "yd", "u", "w_hat", "m", "c", "f1", "f3", "kt", "k0", "k1",
                       "p0", "status", "domain_warning", "step_warning"]
    for name in ("x1", "x2", "yd"):
        assert (v[name].causality, v[name].variability, v[name].start) == \
            ("input", "continuous", "0.0")
    for name, kind in (("u", "Real"), ("w_hat", "Real"), ("status", "Integer"),
                       ("domain_warning", "Boolean"), ("step_warning", "Boolean")):
        assert (v[name].causality, v[name].variability, v[name].initial, v[name].type) == \
            ("output", "discrete", "calculated", kind)
    defaults = {"m": 1.0, "c": 5.0, "f1": 100.0, "f3": 500000.0, "kt": 1.0, "k0": 16.0,
                "k1": 99.0, "p0": 5.0}
    for name, value in defaults.items():
        assert (v[name].causality, v[name].variability, v[name].initial) == \
            ("parameter", "tunable", "exact")
        assert float(v[name].start) == value
    assert all(x.unit is None for x in md.modelVariables)   # the model gives none
    assert len({x.valueReference for x in md.modelVariables}) == len(v)
    assert all(x.description for x in md.modelVariables)
    outputs = {u.variable.name: {d.name for d in u.dependencies}
               for u in md.outputs}
    assert outputs["u"] == {"x1", "x2", "yd"}       # direct feedthrough, declared
    assert (md.defaultExperiment.stopTime, md.defaultExperiment.stepSize) == ("30.0", "0.01")


def _model_and_fmu(request, model: str):
    """(the model file, its design, its built FMU) of Duffing or an arm example."""
    if model == "duffing":
        return DUFFING, request.getfixturevalue("duffing"), request.getfixturevalue("built")
    return (EXAMPLES / f"{model}.toml", request.getfixturevalue("arm_designs")[model],
            request.getfixturevalue("arms_built")[model])


@pytest.mark.parametrize("model", ["duffing", "arm2_computed_torque"])
def test_deterministic_and_no_path(request, model, tmp_path):
    """The same model and options: the same bytes, whichever folder the model is read from;
    the sources are the C target's; the GUID follows the options."""
    source, design, fmu = _model_and_fmu(request, model)
    c_files = generate(design, "c")
    with zipfile.ZipFile(fmu["fmu"]) as zf:
        for name in (f"{model}_dobc.h", f"{model}_dobc.c", "README.md"):
            assert zf.read(f"sources/{name}") == c_files[name]
    odd = tmp_path / "we ird*/ dir"
    odd.mkdir(parents=True)
    copy = odd / f"{model}.toml"
    copy.write_bytes(source.read_bytes())
    again = generate(dobc_sym.derive(dobc_sym.load_model(copy)), "fmu")[f"{model}.fmu"]
    assert again == fmu["bytes"]
    assert b"we ird" not in again and str(tmp_path).encode() not in again
    assert str(EXAMPLES).encode() not in again
    guid = read_model_description(str(fmu["fmu"])).guid
    rk4 = tmp_path / "rk4.fmu"
    rk4.write_bytes(generate(design, "fmu", discretization="rk4",
                             source_only=True)[f"{model}.fmu"])
    assert validate_fmu(str(rk4)) == []
    assert read_model_description(str(rk4)).guid != guid
    lowpass = tmp_path / "lp.fmu"
    lowpass.write_bytes(generate(design, "fmu", source_only=True)[f"{model}.fmu"])
    assert read_model_description(str(lowpass)).guid == guid   # the binary is not in the GUID
    with zipfile.ZipFile(lowpass) as zf:
        assert not any(n.startswith("binaries/") for n in zf.namelist())


# ------------------------------------------------------------------ co-simulation

@needs_gcc
def test_cosimulation_matches_the_c_and_the_paper(built):
    fmu_rows = run_fmu(built["unzip"])
    c_rows = run_c(built["lib"])
    assert np.max(np.abs(fmu_rows[:, 1] - c_rows[:, 1])) <= 1e-12      # u
    assert np.max(np.abs(fmu_rows[:, 2] - c_rows[:, 2])) <= 1e-12      # w_hat
    assert fmu_rows[0, 2] == 0.0 and set(fmu_rows[:, 5]) == {0}        # w_hat(0) = 0, no flags
    hand = RATE / (5.0 * N)                                            # 0.8 N
    lo, hi = ramp_error(fmu_rows, 5.0, 10.0)                           # the ramp up, settled
    assert lo == pytest.approx(hand, rel=RAMP_RTOL) and hi == pytest.approx(hand, rel=RAMP_RTOL)
    lo, hi = ramp_error(fmu_rows, 23.0, 25.0)                          # the ramp down
    assert lo == pytest.approx(-hand, rel=RAMP_RTOL) and hi == pytest.approx(-hand, rel=RAMP_RTOL)
    assert abs(ramp_error(fmu_rows, 19.0, 20.0)[1]) < 1e-6             # a flat load: no error
    # the position error follows the estimation error: about r/(p0 k1) on the ramp (paper)
    ramp = (fmu_rows[:, 0] >= 5.0) & (fmu_rows[:, 0] <= 10.0)
    assert np.max(np.abs(fmu_rows[ramp, 4])) == pytest.approx(RATE / (5.0 * 99.0), rel=0.05)


@needs_gcc
def test_p0_through_the_parameter(built):
    rows = run_fmu(built["unzip"], p0=10.0)
    c_rows = run_c(built["lib"], p0=10.0)
    assert np.max(np.abs(rows[:, 1:3] - c_rows[:, 1:3])) <= 1e-12
    hand = RATE / (10.0 * N)                                           # 0.4 N
    lo, hi = ramp_error(rows, 5.0, 10.0)
    assert lo == pytest.approx(hand, rel=RAMP_RTOL) and hi == pytest.approx(hand, rel=RAMP_RTOL)


# ------------------------------------------------------------------ the command

def test_cli_writes_the_fmu(tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", str(DUFFING), "--target", "fmu", "--out", str(out),
                 "--source-only", "--discretization", "euler"]) == 0
    assert capsys.readouterr().out == f"wrote 1 file to {out}: duffing.fmu\n"
    with zipfile.ZipFile(out / "duffing.fmu") as zf:
        assert b"discretization: euler" in zf.read("sources/duffing_dobc.c")
        assert not any(n.startswith("binaries/") for n in zf.namelist())


def test_cli_missing_compiler_is_a_warning(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    out = tmp_path / "gen"
    assert main(["generate", str(DUFFING), "--target", "fmu", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"warning: {DUFFING}: no C compiler was found") and err.count("\n") == 1
    with zipfile.ZipFile(out / "duffing.fmu") as zf:
        assert not any(n.startswith("binaries/") for n in zf.namelist())
    assert validate_fmu(str(out / "duffing.fmu")) == []


@pytest.mark.parametrize("args, message", [
    (["--target", "fmux"], "argument --target: invalid choice: 'fmux'"),
    (["--target", "c", "--source-only"], "--source-only applies to --target fmu only"),
    (["--target", "casadi", "--discretization", "rk4"],
     "--discretization applies to --target c and fmu only"),
    (["--target", "fmu", "--discretization", "bogus"], "unknown discretization 'bogus'"),
])
def test_cli_bad_options(tmp_path, capsys, args, message):
    out = tmp_path / "gen"
    try:
        code = main(["generate", str(DUFFING), "--out", str(out), *args])
    except SystemExit as stop:           # argparse's own usage errors
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_unwritable_folder_and_bad_name(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    # missing parent folders are made (#20 item 15), but not through a file
    for out in (tmp_path / "file" / "sub" / "gen", tmp_path / "file" / "gen"):
        assert main(["generate", str(DUFFING), "--target", "fmu", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "cannot write" in err and err.count("\n") == 1
    bad = tmp_path / "bad.toml"
    bad.write_text(DUFFING.read_text().replace('name = "duffing"', 'name = "duffing-2"'))
    assert main(["generate", str(bad), "--target", "fmu", "--out", str(tmp_path / "g")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "not a C identifier" in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "file"]


def test_registry_and_api(duffing):
    from dobc_sym.backends.base import BACKENDS
    assert BACKENDS["fmu"].options == ("discretization", "source_only")
    with pytest.raises(dobc_sym.CodegenError, match="takes discretization, source_only"):
        generate(duffing, "fmu", bogus=1)
    assert Path(fmu_target.__file__).parent.name == "fmu"


def test_typed_options(duffing):
    """#21 item 6: each target's options are a frozen dataclass that generate() builds; an
    ill-typed option is a CodegenError naming it, and the FMU takes the C target's CConfig."""
    from dobc_sym.backends.c import CConfig
    with pytest.raises(dobc_sym.CodegenError, match="option source_only is a bool, not 'no'"):
        generate(duffing, "fmu", source_only="no")
    with pytest.raises(dobc_sym.CodegenError, match="option discretization is a str, not 3"):
        generate(duffing, "c", discretization=3)
    with pytest.raises(dobc_sym.CodegenError, match="takes a CasadiConfig, not CConfig"):
        generate(duffing, "casadi", config=CConfig())
    by_config = generate(duffing, "fmu", config=CConfig(discretization="euler"),
                         source_only=True)
    assert by_config == generate(duffing, "fmu", discretization="euler", source_only=True)
    assert generate(duffing, "c", config=CConfig(discretization="rk4")) == \
        generate(duffing, "c", discretization="rk4")


# ================================================================================ vector models
# The fmu target for vector models (#14), checked with FMPy as the importer: the FMUs of both arm
# examples validate and name every signal as the model file does (tau1, tau2, d1_hat, d2_hat,
# p0_11 ...); co-simulated against the two-link arm under a constant disturbance the computed
# torque FMU gives the generated C's u and w_hat to 1e-12, its estimates converge to the
# disturbance and its torques to G(yd) - d (computed torque minus the estimate, by hand); the
# observer FMU (no [controller]: tau1, tau2 are its inputs) estimates the disturbance under a
# torque it is told; the wrapper compiles with the strict flags, FMU states replay and a NaN holds
# the outputs, and it runs clean under AddressSanitizer and UndefinedBehaviorSanitizer in FMPy;
# hostile names (C keywords as parameters, names that clash with the FMU's outputs).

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
def arm_designs():
    return {n: dobc_sym.derive(dobc_sym.load_model(VECTOR / f"{n}.toml")) for n in (CT, OBS)}


@pytest.fixture(scope="module")
def arms_built(arm_designs, tmp_path_factory):
    """Each arm's FMU (with its binary), extracted, and its generated C as a library."""
    if fmu_target.build.missing() is not None or CC is None:
        pytest.skip(f"no binary can be built here: {fmu_target.build.missing() or 'no cc'}")
    out = {}
    for name, design in arm_designs.items():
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

def test_validates_and_names_the_signals(arms_built):
    for name in (CT, OBS):
        assert validate_fmu(str(arms_built[name]["fmu"])) == []
    md = read_model_description(str(arms_built[CT]["fmu"]))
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


def test_without_controller_the_inputs_are_inputs(arms_built):
    md = read_model_description(str(arms_built[OBS]["fmu"]))
    v = {x.name: x for x in md.modelVariables}
    assert list(v)[:8] == ["q1", "q2", "q1d", "q2d", "tau1", "tau2", "d1_hat", "d2_hat"]
    assert (v["tau1"].causality, v["tau2"].start) == ("input", "0.0")
    assert [u.variable.name for u in md.outputs] == ["d1_hat", "d2_hat", "status",
                                                     "domain_warning", "step_warning"]
    assert "yd_1" not in v and md.defaultExperiment is None


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_wrappers_compile_with_strict_flags(arms_built, tmp_path, cc):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} is not installed")
    headers = fmu_target.build.fmi_headers()
    for name in (CT, OBS):
        src = arms_built[name]["unzip"] / "sources"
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


def run_ct(arms_built, steps: int, params: dict | None = None) -> dict:
    """The computed-torque FMU and its C, each closing the loop around its own copy of the arm
    (from the set point, DIST from t = 0): rows of (tau1, tau2, d1_hat, d2_hat) and the
    FMU's states and status."""
    fmu, vr = slave(arms_built[CT]["unzip"], params)
    lib, p, state = c_library(arms_built[CT]["lib"], CT, params)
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
def ct_run(arms_built):
    return run_ct(arms_built, 500)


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


def test_p0_through_the_parameters(arms_built, ct_run):
    """P0 = 5 I set through p0_11, p0_22: the same as the C with those values, and slower."""
    slow = run_ct(arms_built, 100, {"p0_11": 5.0, "p0_22": 5.0})
    assert np.max(np.abs(slow["fmu"] - slow["c"])) <= 1e-12
    err = np.linalg.norm(slow["fmu"][:, 2:] - DIST, axis=1)
    fast = np.linalg.norm(ct_run["fmu"][:101, 2:] - DIST, axis=1)
    assert err[-1] > 20 * fast[-1] and err[-1] < np.linalg.norm(DIST)


def test_observer_fmu_estimates_under_a_given_torque(arms_built):
    """No [controller]: the torque applied (here a PD law with gravity compensation, computed
    by the test) is the FMU's input; its estimates equal the C's observer_update under the
    same inputs and converge to the constant disturbance."""
    fmu, vr = slave(arms_built[OBS]["unzip"])
    lib, p, state = c_library(arms_built[OBS]["lib"], OBS)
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


def test_fmu_states_and_a_nan_input(arms_built):
    """getFMUstate/setFMUstate and the serialised state replay five samples exactly (the
    arrays of the observer state are in the FMU state); a NaN state holds every output and
    says -2 (EINPUT); outside [domain] (q1d = 6 > 5) domain_warning is set."""
    fmu, vr = slave(arms_built[CT]["unzip"])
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
def test_under_sanitizers_in_fmpy(arm_designs, tmp_path):
    """The computed-torque FMU's wrapper and C built with -fsanitize=address,undefined and run
    in a fresh Python with libasan preloaded (as test_fmu_hardening does for Duffing): the
    co-simulation of this file's __main__, clean, and the C's numbers."""
    libasan = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True,
                             text=True).stdout.strip()
    if not os.path.isfile(libasan):
        pytest.skip("libasan is not installed")
    folder = unzip(generate(arm_designs[CT], "fmu", source_only=True)[f"{CT}.fmu"], tmp_path)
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
