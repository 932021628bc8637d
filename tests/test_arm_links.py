"""The n-link arm of #25 item 1 (tests/support/arm.py) and the certificates that make it scale:
double intervals (symbolic/interval_float.py), Fourier normal forms (symbolic/fourier.py), the
sign certificate (symbolic/batch_sign.py) and λ0 on the congruent pencil (symbolic/pencil.py).
Correctness only: the speed is bench/arm.py's."""
import math
from fractions import Fraction

import mpmath
import numpy as np
import pytest
import sympy as sp

import dobc_sym
from dobc_sym.symbolic import batch_eigen, fourier, interval_float as fi
from dobc_sym.symbolic.batch_sign import keeps_sign
from dobc_sym.symbolic.eigen import min_eigenvalue
from dobc_sym.symbolic.pencil import pencil_bounds
from support.arm import _bias, arm_toml, mass_matrix


def _iv(lo, hi):
    return np.array([float(lo)]), np.array([float(hi)])


# --------------------------------------------------------------------------- the generator

def test_two_link_mass_matrix_is_the_examples():
    # examples/arm2_torques.toml: M = [[a + 2b cos q2, d + b cos q2], [d + b cos q2, d]] with
    # a = I1 + I2 + m1 r1² + m2 (l1² + r2²) = 1/12 + 1/12 + 1/4 + 5/4 = 5/3, b = m2 l1 r2 = 1/2,
    # d = I2 + m2 r2² = 1/3 (uniform 1 kg, 1 m rods)
    M, (q1, q2) = mass_matrix(2, values=True)
    a, b, d, c = sp.Rational(5, 3), sp.Rational(1, 2), sp.Rational(1, 3), sp.cos(q2)
    assert sp.expand(M - sp.Matrix([[a + 2 * b * c, d + b * c], [d + b * c, d]])) == sp.zeros(2)


def _rod_kinetic_energy(n):
    """½ Σ (m |v_com|² + I θ̇²) of n uniform rods from their positions (independent of the
    H_ab formula of the generator)."""
    q = sp.symbols(f"q1:{n + 1}", real=True)
    qd = sp.symbols(f"v1:{n + 1}", real=True)
    t = sp.Symbol("t")
    path = {qi: sp.Function(f"f{i}")(t) for i, qi in enumerate(q)}
    theta = [sum(q[:k + 1]) for k in range(n)]
    T, base = 0, sp.Matrix([0, 0])
    for k in range(n):
        com = base + sp.Rational(1, 2) * sp.Matrix([sp.cos(theta[k]), sp.sin(theta[k])])
        v = com.xreplace(path).diff(t)
        w = theta[k].xreplace(path).diff(t)
        T += sp.Rational(1, 2) * (v.dot(v) + sp.Rational(1, 12) * w**2)
        base = base + sp.Matrix([sp.cos(theta[k]), sp.sin(theta[k])])
    rates = {path[qi].diff(t): vi for qi, vi in zip(q, qd)}
    return sp.expand(sp.trigsimp(T.xreplace(rates).xreplace({v: k for k, v in path.items()}))), q, qd


def test_three_link_mass_matrix_from_the_kinetic_energy():
    M, q = mass_matrix(3, values=True)
    T, q2, v = _rod_kinetic_energy(3)
    assert q2 == q
    quad = sp.expand(sp.Rational(1, 2) * (sp.Matrix(v).T * M * sp.Matrix(v))[0])
    assert sp.simplify(sp.expand_trig(quad - T)) == 0
    f = sp.lambdify(q, M)
    for point in [(0, 0, 0), (0.3, -2.0, 2.9), (1, 3.1, -3.1)]:
        A = np.array(f(*point), dtype=float)
        assert np.allclose(A, A.T) and np.linalg.eigvalsh(A)[0] > 0


def test_three_link_bias_is_euler_lagrange():
    # d/dt ∂T/∂q̇ − ∂T/∂q + ∂V/∂q = τ, V = Σ G_a sin θ_a: −(C q̇ + G) = −(Ṁ q̇ − ∂T/∂q + ∂V/∂q)
    M, q = mass_matrix(3)
    qd = sp.symbols("q1d q2d q3d", real=True)
    G = sp.symbols("G1:4", real=True)
    T = sp.Rational(1, 2) * (sp.Matrix(qd).T * M * sp.Matrix(qd))[0]
    V = sum(g * sp.sin(sum(q[:k + 1])) for k, g in enumerate(G))
    Mdot_qd = [sum(M[i, j].diff(q[k]) * qd[k] * qd[j] for j in range(3) for k in range(3))
               for i in range(3)]
    expected = [-(Mdot_qd[i] - T.diff(q[i]) + V.diff(q[i])) for i in range(3)]
    got = _bias(3, M, q)
    assert all(sp.expand(a - b) == 0 for a, b in zip(got, expected))


def test_model_file_gives_the_inverse_mass_matrix(tmp_path):
    path = tmp_path / "arm3.toml"
    path.write_text(arm_toml(3))
    system = dobc_sym.load_model(str(path))
    M, q = mass_matrix(3, values=True)
    at = {s: v for s, v in zip(system.states, (0.2, -1.0, 2.5, 0, 0, 0))}
    block = np.array(system.g1[3:, :].xreplace(at).xreplace(system.parameter_values),
                     dtype=float)
    angles = {s: at[x] for s in q for x in system.states if x.name == s.name}
    inverse = np.linalg.inv(np.array(M.xreplace(angles), dtype=float))
    assert np.allclose(block, inverse, rtol=1e-12)


# --------------------------------------------------------------------------- double intervals

