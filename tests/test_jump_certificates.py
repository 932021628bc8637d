"""Steps (sign, Heaviside) in n(x) and D(x) that jump but keep the design's certificate true
(#20): the certificate holds at the value a person finds by hand, or says precisely why not.
Every value below is by hand."""
from __future__ import annotations

import json
import re

import pytest
import sympy as sp

import dobc_sym
from dobc_sym.design.observer import simplest
from dobc_sym.errors import DerivationError
from dobc_sym.functions import NoDerivative, in_table
from dobc_sym.symbolic.graph import Graph

X1, X2, X3, X4 = sp.symbols("x1 x2 x3 x4", real=True)
BOX = {X1: (-1, 1), X2: (-1, 1)}


def oscillator(g2, *, f0=X2):
    """f = [x2, -x1], g1 = [0, 1], g2 = [0, G], h = x1, p0 = 5, x in [-1, 1]² (ρ = 2)."""
    return dobc_sym.ControlAffineSystem(states=[X1, X2], f=[f0, -X1], g1=[0, 1], g2=[0, g2],
                                        h=X1, domain=BOX, p0=5.0)


# --- sign(x1)**2 + 1: sympy's simplify makes it a Piecewise, which the design must not see --

def test_n_of_sign_squared_plus_one_is_certified_at_its_value_at_the_jump():
    # n = L_g2 L_f h = sign(x1)**2 + 1 is 2 for x1 != 0 and 1 at x1 = 0: n0 = 1, n_max = 2
    # (before: "cannot differentiate Equality (Eq(x1, 0))", the Piecewise simplify made of it)
    out = json.loads(dobc_sym.derive(oscillator(sp.sign(X1) ** 2 + 1)).to_json())
    assert (out["n0"], out["n_max"], out["p0"]) == (1.0, 2.0, 5.0)
    assert out["n"] == "sign(x1)**2 + 1"


def test_simplest_keeps_the_form_when_simplify_leaves_the_table():
    # simplify(sign(x1)**2 + 1) = Piecewise((1, Eq(x1, 0)), (2, True)): shorter, but no stage
    # differentiates, encloses or prints its condition
    e = sp.sign(X1) ** 2 + 1
    assert sp.simplify(e).has(sp.Piecewise)
    assert not in_table(sp.simplify(e)) and in_table(e)
    assert simplest(e, Graph()) == e
    # a simplification inside the table is still taken: sin² + cos² + x1 is 1 + x1
    assert simplest(sp.sin(X1) ** 2 + sp.cos(X1) ** 2 + X1, Graph()) == X1 + 1


def test_a_derivative_of_sign_squared_names_the_models_term():
    # f[0] = x2 + sign(x1)**2: L_g2 L_f h differentiates sign(x1), which has no derivative at
    # 0; the refusal names the model's sign(x1), never sympy's Equality
    with pytest.raises(NoDerivative, match=re.escape("differentiates sign(x1): a step has no "
                                                     "derivative")):
        dobc_sym.derive(oscillator(1, f0=X2 + sp.sign(X1) ** 2))


# --- a vector D(x) that jumps: λ0 = min over the domain of λ_min(sym(P0 D)) -------------------

JUMP = """name = "jump"
states = ["x1", "x2", "x3", "x4"]
inputs = ["u1", "u2"]
disturbances = ["w1", "w2"]
[dynamics]
f = ["x3", "x4", "-x1", "-x2"]
g1 = [["0","0"],["0","0"],["D11","0"],["0","1"]]
g2 = [["0","0"],["0","0"],["D11","0"],["0","1"]]
h = ["x1", "x2"]
[observer]
P0 = [[5.0, 0.0], [0.0, 5.0]]
[domain]
x1 = [-1, 1]
x2 = [-1, 1]
x3 = [-1, 1]
x4 = [-1, 1]
"""


def jump_model(write_model, d11: str, p0: str = "[[5.0, 0.0], [0.0, 5.0]]"):
    """The issue's plant: ρ = (2, 2), D(x) = diag(D11, 1), x in [-1, 1]⁴."""
    text = JUMP.replace("D11", d11).replace("[[5.0, 0.0], [0.0, 5.0]]", p0)
    return dobc_sym.load_model(write_model(text, "jump.toml"))


