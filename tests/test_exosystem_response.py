"""The report's panel of an exosystem observer's frequency response (#22 item 3).

Duffing with the harmonic model at ω = 2 (no constant mode) and both poles at −5:
S(s) = 1 − Ŵ/W = (s² + 4)/(s + 5)² (tests/test_exosystem_design.py), so by hand
|S(j1)| = 3/|5 + j|² = 3/26, |S(0)| = 4/25, |S(j2)| = 0 and |S(jω)| → 1 as ω → ∞.
"""
import numpy as np
import pytest

pytest.importorskip("matplotlib")

from dobc_sym.plot import figure
from dobc_sym.reporting import exo_section
from test_exosystem_design import harmonic  # noqa: F401 (the derived example)


def test_the_curve_is_the_hand_computed_sensitivity(harmonic):
    omega, rows, modes = exo_section.response_curve(harmonic, points=2001)
    assert modes == [2.0] and rows.shape == (1, 2001)
    # the grid: a tenth of the slowest scale (ω = 2) to ten times the fastest (|pole| = 5)
    assert omega[0] == pytest.approx(0.2) and omega[-1] == pytest.approx(50.0)
    exact = np.abs(((1j * omega) ** 2 + 4) / (1j * omega + 5) ** 2)
    assert np.max(np.abs(rows[0] - exact)) < 1e-12
    # at the grid point nearest ω = 1 the hand value (4 − ω²)/(25 + ω²) (3/26 at ω = 1)
    i = np.argmin(np.abs(omega - 1.0))
    assert abs(omega[i] - 1) < 0.01 and rows[0][i] == pytest.approx(3 / 26, rel=0.02)
    assert np.min(rows[0]) < 1e-2 and rows[0][-1] == pytest.approx(1, abs=0.05)


def test_the_figure_ends_with_the_response_panel(harmonic):
    import dobc_sym
    result = dobc_sym.simulate(harmonic, t_final=1.0)
    fig = figure(result, response=exo_section.response_curve(harmonic))
    titles = [ax.get_title() for ax in fig.get_axes()]
    assert titles[-1] == "Frequency response of the estimate: S(s) = 1 − Ŵ/W"
    plain = figure(result)
    assert len(fig.get_axes()) == len(plain.get_axes()) + 1


def test_no_curve_without_a_constant_n():
    # today's bounded-rate observer has no exosystem: no panel
    import dobc_sym
    from conftest import EXAMPLES
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    assert exo_section.response_curve(d) is None
