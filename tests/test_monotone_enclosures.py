"""Interval enclosures of monotone and even functions from their end values (audit 31 item 2).

cosh written as (e^x + e^−x)/2 holds x twice: over [−1/2, 1/4] its interval form is about
[0.69, 1.47] where the true range is [1, cosh(1/2)], so a gain n = cosh(x1) − 1 + 1e-5 (minimum
1e-5 at x1 = 0) looked like it might vanish and took 29 792 boxes to certify, and with a second
state not at all.  The same holds for tan = sin/cos and asin, acos = atan2(x, sqrt(1 − x²)).
The expected values are the functions' own, at the ends worked out by hand."""
import re

import mpmath
import pytest
import sympy as sp

import dobc_sym
from dobc_sym.symbolic.enclosure import enclosure

x = sp.Symbol("x", real=True)


def _ends(got):
    """The interval's two ends as exact mpf numbers (their raw 113-bit values, no rounding)."""
    with mpmath.workprec(200):
        return mpmath.mpf(got._mpi_[0]), mpmath.mpf(got._mpi_[1])


def _value(fn, at: str):
    """fn at the decimal ``at``, to 50 digits (the reference the enclosure must hold tightly)."""
    with mpmath.workdps(50):
        return fn(mpmath.mpf(at))


@pytest.mark.parametrize("expr, ends", [
    # cosh is even and increasing in |x|: the minimum 1 at 0 inside, the maximum at the far end
    (sp.cosh(x), (lambda: mpmath.mpf(1), lambda: _value(mpmath.cosh, "0.5"))),
    # tan, asin increasing; acos decreasing: the values at the ends
    (sp.tan(x), (lambda: _value(mpmath.tan, "-0.5"), lambda: _value(mpmath.tan, "0.25"))),
    (sp.asin(x), (lambda: -mpmath.pi / 6, lambda: _value(mpmath.asin, "0.25"))),
    (sp.acos(x), (lambda: _value(mpmath.acos, "0.25"), lambda: 2 * mpmath.pi / 3)),
])
def test_the_enclosure_over_an_interval_is_its_range_rounded_outward(expr, ends):
    a, b = _ends(enclosure(expr, {x: (-0.5, 0.25)}))
    with mpmath.workdps(50):
        lo, hi = ends[0](), ends[1]()
        assert a <= lo and b >= hi                               # rigorous: outward rounded
        assert lo - a < 1e-30 and b - hi < 1e-30                 # and tight (113 bits)


def test_cosh_is_one_exactly_at_the_bottom():
    # cosh(0) = 1 is exact (e^0 = 1): no rounding at the bottom; cosh(1/2) = 1.12762596520638...
    a, b = _ends(enclosure(sp.cosh(x), {x: (-0.5, 0.25)}))
    assert a == 1 and 1.1276259652063 < b < 1.1276259652064
    # all of one side of 0: [cosh 1, cosh 2] = [1.54308063481524377..., 3.76219569108363145...]
    a, b = _ends(enclosure(sp.cosh(x), {x: (-2.0, -1.0)}))
    with mpmath.workdps(50):
        c1 = mpmath.mpf("1.5430806348152437784779056207570616826015291123659")
        c2 = mpmath.mpf("3.7621956910836314595622134777737461082939735582307")
        assert a <= c1 < a + mpmath.mpf("1e-30") and b - mpmath.mpf("1e-30") < c2 <= b


def test_tan_asin_acos_keep_refusing_where_they_are_not_defined():
    from dobc_sym.symbolic.interval import Undefined
    for expr, box in ((sp.tan(x), (1.0, 2.0)), (sp.asin(x), (0.5, 1.5)),
                      (sp.acos(x), (-1.5, 0.0))):
        with pytest.raises(Undefined):
            enclosure(expr, {x: box})


MODEL = """
name = "{name}"
states = ["x1", "x2"]
[dynamics]
f = ["x2", "-x1 - x2"]
g1 = ["0", "1"]
g2 = ["0", "{n}"]
h = "x1"
[observer]
p0 = 2.0
disturbance_rate = 1.0
[domain]
x1 = [-1.0, 1.0]
x2 = [-1.0, 1.0]
"""


@pytest.mark.parametrize("name, n", [
    ("e06", "cosh(x1) - 1 + 0.00001"),
    ("d04", "cosh(x1) - 1 + 0.0001*x2**2 + 0.00001"),
])
def test_a_gain_of_cosh_certifies_with_its_true_minimum(write_model, name, n):
    # n = L_g2 h with h = x1: the second row of g2; cosh(x1) >= 1 and x2^2 >= 0, so the minimum
    # is 1e-5 at x1 = x2 = 0.  d04 could not be certified at all before (best bound -0.00045
    # after 200 001 boxes), e06 took 29 792 boxes where x1**2 + 1e-4 takes 34
    d = dobc_sym.derive(dobc_sym.load_model(write_model(MODEL.format(name=name, n=n))))
    assert d.n0_certified and 0.999e-5 <= d.n0 <= 1e-5
    boxes = int(re.search(r"\((\d+) boxes\)", d.n0_method).group(1))
    assert boxes < 1000