@pytest.mark.parametrize("d11", ["sign(x1) + 2", "Heaviside(x1) + 1", "sign(x1)**2 + 1"])
def test_a_diagonal_jump_that_stays_positive_certifies_lambda0(write_model, d11):
    # P0·D = diag(5 D11, 5) with D11 in {1, 2, 3}, {1, 3/2, 2} or {1, 2} (D11 >= 1): its
    # smallest eigenvalue is 5 on the whole domain (before: "the symmetric part of P0·D(x)
    # comes within rounding of zero at x1 = -9.31323e-10: its smallest eigenvalue is 5", or
    # for sign(x1)**2 + 1 "cannot differentiate Equality")
    out = json.loads(dobc_sym.derive(jump_model(write_model, d11)).to_json())
    assert 5 * (1 - 1e-9) <= float(out["lambda0"]) <= 5
    assert float(out["lambda0_sampled"]) == 5


def test_a_jump_in_a_full_p0_product_certifies_the_side_that_is_least(write_model):
    # P0 = [[5, 1], [1, 5]], D = diag(sign(x1) + 2, 1): sym(P0 D) = [[5 s, (s + 1)/2],
    # [(s + 1)/2, 5]] with s = sign(x1) + 2.  s = 1 (x1 < 0): [[5, 1], [1, 5]], λ_min = 4;
    # s = 2: 7.5 - sqrt(6.25 + 2.25) = 4.58; s = 3: 10 - sqrt(25 + 4) = 4.61: λ0 = 4, on the
    # side x1 < 0 (the enclosures of the diagonal and off-diagonal entries jump together)
    out = json.loads(dobc_sym.derive(jump_model(write_model, "sign(x1) + 2",
                                                "[[5.0, 1.0], [1.0, 5.0]]")).to_json())
    assert 4 * (1 - 1e-9) <= float(out["lambda0"]) <= 4
    assert float(out["lambda0_sampled"]) == 4


def test_a_jump_below_zero_is_refused_at_a_point_where_it_is_negative(write_model):
    # D11 = sign(x1) + 1/2 is -1/2 for x1 < 0: P0·D = diag(-5/2, 5) there
    with pytest.raises(DerivationError, match=r"P0·D\(x\) is not positive at x1 = -0.5: its "
                                              r"smallest eigenvalue is -2.5$"):
        dobc_sym.derive(jump_model(write_model, "sign(x1) + 0.5"))


def test_a_value_on_the_jump_alone_is_found_exactly(write_model):
    # D11 = 3 sign(x1 - 3/10)**2 + 1 is 4 except at x1 = 3/10, where it is 1: λ0 = 5 at that
    # point alone, which no box centre samples
    out = json.loads(dobc_sym.derive(jump_model(write_model, "3*sign(x1 - 0.3)**2 + 1"))
                     .to_json())
    assert 5 * (1 - 1e-9) <= float(out["lambda0"]) <= 5
    # D11 = sign(x1 - 3/10)**2 is 1 except at x1 = 3/10, where it is 0 and D is singular
    with pytest.raises(DerivationError, match=r"at x1 = 3/10: its smallest eigenvalue is 0; "
                                              r"D\(x\) is singular"):
        dobc_sym.derive(jump_model(write_model, "sign(x1 - 0.3)**2"))


def test_the_observer_of_a_jumping_d_is_generated(write_model):
    # the plant end to end: C with sign(x1) as ((x1 > 0) - (x1 < 0))
    design = dobc_sym.derive(jump_model(write_model, "sign(x1) + 2"))
    source = dobc_sym.generate(design, "c")["jump_dobc.c"].decode()
    assert "(x1 > 0.0) - (x1 < 0.0)" in source


# --- the branch and bound itself, on matrices whose values a person reads off -----------------

def test_a_jump_of_one_entry_is_not_charged_to_another():
    from dobc_sym.symbolic.eigen import min_eigenvalue
    # diag(5 (sign(x1) + 2), 5): the first entry is 5, 10 or 15, the second 5: λ_min = 5
    got = min_eigenvalue(sp.diag(5 * (sp.sign(X1) + 2), 5), {X1: (-1, 1)}, {}, what="S")
    assert 5 * (1 - 1e-9) <= got.lower <= 5 == got.best


