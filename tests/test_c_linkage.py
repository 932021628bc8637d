"""The generated step calls no function of its own file, only libm (#25 item 3).

bench/c_step.py and bench/vector_c.py compile every side with -fno-semantic-interposition: under
-fPIC gcc otherwise takes each function with external linkage as replaceable at load time and
calls CasADi's helpers (``casadi_sq``, external in its generated C) through the PLT instead of
inlining them.  That flag is a like-for-like default only while dobc-sym's step, which it
compares, calls nothing the flag could change: these tests read the step's machine code (gcc -O2
-fPIC, the benches' flags) and check that every call in it goes to a libm function, and that its
code is the same with and without the flag.
"""
from __future__ import annotations

import platform
import re
import shutil

import pytest

from conftest import EXAMPLES
from support.compilers import needs_gcc, run

import dobc_sym
from dobc_sym.backends import c as cgen

OBJDUMP = shutil.which("objdump")
#: the libm functions the examples' steps may call (gcc merges sin and cos of one angle into
#: sincos); a call to anything else, e.g. one of the file's own functions, fails the test
LIBM = {"sin", "cos", "sincos", "exp", "expm1", "log", "sqrt", "tan", "tanh", "atan", "atan2"}
#: the benches' models: the scalar Duffing and arm2 (bench/c_step.py), the two vector arms
#: (bench/vector_c.py)
MODELS = ("duffing", "arm2", "arm2_torques", "arm2_computed_torque")

pytestmark = [needs_gcc,
              pytest.mark.skipif(OBJDUMP is None, reason="objdump (binutils) is not installed"),
              pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                                 reason="reads x86-64 call instructions and relocations")]


@pytest.fixture(scope="module")
def designs():
    return {m: dobc_sym.derive(dobc_sym.load_model(EXAMPLES / f"{m}.toml")) for m in MODELS}


def _step_code(tmp_path, design, disc: str, flags: tuple[str, ...]) -> dict[str, str]:
    """{function: its disassembly with relocations} for the file's sampled step functions."""
    name = design.system.name
    for fname, text in cgen.generate_files(design, disc).items():
        (tmp_path / fname).write_text(text)
    obj = tmp_path / f"{disc}{len(flags)}.o"
    done = run(["gcc", "-std=c99", "-O2", "-fPIC", *flags, "-c", tmp_path / f"{name}_dobc.c",
                "-o", obj])
    assert done.returncode == 0, done.stderr
    dump = run([OBJDUMP, "-dr", "--no-show-raw-insn", obj]).stdout
    out = {}
    for fn in (f"{name}_observer_update", f"{name}_dobc_step"):
        body = dump.split(f"<{fn}>:\n")
        if len(body) > 1:
            # addresses are relative to the section; keep them (both builds start alike)
            out[fn] = body[1].split("\n\n")[0]
    assert out, f"no step function of {name} found in the object"
    return out


def called(code: str) -> list[str]:
    """The function each call instruction of ``code`` (objdump -dr) goes to: the symbol of the
    relocation on the next line, or the call's own operand when it has none (a direct call to
    a function of the same file, e.g. a static one)."""
    lines = code.splitlines()
    out = []
    for k, line in enumerate(lines):
        if re.search(r"\tcall\s", line):
            reloc = re.search(r"R_X86_64_PLT32\s+([A-Za-z_]\w*)", lines[k + 1]
                              if k + 1 < len(lines) else "")
            direct = re.search(r"<([^>+]+)", line)
            out.append(reloc.group(1) if reloc else direct.group(1) if direct else line)
    return out


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("disc", ["lowpass", "euler", "rk4"])
def test_the_step_calls_only_libm(tmp_path, designs, model, disc):
    for fn, code in _step_code(tmp_path, designs[model], disc, ()).items():
        # by hand (objdump of these steps, gcc 12): the arms call sincos and cos; the scalar
        # low-pass also expm1 and exp (the pole, when -q changes); Duffing's Euler nothing
        others = sorted(set(called(code)) - LIBM)
        assert not others, f"{fn} ({disc}) calls {others}"


def test_a_call_to_a_function_of_the_file_is_found(tmp_path):
    # the check above on a step that calls a static helper and a global one of its own file
    src = tmp_path / "own.c"
    src.write_text("#include <math.h>\n"
                   "static double __attribute__((noinline)) sq(double v) { return v*v; }\n"
                   "double twice(double v);\n"
                   "double twice(double v) { return 2.0*v; }\n"
                   "double step(double v);\n"
                   "double step(double v) { return sq(v) + twice(v) + cos(v); }\n")
    assert run(["gcc", "-O2", "-fPIC", "-c", src, "-o", tmp_path / "own.o"]).returncode == 0
    code = run([OBJDUMP, "-dr", "--no-show-raw-insn", tmp_path / "own.o"]).stdout
    # by hand (objdump of this file): a direct call to sq, PLT calls to twice and cos
    assert called(code.split("<step>:\n")[1].split("\n\n")[0]) == ["sq", "twice", "cos"]


@pytest.mark.parametrize("model", ["arm2", "arm2_torques"])
def test_the_step_is_the_same_without_semantic_interposition(tmp_path, designs, model):
    for disc in ("lowpass", "euler", "rk4"):
        plain = _step_code(tmp_path, designs[model], disc, ())
        flagged = _step_code(tmp_path, designs[model], disc, ("-fno-semantic-interposition",))
        assert plain == flagged, f"{model} {disc}: the flag changed the step's code"
