"""Saved exosystem designs (#22 item 4, ``save``/``load_design``): the loaded design is the
derived one, field by field, and read only through the whitelist parser.

By hand (tests/test_exosystem_design.py's docstring): the ramp model of duffing_ramp.toml has
A = [[0, 1], [0, 0]], C = [1, 0] and n = 1/m = 1, so A − K C has the characteristic polynomial
s² + K1 s + K2 = (s + 5)²: K = [10, 25], poles −5, −5; the harmonic model at ω = 2 gives
s² + K1 s + 4 + 2 K2 = (s + 5)²: K = [10, 21/2].
"""
import json
import re
import sys
import tomllib

import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.design.cache_checks import content_sha256
from dobc_sym.model.toml import model_from_dict

MODELS = EXAMPLES


def _vector_system():
    """arm2_torques with d1 harmonic at 2 rad/s (S = 3: two modes for d1, one for d2)."""
    text = (EXAMPLES / "arm2_torques.toml").read_text().replace(
        "P0 = [[20.0, 0.0], [0.0, 20.0]]", "bandwidth = 5.0")
    text = re.sub(r"q2 = \[[^\]]*\]", "q2 = [-0.5, 0.5]", text)
    text += '\n[disturbance_model.d1]\nkind = "harmonic"\nfrequencies = [2.0]\nconstant = false\n'
    return model_from_dict(tomllib.loads(text), source="v", default_name="v")


def _round_trip(tmp_path, system):
    fresh = dobc_sym.derive(system)
    fresh.save(tmp_path / "design.json")
    return fresh, dobc_sym.load_design(system, tmp_path / "design.json")


@pytest.mark.parametrize("name", ["duffing_ramp", "duffing_harmonic", "vector"])
def test_loaded_exosystem_design_equals_the_derived_one(tmp_path, name):
    system = _vector_system() if name == "vector" else dobc_sym.load_model(MODELS / f"{name}.toml")
    fresh, loaded = _round_trip(tmp_path, system)
    for field in set(dobc_sym.Derivation.__dataclass_fields__) - {"system"}:
        assert getattr(loaded, field) == getattr(fresh, field), field
    assert loaded.to_dict() == fresh.to_dict() and loaded.to_text() == fresh.to_text()
    assert dobc_sym.generate(loaded, "casadi") == dobc_sym.generate(fresh, "casadi")
    (tmp_path / "again.json").write_text(loaded.to_cache())      # saved again, loads again
    assert dobc_sym.load_design(system, tmp_path / "again.json").to_dict() == fresh.to_dict()
    if name == "duffing_ramp":
        assert list(loaded.exosystem.K) == [10, 25] and loaded.exosystem.poles == (-5, -5)
    if name == "duffing_harmonic":
        assert list(loaded.exosystem.K) == [10, sp.Rational(21, 2)]
    if name == "vector":
        assert len(loaded.z_dot) == 3 and loaded.exosystem.bounds is None


def test_loading_an_exosystem_design_does_not_derive(tmp_path, monkeypatch):
    path = MODELS / "duffing_ramp.toml"
    dobc_sym.derive(dobc_sym.load_model(path)).save(tmp_path / "d.json")
    derivation = sys.modules["dobc_sym.design.derivation"]
    monkeypatch.setattr(derivation, "_derive", lambda *a: pytest.fail("derived again"))
    assert list(dobc_sym.load_design(path, tmp_path / "d.json").exosystem.K) == [10, 25]


def _resealed(doc: dict) -> str:
    doc["design_sha256"] = content_sha256(doc["nodes"], doc["design"])
    return json.dumps(doc)


def test_a_cache_of_the_wrong_shape_is_refused_in_one_line(tmp_path):
    path = MODELS / "duffing_ramp.toml"
    dobc_sym.derive(dobc_sym.load_model(path)).save(tmp_path / "d.json")
    doc = json.loads((tmp_path / "d.json").read_text())
    doc["design"]["K"] = doc["design"]["K"][:1]              # K 1x1 where S = 2
    (tmp_path / "bad.json").write_text(_resealed(doc))
    with pytest.raises(dobc_sym.ModelError, match=r"design\.K.*must be a 2x1 matrix"):
        dobc_sym.load_design(path, tmp_path / "bad.json")
    doc = json.loads((tmp_path / "d.json").read_text())
    doc["design"]["certificate"]["sqrt_kappa"] = "1e308**9"   # a string is never evaluated
    (tmp_path / "bad.json").write_text(_resealed(doc))
    with pytest.raises(dobc_sym.ModelError, match="sqrt_kappa.*a finite number"):
        dobc_sym.load_design(path, tmp_path / "bad.json")