def test_entries_that_jump_together_are_split_together():
    from dobc_sym.symbolic.eigen import min_eigenvalue
    # [[1 + s², s], [s, 1 + s²]], s = sign(x1): s = ±1 gives [[2, ±1], [±1, 2]] (λ_min 1),
    # s = 0 gives I: λ_min = 1 everywhere (enclosed apart, the entries bound it only by 0)
    s = sp.sign(X1)
    got = min_eigenvalue(sp.Matrix([[1 + s**2, s], [s, 1 + s**2]]), {X1: (-1, 1)}, {},
                         what="S")
    assert 1 - 1e-9 <= got.lower <= 1 == got.best


def test_a_zero_on_a_jump_no_exact_search_finds_is_not_called_a_zero_nearby():
    from dobc_sym.symbolic.eigen import NotCertified, min_eigenvalue
    # diag(5 sign(sin(x1) - 3/10)**2, 15) is diag(5, 15) except at x1 = asin(3/10) = 0.304693,
    # where it is diag(0, 15): the search cannot sample that point; it says it could not
    # certify there, with λ_min = 5 at the point where it stopped, never "within rounding of
    # zero" at a point where λ_min is 5
    with pytest.raises(NotCertified, match=r"is not certified positive near x1 = 0.304693: its "
                                           r"smallest eigenvalue is 5 at that point"):
        min_eigenvalue(sp.diag(5 * sp.sign(sp.sin(X1) - sp.Rational(3, 10)) ** 2, 15),
                       {X1: (-1, 1)}, {}, what="S")
    # and where the value on the jump is positive the bound still holds: λ_min >= 5
    got = min_eigenvalue(sp.diag(5 * sp.sign(sp.sin(X1) - sp.Rational(3, 10)) ** 2 + 5, 15),
                         {X1: (-1, 1)}, {}, what="S")
    assert 5 * (1 - 1e-9) <= got.lower <= 5 and got.best == 10


# --- the scalar n(x) on a jump -----------------------------------------------------------------

def test_a_scalar_n_on_a_jump_alone():
    # n = sign(x1 - 3/10)**2 + 1 is 2 except at x1 = 3/10 where it is 1: n0 = 1 (before: "could
    # not be certified non-zero: it comes within 2 of zero near x1 = 0")
    out = json.loads(dobc_sym.derive(oscillator(sp.sign(X1 - sp.Rational(3, 10)) ** 2 + 1))
                     .to_json())
    assert (out["n0"], out["n_max"]) == (1.0, 2.0)
    # n = sign(x1)**2 is 0 at x1 = 0 exactly (before: "comes within 0 of zero near x1 = 0 (no
    # point where it is zero or changes sign was found)")
    for n, at in ((sp.sign(X1) ** 2, "0"), (sp.sign(X1 - sp.Rational(3, 10)) ** 2, "3/10")):
        with pytest.raises(DerivationError, match=rf"vanishes at x1 = {at} \(inside the domain\)"):
            dobc_sym.derive(oscillator(n))


def test_an_entry_beyond_a_double_gives_no_bound_and_no_numpy_warning(write_model):
    """The review's find: D11 = cosh(x1) over x1 in [-1000, 1000] overflows the second-order
    bound's entries (cosh(1000) > 1.8e308), and numpy's "invalid value encountered in add"
    leaked.  Such a box has no second-order bound; the search goes on without a warning
    (here until the budget, a one-line error)."""
    import warnings
    text = JUMP.replace("D11", "cosh(x1)").replace("x1 = [-1, 1]", "x1 = [-1000, 1000]")
    system = dobc_sym.load_model(write_model(text, "wide.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(DerivationError, match="time budget"):
            dobc_sym.derive(system, time_budget=2.0)


def test_an_entry_outside_its_functions_domain_is_named_first(write_model):
    """The review's find: D11 = sqrt(x1) + 1 on x1 in [-1, 1] searched 200 001 boxes and said
    "best bound so far -inf"; the scalar gain names the function.  Now the vector one does too,
    before any search: P0·D's entry (1, 1) is 5 sqrt(x1) + 5, undefined for x1 < 0."""
    with pytest.raises(DerivationError) as err:
        dobc_sym.derive(jump_model(write_model, "sqrt(x1) + 1"))
    assert str(err.value).endswith("its entry (1, 1) = 5*sqrt(x1) + 5 is not defined at "
                                   "x1 = -1/2 in the domain: sqrt needs x1 >= 0, and it is "
                                   "negative there")
