"""Further systems, derived by hand: rho = 1 and 3, a negative n, a mismatched g2, a disturbance
that never reaches h, a state-dependent n, and the choice of p0 from the bound (7)."""
import sympy as sp
import pytest

import dobc_sym
from dobc_sym.errors import DerivationError

R = dict(real=True)
x1, x2, x3, a, b, k = sp.symbols("x1 x2 x3 a b k", **R)
from dobc_sym.design.observer import P0 as p0, W_HAT as w_hat, Z as z  # noqa: E402 (the design's own)


def system(**kw):
    base = dict(states=(x1, x2), f=(x2 - a * x1, -x1**3), g1=(0, 1), g2=(0, 1), h=x1,
                parameters={a: 2, b: 3}, p0=4)
    base.update(kw)
    return dobc_sym.ControlAffineSystem(**base)


def test_rho_1_negative_n_mismatched():
    # x1' = x2 - a x1 - b w, x2' = -x1^3 + u, h = x1: L_g2 h = -b, so rho = 1, n = -b < 0
    d = dobc_sym.derive(system(g2=(-b, 0), p0=-4))
    assert d.relative_degree == 1 and d.output_derivative == x1
    assert d.n == -b and d.n0 == 3 and d.n_sign == -1
    assert d.p == p0 * x1 and d.l == sp.Matrix([[p0, 0]])
    # z' = -p0 n (z + p) - p0 (f1 + g1_1 u) = p0 b (z + p0 x1) - p0 (x2 - a x1)
    assert sp.expand(d.z_dot - (p0 * b * (z + p0 * x1) - p0 * (x2 - a * x1))) == 0
    # g1 = (0, 1) cannot produce g2 = (-b, 0): not matched
    assert not d.matched and d.g0 is None and d.beta is None and d.control is None


def test_remark_2_sign_of_p0():
    with pytest.raises(DerivationError, match="p0 = 4 has the wrong sign.*must be negative"):
        dobc_sym.derive(system(g2=(-b, 0), p0=4))
    with pytest.raises(DerivationError, match="must be positive"):
        dobc_sym.derive(system(p0=-1))


def test_p0_chosen_from_rate_and_bound():
    # p0 = sign(n) wd / (eps n0) = -1 * 6 / (0.5 * 3) = -4; the bound (7) is then eps
    d = dobc_sym.derive(system(g2=(-b, 0), p0=None, disturbance_rate=6, error_bound=0.5))
    assert d.p0 == -4 and "chosen" in d.p0_source
    assert d.estimation_error_bound == sp.Rational(1, 2)


def test_rho_3_with_matched_gain():
    # x1' = x2, x2' = x3 + sin(x1), x3' = -x3 + k u + k w: L_f^2 h = x3 + sin(x1), n = k
    s = dobc_sym.ControlAffineSystem(
        states=(x1, x2, x3), f=(x2, x3 + sp.sin(x1), -x3), g1=(0, 0, k), g2=(0, 0, k), h=x1,
        parameters={k: 2}, p0=1)
    d = dobc_sym.derive(s)
    assert d.relative_degree == 3
    assert d.lie_derivatives == (x1, x2, x3 + sp.sin(x1))
    assert d.n == k and d.n0 == 2
    assert d.l == sp.Matrix([[p0 * sp.cos(x1), 0, p0]])
    # l (f + g1 u) = p0 (cos(x1) x2 - x3 + k u)
    u = s.input
    want = -p0 * k * (z + p0 * (x3 + sp.sin(x1))) - p0 * (sp.cos(x1) * x2 - x3 + k * u)
    assert sp.expand(d.z_dot - want) == 0
    assert d.matched and d.g0 == 1 and d.beta == -1


def test_alpha_with_unmatched_disturbance_is_an_error():
    r = sp.Symbol("r", **R)
    with pytest.raises(DerivationError, match="not matched"):
        dobc_sym.derive(system(g2=(1, 0), references=(r,), alpha=r - x1 - x2))


def test_disturbance_that_never_reaches_h():
    # x1' = -x1, x2' = x1 + w: h = x1 never sees w
    with pytest.raises(DerivationError, match="never reaches h"):
        dobc_sym.derive(system(f=(-x1, x1)))


def test_state_dependent_n_asks_for_a_domain():
    with pytest.raises(DerivationError, match=r"depends on the state \(x1\).*\[domain\]"):
        dobc_sym.derive(system(g2=(0, 2 + sp.cos(x1))))


def test_derivation_is_frozen():
    import dataclasses
    d = dobc_sym.derive(system())
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.n = 1
