"""One name per signal across outputs (#20 item 12): a scalar model's disturbance is named in its
scenario as a vector model's are, and the CSV, the FMU and python-control give the estimate the
model's name (``TL_hat``) beside the legacy ``w``/``w_hat`` keys, which stay as they were."""
import shutil
import zipfile

import numpy as np
import pytest

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.cli import main
from dobc_sym.errors import ModelError

#: a motor (J om' = -om + V + TL, y = th), the load torque TL named as the model names it
MOTOR = """
name = "motor"
states = ["th", "om"]
input = "V"
disturbance = "TL"
[parameters]
J = 0.5
[dynamics]
f = ["om", "-om/J"]
g1 = ["0", "1/J"]
g2 = ["0", "1/J"]
h = "th"
[observer]
p0 = 4.0
[controller]
references = ["r"]
alpha = "J*(9*(r - th) - 6*om) + om"
[simulation]
t_final = 2.0
dt = 0.01
references = { r = "0.1" }
[simulation.disturbance]
"""
TABLE = 't = [0.0, 1.0, 2.0]\nTL = [0.0, 1.0, 1.0]\n'


def motor(write_model, table=TABLE, name="motor.toml"):
    return write_model(MOTOR + table, name)


def test_the_scalar_scenario_takes_the_disturbance_name(write_model):
    design = dobc_sym.derive(dobc_sym.load_model(motor(write_model)))
    run = dobc_sym.simulate(design).with_observer
    # the table ramps TL from 0 to 1 over the first second, then holds it
    assert np.interp(0.5, run.t, run.w) == pytest.approx(0.5)
    assert run.w[-1] == 1.0


def test_the_disturbance_name_as_an_expression(write_model):
    path = motor(write_model, 'TL = "0.5*sin(t)"\n')
    run = dobc_sym.simulate(dobc_sym.derive(dobc_sym.load_model(path))).with_observer
    assert np.max(np.abs(run.w - 0.5 * np.sin(run.t))) < 1e-12


@pytest.mark.parametrize("table, words", [
    ('t = [0.0, 1.0]\nTL = [0.0, 1.0]\nw = [0.0, 1.0]\n', "give TL or w, not both"),
    ('TL = [0.0, 1.0]\n', "t and TL must be non-empty lists of numbers"),
    ('t = [0.0, 1.0]\nTL = "t"\n', "t is given but TL is not a list"),
    ('t = [0.0, 1.0]\nTL = [0.0, "a"]\n', "simulation.disturbance.TL[1]"),
    ('t = [0.0, 1.0]\nd = [0.0, 1.0]\n', "unknown key 'd' (known: t, w, TL, expression"),
])
def test_bad_named_tables_are_one_line_errors(write_model, capsys, table, words):
    path = motor(write_model, table)
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_the_legacy_w_key_still_works(write_model):
    path = motor(write_model, 't = [0.0, 1.0, 2.0]\nw = [0.0, 1.0, 1.0]\n')
    assert dobc_sym.simulate(dobc_sym.derive(dobc_sym.load_model(path))).with_observer.w[-1] \
        == 1.0


def test_the_csv_adds_the_model_names_after_the_legacy_columns(write_model, tmp_path):
    csv = tmp_path / "run.csv"
    assert main(["simulate", str(motor(write_model)), "--csv", str(csv)]) == 0
    header, *rows = csv.read_text().splitlines()
    cols = header.split(",")
    legacy = ["t", "w", "th_dobc", "om_dobc", "z_dobc", "w_hat_dobc", "u_dobc", "error_dobc",
              "th_baseline", "om_baseline", "z_baseline", "w_hat_baseline", "u_baseline",
              "error_baseline"]
    assert cols == legacy + ["TL", "TL_hat_dobc", "V_dobc", "TL_hat_baseline", "V_baseline"]
    data = np.array([[float(v) for v in r.split(",")] for r in rows])
    at = {c: data[:, i] for i, c in enumerate(cols)}
    for new, old in (("TL", "w"), ("TL_hat_dobc", "w_hat_dobc"), ("V_dobc", "u_dobc"),
                     ("TL_hat_baseline", "w_hat_baseline"), ("V_baseline", "u_baseline")):
        assert np.array_equal(at[new], at[old]), new


def test_a_named_column_a_state_already_has_is_not_repeated(write_model, tmp_path):
    """A state named TL_hat has the column TL_hat_dobc: the estimate stays w_hat_dobc only."""
    text = (MOTOR + TABLE).replace('"th", "om"', '"TL_hat", "om"').replace(
        'h = "th"', 'h = "TL_hat"').replace("(r - th)", "(r - TL_hat)")
    path = write_model(text, "clash.toml")
    csv = tmp_path / "run.csv"
    assert main(["simulate", str(path), "--csv", str(csv)]) == 0
    header, first, *_ = csv.read_text().splitlines()
    cols = header.split(",")
    assert len(cols) == len(set(cols)) and cols[2] == "TL_hat_dobc"
    assert cols[14:] == ["TL", "V_dobc", "V_baseline"]        # TL_hat_<run>: the state
    assert float(first.split(",")[2]) == 0.0          # the state (x0 = 0), not the estimate


def test_python_control_maps_the_model_names_to_its_signals(write_model):
    pytest.importorskip("control")
    design = dobc_sym.derive(dobc_sym.load_model(motor(write_model)))
    blocks = dobc_sym.to_control(design)
    assert blocks.estimate_signals == {"TL_hat": "w_hat"}
    assert blocks.closed_loop.output_labels == ["y", "th", "om", "w_hat", "V"]
    arm = dobc_sym.to_control(dobc_sym.derive(dobc_sym.load_model(
        EXAMPLES / "arm2_computed_torque.toml")))
    assert arm.estimate_signals == {"d1_hat": "w_hat[0]", "d2_hat": "w_hat[1]"}
    assert [arm.closed_loop.output_labels.index(s) for s in arm.estimate_signals.values()] \
        == [6, 7]                            # after y[0], y[1] and the four states


@pytest.fixture
def motor_fmu(write_model, tmp_path):
    pytest.importorskip("fmpy")
    from dobc_sym.backends import fmu as fmu_target
    if fmu_target.build.missing() is not None or shutil.which("gcc") is None:
        pytest.skip("no FMU binary can be built here")
    design = dobc_sym.derive(dobc_sym.load_model(motor(write_model)))
    path = tmp_path / "motor.fmu"
    path.write_bytes(dobc_sym.generate(design, "fmu")["motor.fmu"])
    with zipfile.ZipFile(path) as zf:
        zf.extractall(tmp_path / "unzipped")
    return path, tmp_path / "unzipped"


def test_the_fmu_gives_the_estimate_the_model_name_too(motor_fmu):
    from fmpy import read_model_description
    from support.fmu_cosim import started
    from fmpy.validation import validate_fmu
    path, unzipped = motor_fmu
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(unzipped))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert outputs == ["V", "w_hat", "TL_hat", "status", "domain_warning", "step_warning"]
    fmu, vr = started(unzipped, "m")
    seen = []
    for k, om in enumerate((0.0, 0.1, 0.3, 0.2)):
        fmu.setReal([vr["th"], vr["om"], vr["r"]], [0.0, om, 0.1])
        seen.append(fmu.getReal([vr["w_hat"], vr["TL_hat"]]))
        fmu.doStep(k * 0.01, 0.01)
    fmu.terminate()
    fmu.freeInstance()
    assert all(a == b for a, b in seen) and any(a != 0 for a, _ in seen)
