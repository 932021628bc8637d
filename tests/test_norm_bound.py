"""The certified bound of the fastest rate ν ≥ max ‖P0·D(x)‖₂ (#25 item 4): rigorous (never below
a dense numpy sampling) and within 20 % of it, on hand results and on the two-input CSTR of
tests/data/cstr2.toml."""
import math
from pathlib import Path

import numpy as np
import sympy as sp

from dobc_sym.design.derivation import derive
from dobc_sym.model.toml import load_model
from dobc_sym.symbolic.eigen import _Taylor, norm_bound

x = sp.Symbol("x", real=True)
CSTR = Path(__file__).parent / "data" / "cstr2.toml"


def test_a_shear_reaches_its_largest_norm_at_the_box_end():
    # ‖[[1, x], [0, 1]]‖₂ = (|x| + sqrt(x² + 4))/2, largest at |x| = 2: 1 + sqrt(2)
    got = norm_bound(sp.Matrix([[1, x], [0, 1]]), {x: (-2.0, 2.0)}, {}, what="M")
    true = 1 + math.sqrt(2)
    assert got.best <= true <= got.upper <= 1.01 * true


def test_a_curved_entry_is_bounded_within_one_percent():
    # ‖diag(e^x, 1)‖₂ = e^x on [0, 1]: largest e
    got = norm_bound(sp.Matrix([[sp.exp(x), 0], [0, 1]]), {x: (0.0, 1.0)}, {}, what="M")
    assert got.best <= math.e <= got.upper <= 1.01 * math.e


def _cstr_norms(P0: np.ndarray, ca: np.ndarray, t: np.ndarray) -> np.ndarray:
    """‖P0·D(x)‖₂ with D = [[-r, 0], [hr r, 1]], r = k0 exp(-E/T) Ca (the model file's
    comment), written here from the parameters, not from the design."""
    k0, e, hr = 7.2e10, 8750.0, 209.2
    r = k0 * np.exp(-e / t) * ca
    D = np.zeros(ca.shape + (2, 2))
    D[..., 0, 0], D[..., 1, 0], D[..., 1, 1] = -r, hr * r, 1.0
    return np.linalg.norm(P0 @ D, 2, axis=(-2, -1))


def test_cstr_fastest_rate_is_rigorous_and_within_20_percent_of_a_dense_sampling():
    design = derive(load_model(CSTR))
    P0 = np.array([[float(e) for e in row] for row in design.p0.tolist()])
    ca, t = np.meshgrid(np.linspace(0.2, 0.9, 701), np.linspace(340.0, 360.0, 701))
    sampled = float(_cstr_norms(P0, ca, t).max())
    nu = float(design.rate_max)
    assert sampled <= nu <= 1.2 * sampled       # was 31.74 against 16.38 (1.94×)


def test_the_second_order_norm_bound_holds_on_every_box_of_a_grid():
    ca_, t_ = sp.symbols("Ca T", real=True)
    P0 = np.array([[-9.0, 0.0], [1046.0, 5.0]])
    r = 7.2e10 * sp.exp(-8750 / t_) * ca_
    M = sp.Matrix(P0.tolist()) * sp.Matrix([[-r, 0], [sp.Float(209.2) * r, 1]])
    entries = [(i, j, M[i, j]) for i in range(2) for j in range(2)]
    taylor = _Taylor(entries, [ca_, t_])
    for lo_c, lo_t, w_c, w_t in [(0.2, 340.0, 0.7, 20.0), (0.55, 350.0, 0.35, 10.0),
                                 (0.8, 355.0, 0.1, 5.0), (0.2, 359.0, 0.05, 1.0)]:
        box = {ca_: (lo_c, lo_c + w_c), t_: (lo_t, lo_t + w_t)}
        c, tt = np.meshgrid(np.linspace(lo_c, lo_c + w_c, 101), np.linspace(lo_t, lo_t + w_t, 101))
        k = 7.2e10 * np.exp(-8750.0 / tt) * c
        D = np.zeros(c.shape + (2, 2))
        D[..., 0, 0], D[..., 1, 0], D[..., 1, 1] = -k, 209.2 * k, 1.0
        most = float(np.linalg.norm(P0 @ D, 2, axis=(-2, -1)).max())
        assert taylor.upper_norm(entries, (2, 2), box, {}) >= most


def test_derive_json_reports_the_sampled_rates_beside_the_certified_ones():
    # arm2_torques: P0·D = 20 M(q2)^-1 with, at cos q2 = 1, trace M = 3 and det M = 4/9 - 1/4,
    # so the eigenvalues of M are (3 ± sqrt(74)/3)/2: the slowest rate 20/((3 + sqrt(74)/3)/2)
    # = 6.81728 and the fastest 20/((3 - sqrt(74)/3)/2) = 301.754 (both at q2 = 0)
    from dobc_sym.design.printing import to_dict
    out = to_dict(derive(load_model(Path(__file__).parents[1] / "examples" / "arm2_torques.toml")))
    slow, fast = 20 / ((3 + math.sqrt(74) / 3) / 2), 20 / ((3 - math.sqrt(74) / 3) / 2)
    assert out["lambda0"] <= slow * (1 - 1e-12) <= out["lambda0_sampled"] <= 1.005 * slow
    assert 0.995 * fast <= out["rate_max_sampled"] <= fast * (1 + 1e-12) <= out["rate_max"]
    assert out["rate_max"] <= 1.01 * fast
