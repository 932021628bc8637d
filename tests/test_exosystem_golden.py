"""The #22 examples (examples/duffing_harmonic.toml, examples/duffing_ramp.toml) are golden like
every example (tests/test_golden.py: derive, the C of each discretization, CasADi, the
simulation summary).  The FMU does not build an exosystem observer yet: the command must stop
with one line, exit 2, and write nothing."""
import subprocess
import sys

from conftest import EXAMPLES
from test_golden import MODELS


def test_the_examples_are_golden_examples():
    assert {"duffing_harmonic", "duffing_ramp"} <= set(MODELS)


def test_the_fmu_refuses_in_one_line(tmp_path):
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "dobc_sym", "generate",
                          str(EXAMPLES / "duffing_harmonic.toml"), "--target", "fmu", "--out",
                          str(out)], capture_output=True, text=True)
    assert run.returncode == 2 and not out.exists()
    assert run.stderr.count("\n") == 1 and "not implemented yet" in run.stderr
