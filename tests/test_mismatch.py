"""The true plant apart from the design in every stage (#23 items 2 and 4): CasADi's
closed_loop_mismatch, python-control's plant.NAME parameters, and the lumped disturbance."""
from __future__ import annotations

import json

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.casadi_design import closed_loop_mismatch, to_casadi
from dobc_sym.design.lumped import lumped_disturbance

X = [0.1, 0.2]


@pytest.fixture(scope="module")
def duffing():
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


def test_casadi_closed_loop_mismatch(duffing):
    fn = closed_loop_mismatch(duffing)
    assert fn.name_in() == ["x", "z", "r", "w", "params", "plant_params"]
    assert fn.name_out() == ["x_dot", "z_dot"]
    p = duffing.default_params()
    # at the nominal plant it is closed_loop
    same = fn(x=X, z=0.3, r=0, w=2, params=p, plant_params=p[:7])
    ref = to_casadi(duffing)["closed_loop"](x=X, z=0.3, r=0, w=2, params=p)
    for key in ("x_dot", "z_dot"):
        assert np.allclose(same[key].full(), ref[key].full())
    # by hand: w_hat = p0 x2 + z = 1.3, u = m(-k0 x2 - k1 x1)/kt - w_hat/kt + 511/kt = 496.6;
    # the true plant (m = 2): x2' = (-511 + kt u + w)/m = -12.4/2; the observer is nominal:
    # z' = -p0 (kt u - 511)/m - p0 w_hat/m = 72 - 6.5 = 65.5 at m = 1
    plant = list(p[:7])
    plant[0] = 2.0
    got = fn(x=X, z=0.3, r=0, w=2, params=p, plant_params=plant)
    assert np.allclose(got["x_dot"].full().ravel(), [0.2, -6.2])
    assert float(got["z_dot"]) == pytest.approx(65.5)


def test_plant_dot_name_sets_the_plant_block_alone(duffing):
    b = dobc_sym.to_control(duffing)
    # (−511 + 1 + 2)/m = −508/m: plant.m reaches the plant ...
    assert np.allclose(b.plant.dynamics(0.0, X, [1.0, 2.0], params={"plant.m": 2.0}),
                       [0.2, -254.0])
    # ... and not the observer (its rate p0/m stays nominal: z' = −p0(u kt/m − 511/m) − p0 ŵ/m)
    obs = b.observer
    nominal = obs.dynamics(0.0, [0.3], [*X, 1.0])
    assert obs.dynamics(0.0, [0.3], [*X, 1.0], params={"plant.m": 2.0}) == pytest.approx(nominal)
    assert obs.dynamics(0.0, [0.3], [*X, 1.0], params={"m": 2.0}) != pytest.approx(nominal)
    # to_control(plant=) builds the blocks with that true plant, checked like simulate's
    built = dobc_sym.to_control(duffing, plant={"m": 2.0})
    assert built.plant.params["plant.m"] == 2.0 and built.closed_loop.params["plant.m"] == 2.0
    assert np.allclose(built.plant.dynamics(0.0, X, [1.0, 2.0]), [0.2, -254.0])
    with pytest.raises(dobc_sym.ModelError, match="'q' is not a parameter"):
        dobc_sym.to_control(duffing, plant={"q": 1.0})


def test_python_control_and_simulate_agree_on_a_mismatched_run(duffing):
    ct = pytest.importorskip("control")
    b = dobc_sym.to_control(duffing)
    T = np.linspace(0.0, 2.0, 201)
    U = np.vstack([4.0 * T, 0.0 * T])           # w = 4 t (the Fig. 3 ramp), yd = 0
    out = ct.input_output_response(b.closed_loop, T, U, X0=b.initial_state(),
                                   params={"plant.m": 1.5},
                                   solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    run = dobc_sym.simulate(duffing, plant={"m": 1.5}, t_final=2.0,
                            disturbance={"t": [0.0, 2.0], "w": [0.0, 8.0]})
    a = run.with_observer
    assert np.max(np.abs(out.outputs[1] - a.x[:, 0])) < 1e-6
    assert np.max(np.abs(out.outputs[3] - a.w_hat)) < 1e-6
    # the mismatch is real: the nominal run differs by far more than the agreement
    nominal = dobc_sym.simulate(duffing, t_final=2.0, disturbance={"t": [0.0, 2.0],
                                                                   "w": [0.0, 8.0]})
    assert abs(nominal.with_observer.w_hat[-1] - a.w_hat[-1]) > 1e-5


def _uncertain_duffing(tmp_path):
    text = (EXAMPLES / "duffing.toml").read_text()
    text = text.replace("m = 1.0 ", "m = { value = 1.0, range = [0.8, 1.2] } ")
    text = text.replace("kt = 1.0 ", "kt = { value = 1.0, range = [0.9, 1.1] } ")
    path = tmp_path / "duffing.toml"
    path.write_text(text)
    return path


def test_the_lumped_disturbance_of_duffing(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_uncertain_duffing(tmp_path)))
    got = lumped_disturbance(design)
    m, kt, x1, x2, u, w = sp.symbols("m kt x1 x2 u w", real=True)
    # by hand: phi = x2, n_hat = 1/m_hat = 1; the true x2' = (−c x2 − f1 x1 − f3 x1³ + kt u + w)/m
    # and the nominal one without w is −c x2 − f1 x1 − f3 x1³ + u (c = 5, f1 = 100, f3 = 5e5):
    # w_eq = w/m + (1/m − 1)(−5 x2 − 100 x1 − 500000 x1³) + (kt/m − 1) u
    drift = -5 * x2 - 100 * x1 - 500000 * x1 ** 3
    want = w / m + (1 / m - 1) * drift + (kt / m - 1) * u
    assert sp.simplify(got.w_eq[0] - want) == 0
    assert [s.name for s in got.uncertain] == ["m", "kt"]
    # derive shows it, in the text and the JSON (a new key); a model without ranges has none
    text = design.to_text()
    assert "lumped disturbance (the nominal observer on the true plant; m, kt true" in text
    doc = json.loads(design.to_json())["lumped_disturbance"]
    assert doc["uncertain_parameters"] == ["m", "kt"] and doc["disturbance_gain"] == [["1/m"]]
    plain = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    assert lumped_disturbance(plain) is None and "lumped" not in plain.to_text()
    assert "lumped_disturbance" not in json.loads(plain.to_json())


