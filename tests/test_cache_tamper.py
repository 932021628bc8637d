"""Tampered design caches (issue 20, items 8 and 16): an edited cache is refused by its content
checksum; one whose checksum was recomputed still meets the checks of the loaded design (ρ, the
Lie chain, the numbers the backends use), and a hostile node table (a tower of powers, a
3000-level product) is refused while it is read, at once."""
import json
import time

import pytest

import dobc_sym
from dobc_sym.design.cache_checks import content_sha256


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    from conftest import EXAMPLES
    path = EXAMPLES / "duffing.toml"
    folder = tmp_path_factory.mktemp("cache")
    dobc_sym.derive(dobc_sym.load_model(path)).save(folder / "d.json")
    return path, json.loads((folder / "d.json").read_text())


def _load(tmp_path, model, doc, rehash=True):
    doc = json.loads(json.dumps(doc))
    if rehash:      # the tamperer recomputes the checksum too
        doc["design_sha256"] = content_sha256(doc["nodes"], doc["design"])
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    return dobc_sym.load_design(model, tmp_path / "bad.json")


def test_an_edited_design_is_refused_by_its_checksum(tmp_path, saved):
    model, doc = saved
    doc = json.loads(json.dumps(doc))
    doc["design"]["chain"]["rho"] = -1
    with pytest.raises(dobc_sym.ModelError, match=r"bad\.json: the design's content does not "
                                                  r"match its design_sha256"):
        _load(tmp_path, model, doc, rehash=False)
    doc = json.loads(json.dumps(saved[1]))
    del doc["design_sha256"]                      # a cache written without one
    with pytest.raises(dobc_sym.ModelError, match="does not match its design_sha256"):
        _load(tmp_path, model, doc, rehash=False)


def test_the_untouched_cache_loads(tmp_path, saved):
    model, doc = saved
    assert _load(tmp_path, model, doc, rehash=False).relative_degree == 2   # Duffing: rho = 2


@pytest.mark.parametrize("edit, words", [
    # Duffing has n = 2 states and rho = 2
    (lambda d: d["design"]["chain"].update(rho=-1), r"design\.chain\.rho = -1 is not between 1 "
                                                    r"and 2"),
    (lambda d: d["design"]["chain"].update(rho=1), r"design\.chain\.lie_derivatives must be "
                                                   r"L_f\^k h for k = 0\.\.0"),
    (lambda d: d["design"]["chain"].update(
        lie_derivatives=d["design"]["chain"]["lie_derivatives"][:1]),
     r"design\.chain\.lie_derivatives must be L_f\^k h for k = 0\.\.1"),
    # p0 pointed at the state x1: not a number at all
    (lambda d: d["design"].update(p0=d["nodes"].index("x1")), r"p0 = x1 is not a normal double"),
])
def test_a_rehashed_edit_still_fails_the_loaded_checks(tmp_path, saved, edit, words):
    model, doc = saved
    doc = json.loads(json.dumps(doc))
    edit(doc)
    with pytest.raises(dobc_sym.ModelError, match=r"bad\.json: the saved design does not hold: "
                                                  + words):
        _load(tmp_path, model, doc)


def test_a_tower_of_powers_is_refused_at_once(tmp_path, saved):
    model, doc = saved
    doc = json.loads(json.dumps(doc))
    n = len(doc["nodes"])         # "1000", 1000**1000, 1000**(1000**1000)
    doc["nodes"] += ["1000", ["**", n, n], ["**", n, n + 1]]
    doc["design"]["p0"] = n + 2
    start = time.monotonic()
    with pytest.raises(dobc_sym.ModelError, match=rf"nodes\[{n + 1}\]: a constant beyond the "
                                                  r"range of a double"):
        _load(tmp_path, model, doc)
    assert time.monotonic() - start < 10          # was: killed after 120 s


def test_a_deep_product_is_refused_without_recursion(tmp_path, saved):
    model, doc = saved
    doc = json.loads(json.dumps(doc))
    x1 = doc["nodes"].index("x1")
    prev = x1
    for _ in range(3000):                         # x1·(x1·(x1·…)): 3000 levels
        doc["nodes"].append(["*", prev, x1])
        prev = len(doc["nodes"]) - 1
    doc["design"]["estimator"]["z_dot"] = prev
    with pytest.raises(dobc_sym.ModelError, match=r"nodes\[\d+\]: nested deeper than 200 "
                                                  r"levels"):
        _load(tmp_path, model, doc)


@pytest.mark.parametrize("entry, words", [
    (["*", "big", "big"], "a constant beyond the range of a double"),     # 1e308·1e308
    (["*", "tiny", "tiny"], "a constant beyond the range of a double"),   # 1e-300² underflows
    (["+", "big", "big"], "a constant beyond the range of a double"),     # 1e308 + 1e308 overflows
])
def test_numeric_entries_are_computed_in_doubles(tmp_path, saved, entry, words):
    model, doc = saved
    doc = json.loads(json.dumps(doc))
    n = len(doc["nodes"])
    doc["nodes"] += ["1e308", "1e-300"]
    index = {"big": n, "tiny": n + 1}
    doc["nodes"].append([entry[0], index[entry[1]], index[entry[2]]])
    with pytest.raises(dobc_sym.ModelError, match=rf"nodes\[{n + 2}\]: {words}"):
        _load(tmp_path, model, doc)
