"""A run started where numbers overflow diverges with our own one-line warnings, not numpy's
RuntimeWarnings with source lines (#31 item 3): x0 = 1e300 squares to inf in the error's norm,
and the measurement noise's figures subtract inf from inf."""
import json
import subprocess
import sys
import warnings

import dobc_sym
from dobc_sym.sim import DivergenceWarning

from conftest import ROOT
from test_batch_plant import MODEL

NOISY = MODEL.replace("plant = { m = 1.3, c = 0.3 }\n",
                      "plant = { m = 1.3, c = 0.3 }\nnoise = { x1 = 0.001, x2 = 0.01 }\n")


def test_an_overflowing_start_diverges_with_our_warnings_alone(write_model, tmp_path):
    # the command itself (CasADi's own report of a failed step goes to the silenced stderr)
    path, out = write_model(NOISY), tmp_path / "s.json"
    res = subprocess.run([sys.executable, "-m", "dobc_sym", "simulate", str(path), "--x0",
                          "1e300,0", "--json", str(out)], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 0 and "RuntimeWarning" not in res.stderr
    lines = res.stderr.splitlines()
    assert lines and all(line.startswith(f"warning: {path}: ") for line in lines), res.stderr
    assert any(line.startswith(f"warning: {path}: the closed loop with the observer diverged")
               for line in lines)
    summary = json.loads(out.read_text())
    assert summary["diverged_with_observer"] is True
    assert summary["peak_error_with_observer"] is None


def test_simulate_raises_no_numpy_warning(write_model):
    design = dobc_sym.derive(dobc_sym.load_model(write_model(NOISY)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dobc_sym.simulate(design, x0=[1e300, 0.0]).summary()
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert any(issubclass(w.category, DivergenceWarning) for w in caught)
