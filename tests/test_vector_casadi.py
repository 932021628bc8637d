"""The CasADi Functions and files of vector models (#14): the same four Functions with vector
inputs and outputs, checked against the sympy design at a point (values by hand in comments)."""
import json

import casadi as ca
import numpy as np
import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.backends.casadi import generate_files
from dobc_sym.cli import main
from dobc_sym.casadi_design import to_casadi

ARM = EXAMPLES / "arm2_torques.toml"
POINT = dict(q1=0.3, q2=0.7, q1d=-0.4, q2d=1.1)


@pytest.fixture(scope="module")
def arm():
    return dobc_sym.derive(dobc_sym.load_model(ARM))


def _at(design, values):
    """The substitution of the design's parameters, P0's entries and ``values`` (by name)."""
    sub = dict(design.system.parameter_values)
    sub.update(zip(design.p0_symbol, design.p0))
    sub.update({design.symbols[k]: v for k, v in values.items()})   # z_k: the design's own
    return sub


def _float(exprs, sub):
    return np.array([float(sp.sympify(e).xreplace(sub)) for e in exprs])


def test_the_arm_functions_have_vector_signatures(arm):
    fns = to_casadi(arm)
    assert set(fns) == {"observer_rhs", "disturbance_estimate"}     # no [controller]
    rhs = fns["observer_rhs"]
    assert [rhs.name_in(i) for i in range(4)] == ["x", "z", "u", "params"]
    assert [rhs.size1_in(i) for i in range(4)] == [4, 2, 2, 9]      # 5 parameters + 4 of P0
    assert rhs.size1_out(0) == 2 and fns["disturbance_estimate"].size1_out(0) == 2


def test_observer_rhs_and_estimate_equal_the_sympy_design_at_a_point(arm):
    fns = to_casadi(arm)
    values = {**POINT, "z_1": 0.1, "z_2": -0.4, "tau1": 0.5, "tau2": -2.0}
    sub = _at(arm, values)
    x = [POINT[k] for k in ("q1", "q2", "q1d", "q2d")]
    p = arm.default_params()
    got = np.array(fns["observer_rhs"](x, [0.1, -0.4], [0.5, -2.0], p)).ravel()
    assert np.allclose(got, _float(arm.z_dot, sub), rtol=1e-12, atol=1e-12)
    # ŵ = z + P0 φ with φ = (q1d, q2d) and P0 = 20 I: (0.1 + 20·(−0.4), −0.4 + 20·1.1)
    est = np.array(fns["disturbance_estimate"](x, [0.1, -0.4], p)).ravel()
    assert np.allclose(est, [0.1 - 8.0, -0.4 + 22.0], rtol=0, atol=1e-12)


def test_a_non_diagonal_p0_is_read_from_params(arm):
    # params carries P0 row by row: with P0 = [[20, 1], [-2, 15]], ŵ_1 = z_1 + 20 q1d + q2d
    fns = to_casadi(arm)
    p = arm.default_params()[:5] + [20.0, 1.0, -2.0, 15.0]
    est = np.array(fns["disturbance_estimate"]([0, 0, -0.4, 1.1], [0, 0], p)).ravel()
    assert np.allclose(est, [20 * -0.4 + 1.1, -2 * -0.4 + 15 * 1.1], atol=1e-12)


def test_three_inputs_and_two_disturbances(write_model):
    # m = 3 inputs, q = 2 disturbances: u has 3 entries, z and w_hat 2 (test_vector's model)
    text = """
    states = ["x1", "x2", "x3", "x4"]
    inputs = ["u1", "u2", "u3"]
    disturbances = ["w1", "w2"]
    [parameters]
    k = 2.0
    [dynamics]
    f = ["x2", "-x1", "x4", "-x3"]
    g1 = [["0", "0", "0"], ["1", "0", "1"], ["0", "0", "0"], ["0", "1", "0"]]
    g2 = [["0", "0"], ["k", "0"], ["0", "0"], ["0", "1"]]
    h = ["x1", "x3"]
    [observer]
    P0 = [[4.0, 0.0], [0.0, "k"]]
    """
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    rhs = to_casadi(d)["observer_rhs"]
    assert [rhs.size1_in(i) for i in range(4)] == [4, 2, 3, 5]
    # ż = −P0 D (z + p) − P0 L_(f+g1 u) φ with φ = (x2, x4), D = diag(k, 1), P0 = diag(4, k):
    # ż_1 = −4k (z_1 + 4 x2) − 4 (−x1 + u1 + u3), ż_2 = −k (z_2 + k x4) − k (−x3 + u2)
    x, z, u = [1.0, 0.5, -1.0, 2.0], [0.3, -0.2], [1.0, 2.0, 3.0]
    got = np.array(rhs(x, z, u, d.default_params())).ravel()
    k = 2.0
    want = [-4 * k * (0.3 + 4 * 0.5) - 4 * (-1.0 + 1.0 + 3.0),
            -k * (-0.2 + k * 2.0) - k * (1.0 + 2.0)]
    assert np.allclose(got, want, atol=1e-12)


def test_the_casadi_files_of_the_arm(arm, tmp_path):
    files = generate_files(arm, "casadi")
    assert sorted(files) == ["arm2_torques_disturbance_estimate.casadi",
                             "arm2_torques_observer_rhs.casadi", "arm2_torques_params.json"]
    doc = json.loads(files["arm2_torques_params.json"])
    assert doc["inputs"] == ["tau1", "tau2"] and doc["disturbances"] == ["d1", "d2"]
    assert "input" not in doc and "disturbance" not in doc
    assert doc["params"][5:] == ["p0_11", "p0_12", "p0_21", "p0_22"]
    assert doc["default_params"][5:] == [20.0, 0.0, 0.0, 20.0]
    assert doc["functions"]["observer_rhs"]["inputs"][2] == {"name": "u", "size": 2}
    path = tmp_path / "est.casadi"
    path.write_bytes(files["arm2_torques_disturbance_estimate.casadi"])
    est = ca.Function.load(str(path))
    assert np.allclose(np.array(est([0, 0, 1.0, 0], [1.0, 2.0], doc["default_params"])).ravel(),
                       [21.0, 2.0])


def test_generate_casadi_c_of_a_vector_model(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["generate", str(ARM), "--target", "casadi-c", "--out", str(out)]) == 0
    text = (out / "arm2_torques_casadi.c").read_text()
    assert "arm2_torques_observer_rhs" in text and "arm2_torques_disturbance_estimate" in text
