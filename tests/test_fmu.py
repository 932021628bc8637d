"""The fmu target (dobc_sym.backends.fmu), checked with FMPy as the importer: the FMU validates,
shows the model's variables, is deterministic and carries no path; co-simulated against the
Duffing plant it gives the generated C's u and w_hat to 1e-12 and the paper's steady ramp error
r/(p0 n) (eqs. 7, 10), also after p0 is changed through its parameter; the command's options and
errors.  Hardening (strict flags, sanitizers, FMI call errors, FMU states) is in
test_fmu_hardening.py."""
from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.backends import fmu as fmu_target
from dobc_sym.backends.base import generate
from dobc_sym.cli import main
from support.compilers import GCC, needs_gcc
from support.fmu_cosim import (  # noqa: F401  (plant_step: docs)
    plant_step, ramp_error, run_c, run_fmu)

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402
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


def test_deterministic_and_no_path(duffing, built, tmp_path):
    """The same model and options: the same bytes, whichever folder the model is read from;
    the GUID follows the options."""
    odd = tmp_path / "we ird*/ dir"
    odd.mkdir(parents=True)
    copy = odd / "duffing.toml"
    copy.write_bytes(DUFFING.read_bytes())
    again = generate(dobc_sym.derive(dobc_sym.load_model(copy)), "fmu")["duffing.fmu"]
    assert again == built["bytes"]
    assert b"we ird" not in again and str(tmp_path).encode() not in again
    assert str(EXAMPLES).encode() not in again
    guid = read_model_description(str(built["fmu"])).guid
    rk4 = tmp_path / "rk4.fmu"
    rk4.write_bytes(generate(duffing, "fmu", discretization="rk4",
                             source_only=True)["duffing.fmu"])
    assert read_model_description(str(rk4)).guid != guid
    lowpass = tmp_path / "lp.fmu"
    lowpass.write_bytes(generate(duffing, "fmu", source_only=True)["duffing.fmu"])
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
