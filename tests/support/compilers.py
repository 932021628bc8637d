"""The C compilers the tests use and the flag sets they build the generated C with, written once.

``WARNINGS`` is what every generated C file compiles clean under (``-Werror``); ``STRICT`` adds
``-std=c99``; ``PROTOTYPES`` the prototype and float-promotion warnings the FMU wrapper and the
printed C are also held to (``STRICT_PROTOTYPES`` = both); ``SANITIZE`` builds a program under
AddressSanitizer and UndefinedBehaviorSanitizer (division by zero included, the first report
fatal) and ``SANITIZER_ENV`` is the environment such a program is run in.
"""
from __future__ import annotations

import os
import shutil
import subprocess

import pytest

GCC, CLANG, GXX = shutil.which("gcc"), shutil.which("clang"), shutil.which("g++")
#: gcc, else whatever ``cc`` is (the FMU tests build with the system's compiler)
CC = GCC or shutil.which("cc")

WARNINGS = ("-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wconversion", "-Wshadow")
STRICT = ("-std=c99", *WARNINGS)
PROTOTYPES = ("-Wdouble-promotion", "-Wstrict-prototypes", "-Wmissing-prototypes")
STRICT_PROTOTYPES = (*STRICT, *PROTOTYPES)
SANITIZE = ("-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
            "-fsanitize=float-divide-by-zero", "-fno-sanitize-recover=all")
#: how a SANITIZE program is run: UBSan halts with a stack trace, ASan without leak checks
SANITIZER_ENV = {"UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1",
                 "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0"}

needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is not installed")


def compiler(name: str) -> str:
    """The path of ``gcc`` or ``clang``; the test is skipped, with the reason, without it."""
    path = {"gcc": GCC, "clang": CLANG}[name]
    if path is None:
        pytest.skip(f"{name} is not on PATH (install it, e.g. apt-get install -y {name}); "
                    f"the {name} checks are skipped")
    return path


def run(cmd, **kw) -> subprocess.CompletedProcess:
    """Run ``cmd`` (paths allowed) capturing text output; the caller checks the status."""
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, check=False,
                          **kw)


def sanitizer_env() -> dict:
    """The process environment with :data:`SANITIZER_ENV` set."""
    return dict(os.environ, **SANITIZER_ENV)
