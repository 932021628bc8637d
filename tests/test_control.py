"""The matching condition (11), solved exactly, and the composite law (8)."""
import sympy as sp

import dobc_sym
from dobc_sym.control import matching
from dobc_sym.lie import Graph

R = dict(real=True)
x1, x2, a = sp.symbols("x1 x2 a", **R)


def system(g1, g2):
    return dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -x1), g1=g1, g2=g2, h=x1,
                                        parameters={a: 3}, p0=1)


def test_state_dependent_matched_gain():
    # g1 = (0, x1**2 + 1), g2 = (0, 2 x1**2 + 2): g0 = 2
    m = matching(system((0, x1**2 + 1), (0, 2 * x1**2 + 2)), Graph())
    assert m.matched and m.g0 == 2


def test_gain_that_is_a_ratio():
    # g1 = (x1, x1 x2), g2 = (a, a x2): g0 = a/x1 solves both entries
    m = matching(system((x1, x1 * x2), (a, a * x2)), Graph())
    assert m.matched and m.g0 == a / x1


def test_unmatched_names_the_entry():
    # g1 = (1, x1), g2 = (1, 1): g0 = 1 from entry 0 leaves x1 - 1 in entry 1
    m = matching(system((1, x1), (1, 1)), Graph())
    assert not m.matched and m.g0 is None and "entry 1 leaves x1 - 1" in m.reason


def test_matched_only_at_the_parameter_value():
    # g1 = (0, 1), g2 = (a - 3, 1): entry 0 is a - 3 = 0 at a = 3
    m = matching(system((0, 1), (a - 3, 1)), Graph())
    assert m.matched and m.g0 == 1


def test_composite_law():
    r = sp.Symbol("r", **R)
    s = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -x1), g1=(0, 2), g2=(0, 1), h=x1,
                                     p0=1, references=(r,), alpha=r - x1 - x2)
    d = dobc_sym.derive(s)
    assert d.beta == -sp.Rational(1, 2)
    assert d.control == r - x1 - x2 - d.w_hat_symbol / 2
