"""The registry's updates (:mod:`dobc_sym.design.discrete`) for a vector design (#14): q
disturbances, m inputs, the observer ż = −P0 D(x) (z + p) − P0 L_(f+g1 u) φ, ŵ = z + p.

Between the samples x_k (``previous``) and x_(k+1), with the input u_k held:

* ``lowpass`` (kind LOWPASS), the backward-Euler low-pass.  Along the plant
  dφ/dt = L_(f+g1 u) φ + D(x) w, so over the interval, with D̄ = (D(x_k) + D(x_(k+1)))/2 and
  the trapezoid for the drift, D̄·w̃ = (φ(x_(k+1)) − φ(x_k))/dt − (L(x_k) + L(x_(k+1)))/2
  defines the model-inverse estimate w̃, and with M = P0·D̄

      (I + dt·M) ŵ_(k+1) = ŵ_k + dt·M·w̃ = ŵ_k + P0·[φ(x_(k+1)) − φ(x_k) − dt (L(x_k) + L(x_(k+1)))/2],

  so neither D̄ nor anything else is inverted but I + dt·M.  For q = 1 this is
  ŵ_(k+1) = (ŵ_k + p0 [Δφ − dt·L̄]) / (1 + p0·n̄·dt): the scalar low-pass with its pole
  exp(−q) replaced by 1/(1 + q).  It contracts for every dt > 0 when λ0 > 0 (docs/vector.md,
  "sampled-time update"): ‖(I + dt·M)⁻¹‖₂ ≤ 1/(1 + dt·λ0).
* ``euler``, ``rk4`` (kind RUNGE_KUTTA): the method's tableau on the vector ż, x linear between
  the samples.  Their step limit for a vector design is ``disc_radius``·2λ0/ν² (λ0, ν the
  certified bounds of the design): :func:`vector_step_limit`.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..symbolic.graph import Graph, finish, substitute
from ..symbolic.lie import lie_derivative


@dataclass(frozen=True)
class VectorUpdate:
    """z_next and ŵ_next (tuples of q) over the states (the new sample), ``previous``, the
    design's z_symbol, its inputs, ``dt`` and the parameters with P0's entries.  For lowpass
    ``matrix`` (I + dt·M) and ``rhs`` give ŵ_next as the solution of matrix·ŵ_next = rhs (a
    numeric caller solves that; ``w_hat_next`` is the symbolic solution)."""

    method: str
    previous: tuple
    dt: sp.Symbol
    z_next: tuple
    w_hat_next: tuple
    matrix: sp.ImmutableMatrix | None = None
    rhs: sp.ImmutableMatrix | None = None


def drift_derivatives(design, graph: Graph) -> tuple:
    """L_(f+g1 u) φ_j for each output j: φ's rate along the plant without the disturbance."""
    system = design.system
    drift = [fi + sum((system.g1[i, k] * u for k, u in enumerate(system.inputs)), sp.S.Zero)
             for i, fi in enumerate(system.f)]
    return tuple(lie_derivative(phi, system.states, drift, graph)
                 for phi in design.output_derivative)


def vector_step_limit(design, method) -> float | None:
    """The largest dt for which ``method`` contracts the error of a vector design:
    ``disc_radius``·2λ0/ν² (None for a method stable for every dt).  For Euler (radius 1)
    ‖I − dt·M‖² ≤ 1 − 2 dt λ0 + dt² ν²; for a method whose stability region holds the disc
    D(−r, r), von Neumann's inequality applied to the contraction I − (dt/r)·M bounds its
    amplification by the maximum of |R| over that disc (docs/vector.md)."""
    if method.disc_radius is None:
        return None
    lam0, nu = float(design.lambda0), float(design.rate_max)
    return method.disc_radius * 2.0 * lam0 / nu ** 2


def _interpolated(states, prev, c) -> dict:
    if c == 0:
        return dict(zip(states, prev))
    if c == 1:
        return {}
    r = sp.Rational(c.numerator, c.denominator)
    return {x: xp + r * (x - xp) for x, xp in zip(states, prev)}


def vector_runge_kutta(design, method, prev, dt) -> VectorUpdate:
    """The tableau of ``method`` on the vector ż (each stage a q-vector)."""
    g = Graph()
    states = design.system.states
    z = list(design.z_symbol)
    tab = method.tableau
    stages: list[list] = []
    for c, row in zip(tab.c, tab.a):
        z_arg = [zi + sum((dt * sp.Rational(a.numerator, a.denominator) * k[i]
                           for a, k in zip(row, stages) if a), sp.S.Zero)
                 for i, zi in enumerate(z)]
        at = {**_interpolated(states, prev, c), **dict(zip(z, z_arg))}
        stages.append([substitute(e, at, g) for e in design.z_dot])
    z_next = tuple(finish(zi + dt / tab.den * sum(b * k[i] for b, k in zip(tab.b, stages)), g)
                   for i, zi in enumerate(z))
    w_hat_next = tuple(finish(zn + p, g) for zn, p in zip(z_next, design.p))
    return VectorUpdate(method.name, prev, dt, z_next, w_hat_next)


def vector_lowpass(design, method, prev, dt) -> VectorUpdate:
    """The backward-Euler low-pass of the module docstring."""
    g = Graph()
    at_prev = dict(zip(design.system.states, prev))
    q = len(design.z_symbol)
    P0 = sp.Matrix(design.p0_symbol)
    D = sp.Matrix(design.n)
    d_bar = (D.applyfunc(lambda e: substitute(e, at_prev, g)) + D) / 2
    phi = design.output_derivative
    lie = drift_derivatives(design, g)
    innovation = sp.Matrix([phi[j] - substitute(phi[j], at_prev, g)
                            - dt * (substitute(lie[j], at_prev, g) + lie[j]) / 2
                            for j in range(q)])
    w_hat_prev = sp.Matrix([z + substitute(p, at_prev, g)
                            for z, p in zip(design.z_symbol, design.p)])
    A = sp.ImmutableMatrix(sp.eye(q) + dt * P0 * d_bar)
    rhs = sp.ImmutableMatrix(w_hat_prev + P0 * innovation)
    w_hat_next = tuple(A.LUsolve(rhs))
    z_next = tuple(w - p for w, p in zip(w_hat_next, design.p))
    return VectorUpdate(method.name, prev, dt, z_next, w_hat_next, A, rhs)
