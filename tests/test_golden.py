"""Golden files: what the command writes for every example, byte for byte.

Each example's derive text and JSON and every generated folder (C for each discretization,
CasADi and CasADi C) are compared with tests/golden/EXAMPLE/.  A change that alters a byte fails
here; a change that alters output on purpose refreshes the files with
``pytest tests/test_golden.py --update-golden`` in a commit of its own, so the diff shows it.
The model is given by its path relative to the project, as a user in the project folder would.
Generation runs the command in a fresh process, as a user does: CasADi's serialised Functions
depend on what the process built before (the same Function, other bytes), so an in-process run
after other tests is not what a user gets.
"""
import difflib
import subprocess
import sys

import pytest

from conftest import EXAMPLES, ROOT

from dobc_sym.cli import main

GOLDEN = ROOT / "tests" / "golden"
MODELS = sorted(p.stem for p in EXAMPLES.glob("*.toml"))
TARGETS = [("c-lowpass", ["--target", "c"]),
           ("c-euler", ["--target", "c", "--discretization", "euler"]),
           ("c-rk4", ["--target", "c", "--discretization", "rk4"]),
           ("casadi", ["--target", "casadi"]),
           ("casadi-c", ["--target", "casadi-c"])]


def _check(path, data: bytes, update: bool) -> None:
    if update:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        return
    name = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    assert path.exists(), f"no golden file {name}: run with --update-golden"
    expected = path.read_bytes()
    if data != expected:     # raised, not asserted: pytest would re-indent the diff
        raise AssertionError(f"{name} differs from the golden file:\n"
                             + unified_diff(expected, data, str(name)))


#: at most this many lines of a diff are shown (a wholly different file is not printed whole)
DIFF_LINES = 200


def unified_diff(expected: bytes, actual: bytes, name: str) -> str:
    """The unified diff (3 lines of context) from the golden bytes to the generated ones, at most
    :data:`DIFF_LINES` lines; bytes that are not UTF-8 are shown as escapes.  A difference in
    line endings alone or in the final newline shows as a changed line."""
    def lines(data: bytes) -> list[str]:
        return data.decode("utf-8", errors="backslashreplace").splitlines(keepends=True)

    out = list(difflib.unified_diff(lines(expected), lines(actual), f"{name} (golden)",
                                    f"{name} (generated)"))
    if len(out) > DIFF_LINES:
        out = out[:DIFF_LINES] + [f"... ({len(out) - DIFF_LINES} more lines of diff)\n"]
    return "".join(line if line.endswith("\n") else line + "\n\\ No newline at end of file\n"
                   for line in out)


@pytest.fixture
def in_root(monkeypatch):
    monkeypatch.chdir(ROOT)


@pytest.mark.parametrize("model", MODELS)
def test_derive_output(model, in_root, capsys, update_golden):
    for kind, flags in (("derive.txt", []), ("derive.json", ["--json"])):
        assert main(["derive", f"examples/{model}.toml", *flags]) == 0
        _check(GOLDEN / model / kind, capsys.readouterr().out.encode(), update_golden)


@pytest.mark.parametrize("target, flags", TARGETS, ids=[t for t, _ in TARGETS])
@pytest.mark.parametrize("model", MODELS)
def test_generated_files(model, target, flags, in_root, tmp_path, update_golden):
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "dobc_sym", "generate", f"examples/{model}.toml",
                          *flags, "--out", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    written = sorted(p.name for p in out.iterdir())
    folder = GOLDEN / model / target
    if update_golden:
        for old in folder.glob("*") if folder.exists() else ():
            old.unlink()
    else:
        assert written == sorted(p.name for p in folder.iterdir() if p.is_file()), \
            f"the files of {target} for {model} differ from the golden folder"
    for name in written:
        _check(folder / name, (out / name).read_bytes(), update_golden)


SIMULATED = sorted(p.stem for p in EXAMPLES.glob("*.toml") if "[simulation]" in p.read_text())


@pytest.mark.parametrize("model", SIMULATED)
def test_simulation_summary(model, in_root, tmp_path, update_golden):
    """The closed-loop summary (CVODES on this machine's libraries: the same numbers each run)."""
    out = tmp_path / "summary.json"
    assert main(["simulate", f"examples/{model}.toml", "--json", str(out)]) == 0
    _check(GOLDEN / model / "simulate.json", out.read_bytes(), update_golden)


def test_a_mismatch_shows_a_unified_diff(tmp_path):
    """The failure names the file and shows the changed line as -/+ with its context."""
    golden = tmp_path / "x.c"
    golden.write_bytes(b"int a;\nint b;\nint c;\n")
    with pytest.raises(AssertionError) as err:
        _check(golden, b"int a;\nint B;\nint c;\n", update=False)
    text = str(err.value)
    assert "differs from the golden file" in text
    assert ("@@ -1,3 +1,3 @@\n int a;\n-int b;\n+int B;\n int c;\n") in text
    _check(golden, b"int a;\nint b;\nint c;\n", update=False)     # equal bytes pass


def test_the_diff_of_a_whole_file_is_cut_and_odd_bytes_are_escaped():
    many = unified_diff(b"".join(b"%d\n" % k for k in range(500)), b"", "f")
    assert many.count("\n") == DIFF_LINES + 1 and many.endswith("more lines of diff)\n")
    odd = unified_diff(b"a\n", b"a\xff", "f")
    assert "-a\n" in odd and "+a\\xff\n\\ No newline at end of file\n" in odd