def test_interval_product_rounds_outward():
    # [1, 2]·[−3, 4] = [min(−3, 4, −6, 8), max(...)] = [−6, 8], each end one double outward
    lo, hi = fi.mul(_iv(1, 2), _iv(-3, 4))
    assert lo[0] == np.nextafter(-6.0, -np.inf) and hi[0] == np.nextafter(8.0, np.inf)


def test_interval_sum_encloses_the_exact_sum():
    # 0.1 + 0.2 of the doubles: the exact sum is not a double; the ends bracket it
    lo, hi = fi.add(_iv(0.1, 0.1), _iv(0.2, 0.2))
    exact = Fraction(0.1) + Fraction(0.2)
    assert Fraction(lo[0]) < exact < Fraction(hi[0])


def test_interval_functions_enclose_known_values():
    lo, hi = fi.cos(_iv(0, math.pi))               # cos over [0, π] is [−1, 1]
    assert (lo[0], hi[0]) == (-1.0, 1.0)
    lo, hi = fi.sin(_iv(0.1, 0.2))                 # increasing there: [sin 0.1, sin 0.2]
    mpmath.mp.prec = 200
    assert lo[0] < mpmath.sin(mpmath.mpf(0.1)) and hi[0] > mpmath.sin(mpmath.mpf(0.2))
    assert hi[0] - lo[0] < math.sin(0.2) - math.sin(0.1) + 1e-14
    lo, hi = fi.power(_iv(-2, 1), 2)               # x² over [−2, 1] is [0, 4]
    assert lo[0] <= 0 and 4 <= hi[0] < 4 + 1e-14
    lo, hi = fi.reciprocal(_iv(-1, 1))             # 1/x over an interval holding 0: undefined
    assert np.isnan(lo[0]) and np.isnan(hi[0])


# --------------------------------------------------------------------------- Fourier forms

def test_fourier_normal_form_multiplies_out():
    x, y = sp.symbols("x y", real=True)
    # cos² x = 1/2 + cos(2x)/2; cos x cos y = cos(x − y)/2 + cos(x + y)/2; sin x cos x = sin(2x)/2
    form = fourier.trigonometric_form
    assert form(sp.cos(x)**2, [x, y], {}) == sp.Rational(1, 2) + sp.cos(2 * x) / 2
    assert form(sp.cos(x) * sp.cos(y), [x, y], {}) == sp.cos(x - y) / 2 + sp.cos(x + y) / 2
    assert form(sp.sin(x) * sp.cos(x), [x, y], {}) == sp.sin(2 * x) / 2
    assert form(x * sp.cos(x), [x, y], {}) is None          # not a trigonometric polynomial


def test_fourier_division_is_exact_or_none():
    x, y = sp.symbols("x y", real=True)
    d = fourier.normal_form(2 + sp.cos(x) + sp.sin(x + y), [x, y], {})
    m = fourier.normal_form(3 - sp.cos(y) * sp.sin(x), [x, y], {})
    assert fourier.divide(fourier.mul(d, m), d) == m
    assert fourier.divide(m, d) is None


# --------------------------------------------------------------------------- certificates

def _det3():
    M, q = mass_matrix(3, values=True)
    return M.det(method="berkowitz"), {s: (-3.2, 3.2) for s in q[1:]}


def test_three_link_det_certified_against_its_hand_minimum():
    # det M = det H at the stretched arm (all cos = 1, det S = 1): H = [[7/3, 3/2, 1/2],
    # [3/2, 4/3, 1/2], [1/2, 1/2, 1/3]], det H = 7/3·7/36 − 3/2·1/4 + 1/2·1/12 = 13/108
    # = 0.120370..., the minimum over the angles (a dense sampling finds 0.12038)
    det, box = _det3()
    assert det.xreplace({s: 0 for s in box}) == sp.Rational(13, 108)
    assert keeps_sign(det - sp.Rational(12, 100), box, {})
    assert not keeps_sign(det - sp.Rational(1204, 10000), box, {})   # 0.1204 > 13/108


def test_three_link_lambda0_on_the_pencil():
    # K = 20·M⁻¹ = 20·adj M/det M; λ_min(K) = 20/λ_max(M), least at the stretched arm, where
    # M(0) = Sᵀ H S (H above): numpy gives λ_min(20·M(0)⁻¹) = 1.710924...
    M, q = mass_matrix(3, values=True)
    K = 20 * M.adjugate() / M.det(method="berkowitz")
    box = {s: (-3.2, 3.2) for s in q[1:]}
    M0 = np.array(M.xreplace({s: 0 for s in q}), dtype=float)
    truth = float(np.linalg.eigvalsh(20 * np.linalg.inv(M0))[0])
    bounds, words = pencil_bounds(K, box, {}, 0.005)
    assert words.startswith("the pencil |c|·I")        # K symmetric: through K⁻¹ = P/c
    lower, best, at, _ = batch_eigen.lambda_min(bounds, sorted(box, key=str), box,
                                                tolerance=0.005, seconds=60, max_boxes=10**6,
                                                fail=AssertionError, what="K")
    assert 0.99 * truth <= lower <= truth and best == pytest.approx(truth, rel=1e-9)


def test_unenclosable_box_is_split():
    # 1/(x² − x + 1) over [0, 2]: the naive interval of x² − x + 1 on the whole box is [−1, 5]
    # (it holds 0), its true range [3/4, 3]; λ_min(diag(1/(x² − x + 1), 1)) = 1/3 at x = 2
    x = sp.Symbol("x", real=True)
    got = min_eigenvalue(sp.Matrix([[1 / (x**2 - x + 1), 0], [0, 1]]), {x: (0.0, 2.0)}, {},
                         what="S")
    assert (1 - 0.006) / 3 <= got.lower <= 1 / 3
