"""The paper's Duffing example (eqs. 13-14) against the hand results of Chen & Guo (2004)."""
import json

import sympy as sp

import dobc_sym

R = dict(real=True)
x1, x2, m, c, f1, f3, kt, k0, k1, yd = sp.symbols("x1 x2 m c f1 f3 kt k0 k1 yd", **R)
u = sp.Symbol("u", **R)
# the design's own p0, z and w_hat: objects no model name equals (d.symbols has them)
from dobc_sym.design.observer import P0 as p0, W_HAT as w_hat, Z as z  # noqa: E402


def test_hand_results(duffing_path):
    d = dobc_sym.derive(dobc_sym.load_model(duffing_path))
    assert d.relative_degree == 2                       # rho = 2
    assert d.output_derivative == x2                    # L_f h = x2
    assert d.n == 1 / m                                 # n = L_g2 L_f h = 1/m
    assert d.n0 == 1 and d.n_sign == 1                  # n0 = 1/m with m = 1
    assert d.p == p0 * x2                               # eq. (6)
    assert d.l == sp.Matrix([[0, p0]])                  # eq. (5), a 1x2 row
    assert d.p0 == 5 and d.p0_source == "given"
    assert d.matched and d.g0 == 1 / kt                 # eq. (11)
    assert d.beta == -1 / kt                            # Theorem 3
    # eq. (3): z' = -l g2 (z + p) - l (f + g1 u)
    f = (x2, (-c * x2 - f1 * x1 - f3 * x1**3) / m)
    want_zdot = -p0 * (1 / m) * (z + p0 * x2) - p0 * (f[1] + kt / m * u)
    assert sp.simplify(d.z_dot - want_zdot) == 0
    assert d.w_hat == z + p0 * x2
    # eq. (14) with eq. (8)
    alpha = m * (k1 * (yd - x1) - k0 * x2) / kt + (c * x2 + f1 * x1 + f3 * x1**3) / kt
    assert sp.simplify(d.alpha - alpha) == 0
    assert sp.simplify(d.control - (alpha - w_hat / kt)) == 0
    # eq. (7): wd = 4 N/s, p0 = 5, n0 = 1
    assert d.estimation_error_bound == sp.Rational(4, 5)


def test_json_keys_and_values(duffing_path):
    d = json.loads(dobc_sym.derive(dobc_sym.load_model(duffing_path)).to_json())
    assert d["name"] == "duffing" and d["states"] == ["x1", "x2"]
    assert d["relative_degree"] == 2 and d["output_derivative"] == "x2"
    assert d["n"] == "1/m" and d["n0"] == 1 and d["p"] == "p0*x2" and d["l"] == ["0", "p0"]
    assert d["p0"] == 5 and d["matched"] is True
    assert d["g0"] == "1/kt" and d["beta"] == "-1/kt"
    assert d["observer"]["w_hat"] == "p0*x2 + z"
    assert d["estimation_error_bound"] == 0.8
    # strings are sympy syntax in the model's own names (read back here only to check them)
    names = {s.name: s for s in (x1, x2, m, c, f1, f3, kt, k0, k1, yd, p0, z, w_hat, u)}
    back = sp.parse_expr(d["observer"]["z_dot"], local_dict=names)
    assert sp.simplify(back - (-p0 / m * (z + p0 * x2)
                              - p0 * ((-c * x2 - f1 * x1 - f3 * x1**3) / m + kt * u / m))) == 0
    assert sp.simplify(sp.parse_expr(d["control"], local_dict=names)
                       - (m * (k1 * (yd - x1) - k0 * x2) / kt
                          + (c * x2 + f1 * x1 + f3 * x1**3) / kt - w_hat / kt)) == 0
