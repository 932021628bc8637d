"""Model names that pass the model's checks but that C, GNU C or C++ reserve (issue #12 item 14).

One model carries all of them at once: <math.h> macros (HUGE_VAL, INFINITY, NAN, M_PI, M_E),
GNU keywords (asm, typeof), the compilers' own macros in gnu modes (linux, unix), C++ keywords
(new, this, template), names of the generated code (hx_NX, hx_WDOMAIN, HX_DOBC_H, hx_params,
hx_state, hx_init, a reference named hx_NR) and ``int`` beside ``int_``.  The C compiles with
gcc at -std=c99 and -std=gnu17 and with clang under the strict flags, the header with g++, and a
C++ program linked with the C reads every default back under its mangled field.
"""
from __future__ import annotations

import subprocess

import pytest

from support.compilers import CLANG, GCC, GXX, WARNINGS

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.cnames import RESERVED, c_identifiers

WARN = WARNINGS

#: parameter -> its default; every one of them is used by the dynamics
PARAMS = {"HUGE_VAL": 1.5, "INFINITY": 2.0, "NAN": 3.0, "M_PI": 4.0, "M_E": 5.0, "asm": 6.0,
          "typeof": 7.0, "int": 8.0, "int_": 9.0, "new": 10.0, "this": 11.0, "template": 12.0,
          "hx_NX": 13.0, "hx_WDOMAIN": 14.0, "HX_DOBC_H": 15.0, "hx_params": 16.0,
          "hx_state": 17.0, "hx_init": 18.0, "linux": 19.0, "hx_WSTEP": 20.0}
#: the fields the test expects (checked by hand: a trailing _ per clash, int_ after int)
FIELDS = {"HUGE_VAL": "HUGE_VAL_", "INFINITY": "INFINITY_", "NAN": "NAN_", "M_PI": "M_PI_",
          "M_E": "M_E_", "asm": "asm_", "typeof": "typeof_", "int": "int_", "int_": "int__",
          "new": "new_", "this": "this_", "template": "template_", "hx_NX": "hx_NX_",
          "hx_WDOMAIN": "hx_WDOMAIN_", "HX_DOBC_H": "HX_DOBC_H_", "hx_params": "hx_params_",
          "hx_state": "hx_state_", "hx_init": "hx_init_", "linux": "linux_",
          "hx_WSTEP": "hx_WSTEP_"}

MODEL = """
name = "hx"
states = ["x1", "unix"]
input = "u"
disturbance = "w"

[parameters]
{params}

[dynamics]
f  = ["unix", "-({sum})*x1 - unix"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h  = "x1"

[domain]
x1 = [-1.0, 1.0]
unix = [-1.0, 1.0]

[observer]
p0 = 2.0

[controller]
kind = "feedback_linearization"
poles = [-3, -4]
references = ["hx_NR"]
"""


def test_c_identifiers_mangles_once_and_uniquely():
    assert c_identifiers(["x", "int", "int_", "new", "M_PI"]) == {
        "x": "x", "int": "int_", "int_": "int__", "new": "new_", "M_PI": "M_PI_"}
    assert c_identifiers(["t1", "a"], pattern=r"t[0-9]+") == {"t1": "t1_", "a": "a"}
    assert {"asm", "typeof", "this", "template", "linux", "INFINITY"} <= RESERVED


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    path = tmp_path_factory.mktemp("hx")
    params = "\n".join(f"{k} = {v}" for k, v in PARAMS.items())
    (path / "hx.toml").write_text(MODEL.format(params=params, sum=" + ".join(PARAMS)))
    design = dobc_sym.derive(dobc_sym.load_model(path / "hx.toml"))
    for name, text in cgen.generate_files(design).items():
        (path / name).write_text(text)
    return path


def _run(cmd):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    assert res.returncode == 0 and not res.stderr, " ".join(map(str, cmd)) + "\n" + res.stderr
    return res


def test_fields_are_the_mangled_names(folder):
    header = (folder / "hx_dobc.h").read_text()
    for old, new in FIELDS.items():
        assert f"    double {new};" in header, old
    assert "The parameter `int_` is a name C or C++ reserves" in (folder / "README.md").read_text()