def test_the_observer_estimates_the_lumped_disturbance(tmp_path):
    # at m = 1.2 (x at rest at the end of a constant load) the estimate settles where w_eq is:
    # ŵ' = p0 n̂ (w_eq − ŵ), so ŵ(T) ≈ w_eq(x(T), u(T), w) at the true m
    design = dobc_sym.derive(dobc_sym.load_model(_uncertain_duffing(tmp_path)))
    run = dobc_sym.simulate(design, plant={"m": 1.2}, t_final=8.0,
                            disturbance={"t": [0.0], "w": [10.0]})
    a = run.with_observer
    w_eq = lumped_disturbance(design).w_eq[0]
    m, kt, x1, x2, u, w = sp.symbols("m kt x1 x2 u w", real=True)
    value = float(w_eq.subs({m: 1.2, kt: 1.0, x1: a.x[-1, 0], x2: a.x[-1, 1], u: a.u[-1],
                             w: 10.0}))
    assert a.w_hat[-1] == pytest.approx(value, rel=1e-5)


def test_the_casadi_mismatched_loop_integrates_to_simulate(duffing):
    from scipy.integrate import solve_ivp
    fn = closed_loop_mismatch(duffing)
    p = duffing.default_params()
    plant = list(p[:7])
    plant[0] = 1.5                                            # the true m

    def rhs(t, s):
        out = fn(s[:2], s[2], 0.0, 4.0 * t, p, plant)        # w = 4 t, yd = 0
        return np.concatenate([out[0].full().ravel(), out[1].full().ravel()])

    z0 = -p[-1] * 0.0                                         # z0 = −p0 x2(0) = 0: ŵ(0) = 0
    T = np.linspace(0.0, 2.0, 201)
    sol = solve_ivp(rhs, (0.0, 2.0), [0.0, 0.0, z0], t_eval=T, rtol=1e-10, atol=1e-12)
    run = dobc_sym.simulate(duffing, plant={"m": 1.5}, t_final=2.0,
                            disturbance={"t": [0.0, 2.0], "w": [0.0, 8.0]})
    assert np.max(np.abs(sol.y[0] - run.with_observer.x[:, 0])) < 1e-6
    w_hat = sol.y[2] + 5.0 * sol.y[1]                         # ŵ = z + p0 x2
    assert np.max(np.abs(w_hat - run.with_observer.w_hat)) < 1e-6


def test_the_casadi_target_of_an_uncertain_model_has_the_mismatched_loop(tmp_path):
    import casadi as ca
    design = dobc_sym.derive(dobc_sym.load_model(_uncertain_duffing(tmp_path)))
    files = dobc_sym.generate(design, "casadi")
    fn = ca.Function.load(str(_saved(tmp_path, files, "duffing_closed_loop_mismatch.casadi")))
    assert fn.name_in()[-1] == "plant_params"
    doc = json.loads(files["duffing_params.json"])
    assert doc["functions"]["closed_loop_mismatch"]["inputs"][-1] == {"name": "plant_params",
                                                                     "size": 7}
    # a model without ranges: the four Functions only, as before
    plain = dobc_sym.generate(dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml")),
                              "casadi")
    assert "duffing_closed_loop_mismatch.casadi" not in plain


def _saved(tmp_path, files, name):
    path = tmp_path / name
    path.write_bytes(files[name])
    return path
