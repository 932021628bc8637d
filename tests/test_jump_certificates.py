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
