"""The certified Euler step limit scales with the frequency and stays tight (audit finding 2).

duffing with a harmonic disturbance model of ω and its constant mode (S = 3), bandwidth 5:
A = diag(0, [[0, ω], [−ω, 0]]), so e^{A t} = diag(1, [[cos ωt, sin ωt], [−sin ωt, cos ωt]]) and
Γ_A = ∫_0^t e^{Aτ} dτ = diag(t, [[sin ωt, 1 − cos ωt], [cos ωt − 1, sin ωt]]/ω), D = 1/m = 1.
The truth is scanned here from these closed forms (no matrix exponential), in the spectral
norm of R E R⁻¹ with R = √P: ‖E‖_P < 1 below the limit, and the first dt where it reaches 1
lies just above.  The walk took 150 s at ω = 50 (its slope bound grew as e^{‖A‖_P dt}) and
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


def _true_norms(design, omega: float, dts: np.ndarray) -> np.ndarray:
    g = design.exosystem
    A = np.array(g.exo.A.evalf(17), dtype=float)
    assert np.array_equal(A, [[0, 0, 0], [0, 0, omega], [0, -omega, 0]])
    P = np.array(g.certificate.P.evalf(17), dtype=float)
    KC = np.array((g.K * g.exo.C).evalf(17), dtype=float)          # D = 1
    R = np.real(scipy.linalg.sqrtm(P))
    out = []
    for t in dts:
        c, s = np.cos(omega * t), np.sin(omega * t)
        E = np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
        G = np.array([[t, 0, 0], [0, s / omega, (1 - c) / omega], [0, (c - 1) / omega, s / omega]])
        out.append(np.linalg.norm(R @ (E - KC @ G) @ np.linalg.inv(R), 2))
    return np.array(out)


@pytest.mark.parametrize("omega", ["20", "50", "1e3"])
def test_the_euler_limit_is_certified_and_tight(write_model, omega):
    design = _design(write_model, omega)
    limit = exo_discrete.euler_limit(design)
    w = float(omega)
    below = np.concatenate([np.geomspace(limit * 1e-6, limit, 400), np.linspace(0, limit, 2001)[1:]])
    assert np.all(_true_norms(design, w, below) < 1)
    above = np.linspace(limit, limit * 1.001, 201)
    assert np.any(_true_norms(design, w, above) >= 1)      # within 0.1 % of the truth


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
