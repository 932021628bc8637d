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
    assert path.exists(), f"no golden file {path.relative_to(ROOT)}: run with --update-golden"
    assert data == path.read_bytes(), f"{path.relative_to(ROOT)} differs from the golden file"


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
