"""The sampled updates of an exosystem observer (#22 item 4, dobc_sym.design.exo_discrete):
the exact transition, the low-pass stable for every dt, euler with the exosystem kept exact and
its certified step limit.

duffing_harmonic.toml: ω = 2, A = [[0, 2], [-2, 0]], C = [1, 0], n = 1/m = 1, poles −5, −5, so
K = [10, 21/2] (tests/test_exosystem_design.py).  With w = 10 sin 2t the continuous observer's
error is w − ŵ = 20 t e^{−5t} (tests/test_exosystem_sampled.py).
"""
import math
import warnings

import numpy as np
import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.design import exo_discrete
from dobc_sym.design.discrete import discretization, observer_update
from dobc_sym.design.exosystem import transition
from dobc_sym.sim.sampled import EulerStepWarning
from test_exosystem_design import harmonic, ramp  # noqa: F401 (the derived examples)

DT = sp.Symbol("dt", positive=True)


def test_the_harmonic_transition_is_the_rotation(harmonic):
    # ξ̇ = [[0, 2], [-2, 0]] ξ: ξ1 = a cos 2t + b sin 2t, ξ2 = -a sin 2t + b cos 2t, so
    # e^{A dt} = [[cos 2dt, sin 2dt], [-sin 2dt, cos 2dt]] and its integral from 0 to dt is
    # [[sin 2dt, 1 - cos 2dt], [cos 2dt - 1, sin 2dt]]/2
    exo = harmonic.exosystem.exo
    c, s = sp.cos(2 * DT), sp.sin(2 * DT)
    assert sp.Matrix(transition(exo, DT)) == sp.Matrix([[c, s], [-s, c]])
    gamma = exo_discrete.transition_integral(exo, DT)
    assert sp.simplify(gamma - sp.Matrix([[s, 1 - c], [c - 1, s]]) / 2) == sp.zeros(2, 2)


def test_the_ramp_transition_is_a_polynomial_in_dt(ramp):
    # A = [[0, 1], [0, 0]] (ξ1 = w, ξ2 = its rate): e^{A dt} = I + A dt, Γ_A = I dt + A dt²/2
    exo = ramp.exosystem.exo
    assert sp.Matrix(transition(exo, DT)) == sp.Matrix([[1, DT], [0, 1]])
    assert exo_discrete.transition_integral(exo, DT) == sp.Matrix([[DT, DT ** 2 / 2], [0, DT]])


def test_euler_keeps_an_estimate_in_the_class_exact(harmonic):
    # Plant at rest (x = x_prev = 0, u = 0: Δφ = 0, a = 0) and ξ̂_k = z_k (p = K x2 = 0): the
    # update is ξ̂_(k+1) = e^{A dt} ξ̂_k − K n C Γ_A ξ̂_k; at dt = π/4 (2 dt = π/2) with z = (1, 0):
    # e^{A dt} z = (0, -1), C Γ_A z = sin(π/2)/2 = 1/2, so ξ̂ = (0, -1) − (10, 21/2)/2
    d = harmonic
    upd = observer_update(d, "euler")
    states = d.system.states
    at = {**{x: 0 for x in (*states, *upd.previous, *d.system.inputs)},
          d.z_symbol[0]: 1, d.z_symbol[1]: 0, upd.dt: sp.pi / 4,
          **dict(zip(d.param_symbols, [sp.nsimplify(v) for v in d.default_params()]))}
    got = [sp.simplify(e.xreplace(at)) for e in upd.z_next]
    assert got == [-5, -1 - sp.Rational(21, 4)]


def _first_order(design, method: str) -> list[float]:
    """|(w − ŵ)(1) − 20 e^{-5}| at dt = 0.01 and 0.005 (the continuous observer by hand)."""
    exact = 20 * math.exp(-5)
    out = []
    for dt in (0.01, 0.005):
        run = dobc_sym.simulate_sampled(design, dt, method, t_final=1.0)
        k = int(round(1 / dt))
        out.append(abs(float(np.ravel(run.w)[k] - np.ravel(run.w_hat)[k]) - exact))
    return out


