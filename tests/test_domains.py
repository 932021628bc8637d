"""The functions' own domains over the [domain] box (issue 20, item 17): sqrt, fractional
powers, log, asin and acos whose argument leaves their domain give a warning naming the field,
the function and a point where the expression is not defined; a proved domain gives none; the
observer is produced either way.  The points are checked by hand in the comments (x1 in
[-0.5, 0.5]; the search bisects at 0, then looks at the centre of [-0.5, 0])."""
import pytest

import dobc_sym
from dobc_sym.symbolic.domains import conditions, holds

SCALAR = """
name = "p"
states = ["x1", "x2"]
[parameters]
a = 2.0
[dynamics]
f = ["x2", "{f}"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = "x1"
[observer]
p0 = 5.0
[domain]
x1 = [-0.5, 0.5]
x2 = [-5.0, 5.0]
"""


@pytest.mark.parametrize("f, words", [
    # sqrt(-1/4) is not real
    ("sqrt(x1)", "dynamics.f[1] = sqrt(x1) is not defined at x1 = -1/4 in the domain: sqrt "
                 "needs x1 >= 0, and it is negative there"),
    # C's pow(-1/4, 1/3.) is NaN
    ("x1**(1/3)", "dynamics.f[1] = x1**(1/3) is not defined at x1 = -1/4 in the domain: "
                  "**(1/3) needs x1 >= 0"),
    # log(0) = -inf
    ("log(x1)", "dynamics.f[1] = log(x1) is not defined at x1 = 0 in the domain: log needs "
                "x1 > 0, and it is not positive there"),
    # 4·x1 in [-2, 2]: bisect at 0, the centre -1/4 of [-0.5, 0] gives -1 (inside); the centre
    # -3/8 of [-0.5, -0.25] gives -3/2, outside [-1, 1]
    ("asin(4*x1)", "dynamics.f[1] = asin(4*x1) is not defined at x1 = -3/8 in the domain: asin "
                   "needs |4*x1| <= 1, and it is outside [-1, 1] there"),
])
def test_a_function_outside_its_domain_warns_with_a_point(write_model, f, words):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(SCALAR.format(f=f))))
    assert any(w.startswith(words) for w in d.warnings), d.warnings
    assert dobc_sym.generate(d, "c")       # the observer is produced


@pytest.mark.parametrize("f", ["sqrt(x1 + 1)",            # x1 + 1 >= 1/2
                               "sqrt(x1**2 - 2*x1 + 1)",  # (x1 − 1)² >= 0: by bisection
                               "log(a + x1)",             # 2 + x1 >= 3/2
                               "acos(x1)",                # |x1| <= 1/2
                               "sqrt(x2**2)"])
def test_a_proved_domain_gives_no_warning(write_model, f):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(SCALAR.format(f=f))))
    assert not any("is not defined" in w or "could not be certified" in w for w in d.warnings)


def test_the_vector_design_warns_too(write_model):
    text = """
    name = "v"
    states = ["x1", "x2", "x3", "x4"]
    inputs = ["u1", "u2"]
    disturbances = ["d1", "d2"]
    [dynamics]
    f = ["x3", "x4", "-x1 + sqrt(x2)", "-x2"]
    g1 = [["0", "0"], ["0", "0"], ["1", "0"], ["0", "1"]]
    g2 = [["0", "0"], ["0", "0"], ["1", "0"], ["0", "1"]]
    h = ["x1", "x2"]
    [observer]
    P0 = [[2.0, 0.0], [0.0, 2.0]]
    [domain]
    x1 = [-1.0, 1.0]
    x2 = [-1.0, 1.0]
    x3 = [-1.0, 1.0]
    x4 = [-1.0, 1.0]
    """
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    # bisect [-1, 1] at 0, then the centre of [-1, 0]: sqrt(-1/2)
    assert any(w.startswith("dynamics.f[2] = -x1 + sqrt(x2) is not defined at x2 = -1/2")
               for w in d.warnings), d.warnings


def test_conditions_found_in_an_expression():
    import sympy as sp
    x = sp.Symbol("x", real=True)
    assert set(conditions(sp.sqrt(x) + sp.log(x + 1))) == {("sqrt", ">= 0", x),
                                                           ("log", "> 0", x + 1)}
    assert holds(x + 1, "> 0", {x: (0.0, 1.0)}, {}) == (True, None)
