"""Issue 20, item 7: every number a design hands to the backends (p0 or P0, n0, n_max, lambda0,
nu, the step limits, the error bound) is a finite, normal double, checked once at derive with a
one-line DerivationError naming the field.  The expected values are worked out by hand in the
comments (the plants' D is constant, so lambda0 and nu are exact)."""
import pytest

import dobc_sym
from dobc_sym.cli import main

SCALAR = """
name = "plant"
states = ["x1", "x2"]
[parameters]
a = 2.0
[dynamics]
f = ["x2", "-a*x1"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = "x1"
[observer]
"""

# D = [[1, 0], [b, 1]] with b = 0.5 everywhere (rho = 2 for both outputs)
VECTOR = """
name = "v2"
states = ["x1", "x2", "x3", "x4"]
inputs = ["u1", "u2"]
disturbances = ["d1", "d2"]
[parameters]
a = 2.0
b = 0.5
[dynamics]
f = ["x3", "x4", "-a*x1 + b*x3*x4", "-a*x2 - sin(x1)"]
g1 = [["0", "0"], ["0", "0"], ["1", "0"], ["b", "1"]]
g2 = [["0", "0"], ["0", "0"], ["1", "0"], ["b", "1"]]
h = ["x1", "x2"]
[domain]
x1 = [-1.0, 1.0]
x2 = [-1.0, 1.0]
x3 = [-2.0, 2.0]
x4 = [-2.0, 2.0]
[observer]
"""


@pytest.mark.parametrize("observer, words", [
    # |p0| n_max = 1e-300 is normal, its Euler limit 2/1e-300 = 2e300 too, the bound
    # wd/(p0 n0) = 1e10/1e-300 = 1e310 is not
    ("p0 = 1e-300\ndisturbance_rate = 1e10", r"estimation_error_bound = 1\.000e\+310"),
    # n = 1: the Euler limit 2/(|p0| n_max) = 2e-308 is below 2.2251e-308
    ("p0 = 1e308", r"the euler step limit = 2\.000e-308 \(2\.0/\(\|p0\| n_max\)\) is not a normal"),
    # wd/(p0 n0) = 1e-307/100 = 1e-309
    ("p0 = 100.0\ndisturbance_rate = 1e-307",
     r"estimation_error_bound = 1\.000e-309 \(wd/\(p0 n0\), eq\. 7\) is not a normal double"),
])
def test_scalar_numbers_beyond_a_normal_double_are_refused(write_model, observer, words):
    with pytest.raises(dobc_sym.DerivationError, match=words):
        dobc_sym.derive(dobc_sym.load_model(write_model(SCALAR + observer)))


@pytest.mark.parametrize("observer, words", [
    # P0 = bandwidth·D⁻¹, D⁻¹ = [[1, 0], [-0.5, 1]]: P0[0][0] = bandwidth
    # (bandwidth = 1e-308 or 5e-324 is refused by the file already: tests below)
    ("bandwidth = 3e-308", r"P0\[1\]\[0\] = -1\.500e-308 \(bandwidth·D\(x̄\)⁻¹\) is not a "
                           "normal double"),
    # P0 = 1e-300·I: nu = 1e-300·‖D‖₂ = 1e-300·1.2808 (D^T D has eigenvalues
    # (2.25 ± sqrt(1.0625))/2), nu² = 1.640e-600
    ("P0 = [[1e-300, 0.0], [0.0, 1e-300]]", r"nu² = 1\.640e-600"),
    ("P0 = [[1e308, 0.0], [0.0, 1e308]]", r"nu² = 1\.640e\+616"),
    # P0 = D⁻¹ gives P0·D = I, lambda1 = 1; c = wd/(error_bound·1) = 1e308/1e-300
    ("disturbance_rate = 1e308\nerror_bound = 1e-300",
     r"the scale c = wd/\(error_bound·lambda0\) of P0 = 1\.000e\+608 is not a normal double"),
    # c = 1/1e-300, P0·D = 1e300·I, nu = 1e300, nu² = 1e600
    ("disturbance_rate = 1.0\nerror_bound = 1e-300", r"nu² = 1\.000e\+600"),
    # P0 = 1e308·D⁻¹ is in range, its rate is not
    ("bandwidth = 1e308", r"P0 \(entries up to 1e\+308 in magnitude\) is beyond the range"),
])
def test_vector_numbers_beyond_a_normal_double_are_refused(write_model, capsys, observer,
                                                          words):
    path = write_model(VECTOR + observer)
    with pytest.raises(dobc_sym.DerivationError, match=words):
        dobc_sym.derive(dobc_sym.load_model(path))
    assert main(["derive", str(path)]) == 2          # the CLI: one line, exit 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: ")


def test_gains_within_range_still_derive(write_model):
    # the same plant with P0 = 2·I: P0·D = [[2, 0], [1, 2]], sym part [[2, .5], [.5, 2]],
    # lambda0 = 1.5 exactly
    d = dobc_sym.derive(dobc_sym.load_model(write_model(
        VECTOR + "P0 = [[2.0, 0.0], [0.0, 2.0]]")))
    assert float(d.lambda0) == 1.5


@pytest.mark.parametrize("observer, field", [
    ("bandwidth = 1e-308", "observer.bandwidth: value = 1e-308"),
    ("bandwidth = 5e-324", "observer.bandwidth: value = 5e-324"),
    ("p0 = 3e-320", "observer.p0: value = 3e-320"),
    ("disturbance_rate = 1e308\nerror_bound = 1e-308", "observer.error_bound: value = 1e-308"),
])
def test_subnormal_numbers_in_the_file_are_refused(write_model, observer, field):
    text = (VECTOR if "bandwidth" in observer else SCALAR) + observer
    with pytest.raises(dobc_sym.ModelError, match=field + " is below the range of a normal "
                                                          "double"):
        dobc_sym.load_model(write_model(text))