@pytest.mark.parametrize("cc, std", [("gcc", "c99"), ("gcc", "gnu17"), ("clang", "c99"),
                                     ("clang", "gnu17")])
def test_compiles_in_c(folder, cc, std):
    path = GCC if cc == "gcc" else CLANG
    if path is None:
        pytest.skip(f"{cc} is not on PATH")
    _run([path, f"-std={std}", *WARN, "-O2", "-c", folder / "hx_dobc.c",
          "-o", folder / f"hx_{cc}_{std}.o"])


CXX_DRIVER = """
#include <cstdio>
#include "hx_dobc.h"
int main()
{
    hx_params p;
    hx_state s;
    const double x[hx_NX] = {0.1, 0.2};
    const double r[hx_NR] = {0.0};
    double u = 0.0, w = 0.0;
    hx_params_default(&p);
    hx_init(&s, x, &p);
    int rc = hx_dobc_step(&s, x, r, 0.0, &p, &u, &w);
    std::printf("%d %.17g %.17g\\n", rc, u, w);
    std::printf("%s\\n", "FIELDS");
    return 0;
}
"""


def test_header_compiles_in_cxx_and_the_defaults_read_back(folder):
    if GXX is None or GCC is None:
        pytest.skip("g++ or gcc is not on PATH")
    reads = "\n".join(f'    std::printf("%.17g\\n", p.{f});' for f in FIELDS.values())
    src = CXX_DRIVER.replace('    std::printf("%s\\n", "FIELDS");', reads)
    (folder / "drv.cpp").write_text(src)
    obj = folder / "hx_cxx.o"
    _run([GCC, "-std=c99", *WARN, "-O2", "-c", folder / "hx_dobc.c", "-o", obj])
    _run([GXX, "-std=c++17", *WARN, "-O2", "-I", folder, "-c", folder / "drv.cpp",
          "-o", folder / "drv.o"])
    _run([GXX, folder / "drv.o", obj, "-o", folder / "drv", "-lm"])
    out = _run([folder / "drv"]).stdout.split()
    assert out[0] == "0" and out[2] == "0"          # dt = 0 at x0: success, w_hat = 0
    assert [float(v) for v in out[3:]] == list(PARAMS.values())


def test_every_entry_of_a_large_p0_has_its_own_name(tmp_path):
    # 11 disturbances: written together, P0[0][10] and P0[10][0] were both p0_111, one
    # symbol for two entries (sympy's equal Internals), and the C header declared the member
    # twice (gcc: "duplicate member 'p0_111__'"); from q = 11 on the row and the column are
    # parted: p0_1_11, p0_11_1.  P0 = 2·I with P0[0][10] = 1/2: by hand λ0 = λ_min of
    # [[2, 1/4], [1/4, 2]] (the symmetric part on rows 1 and 11) = 7/4
    import sympy as sp
    from support.compilers import CC, STRICT
    from support.diagonal import diagonal_system
    p0 = sp.Matrix(2 * sp.eye(11))
    p0[0, 10] = sp.Rational(1, 2)
    design = dobc_sym.derive(diagonal_system(11, p0))
    # up to q = 10 the names written together are distinct and stay as they were
    ten = [s.name for s in dobc_sym.derive(diagonal_system(10)).p0_symbol]
    assert len(set(ten)) == 100 and ten[9] == "p0_110" and ten[90] == "p0_101"
    names = [s.name for s in design.p0_symbol]
    assert len(set(names)) == 121 and names[10] == "p0_1_11" and names[110] == "p0_11_1"
    assert abs(float(design.lambda0) - 1.75) < 1e-9
    files = cgen.generate_files(design, "euler")
    header = files["diag11_dobc.h"]
    assert "double p0_1_11;" in header and "double p0_11_1;" in header
    assert "P0[0][10] of the observer gain, default 0.5 " in header
    for name, text in files.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    subprocess.run([CC, *STRICT, "-c", str(tmp_path / "diag11_dobc.c"), "-o",
                    str(tmp_path / "diag11.o")], check=True, capture_output=True)
