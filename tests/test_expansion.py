"""Issue 20, item 8 (b): sympy's expand/cancel/factor run only on expressions whose expansion
is bounded by the graph's cap (2 million terms); a [definitions] squaring chain 40 deep,
(x1 + x2)^(2^39), stops at once with a one-line error instead of taking 8.9 GB."""
import time

import pytest
import sympy as sp

from dobc_sym.cli import main
from dobc_sym.symbolic.expansion import MAX_TERMS, expanded_terms, require_expandable
from dobc_sym.symbolic.graph import GraphTooLarge
from test_numbers import VECTOR

x, y, z = sp.symbols("x y z", real=True)


@pytest.mark.parametrize("expr, terms", [
    (x, 1),
    (x + y, 2),
    ((x + y) ** 3, 4),                     # x³ + 3x²y + 3xy² + y³
    ((x + y + z) ** 2, 6),                 # C(4, 2): x², y², z², xy, xz, yz
    (sp.Mul(x + y, x + z, evaluate=False), 4),   # an upper bound: 2·2
    ((x + y) ** -2, 3),                    # the denominator x² + 2xy + y²
    (sp.sin((x + y) ** 2) + x, 1 + 1 + 3),  # sin(…) and x at the top, 3 terms inside sin
])
def test_expanded_terms_by_hand(expr, terms):
    assert expanded_terms([expr]) == terms


def test_a_power_of_a_sum_with_a_huge_exponent_is_refused():
    e = (x + y) ** (2 ** 39)               # 2^39 + 1 terms
    assert expanded_terms([e]) == MAX_TERMS + 1
    with pytest.raises(GraphTooLarge, match="more than 2,000,000 terms"):
        require_expandable([e], "a stage")
    xs, ys = sp.symbols("p:1000"), sp.symbols("q:2000")
    require_expandable([sp.Mul(sp.Add(*xs), sp.Add(*ys))])   # exactly MAX_TERMS terms: allowed


@pytest.mark.parametrize("n, size", [
    (2 ** 12, 2 ** 12 + 1),                # coefficients below 2^4096: 1 kB each at most
    (2 ** 16, (2 ** 16 + 1) * 9),          # C(2^16, k) < 2^(2^16): 8 kB more per term
    (2 ** 17, MAX_TERMS + 1),              # 2^17 + 1 terms of 16 kB more: 2.2 million
])
def test_large_binomial_coefficients_count(n, size):
    """(x + y)^n has only n + 1 terms but coefficients of up to n bits (C(n, n/2) ~ 2^n/√n):
    (x + y)^(2^18) multiplied out is 262145 terms and 8.6 GB of integers (issue 20 item 8(b),
    the 15.5 GB of a squaring chain 20 deep)."""
    assert expanded_terms([(x + y) ** n]) == size
    if size > MAX_TERMS:
        with pytest.raises(GraphTooLarge, match="more than 2,000,000 terms"):
            require_expandable([(x + y) ** n], "a stage")


# test_numbers' vector plant (D constant), its third state driven by e_depth = (x1 + x2)^(2^depth)
SQUARES_OBSERVER = """P0 = [[10.0, 0.0], [0.0, 10.0]]
disturbance_rate = 1.0
[controller]
kind = "feedback_linearization"
poles = [-5, -5]
"""


def _squares(depth: int) -> str:
    definitions = "\n".join(['[definitions]', 'e0 = "x1 + x2"',
                             *(f'e{k} = "e{k - 1}*e{k - 1}"' for k in range(1, depth + 1))])
    text = VECTOR.replace("[dynamics]", definitions + "\n[dynamics]")
    return text.replace('"-a*x1 + b*x3*x4"', f'"-a*x1 + b*x3*x4 + e{depth}"') + SQUARES_OBSERVER


@pytest.mark.parametrize("depth", [18, 20, 40])
def test_a_squaring_chain_of_definitions_fails_fast(write_model, capsys, depth):
    """40 deep was 8.9 GB and no end in sight; 20 deep 15.5 GB and the 60 s budget, 18 deep
    3.4 GB in 20 s: few terms, (x1 + x2)^(2^18) has 2^18 + 1, but 2^18-bit coefficients."""
    path = write_model(_squares(depth))
    start = time.monotonic()
    assert main(["derive", str(path)]) == 2
    assert time.monotonic() - start < 30
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "solving A(x) alpha = v - b: multiplying the expressions out could give more than " \
           "2,000,000 terms" in err


def test_a_short_squaring_chain_still_derives(write_model, capsys):
    # (x1 + x2)^8: alpha has 9 terms from it, well inside the bound
    assert main(["derive", str(write_model(_squares(3)))]) == 0
