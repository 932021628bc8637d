"""The FMU's binary: the sources compiled with the system C compiler into
``binaries/<platform>/NAME.<so|dylib>``, against the FMI 2.0 headers FMPy ships.

Nothing from a path reaches the binary: the sources are compiled in a temporary folder under
their own names (no ``-g``), so the same sources, compiler and flags give the same bytes.
"""
from __future__ import annotations

import os
import platform
import shlex
import shutil
import subprocess
import tempfile
from importlib import util
from pathlib import Path
from typing import Mapping

from ...errors import CodegenError

#: the FMI 2.0 headers a build needs (FMPy ships them in fmpy/c-code; BSD-2, Modelica Association)
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

#: flags of the shared library; the FMI functions are the only symbols it exports
FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden")

#: how long a compile may take, in seconds
TIMEOUT = 120


def fmi_platform() -> tuple[str, str] | None:
    """The FMI 2.0 platform folder and the library suffix of this machine, or None where FMI
    2.0 names none (it knows 64-bit x86 only: linux64, darwin64, win64)."""
    machine = platform.machine().lower()
    if machine not in ("x86_64", "amd64"):
        return None
    return {"Linux": ("linux64", ".so"), "Darwin": ("darwin64", ".dylib")}.get(
        platform.system())


def fmi_headers() -> Path | None:
    """The folder of FMPy's copy of the FMI 2.0 headers, or None (FMPy not installed)."""
    try:
        spec = util.find_spec("fmpy")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        folder = Path(root) / "c-code"
        if all((folder / h).is_file() for h in HEADERS):
            return folder
    return None


def compiler() -> list[str] | None:
    """The C compiler: $CC (split like a shell word list), else cc, gcc or clang on PATH."""
    if os.environ.get("CC"):
        words = shlex.split(os.environ["CC"])
        if words and shutil.which(words[0]):
            return words
        return None
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def missing() -> str | None:
    """Why no binary can be built here (a sentence), or None when one can."""
    if fmi_platform() is None:
        return (f"FMI 2.0 names no binaries folder for {platform.system()} on "
                f"{platform.machine()}")
    if compiler() is None:
        return "no C compiler was found (set CC, or install cc, gcc or clang)"
    if fmi_headers() is None:
        return "the FMI 2.0 headers were not found (they come with FMPy: pip install fmpy)"
    return None


def build(sources: Mapping[str, str], name: str, flags: tuple[str, ...] = FLAGS) -> bytes:
    """The shared library of ``sources`` ({file name: C text}; the .c files are compiled), as
    bytes.  A CodegenError with the compiler's first lines if it fails; call :func:`missing`
    first."""
    cc, headers, plat = compiler(), fmi_headers(), fmi_platform()
    if cc is None or headers is None or plat is None:
        raise CodegenError(f"cannot build the FMU's binary: {missing()}")
    out = name + plat[1]
    with tempfile.TemporaryDirectory(prefix="dobc-sym-fmu-") as tmp:
        for file, text in sources.items():
            Path(tmp, file).write_text(text, encoding="utf-8")
        shutil.copytree(headers, Path(tmp, "fmi2"), ignore=lambda _d, names: [
            n for n in names if n not in HEADERS])
        cmd = [*cc, *flags, "-I", "fmi2", "-I", ".",
               *sorted(f for f in sources if f.endswith(".c")), "-o", out, "-lm"]
        try:
            res = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True,
                                 timeout=TIMEOUT)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CodegenError(f"the C compiler {cc[0]} could not run ({exc}); "
                               f"use --source-only to write the FMU without binaries") from None
        if res.returncode != 0:
            first = " ".join((res.stderr or res.stdout).split())[:300]
            raise CodegenError(f"the C compiler {cc[0]} failed on the FMU's sources: {first}; "
                               f"use --source-only to write the FMU without binaries")
        return Path(tmp, out).read_bytes()


__all__ = ["FLAGS", "HEADERS", "build", "compiler", "fmi_headers", "fmi_platform", "missing"]
