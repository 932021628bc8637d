"""Certified n0, n_max and sign over a domain box, witnesses of failure, denominators."""
import math

import sympy as sp
import pytest

import dobc_sym
from dobc_sym.symbolic.certify import bound_abs, enclosure, point_enclosure
from dobc_sym.errors import DerivationError

R = dict(real=True)
x1, x2 = sp.symbols("x1 x2", **R)


def system(n_expr, domain, p0=1, **kw):
    # x1' = x2 + n(x) w, x2' = -x1 + u, h = x1: rho = 1 and n = L_g2 h = n_expr
    return dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -x1), g1=(0, 1),
                                        g2=(n_expr, 0), h=x1, p0=p0, domain=domain, **kw)


def test_enclosures_are_rigorous():
    box = enclosure(x1**2 - x1, {x1: (0.0, 1.0)})
    assert float(box.a) <= -0.25 and float(box.b) >= 0.0
    lo, hi = point_enclosure(sp.sin(x1)**2 + sp.cos(x1)**2, {x1: 0.7})
    assert lo <= 1 <= hi and hi - lo < 1e-15
    assert point_enclosure(1 / x1, {x1: 0.0}) is None


def test_certified_bounds_by_hand():
    # n = 2 + cos(x1) on [-pi, pi]: min 1 at the ends, max 3 at 0
    d = dobc_sym.derive(system(2 + sp.cos(x1), {x1: (-math.pi, math.pi)}))
    assert d.n0_certified and d.n_sign == 1
    assert 0.99 <= d.n0 <= 1.0 and 3.0 <= d.n_max <= 3.03
    assert "branch and bound" in d.n0_method
    # two states: n = 1/(1 + x1^2 + x2^2) on [-1, 1]^2: min 1/3, max 1
    d = dobc_sym.derive(system(1 / (1 + x1**2 + x2**2), {x1: (-1, 1), x2: (-1, 1)}))
    assert 0.99 / 3 <= d.n0 <= 1 / 3 and 1 <= d.n_max <= 1.01


def test_negative_n_and_p0_from_certified_n0():
    # n = -(1 + x1^2) on [-2, 2]: sign -1, n0 = 1, n_max = 5; p0 = -wd/(eps n0) = -10
    d = dobc_sym.derive(system(-(1 + x1**2), {x1: (-2, 2)}, p0=None, disturbance_rate=1,
                               error_bound=0.1))
    assert d.n_sign == -1 and 0.99 <= d.n0 <= 1 and 5 <= d.n_max <= 5.05
    assert -10.1 <= d.p0 <= -10
    assert d.max_euler_step == pytest.approx(2 / (abs(d.p0) * d.n_max))
    j = d.to_dict()
    assert j["n0_certified"] is True and j["n_sign"] == -1
    assert j["max_euler_step"] == pytest.approx(2 / (abs(float(d.p0)) * float(d.n_max)))


@pytest.mark.parametrize("n_expr, box, words", [
    (x1, {x1: (-1, 1)}, r"n\(x\) = x1 changes sign over the domain: 1 at x1 = 1 and -1 at "
                        r"x1 = -1; it vanishes at x1 = 0 \(inside the domain\)"),
    (x1 - sp.Rational(3, 10), {x1: (0, 1)}, r"vanishes at x1 = 3/10 \(inside the domain\)"),
    (x1**2, {x1: (-1, 1)}, r"= x1\*\*2 vanishes at x1 = 0 \(inside the domain\) \("),
    # sin(x1) + 1/2 has no exact zero to give: the two points with values of both signs
    (sp.sin(x1) + sp.Rational(1, 2), {x1: (0, 4)},
     r"changes sign over the domain: 1.4093 at x1 = 2 and -0.0715613 at x1 = 3.75 \(Assumption"),
])
def test_vanishing_n_names_a_point(n_expr, box, words):
    with pytest.raises(DerivationError, match=words):
        dobc_sym.derive(system(n_expr, box))


