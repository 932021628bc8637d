"""python-control blocks (dobc_sym.interop): python-control's ``params`` convention.

Duffing (examples/duffing.toml), by hand from its derivation:
  plant       x2' = (−c x2 − f1 x1 − f3 x1³ + kt u + w)/m
  observer    ŵ = p0 x2 + z
  controller  u = m(−k0 x2 + k1(yd − x1))/kt − ŵ/kt + (c x2 + f1 x1 + f3 x1³)/kt
At x = (0.1, 0.2), u = 1, w = 2: −c x2 − f1 x1 − f3 x1³ = −1 − 10 − 500 = −511.
"""
import numpy as np
import pytest

import dobc_sym
from conftest import EXAMPLES

ct = pytest.importorskip("control")

X = [0.1, 0.2]


@pytest.fixture(scope="module")
def blocks():
    return dobc_sym.to_control(dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml")))


def test_blocks_carry_the_parameters_by_name(blocks):
    want = {"m": 1.0, "c": 5.0, "f1": 100.0, "f3": 500000.0, "kt": 1.0, "k0": 16.0, "k1": 99.0,
            "p0": 5.0}
    for block in blocks.values():
        assert block.params == want


def test_plant_honours_params(blocks):
    plant = blocks["plant"]
    # (−511 + 1 + 2)/m = −508/m
    assert np.allclose(plant.dynamics(0.0, X, [1.0, 2.0]), [0.2, -508.0])
    assert np.allclose(plant.dynamics(0.0, X, [1.0, 2.0], params={"m": 2.0}), [0.2, -254.0])
    # run-time params do not stick: the next call without them is back at the defaults
    assert np.allclose(plant.dynamics(0.0, X, [1.0, 2.0], params={}), [0.2, -508.0])


def test_observer_honours_params(blocks):
    obs = blocks["observer"]
    # ŵ = p0 x2 + z with z = 0.3
    assert obs.output(0.0, [0.3], [*X, 1.0])[0] == pytest.approx(5 * 0.2 + 0.3)
    assert obs.output(0.0, [0.3], [*X, 1.0], params={"p0": 7.0})[0] == pytest.approx(7 * 0.2 + 0.3)


def test_controller_honours_params_and_ignores_other_names(blocks):
    law = blocks["controller"]
    # ŵ = 1, yd = 0: m(−16·0.2 − 99·0.1)/kt − 1/kt + 511/kt = (−13.1 − 1 + 511)/kt = 496.9/kt
    assert law.output(0.0, [], [*X, 1.0, 0.0])[0] == pytest.approx(496.9)
    got = law.output(0.0, [], [*X, 1.0, 0.0], params={"kt": 2.0, "gain_of_another_block": 3.0})
    assert got[0] == pytest.approx(496.9 / 2)


def test_interconnection_passes_params_to_the_blocks(blocks):
    loop = ct.interconnect(list(blocks.values()), inplist=["w", "yd"],
                           outlist=["x1", "x2", "w_hat", "u"])
    # states x1, x2, z; inputs w = 2, yd = 0; ŵ = p0 x2 + z with z = 0.3
    y = loop.output(0.0, [*X, 0.3], [2.0, 0.0], params={"p0": 7.0})
    assert y[2] == pytest.approx(7 * 0.2 + 0.3)
