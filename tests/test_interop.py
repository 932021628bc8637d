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


# -- the returned object, the plant's outputs and the observer's start (issue #13, item 9)

def test_named_blocks_and_the_old_mapping(blocks):
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the mapping interface warns of nothing
        assert blocks["plant"] is blocks.plant
        assert blocks["observer"] is blocks.observer and blocks["controller"] is blocks.controller
        assert set(blocks) == {"plant", "observer", "controller"} and len(blocks) == 3
    assert blocks.plant.output_labels == ["y", "x1", "x2"]
    loop = blocks.closed_loop
    assert loop.input_labels == ["w", "yd"]
    assert loop.output_labels == ["y", "x1", "x2", "w_hat", "u"]
    assert loop.state_labels == ["plant_x1", "plant_x2", "observer_zeta"]
    assert loop.params == blocks.plant.params


def test_plant_outputs_y_and_the_states():
    import sympy as sp
    x1, x2, y = sp.symbols("x1 x2 y", real=True)
    # h = x1 + 2 x2: L_g2 h = 2, rho = 1; no controller
    system = dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, -x1], g1=[0, 1], g2=[0, 1],
                                          h=x1 + 2 * x2, p0=3)
    b = dobc_sym.to_control(dobc_sym.derive(system))
    assert b.controller is None and b.closed_loop is None and set(b) == {"plant", "observer"}
    assert np.allclose(b.plant.output(0.0, X, [0.0, 0.0]), [0.1 + 2 * 0.2, 0.1, 0.2])
    # a state named y: the output y = h(x) is y_
    system = dobc_sym.ControlAffineSystem(states=[x1, y], f=[y, -x1], g1=[0, 1], g2=[0, 1],
                                          h=x1, p0=3)
    assert dobc_sym.to_control(dobc_sym.derive(system)).plant.output_labels == ["y_", "x1", "y"]


def test_observer_starts_at_w_hat_zero():
    from dobc_sym.interop import initial_observer_state
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    b = dobc_sym.to_control(design, x0=X)
    # p(x0) = p0 x2 = 5 * 0.2 = 1: the old zero state z = 0 gave w_hat(0) = p(x0) = 1
    assert initial_observer_state(design, X) == pytest.approx(-1.0)
    assert b.observer.output(0.0, [0.0], [*X, 0.0])[0] == pytest.approx(0.0)
    # zeta = z + p(x0): at x2 = 0.3, w_hat = z + p0 x2 = -1 + 1.5
    assert b.observer.output(0.0, [0.0], [0.1, 0.3, 0.0])[0] == pytest.approx(0.5)
    assert b.initial_state() == [0.1, 0.2, 0.0]
    assert b.observer_state([0.0, 0.0]) == pytest.approx(1.0)  # p(x0) - p(0)
    T = np.linspace(0.0, 0.01, 3)
    out = ct.input_output_response(b.closed_loop, T, np.zeros((2, 3)), X0=b.initial_state())
    # u(0) = m(-k0 x2 + k1(yd - x1))/kt - w_hat/kt + (c x2 + f1 x1 + f3 x1^3)/kt
    #      = -3.2 - 9.9 - 0 + 511 = 497.9
    assert out.outputs[:, 0] == pytest.approx([0.1, 0.1, 0.2, 0.0, 497.9])
    # w_hat(0) = 0 also under run-time params (p0 = 7: the shift follows p(x0) = 7 * 0.2)
    out = ct.input_output_response(b.closed_loop, T, np.zeros((2, 3)), X0=b.initial_state(),
                                   params={"p0": 7.0})
    assert out.outputs[3, 0] == pytest.approx(0.0)


def test_observer_start_defaults_to_the_simulation_x0():
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "maglev.toml"))
    b = dobc_sym.to_control(design)
    assert b.x0 == [0.01, 0.0, 1.5660458]  # maglev.toml [simulation] x0
    assert b.closed_loop.input_labels == ["F", "yd"]
    with pytest.raises(dobc_sym.ModelError, match="x0 has 2 values, expected 3"):
        dobc_sym.to_control(design, x0=[0.0, 0.0])


def test_without_python_control_to_control_raises_import_error(monkeypatch):
    """#20 item 15: a missing optional package is an ImportError, not bad input."""
    import sys

    from dobc_sym.errors import ModelError
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    monkeypatch.setitem(sys.modules, "control", None)      # `import control` now fails
    with pytest.raises(ImportError, match=r"pip install 'dobc-sym\[control\]'") as info:
        dobc_sym.to_control(design)
    assert not isinstance(info.value, ModelError) and "\n" not in str(info.value)