# Issue #12 item 2: each failure said exactly, never "changes sign" where n does not
@pytest.mark.parametrize("n_expr, box, words", [
    # >= 0 and zero only at a corner
    (sp.sin(x1) + x2**2, {x1: (0, 1), x2: (0, 1)},
     r"= x2\*\*2 \+ sin\(x1\) vanishes at x1 = 0, x2 = 0 \(a corner of the domain\) \(As"),
    # zero at an end of the interval
    (sp.sin(x1), {x1: (0, 1)}, r"= sin\(x1\) vanishes at x1 = 0 \(on the boundary of the "
                               r"domain\) \(As"),
    # a polynomial: the exact root, not a bisected point
    (x1 + x2**2, {x1: (-1, 1), x2: (-1, 1)},
     r"changes sign over the domain: 1 at x1 = 1, x2 = 0 and -1 at x1 = -1, x2 = 0; it vanishes "
     r"at x1 = 0, x2 = 0 \(inside the domain\)"),
])
def test_failures_are_worded_exactly(n_expr, box, words):
    with pytest.raises(DerivationError, match=words) as err:
        dobc_sym.derive(system(n_expr, box))
    if "changes sign" not in words:
        assert "changes sign" not in str(err.value)


def test_unbounded_at_the_boundary_names_the_square_root():
    # a tank-like n = 2/sqrt(h1) on h1 in [0, 1.5]: it never vanishes, it grows without bound
    h1 = sp.Symbol("h1", real=True)
    s = dobc_sym.ControlAffineSystem(states=(h1,), f=(-h1,), g1=(1,), g2=(2 / sp.sqrt(h1),),
                                     h=h1, p0=1, domain={h1: (0, 1.5)})
    with pytest.raises(DerivationError, match=r"dynamics.g2\[0\] = 2/sqrt\(h1\) is unbounded "
                                              r"near h1 = 0 \(on the boundary of the domain\): "
                                              r"it divides by sqrt\(h1\), which is 0 there") as e:
        dobc_sym.derive(s)
    assert "changes sign" not in str(e.value) and "vanishes" not in str(e.value)


def test_a_removable_singularity_is_not_called_unbounded():
    from dobc_sym.symbolic.zeros import undefined_reason
    why = undefined_reason(sp.sin(x1) / x1, {x1: (0, 1)})
    assert why == "is not defined at x1 = 0 (on the boundary of the domain): it divides by x1, " \
                  "which is 0 there"


def test_a_square_root_of_a_negative_number_names_the_function():
    # n = sqrt(x1) + 1 over x1 in [-1, 1]: >= 1 where defined, but sqrt is not real for x1 < 0
    # (the branch and bound's first witness is the centre of [-1, 0], x1 = -1/2): that, not
    # "comes within 1 of zero", is what is wrong (audit 31 item 3)
    with pytest.raises(DerivationError) as err:
        dobc_sym.derive(system(sp.sqrt(x1) + 1, {x1: (-1, 1), x2: (-1, 1)}))
    assert str(err.value).startswith("n(x) = sqrt(x1) + 1 is not defined at x1 = -1/2 in the "
                                     "domain: sqrt needs x1 >= 0, and it is negative there")
    assert "comes within" not in str(err.value)
    # asin(x1/2) + 2 on [-3, 1]: asin needs |x1/2| <= 1, false at x1 = -5/2 (the centre of
    # [-3, -2], after [-3, 1] and [-3, -1] whose centres -1 and -2 give x1/2 = -1/2 and -1)
    with pytest.raises(DerivationError, match=r"^n\(x\) = asin\(x1/2\) \+ 2 is not defined at "
                                              r"x1 = -5/2 in the domain: asin needs \|x1/2\| <= 1"):
        dobc_sym.derive(system(sp.asin(x1 / 2) + 2, {x1: (-3, 1), x2: (-1, 1)}))


def test_missing_domain_names_the_table_and_states():
    with pytest.raises(DerivationError, match=r"depends on the state \(x1\).*\[domain\] table "
                                              r"with x1 = \[lower, upper\]"):
        dobc_sym.derive(system(2 + sp.cos(x1), {}))


def test_denominators_that_vanish_in_the_domain():
    # a maglev-like 1/x1**2 with x1 in [0, 1]
    s = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, 1 - 1 / x1**2), g1=(0, 1),
                                     g2=(0, 1), h=x1, p0=1, domain={x1: (0, 1)})
    with pytest.raises(DerivationError, match=r"dynamics.f\[1\] = 1 - 1/x1\*\*2 is unbounded near "
                                              r"x1 = 0 \(on the boundary of the domain\): it "
                                              r"divides by x1\*\*2, which is 0 there"):
        dobc_sym.derive(s)
    ok = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, 1 - 1 / x1**2), g1=(0, 1),
                                      g2=(0, 1), h=x1, p0=1, domain={x1: (0.5, 1)})
    assert dobc_sym.derive(ok).relative_degree == 2


