"""Saved designs (dobc_sym.design.cache): Derivation.save and dobc_sym.load_design."""
import json
import sys

import pytest

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.design import cache
from dobc_sym.design.control import Controller, InputDegree, Matching
from dobc_sym.design.observer import NBounds, Observer, RelativeDegree
from dobc_sym.symbolic.graph import CANONICAL_LIMIT, Graph

from support.chain import chain_system

EXAMPLE_NAMES = ["duffing", "maglev", "arm2", "arm2_angles"]


def assert_same_design(loaded, fresh):
    assert loaded.to_dict() == fresh.to_dict()
    assert loaded.to_text() == fresh.to_text()
    for method in ("lowpass", "euler", "rk4"):
        assert dobc_sym.generate(loaded, "c", discretization=method) == \
            dobc_sym.generate(fresh, "c", discretization=method)


@pytest.mark.parametrize("example", EXAMPLE_NAMES)
def test_loaded_design_equals_the_derived_one(tmp_path, example):
    path = EXAMPLES / f"{example}.toml"
    fresh = dobc_sym.derive(dobc_sym.load_model(path))
    fresh.save(tmp_path / "design.json")
    loaded = dobc_sym.load_design(path, tmp_path / "design.json")
    assert_same_design(loaded, fresh)
    assert loaded.relative_degree == fresh.relative_degree
    assert loaded.z_dot == fresh.z_dot and loaded.control == fresh.control
    # every field of the one design type (#21 item 1) survives the cache, for both shapes (the
    # system is the one load_design is given, its content checked by the model's SHA-256)
    for field in set(dobc_sym.Derivation.__dataclass_fields__) - {"system"}:
        assert getattr(loaded, field) == getattr(fresh, field), field


def test_large_design_keeps_its_graph(tmp_path):
    """chain7's quantities are too large to be made canonical (they stay shared graphs): the
    cache keeps each node as it is, so the C is byte-identical."""
    system = chain_system(7)
    fresh = dobc_sym.derive(system)
    assert Graph().tree_ops(fresh.z_dot) > CANONICAL_LIMIT
    fresh.save(tmp_path / "chain.json")
    loaded = dobc_sym.load_design(system, tmp_path / "chain.json")
    assert_same_design(loaded, fresh)


def test_loading_does_not_derive(tmp_path, duffing_path, monkeypatch):
    dobc_sym.derive(dobc_sym.load_model(duffing_path)).save(tmp_path / "d.json")
    derivation = sys.modules["dobc_sym.design.derivation"]
    monkeypatch.setattr(derivation, "_derive", lambda *a: pytest.fail("derived again"))
    assert dobc_sym.load_design(duffing_path, tmp_path / "d.json").p0 == 5


def test_other_model_content_is_refused(tmp_path, duffing_path):
    dobc_sym.derive(dobc_sym.load_model(duffing_path)).save(tmp_path / "d.json")
    other = tmp_path / "duffing.toml"
    other.write_text(duffing_path.read_text().replace("p0 = 5.0", "p0 = 6.0"))
    with pytest.raises(dobc_sym.ModelError, match="d.json: derived from other model content"):
        dobc_sym.load_design(other, tmp_path / "d.json")
    # a comment is model content too: the cache is keyed by the file's bytes
    other.write_text(duffing_path.read_text() + "# edited\n")
    with pytest.raises(dobc_sym.ModelError, match="other model content"):
        dobc_sym.load_design(other, tmp_path / "d.json")


def test_python_built_system_is_keyed_by_its_model_file(tmp_path):
    system = chain_system(3)
    dobc_sym.derive(system).save(tmp_path / "c.json")
    assert json.loads((tmp_path / "c.json").read_text())["model_sha256"] == \
        cache.model_sha256(system)
    assert_same_design(dobc_sym.load_design(chain_system(3), tmp_path / "c.json"),
                       dobc_sym.derive(system))
    with pytest.raises(dobc_sym.ModelError, match="other model content"):
        dobc_sym.load_design(chain_system(4), tmp_path / "c.json")


def _doc(tmp_path, duffing_path):
    dobc_sym.derive(dobc_sym.load_model(duffing_path)).save(tmp_path / "d.json")
    return json.loads((tmp_path / "d.json").read_text())


def _load(tmp_path, duffing_path, doc):
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    return dobc_sym.load_design(duffing_path, tmp_path / "bad.json")


def test_other_format_version_is_refused(tmp_path, duffing_path):
    doc = _doc(tmp_path, duffing_path)
    assert doc["format"] == "dobc-sym design cache" and doc["version"] == 2
    doc["version"] = 1
    with pytest.raises(dobc_sym.ModelError, match="cache format version 1; this dobc-sym "
                                                  "reads version 2"):
        _load(tmp_path, duffing_path, doc)


@pytest.mark.parametrize("entry, message", [
    ("__import__('os').system('touch pwned')", "call of a function that is not allowed"),
    ("x1.__class__", "Attribute is not allowed"),
    ("undeclared", "unknown name 'undeclared'"),
    (["eval", 0], "unknown operation 'eval'"),
    (["+", 0, 10**6], "not the number of an earlier entry"),
    (["sin", 0, 0], "sin takes 1 argument"),
    (["Float", 0, -1, 0, 53], "a Float is"),
    ({"op": "+"}, "must be a string or a list"),
])
def test_malicious_nodes_are_refused(tmp_path, duffing_path, entry, message):
    doc = _doc(tmp_path, duffing_path)
    doc["nodes"].append(entry)
    with pytest.raises(dobc_sym.ModelError, match=message) as info:
        _load(tmp_path, duffing_path, doc)
    assert f"bad.json: nodes[{len(doc['nodes']) - 1}]" in str(info.value)
    assert not (tmp_path / "pwned").exists()


def test_malformed_caches_are_refused(tmp_path, duffing_path):
    doc = _doc(tmp_path, duffing_path)
    doc["design"]["chain"]["rho"] = "2"
    with pytest.raises(dobc_sym.ModelError, match="design.chain.rho: must be an integer"):
        _load(tmp_path, duffing_path, doc)
    doc = _doc(tmp_path, duffing_path)
    doc["design"]["estimator"]["z_dot"] = 10**9
    with pytest.raises(dobc_sym.ModelError, match="design.estimator.z_dot: 1000000000 is not"):
        _load(tmp_path, duffing_path, doc)
    (tmp_path / "nan.json").write_text('{"format": NaN}')
    with pytest.raises(dobc_sym.ModelError, match="not valid JSON"):
        dobc_sym.load_design(duffing_path, tmp_path / "nan.json")
    with pytest.raises(dobc_sym.ModelError, match="not a dobc-sym design cache"):
        _load(tmp_path, duffing_path, [1, 2])


def test_the_schema_names_every_field():
    # each part's schema names every field of its class, in both shapes' schemas (that every
    # field of the design itself is stored is test_loaded_design_equals_the_derived_one's)
    from dobc_sym.design.decoupling import VectorController
    for parts, classes in ((cache.PARTS, (RelativeDegree, NBounds, Observer, Matching,
                                          InputDegree, Controller)),
                           (cache.VECTOR_PARTS, (RelativeDegree, Matching, VectorController))):
        for cls in classes:
            name = next(k for k, (c, _) in parts.items() if c is cls)
            assert list(parts[name][1]) == list(cls.__dataclass_fields__)
