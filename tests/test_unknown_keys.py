"""An unknown key in any table of a model file, or of its [simulation] table, is refused by one
rule (model/keys.check_keys) with the message each table has always given: the key as written
(a model file's longer than 70 characters shortened) and the table's known keys, in order.
The expected texts are written out by hand from the tables' key lists (model/keys.py,
sim/scenario.py), not taken from the code's output."""
from __future__ import annotations

import copy

import pytest

from dobc_sym.errors import ModelError
from dobc_sym.model.toml import model_from_dict
from dobc_sym.sim.scenario import scenario_from_table

SCALAR = {"name": "m", "states": ["x"], "input": "u", "disturbance": "w",
          "dynamics": {"f": ["-x"], "g1": ["1"], "g2": ["1"], "h": "x"},
          "observer": {"p0": 2}, "controller": {"alpha": "-x"}}
VECTOR = {"name": "v", "states": ["x1", "x2"], "inputs": ["u1", "u2"],
          "disturbances": ["d1", "d2"],
          "dynamics": {"f": ["-x1", "-x2"], "g1": [["1", "0"], ["0", "1"]],
                       "g2": [["1", "0"], ["0", "1"]], "h": ["x1", "x2"]},
          "observer": {"P0": [[2, 0], [0, 2]]}, "controller": {"alpha": ["-x1", "-x2"]}}


def _with(doc: dict, table: str | None, key: str) -> dict:
    out = copy.deepcopy(doc)
    (out if table is None else out[table])[key] = 1
    return out


@pytest.mark.parametrize("table, key, known", [
    (None, "bogus", "name, states, input, disturbance, inputs, disturbances, parameters, "
                    "definitions, dynamics, observer, domain, controller, simulation, "
                    "disturbance_model"),
    ("dynamics", "F", "f, g1, g2, h"),
    ("controller", "gain", "references, alpha, kind, poles, coefficients, equilibrium, u_min, "
                           "u_max"),
    ("observer", "q0", "p0, bandwidth, nominal, disturbance_rate, error_bound, poles, K"),
])
def test_an_unknown_key_of_a_model_file_table_is_named_with_the_known_ones(table, key, known):
    with pytest.raises(ModelError) as info:
        model_from_dict(_with(SCALAR, table, key), source="m.toml", default_name="m")
    assert info.value.message == f"unknown key {key!r} (known: {known})"
    assert info.value.field == table and info.value.source == "m.toml"


def test_a_long_unknown_key_is_shortened_to_keep_the_message_one_line():
    key = "k" * 80           # 64 characters kept, then how long it was
    with pytest.raises(ModelError) as info:
        model_from_dict(_with(SCALAR, "dynamics", key), source="m.toml", default_name="m")
    assert info.value.message == f"unknown key '{'k' * 64}... (80 characters)' (known: f, g1, g2, h)"


@pytest.mark.parametrize("doc, table, field, known", [
    (SCALAR, {"bogus": 1}, "simulation",
     "t_final, x0, dt, references, disturbance, rtol, atol, noise, seed, compare, ladrc, plant"),
    (SCALAR, {"ladrc": {"bogus": 1}}, "simulation.ladrc",
     "observer_bandwidth, controller_bandwidth, b0"),
    # the scalar disturbance's table: t, w (its name here), expression and the noise's keys
    (SCALAR, {"disturbance": {"t": [0.0], "w": [1.0], "bogus": 1}}, "simulation.disturbance",
     "t, w, expression, noise_std, noise_dt, seed"),
    # a vector model's: t, each disturbance by name and the noise's keys
    (VECTOR, {"disturbance": {"t": [0.0], "d1": [1.0], "bogus": 1}}, "simulation.disturbance",
     "t, d1, d2, noise_std, noise_dt, seed"),
])
def test_an_unknown_key_of_the_simulation_table_is_named_with_the_known_ones(doc, table, field,
                                                                             known):
    system = model_from_dict(doc, source="m.toml", default_name="m")
    with pytest.raises(ModelError) as info:
        scenario_from_table(system, table)
    assert info.value.message == f"unknown key 'bogus' (known: {known})"
    assert info.value.field == field
