"""Uncertain parameters and the true plant of a run (#23 item 1)."""
from __future__ import annotations

import dataclasses

import pytest
import sympy as sp

import dobc_sym

MODEL = """name = "osc"
states = ["x1", "x2"]
[parameters]
m = {m}
kt = 1.0
[dynamics]
f  = ["x2", "-x1/m"]
g1 = ["0", "kt/m"]
g2 = ["0", "1/m"]
h  = "x1"
[observer]
p0 = 5.0
[controller]
alpha = "-x1 - x2"
[simulation]
t_final = 1.0
disturbance = {{ t = [0.0], w = [1.0] }}
{extra}
"""


def _model(tmp_path, m="{ value = 1.0, range = [0.8, 1.6] }", extra=""):
    path = tmp_path / "osc.toml"
    path.write_text(MODEL.format(m=m, extra=extra))
    return path


def test_a_range_is_kept_and_the_design_uses_the_value(tmp_path):
    system = dobc_sym.load_model(_model(tmp_path))
    m = system.parameter_symbols[0]
    assert system.parameters[m] == 1 and system.parameter_ranges == {m: (sp.Rational(4, 5),
                                                                         sp.Rational(8, 5))}
    assert dobc_sym.derive(system).default_params()[:2] == [1.0, 1.0]
    # a plain number stays a number: no range
    assert dobc_sym.load_model(_model(tmp_path, m="1.0")).parameter_ranges == {}


def test_to_toml_writes_the_range_back(tmp_path):
    system = dobc_sym.load_model(_model(tmp_path))
    text = system.to_toml()
    assert "m = { value = 1, range = [0.8, 1.6] }" in text
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert dict(dobc_sym.load_model(again).parameter_ranges) == dict(system.parameter_ranges)
    # dataclasses.replace passes the ranges back: they survive
    assert dataclasses.replace(system, p0=3).parameter_ranges == system.parameter_ranges


@pytest.mark.parametrize("entry, message", [
    ("{ value = 1.7, range = [0.8, 1.6] }", "parameters.m: value 1.7 is outside its range "
                                            r"\[0.8, 1.6\]"),
    ("{ value = 1.0, range = [1.6, 0.8] }", "range lower bound 1.6 is not below its upper"),
    ("{ value = 1.0, rang = [0.8, 1.6] }", "unknown key 'rang'"),
    ("{ range = [0.8, 1.6] }", "give its value"),
    ("{ value = 1.0, range = [0.8] }", r"range must be \[lower, upper\]"),
])
def test_bad_ranges_are_one_line_errors(tmp_path, entry, message):
    with pytest.raises(dobc_sym.ModelError, match=message):
        dobc_sym.load_model(_model(tmp_path, m=entry))


def test_the_api_takes_the_same_mapping():
    x1, x2, m = sp.symbols("x1 x2 m", real=True)
    kw = dict(states=[x1, x2], f=[x2, -x1 / m], g1=[0, 1 / m], g2=[0, 1 / m], h=x1, p0=5,
              alpha=-x1 - x2)
    system = dobc_sym.ControlAffineSystem(parameters={m: {"value": 1.0, "range": (0.8, 1.6)}},
                                          **kw)
    assert tuple(map(float, system.parameter_ranges[m])) == (0.8, 1.6) and system.parameters[m] == 1
    with pytest.raises(dobc_sym.ModelError, match="parameter m: value 2 is outside"):
        dobc_sym.ControlAffineSystem(parameters={m: {"value": 2, "range": (0.8, 1.6)}}, **kw)


def test_the_scenario_plant_and_plant_by_name(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path, extra="plant = { m = 1.5 }")))
    by_table = dobc_sym.simulate(design)
    by_name = dobc_sym.simulate(design, plant={"m": 1.5})
    positional = dobc_sym.simulate(design, plant_params=[1.5, 1.0])
    nominal = dobc_sym.simulate(design, plant={"m": 1.0})
    assert by_table.scenario.plant == (("m", 1.5),)
    # the summary names the true plant when it differs (a nominal run has no such key)
    assert by_name.summary()["plant"] == {"m": 1.5} and positional.scenario.plant == (("m", 1.5),)
    assert "plant" not in nominal.summary()
    assert by_table.with_observer.x[-1] == pytest.approx(by_name.with_observer.x[-1], abs=0)
    assert by_name.with_observer.x[-1] == pytest.approx(positional.with_observer.x[-1], abs=0)
    # the true plant differs from the nominal one: x2' = (-x1 + u + w)/m is slower at m = 1.5
    assert abs(by_name.with_observer.x[-1][1] - nominal.with_observer.x[-1][1]) > 1e-3


@pytest.mark.parametrize("plant, message", [
    ({"q": 1.0}, "'q' is not a parameter of the model"),
    ({"m": 2.0}, r"m = 2 is outside its range \[0.8, 1.6\]"),
    ({"m": "x"}, "m must be a number"),
])
def test_a_bad_plant_is_a_one_line_error(tmp_path, plant, message):
    design = dobc_sym.derive(dobc_sym.load_model(_model(tmp_path)))
    with pytest.raises(dobc_sym.ModelError, match=message):
        dobc_sym.simulate(design, plant=plant)
    with pytest.raises(dobc_sym.ModelError, match="outside its range"):
        dobc_sym.simulate(design, plant_params=[2.0, 1.0])     # positional: checked too


def test_a_bad_scenario_plant_names_the_field(tmp_path, capsys):
    from dobc_sym.cli import main
    path = _model(tmp_path, extra="plant = { mm = 1.5 }")
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulation.plant: 'mm' is not a parameter" in err
