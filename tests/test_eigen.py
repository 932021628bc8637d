"""The certified smallest eigenvalue of a symmetric matrix function over a box (the vector
observer's convergence rate λ0), against hand results."""
import math

import pytest
import sympy as sp

from dobc_sym.symbolic.eigen import NotPositive, min_eigenvalue

q2, x1 = sp.symbols("q2 x1", real=True)


def test_two_link_arm_rate_within_one_percent():
    # D = M(q)^-1 of the two-link arm (a = 5/3, b = 1/2, d = 1/3), P0 = 20 I: the smallest
    # eigenvalue of 20 M^-1 is 20/lambda_max(M).  With c = cos q2, trace M = 2 + c and
    # det M = 4/9 - c^2/4, so lambda_max grows with c and is largest at c = 1:
    # (3 + sqrt(74)/3)/2 = 2.93372..., and lambda0 = 20/2.93372... = 6.81728...
    a, b, d = sp.Rational(5, 3), sp.Rational(1, 2), sp.Rational(1, 3)
    c = sp.cos(q2)
    M = sp.Matrix([[a + 2 * b * c, d + b * c], [d + b * c, d]])
    D = M.inv()
    true = 20 / ((3 + math.sqrt(74) / 3) / 2)
    got = min_eigenvalue(20 * D, {q2: (-3.2, 3.2)}, {}, what="P0 D(x)", tolerance=0.01)
    assert 0.99 * true <= got.lower <= true <= got.best * (1 + 1e-12) <= 1.01 * true
    assert abs(math.cos(got.best_at[q2]) - 1) < 1e-3        # found where cos q2 = 1


def test_a_matrix_that_loses_definiteness_names_the_point():
    with pytest.raises(NotPositive, match=r"P0 D\(x\) is not positive at x1 = 0: its smallest "
                                          r"eigenvalue is -0.3"):
        min_eigenvalue(sp.Matrix([[x1 - sp.Rational(3, 10), 0], [0, 1]]), {x1: (-1, 1)}, {},
                       what="P0 D(x)")
    # singular exactly at the centre: said, and not claimed negative
    D = sp.Matrix([[x1, 0], [0, 1]])
    with pytest.raises(NotPositive, match=r"comes within rounding of zero at x1 = 0: its "
                                          r"smallest eigenvalue is 0; D\(x\) is singular or "
                                          r"nearly so there"):
        min_eigenvalue(D, {x1: (-1, 1)}, {}, what="P0 D(x)", singular=D)


def test_a_non_symmetric_product_is_symmetrised():
    # M = [[2, 3], [-3, 2]]: its symmetric part is 2 I, so lambda0 = 2 although M has no real
    # eigenvalues
    got = min_eigenvalue(sp.Matrix([[2, 3 + 0 * x1], [-3, 2]]), {x1: (0, 1)}, {}, what="M")
    assert 0.99 * 2 <= got.lower <= 2 == got.best


def test_the_second_order_bound_never_exceeds_the_true_minimum_on_a_box():
    # S(x1, q2) = [[2 + sin(3 x1) q2, x1 q2], [x1 q2, 1 + x1^2]] on small and large boxes: the
    # Taylor bound of each box is at most the least eigenvalue sampled densely over it
    import itertools
    import numpy as np
    from dobc_sym.symbolic.eigen import _Taylor, _entries
    S = sp.Matrix([[2 + sp.sin(3 * x1) * q2, x1 * q2], [x1 * q2, 1 + x1 ** 2]])
    entries, xs = _entries(S), [q2, x1]
    taylor = _Taylor(entries, xs)
    f = sp.lambdify((q2, x1), S, "numpy")
    for (a, b), w in itertools.product([(-0.3, 0.2), (0.5, -0.7), (0.0, 0.0)], [0.05, 0.4, 1.0]):
        box = {q2: (a - w, a + w), x1: (b - w, b + w)}
        low = taylor.lower(entries, 2, box, {})
        grid = np.linspace(-w, w, 41)
        least = min(np.linalg.eigvalsh(np.array(f(a + s, b + t), dtype=float))[0]
                    for s in grid for t in grid)
        assert low <= least + 1e-12
        if w == 0.05:
            assert least - low < 0.02        # quadratic in the width: tight on small boxes
