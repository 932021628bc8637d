"""Extreme numbers in an exosystem observer end in a correct design or a true one-line error
(audit finding 3).

The base is examples/duffing.toml with a harmonic disturbance model of one frequency ω (and its
constant mode, S = 3) and bandwidth 5: D = n = 1/m = 1 is constant and K is placed exactly, so
A − K D C has the poles −5, −5, −5 for every ω; its characteristic polynomial is
(s + 5)³ = s³ + 15 s² + 75 s + 125.  numpy's eigenvalues of that defective matrix put a pole
at +0.26 for ω = 7.27e-5 and the derive said "the estimate diverges", which was false.
"""
from fractions import Fraction as F

import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.design import exosystem as ex
from dobc_sym.errors import DerivationError


def _model(frequency: str, observer: str = "bandwidth = 5") -> str:
    text = (EXAMPLES / "duffing.toml").read_text()
    text = text.split("[simulation]")[0] if "[simulation]" in text else text
    text = "\n".join(line for line in text.splitlines()
                     if not line.startswith(("p0", "disturbance_rate", "bandwidth")))
    text = text.replace("[observer]", f"[observer]\n{observer}")
    return text + f"\n[disturbance_model]\nkind = \"harmonic\"\nfrequencies = [{frequency}]\n"


@pytest.fixture
def model(write_model):
    return lambda *args: write_model(_model(*args))


def test_routh_hurwitz_is_exact():
    assert ex.routh_hurwitz([F(1), F(15), F(75), F(125)])        # (s + 5)^3
    assert not ex.routh_hurwitz([F(1), F(1), F(1), F(1)])        # (s + 1)(s^2 + 1): ±j
    assert ex.routh_hurwitz([F(1), F(2), F(1), F(1)])            # a1 a2 = 2 > a0 a3 = 1
    assert not ex.routh_hurwitz([F(1), F(1), F(2), F(3)])        # a1 a2 = 2 < a0 a3 = 3
    assert not ex.routh_hurwitz([F(1), F(0), F(1)])              # s^2 + 1
    assert ex.routh_hurwitz([F(1), F(5)])                        # s + 5


@pytest.mark.parametrize("frequency", ["7.27e-5", "1e-6"])
def test_a_stable_placed_gain_is_never_called_divergent(model, frequency):
    system = dobc_sym.load_model(model(frequency))
    exo = ex.exosystem(system.disturbance_model, {})
    K = ex.design_gain(exo, sp.Matrix([[1]]), bandwidth=5)
    M = ex.error_matrix(exo, K, sp.Matrix([[1]]))
    assert ex.exact_poles(M) == [-5, -5, -5]
    lam = sp.Symbol("s")
    assert sp.expand(M.charpoly(lam).as_expr() - (lam + 5) ** 3) == 0
    with pytest.raises(DerivationError) as err:
        dobc_sym.derive(system)
    text = str(err.value)
    assert "diverges" not in text and "varies too much" not in text
    assert "stable (Routh-Hurwitz, exact; decay rate 5 1/s)" in text


@pytest.mark.parametrize("frequency, observer, why", [
    # det(sI − A + K C) = (s + 5)³: its constant term 125 = k ω², so an entry k = 125/ω²
    ("1e-300", "bandwidth = 5", "not certifiable in double precision: its largest entry is "
                                "1.25e+602"),
    ("1e4", "bandwidth = 5", "no Lyapunov matrix P could be certified"),   # was sqrt_kappa inf
    ("1e5", "bandwidth = 5", "no Lyapunov matrix P could be certified"),
    ("1e6", "bandwidth = 5", "no Lyapunov matrix P could be certified"),
    ("2", "bandwidth = 1e300", "not certifiable in double precision"),
    ("2", "poles = [-1e300, -6, -7]", "not certifiable in double precision"),
    ("2", "poles = [-1e-300, -6, -7]", "decay rate 1e-300 1/s"),
])
def test_extreme_numbers_are_one_line_errors(model, capsys, frequency, observer, why):
    from dobc_sym.cli import main
    path = model(frequency, observer)
    assert main(["derive", str(path), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and why in err, err
    assert "Warning" not in err
    assert "diverges" not in err and "varies too much" not in err and "internal" not in err
