"""The #22 examples (examples/duffing_harmonic.toml, examples/duffing_ramp.toml) are golden like
every example (tests/test_golden.py: derive, the C of each discretization, CasADi, the
simulation summary).  The FMU builds them too (tests/test_exosystem_fmu.py; no FMU is golden):
the command writes NAME.fmu (and its manifest) only."""
import subprocess
import sys

from conftest import EXAMPLES
from test_golden import MODELS


def test_the_examples_are_golden_examples():
    assert {"duffing_harmonic", "duffing_ramp"} <= set(MODELS)


def test_the_fmu_command_writes_the_fmu(tmp_path):
    # #22 item 4: the exosystem observer's FMU, sources only (no compiler needed)
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "dobc_sym", "generate",
                          str(EXAMPLES / "duffing_harmonic.toml"), "--target", "fmu",
                          "--source-only", "--out", str(out)], capture_output=True, text=True)
    assert run.returncode == 0 and run.stderr == ""
    assert run.stdout == f"wrote 1 file to {out}: duffing_harmonic.fmu\n"
    # the FMU and the command's own manifest of what it wrote
    assert sorted(p.name for p in out.iterdir()) == [".dobc-sym.json", "duffing_harmonic.fmu"]
