"""The FMU's wrapper under stress: it compiles with the strict flags (gcc and clang), the FMI
calls it refuses or survives (FMU states, inputs that are not finite, wrong GUID, bad value
references), a sanitized build loaded into FMPy (libasan preloaded into a fresh Python), the
source-only FMU built by FMPy itself from <SourceFiles>, and a model without a controller."""
from __future__ import annotations

import math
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
from support.compilers import GCC, SANITIZE, STRICT_PROTOTYPES, needs_gcc
from support.fmu_cosim import exercise, run_fmu

fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

STRICT = STRICT_PROTOTYPES          # the name this module exported before tests/support/
HEADERS = fmu_target.build.fmi_headers()


@pytest.fixture(scope="module")
def duffing():
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


def unzip(data: bytes, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "model.fmu"
    path.write_bytes(data)
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder / "x")
    return folder / "x"


@pytest.fixture(scope="module")
def source_fmu(duffing, tmp_path_factory):
    data = generate(duffing, "fmu", source_only=True)["duffing.fmu"]
    return unzip(data, tmp_path_factory.mktemp("src"))


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_wrapper_compiles_with_strict_flags(source_fmu, tmp_path, cc):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} is not installed")
    src = source_fmu / "sources"
    for opt in ("-O0", "-O2"):
        res = subprocess.run([cc, *STRICT, opt, "-I", str(HEADERS), "-I", str(src), "-c",
                              str(src / "duffing_fmi2.c"), "-o", str(tmp_path / "w.o")],
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


@needs_gcc
def test_the_fmi_calls(duffing, tmp_path):
    """FMU states replay steps exactly; a NaN input holds the outputs and says -2 (EINPUT);
    outside [domain] the status is 1 and domain_warning is set; refused calls are fmi2Error."""
    out = exercise(unzip(generate(duffing, "fmu")["duffing.fmu"], tmp_path))
    assert out["wrong_guid"] == "Failed to instantiate model"
    assert out["get_before_init"] and out["bad_vr"] and out["set_output"]
    assert out["negative_step"] and out["after_terminate"]
    assert out["replay"] and out["deserialized_replay"]
    assert out["u0"] == pytest.approx([0.51, 0.0], abs=1e-15)   # eq. (14) at x1 = 0.01
    status, held, _ = out["nan"]
    assert (status, held) == (-2, True)
    assert out["outside"] == (1, [True, False])
    assert out["after_reset"] == [0.0, 0.0, 5.0]                  # the start values again


def sanitized_run(source_fmu: Path, tmp_path: Path, patch=None) -> subprocess.CompletedProcess:
    """fmu_cosim.py in a fresh Python with libasan preloaded (ASan must come first; leak checks
    off: the interpreter's own allocations would be reported, the FMU's are counted instead),
    on the FMU whose wrapper and C are built with -fsanitize=address,undefined; ``patch``
    edits the wrapper's text first (the canary)."""
    libasan = subprocess.run([GCC, "-print-file-name=libasan.so"], capture_output=True,
                             text=True).stdout.strip()
    if not os.path.isfile(libasan):
        pytest.skip("libasan is not installed")
    fmu_dir = tmp_path / "fmu"
    shutil.copytree(source_fmu, fmu_dir)
    src = fmu_dir / "sources"
    if patch is not None:
        wrapper = src / "duffing_fmi2.c"
        wrapper.write_text(patch(wrapper.read_text()))
    (fmu_dir / "binaries" / "linux64").mkdir(parents=True)
    subprocess.run([GCC, "-std=c99", *SANITIZE, "-fPIC", "-shared", "-I", str(HEADERS), "-I",
                    str(src), str(src / "duffing_dobc.c"), str(src / "duffing_fmi2.c"), "-o",
                    str(fmu_dir / "binaries" / "linux64" / "duffing.so"), "-lm"], check=True)
    lib = tmp_path / "libduffing.so"
    subprocess.run([GCC, "-std=c99", "-O1", "-fPIC", "-shared", str(src / "duffing_dobc.c"),
                    "-o", str(lib), "-lm"], check=True)
    env = dict(os.environ, LD_PRELOAD=libasan, PYTHONPATH=os.pathsep.join(
        [str(ROOT), str(ROOT / "tests")]),
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=1",
        UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    return subprocess.run([sys.executable, str(ROOT / "tests" / "support" / "fmu_cosim.py"),
                           str(fmu_dir), str(lib)], capture_output=True, text=True, env=env,
                          timeout=300)


linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="LD_PRELOAD of libasan")


@needs_gcc
@linux_only
def test_under_sanitizers_in_fmpy(source_fmu, tmp_path):
    """The co-simulation and every call of :func:`exercise` run clean, nothing leaks."""
    res = sanitized_run(source_fmu, tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Sanitizer" not in res.stderr and "runtime error" not in res.stderr
    lines = res.stdout.splitlines()      # the agreement, FMPy's log lines, the calls
    first, calls = lines[0], lines[-1]
    assert float(first) <= 1e-12 and "'replay': True" in calls
    assert "'live_blocks': 0" in calls


@needs_gcc
@linux_only
def test_the_sanitizer_run_sees_an_overflow(source_fmu, tmp_path):
    """The canary: one byte written past the instance name is reported (FMPy's own callbacks
    allocate with libc's calloc, which ASan does not see; fmu_cosim.callbacks' are seen)."""
    copy = "memcpy(c->instance_name, instanceName, len + 1);"
    res = sanitized_run(source_fmu, tmp_path, patch=lambda text: text.replace(
        copy, copy + " c->instance_name[len + 1] = 0;"))
    assert res.returncode != 0 and "heap-buffer-overflow" in res.stderr


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
def test_fmpy_builds_the_source_fmu(duffing, source_fmu, tmp_path):
    """An importer builds the binary from <SourceFiles> alone (FMPy's build_platform_binary:
    its own headers, CMake): the same co-simulation as the binary dobc-sym builds."""
    from fmpy.build import build_platform_binary

    mine = shutil.copytree(source_fmu, tmp_path / "theirs")
    (tmp_path / "build").mkdir()
    build_platform_binary(mine, build_dir=tmp_path / "build")
    if fmu_target.build.missing() is not None:
        pytest.skip(f"no binary can be built here: {fmu_target.build.missing()}")
    ours = unzip(generate(duffing, "fmu")["duffing.fmu"], tmp_path / "ours")
    a, b = run_fmu(mine, steps=300), run_fmu(ours, steps=300)
    assert np.max(np.abs(a[:, 1:3] - b[:, 1:3])) <= 1e-12


# a damped pendulum observed from its angle, no [controller]
OBSERVER_ONLY = """
name = "obs"
states = ["q", "v"]
parameters = {k = 2.0, b = 0.3}
dynamics = {f = ["v", "-k*sin(q) - b*v"], g1 = ["0", "1"], g2 = ["0", "1"], h = "q"}
observer = {p0 = 3.0}
"""


def test_observer_without_controller(tmp_path):
    """A model without [controller]: the applied input u is an input of the FMU, w_hat its
    output; a constant disturbance is estimated (error decays at p0 n = 3 per second)."""
    model = tmp_path / "obs.toml"
    model.write_text(OBSERVER_ONLY)
    design = dobc_sym.derive(dobc_sym.load_model(model))
    path = tmp_path / "obs.fmu"
    path.write_bytes(generate(design, "fmu")["obs.fmu"])
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    v = {x.name: x for x in md.modelVariables}
    assert v["u"].causality == "input" and v["w_hat"].causality == "output"
    if fmu_target.build.missing() is not None:
        return
    from fmpy.fmi2 import FMU2Slave

    folder = tmp_path / "x"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier="obs")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    x, h, w, u = np.array([0.1, 0.0]), 0.01, 0.5, 0.2   # q, v; the step; the load; the input
    for k in range(400):          # 4 s: exp(-12) of the initial error is left
        fmu.setReal([v["q"].valueReference, v["v"].valueReference, v["u"].valueReference],
                    [x[0], x[1], u])
        w_hat = fmu.getReal([v["w_hat"].valueReference])[0]
        for _ in range(10):       # the plant: 10 Euler substeps
            x = x + h / 10 * np.array([x[1], -2.0 * math.sin(x[0]) - 0.3 * x[1] + u + w])
        fmu.doStep(k * h, h)
    assert w_hat == pytest.approx(w, abs=1e-3)
    fmu.terminate()
    fmu.freeInstance()