def test_lowpass_agrees_with_the_continuous_observer_to_first_order(harmonic):
    gaps = _first_order(harmonic, "lowpass")
    assert 1.8 < gaps[0] / gaps[1] < 2.5           # halving dt halves the error
    assert gaps[0] < 0.05                           # O(ω dt) of an amplitude of 10


def test_lowpass_is_bounded_far_above_the_euler_limit(harmonic):
    # at dt = 0.5 (2.5 times the certified euler limit below) euler diverges and says so;
    # the low-pass contracts, ‖e^{M dt}‖_P ≤ e^{-λ0 dt}, and the estimate stays bounded by
    # the disturbance's amplitude (10) while the loop stays at rest-size
    with pytest.warns(EulerStepWarning, match="certified to contract only for dt < 0.19"):
        with pytest.raises(dobc_sym.DerivationError, match="diverged"):
            dobc_sym.simulate_sampled(harmonic, 0.5, "euler", t_final=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", EulerStepWarning)
        run = dobc_sym.simulate_sampled(harmonic, 0.5, "lowpass", t_final=20.0)
    assert np.max(np.abs(run.w_hat)) < 10 and np.all(np.isfinite(run.x))


def _euler_error_matrix(dt: float) -> np.ndarray:
    """E = e^{A dt} − n K C Γ_A by the closed forms above (n = 1, K = [10, 21/2])."""
    c, s = math.cos(2 * dt), math.sin(2 * dt)
    gamma = np.array([[s, 1 - c], [c - 1, s]]) / 2
    return np.array([[c, s], [-s, c]]) - np.array([[10.0], [10.5]]) @ gamma[:1]


def _p_norm(P, E) -> float:
    """‖E‖_P = √λ_max(Eᵀ P E, P), by the Cholesky factor P = LLᵀ: ‖Lᵀ E L⁻ᵀ‖₂."""
    L = np.linalg.cholesky(P)
    return float(np.linalg.norm(L.T @ E @ np.linalg.inv(L.T), 2))


def test_the_euler_limit_is_a_contraction_below_it(harmonic):
    limit, why = exo_discrete.step_limit(harmonic, discretization("euler"))
    # n is constant, so the error obeys e_(k+1) = E e_k with one matrix: it contracts exactly
    # while E's spectral radius is below 1; a grid of 400 points by the closed form
    assert all(max(abs(np.linalg.eigvals(_euler_error_matrix(t)))) < 1
               for t in np.linspace(1e-4, limit, 400))
    # and the error dies out at the limit itself (over 20/(1 − ρ) samples)
    E = _euler_error_matrix(limit)
    k = int(20 / (1 - max(abs(np.linalg.eigvals(E)))))
    assert np.linalg.norm(np.linalg.matrix_power(E, k), 2) < 1e-3
    # it is within 1 % of the truth (#25 item 4): the radius reaches 1 between 0.197 and 0.198
    # (1.034 at dt = 0.2), so the estimate diverges there
    assert max(abs(np.linalg.eigvals(_euler_error_matrix(0.198)))) > 1
    assert max(abs(np.linalg.eigvals(_euler_error_matrix(0.2)))) > 1
    assert 0.196 < limit < 0.198 and "certified range" in why
    with pytest.warns(EulerStepWarning):
        dobc_sym.simulate_sampled(harmonic, limit * 1.01, "euler", t_final=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", EulerStepWarning)
        dobc_sym.simulate_sampled(harmonic, limit * 0.99, "euler", t_final=1.0)


def _rk4(X: np.ndarray) -> np.ndarray:
    """R(X) = I + X + X²/2 + X³/6 + X⁴/24, the classic RK4 step of ė = M e, X = dt M."""
    I = np.eye(len(X))
    return I + X @ (I + X @ (I + X @ (I + X / 4) / 3) / 2)


def test_lowpass_has_no_limit_and_rk4_contracts_below_its_limit(harmonic):
    from scipy.linalg import solve_discrete_lyapunov
    assert exo_discrete.step_limit(harmonic, discretization("lowpass"))[0] is None
    limit, why = exo_discrete.step_limit(harmonic, discretization("rk4"))
    # M = A − K n C with n = 1/m = 1, K = [10, 21/2], C = [1, 0], A = [[0, 2], [−2, 0]]:
    # trace −10, determinant 25, the double pole −5.  RK4's exact limit on it is where −5 dt
    # leaves its stability region on the real axis, 2.785293/5 = 0.5571 s; the disc D(−r, r),
    # r = 1.39, holds −5 dt up to 1.39·2/5 = 0.556 s (#25 item 4: the certificate's P alone
    # gave 0.118 s)
    M = np.array([[-10.0, 2.0], [-12.5, 0.0]])
    assert 0.55 < limit < 0.556 and "von Neumann" in why
    # the norm of the proof, built here: h = limit/r puts I + h M's double eigenvalue 1 − 5h
    # inside the unit disc; with P from the discrete Lyapunov equation Tᵀ P T − P = −I,
    # ‖T‖_P < 1, so every step R(dt M), dt ≤ limit, is a P-norm contraction (von Neumann)
    T = np.eye(2) + limit / 1.39 * M
    P = solve_discrete_lyapunov(T.T, np.eye(2))
    assert _p_norm(P, T) < 1
    for dt in np.linspace(1e-3, limit, 50):
        assert _p_norm(P, _rk4(dt * M)) <= 1 + 1e-12
    assert np.linalg.norm(np.linalg.matrix_power(_rk4(limit * M), 3000), 2) < 1e-3
    # the continuous certificate's P is not that norm: at dt = 0.5 one step grows the error in
    # it (M is not normal) while the step's spectral radius is below 1
    P0 = np.array(harmonic.exosystem.certificate.P.evalf(17), dtype=float)
    assert max(abs(np.linalg.eigvals(_rk4(0.5 * M)))) < 1 < _p_norm(P0, _rk4(0.5 * M))


def test_derive_json_states_each_discretizations_region(harmonic):
    """``sampled_step_limits``: the region of each sampled update, as the C flags it (#22 item
    4): lowpass every dt (null), rk4 the P-norm limit of the test above, euler the certified
    0.15–0.2 of the test above; ``max_euler_step`` keeps forward Euler on ė = M e: 2·5/25."""
    data = harmonic.to_dict()
    limits = data["sampled_step_limits"]
    assert sorted(limits) == ["euler", "lowpass", "rk4"]
    assert limits["lowpass"]["dt_max"] is None
    assert limits["rk4"]["dt_max"] == pytest.approx(
        exo_discrete.step_limit(harmonic, discretization("rk4"))[0])
    assert 0.15 < limits["euler"]["dt_max"] < 0.2
    assert data["max_euler_step"] == pytest.approx(0.4)


def test_the_step_limits_are_computed_once_per_design(monkeypatch):
    """The certified euler limit (a bisection and a norm walk) is computed once per design
    (#21): derive's JSON and text, the report, the C and the sampled simulation all state it
    and read one memo; a second design of the same model computes its own, the same value."""
    calls = []
    real = exo_discrete.euler_limit
    monkeypatch.setattr(exo_discrete, "euler_limit", lambda d: calls.append(d) or real(d))
    model = dobc_sym.load_model(EXAMPLES / "duffing_harmonic.toml")
    first = dobc_sym.derive(model)
    json_limit = first.to_dict()["sampled_step_limits"]["euler"]["dt_max"]
    assert "sampled euler stable for dt" in first.to_text()
    assert "largest dt, forward Euler" in dobc_sym.report(first, "md", simulation=False)
    for method in ("euler", "rk4", "lowpass"):
        dobc_sym.generate(first, "c", discretization=method)
    with pytest.warns(EulerStepWarning):
        dobc_sym.simulate_sampled(first, 0.2, "euler", t_final=0.4)
    assert calls == [first]
    second = dobc_sym.derive(model)
    assert second.to_dict()["sampled_step_limits"]["euler"]["dt_max"] == json_limit
    assert calls == [first, second]
    assert 0.15 < json_limit < 0.2          # the certified 0.19 s of the tests above
