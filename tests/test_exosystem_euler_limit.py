"""The certified Euler step limit scales with the frequency and stays tight (audit finding 2).

duffing with a harmonic disturbance model of ω and its constant mode (S = 3), bandwidth 5:
A = diag(0, [[0, ω], [−ω, 0]]), so e^{A t} = diag(1, [[cos ωt, sin ωt], [−sin ωt, cos ωt]]) and
Γ_A = ∫_0^t e^{Aτ} dτ = diag(t, [[sin ωt, 1 − cos ωt], [cos ωt − 1, sin ωt]]/ω), D = 1/m = 1.
The truth is scanned here from these closed forms (no matrix exponential): D is constant, so
the error obeys e_(k+1) = E e_k with one matrix E, and it contracts exactly when E's spectral
radius is below 1 (#25 item 4: the limit walks on in a norm made for each stretch of dt, no
longer in the continuous certificate's P alone, where it stopped at the first dt with
‖E‖_P = 1: 0.093 s at ω = 20 against the truth 0.129 s).  The walk took 150 s at ω = 50 (its slope bound grew as e^{‖A‖_P dt}) and
reported 3.5e-11 s at ω = 1e3, where the truth is 6.29e-5 s.
"""
import numpy as np
import pytest
import scipy.linalg

import dobc_sym
from dobc_sym.design import exo_discrete
from test_exosystem_numerics import _model


def _design(write_model, omega: str):
    return dobc_sym.derive(dobc_sym.load_model(write_model(_model(omega))))


def _error_matrices(design, omega: float, dts: np.ndarray) -> list:
    """E(dt) = e^{A dt} − K C Γ_A (D = 1) by the closed forms of the module docstring."""
    g = design.exosystem
    A = np.array(g.exo.A.evalf(17), dtype=float)
    assert np.array_equal(A, [[0, 0, 0], [0, 0, omega], [0, -omega, 0]])
    KC = np.array((g.K * g.exo.C).evalf(17), dtype=float)          # D = 1
    out = []
    for t in dts:
        c, s = np.cos(omega * t), np.sin(omega * t)
        E = np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
        G = np.array([[t, 0, 0], [0, s / omega, (1 - c) / omega], [0, (c - 1) / omega, s / omega]])
        out.append(E - KC @ G)
    return out


def _radii(design, omega: float, dts: np.ndarray) -> np.ndarray:
    return np.array([max(abs(np.linalg.eigvals(E))) for E in _error_matrices(design, omega, dts)])


@pytest.mark.parametrize("omega, truth", [("20", 0.0942), ("50", 0.0518), ("1e3", 6.29e-5)])
def test_the_euler_limit_is_certified_and_tight(write_model, omega, truth):
    """Below the limit E's spectral radius is below 1 and its powers die out; the limit lies
    within 2 % of the first dt where the radius reaches 1 (scanned: 0.0942 s at ω = 20,
    0.0518 s at ω = 50).  At ω = 1e3 the walk stays where the continuous certificate's P
    stops (6.29e-5 s; the radius reaches 1 only at 3.1e-3 s): certified, not tight there."""
    design = _design(write_model, omega)
    limit = exo_discrete.euler_limit(design)
    w = float(omega)
    below = np.concatenate([np.geomspace(limit * 1e-6, limit, 400), np.linspace(0, limit, 2001)[1:]])
    assert np.all(_radii(design, w, below) < 1)
    assert truth * 0.98 < limit < truth * 1.01
    if w < 1e3:
        above = np.linspace(limit, limit * 1.02, 201)
        assert np.any(_radii(design, w, above) >= 1)
    # the error itself dies out at the limit: e_(k+1) = E e_k over 20/(1 − ρ) samples
    E, = _error_matrices(design, w, np.array([limit]))
    k = int(20 / (1 - max(abs(np.linalg.eigvals(E)))))
    assert np.linalg.norm(np.linalg.matrix_power(E, k), 2) < 1e-3


def test_the_cost_does_not_grow_with_the_frequency(write_model, monkeypatch):
    """A few hundred exponentials at ω = 50 (the walk was stopped here after 5000: it took
    ~10^5, 150 s)."""
    calls = []
    real = scipy.linalg.expm

    def counted(X):
        calls.append(1)
        if len(calls) > 5000:
            raise AssertionError("more than 5000 matrix exponentials")
        return real(X)
    design = _design(write_model, "50")
    monkeypatch.setattr(scipy.linalg, "expm", counted)
    limit = exo_discrete.euler_limit(design)
    assert len(calls) < 2000 and limit > 0, len(calls)
