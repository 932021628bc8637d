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


def test_one_design_type_holds_shapes_and_shows_a_scalar_model_as_scalars():
    # #21 item 1: derive() returns one type for every shape.  By hand for system(): h = x1,
    # L_g2 h = 0, L_f h = x2 - a*x1, n = L_g2 L_f h = 1, so ρ = 2, D = [[1]], p0 = 4 (given),
    # p = p0 (x2 - a x1) and ŵ = z + p
    d = dobc_sym.derive(system())
    assert type(d) is dobc_sym.Derivation and dobc_sym.design.derivation.VectorDerivation is \
        dobc_sym.Derivation
    assert d.relative_degree == 2 and type(d.relative_degree) is int
    assert d.n == 1 and d.D == sp.ImmutableMatrix([[1]]) and d.p0 == 4
    assert d.p0_symbol is p0 and d.z_symbol is z and d.w_hat_symbol is w_hat
    assert sp.expand(d.p - p0 * (x2 - a * x1)) == 0 and d.w_hat == z + d.p
    assert d.estimator.w_hat == (d.w_hat,) and d.estimator.z_dot == (d.z_dot,)
    assert [c.rho for c in d.chains] == [2] and d.internals[1:] == ((z,), (w_hat,))
    assert d.l.shape == (1, 2) and d.observer == {"z_dot": d.z_dot, "w_hat": d.w_hat}
    assert d.param_symbols == (a, b, p0) and d.default_params() == [2.0, 3.0, 4.0]


def test_one_design_type_shows_a_vector_model_as_lists_and_matrices():
    # two inputs, two disturbances, h = x: by hand ρ = (1, 1), D = L_g2 h = I, and with P0 = 3·I
    # λ0 = 3 exactly; the same type as a scalar design, with the vector attributes
    u1, u2, w1, w2 = sp.symbols("u1 u2 w1 w2", **R)
    s = dobc_sym.ControlAffineSystem(
        states=(x1, x2), f=(-a * x1, x1 * x2), g1=sp.eye(2), g2=sp.eye(2), h=(x1, x2),
        inputs=(u1, u2), disturbances=(w1, w2), parameters={a: 2}, p0=3)
    d = dobc_sym.derive(s)
    assert type(d) is dobc_sym.Derivation
    assert d.relative_degree == [1, 1] and d.D == sp.eye(2) and d.n == sp.eye(2)
    assert d.p0 == 3 * sp.eye(2) and d.lambda0 == 3
    assert isinstance(d.z_dot, tuple) and len(d.z_dot) == 2 and d.l.shape == (2, 2)
    assert d.z_symbol.shape == (2, 1) and d.p0_symbol.shape == (2, 2)
    assert d.drift_derivative == (-a * x1 + u1, x1 * x2 + u2)
    assert repr(d).startswith("VectorDerivation(name='model', relative_degree=[1, 1], "
                              "lambda0=3,")
    with pytest.raises(AttributeError):
        d.n0                   # a vector design has no scalar bound of n(x)