def test_time_budget_stops_with_a_clear_error():
    n = 2 + sp.cos(x1) + sp.cos(x2)
    with pytest.raises(DerivationError, match="within the budget"):
        bound_abs(n, {x1: (-3, 3), x2: (-3, 3)}, {}, what="n", seconds=0.0)


def test_two_link_arm_n_is_certified_within_one_percent():
    # n = (M^-1)_22 = (a + 2b c)/(a d - d^2 - b^2 c^2), c = cos q2, a = 5/3, b = 1/2, d = 1/3:
    # n(c) = (5/3 + c)/(4/9 - c^2/4); dn/dc = 0 at 9c^2 + 30c + 16 = 0, c = -2/3, n = 3 (the
    # minimum); the maximum is at c = 1: (8/3)/(7/36) = 96/7
    from conftest import EXAMPLES
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_angles.toml"))
    assert d.relative_degree == 2 and d.n0_certified
    assert 0.99 * 3 <= d.n0 <= 3
    assert 96 / 7 <= d.n_max <= 1.01 * 96 / 7


# Issue #12 item 1: state dependence decided at the parameter values, by the zero test
def test_disguised_constants_are_constants(write_model):
    # an input gain k - sin^2 - cos^2 + 1 (identically k) needs no [domain] for the baseline
    d = dobc_sym.derive(dobc_sym.load_model(write_model("""
        states = ["x1", "x2"]
        [parameters]
        k = 2.0
        [dynamics]
        f = ["x2", "-x1"]
        g1 = ["0", "k - sin(x1)**2 - cos(x1)**2 + 1"]
        g2 = ["0", "1"]
        h = "x1"
        [observer]
        p0 = 3.0
        [controller]
        kind = "feedback_linearization"
        poles = [-2, -2]
        """)))
    assert d.input_relative_degree == 2 and d.input_gain_certified and d.alpha is not None
    assert d.warnings == ()
    # n = a*x1 + 1 with a = 0: n is 1 at the parameter values, exactly
    d = dobc_sym.derive(dobc_sym.load_model(write_model("""
        states = ["x1", "x2"]
        [parameters]
        a = 0
        [dynamics]
        f = ["x2", "-x1"]
        g1 = ["0", "1"]
        g2 = ["0", "1 + a*x1"]
        h = "x1"
        [observer]
        p0 = 3.0
        """, "a0.toml")))
    assert d.n0 == 1 and d.n_max == 1 and d.n_sign == 1
    assert d.n0_method == "exact: n does not depend on the state at the model's parameter values"


# Issue #12 item 3: a zero on the boundary is found at once; an optional certificate warns
def test_boundary_zero_of_an_optional_gain_is_a_warning(write_model):
    import time
    from conftest import EXAMPLES
    text = (EXAMPLES / "maglev.toml").read_text().replace("x3 = [0.2, 4.0]", "x3 = [0.0, 3.0]")
    text = text[:text.index("[controller]")] + text[text.index("[simulation]"):]
    text = text.replace('references = { yd = "0.01" }\n', "")
    start = time.monotonic()
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text, "maglev0.toml")))
    assert time.monotonic() - start < 10           # was 60 s and a failed derivation
    assert d.z_dot is not None and d.n0 == 20       # n = 1/m, m = 0.05
    assert not d.input_gain_certified
    assert any("L_g1 L_f^2 h = -2*k*x3/(L*m*x1**2) vanishes at" in w and "x3 = 0 (on the "
               "boundary of the domain)" in w for w in d.warnings), d.warnings


# Issue #12 item 4: a matched g0 that is undefined inside the domain is said, with the point
def test_matched_g0_undefined_inside_the_domain_warns():
    s = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -x1), g1=(0, x1), g2=(0, 1), h=x1,
                                     p0=1, domain={x1: (-1, 1)}, alpha=-x2)
    d = dobc_sym.derive(s)
    assert d.matched and d.g0 == 1 / x1 and d.beta == -1 / x1
    assert ("beta = -1/x1 is not defined at x1 = 0 (inside the domain) and unbounded near it: "
            "it divides by x1, which is 0 there; the composite law u = alpha + beta w_hat (8) "
            "is not defined there") in d.warnings
