"""The disturbance-model examples (#22, examples/disturbance_models/) byte for byte: derive's
text and JSON, the C (each discretization) and CasADi targets and the simulation summary, like
tests/test_golden.py does for examples/*.toml.  The FMU does not build an exosystem observer
yet: the command must stop with one line, exit 2, and write nothing."""
import subprocess
import sys

import pytest

from conftest import EXAMPLES
from dobc_sym.cli import main
from test_golden import GOLDEN, TARGETS, _check

MODELS = sorted(p.stem for p in (EXAMPLES / "disturbance_models").glob("*.toml"))
FOLDER = "examples/disturbance_models"


@pytest.fixture
def in_root(monkeypatch):
    monkeypatch.chdir(EXAMPLES.parent)


@pytest.mark.parametrize("model", MODELS)
def test_derive_output(model, in_root, capsys, update_golden):
    for kind, flags in (("derive.txt", []), ("derive.json", ["--json"])):
        assert main(["derive", f"{FOLDER}/{model}.toml", *flags]) == 0
        _check(GOLDEN / model / kind, capsys.readouterr().out.encode(), update_golden)


@pytest.mark.parametrize("target, flags", TARGETS, ids=[t for t, _ in TARGETS])
@pytest.mark.parametrize("model", MODELS)
def test_generated_files(model, target, flags, in_root, tmp_path, update_golden):
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "dobc_sym", "generate", f"{FOLDER}/{model}.toml",
                          *flags, "--out", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    folder = GOLDEN / model / target
    written = sorted(p.name for p in out.iterdir())
    if update_golden:
        for old in folder.glob("*") if folder.exists() else ():
            old.unlink()
    else:
        assert written == sorted(p.name for p in folder.iterdir() if p.is_file())
    for name in written:
        _check(folder / name, (out / name).read_bytes(), update_golden)


@pytest.mark.parametrize("target", ["fmu"])
def test_c_targets_refuse_in_one_line(target, in_root, tmp_path):
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "dobc_sym", "generate",
                          f"{FOLDER}/duffing_harmonic.toml", "--target", target, "--out",
                          str(out)], capture_output=True, text=True)
    assert run.returncode == 2 and not out.exists()
    assert run.stderr.count("\n") == 1 and "not implemented yet" in run.stderr


@pytest.mark.parametrize("model", MODELS)
def test_simulation_summary(model, in_root, tmp_path, update_golden):
    out = tmp_path / "summary.json"
    assert main(["simulate", f"{FOLDER}/{model}.toml", "--json", str(out)]) == 0
    _check(GOLDEN / model / "simulate.json", out.read_bytes(), update_golden)
