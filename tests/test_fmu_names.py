"""A model's names never collide with the FMU's C (issue 20, item 16): the FMI 2.0 headers'
macros (fmi2True, fmi2DoStep, ...) and the wrapper's own (GUID, the value references VR_*) are
taken when the C target names the fields, so the FMU builds and its --source-only sources
compile.  Before, a parameter fmi2True was a field `double fmi2True;` that the header's
`#define fmi2True 1` turned into `double 1;`."""
from __future__ import annotations

import shutil
import subprocess
import zipfile

import pytest

import dobc_sym
from dobc_sym.backends import fmu as fmu_target
from dobc_sym.backends.base import generate

HEADERS = fmu_target.build.fmi_headers()
GCC = shutil.which("gcc")

# the Duffing plant with parameters spelled like the FMU's C names; VR_P_c is the value
# reference the wrapper makes for the parameter c
MODEL = """
name = "dut"
states = ["x1", "x2"]
[parameters]
fmi2True = 1.0
fmi2DoStep = 2.0
GUID = 3.0
VR_P_c = 4.0
c = 5.0
[dynamics]
f = ["x2", "(-c*x2 - VR_P_c*x1 - GUID*x1**3)/fmi2True + 0*fmi2DoStep"]
g1 = ["0", "1/fmi2True"]
g2 = ["0", "1/fmi2True"]
h = "x1"
[observer]
p0 = 5.0
[controller]
references = ["yd"]
alpha = "fmi2True*(yd - x1) - x2"
"""


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "dut.toml"
    path.write_text(MODEL)
    return dobc_sym.derive(dobc_sym.load_model(path))


def test_the_fields_avoid_the_fmi_macros(design):
    h = dobc_sym.generate(design, "c")["dut_dobc.h"].decode()
    for name in ("fmi2True", "fmi2DoStep", "GUID"):
        assert f"double {name}_;" in h
        assert f'the model\'s "{name}" (a macro of the FMI 2.0 headers or of the FMU\'s ' \
               f'wrapper)' in h
    assert "double VR_P_c;" in h and "double c;" in h    # not macros any more: kept


@pytest.mark.skipif(GCC is None or HEADERS is None, reason="gcc or the FMI headers missing")
def test_the_source_only_fmu_compiles(design, tmp_path):
    data = generate(design, "fmu", source_only=True)["dut.fmu"]
    (tmp_path / "dut.fmu").write_bytes(data)
    with zipfile.ZipFile(tmp_path / "dut.fmu") as zf:
        zf.extractall(tmp_path / "x")
    src = tmp_path / "x" / "sources"
    for c in ("dut_fmi2.c", "dut_dobc.c"):
        res = subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-I", str(HEADERS),
                              "-I", str(src), "-c", str(src / c), "-o", str(tmp_path / "o.o")],
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


@pytest.mark.skipif(fmu_target.build.missing() is not None, reason="no FMU build here")
def test_the_fmu_builds_with_its_binary(design):
    data = generate(design, "fmu")["dut.fmu"]
    import io
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert any(n.startswith("binaries/") for n in zf.namelist())


def test_the_fmu_fields_come_from_the_c_naming_function(design):
    """The FMU's parameter fields are the C target's names of the parameters (issue 21,
    item 4), from the design alone: no generated header is read back.  The fields checked by
    hand: fmi2True, fmi2DoStep and GUID are macros, so they get a trailing underscore; VR_P_c
    and c are not; p0 is the observer gain's field."""
    from dobc_sym.backends.fmu.variables import variables
    rows = [v for v in variables(design) if v.role == "parameter"]
    assert [(v.name, v.field) for v in rows] == [
        ("fmi2True", "fmi2True_"), ("fmi2DoStep", "fmi2DoStep_"), ("GUID", "GUID_"),
        ("VR_P_c", "VR_P_c"), ("c", "c"), ("p0", "p0")]
