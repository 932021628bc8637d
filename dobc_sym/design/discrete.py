"""Sampled-time observer updates, as formulas every backend can print.

Between two measurements x_k (``previous``) and x_(k+1) (the new one), with the input u_k held
(zero-order hold), each method advances z_k to z_(k+1); ŵ_(k+1) = z_(k+1) + p(x_(k+1)).

* ``euler``: z_(k+1) = z_k + dt·ż(x_k, z_k, u_k) — faithful to (3), but with e = w − ŵ it gives
  e_(k+1) ≈ (1 − dt·p0·n) e_k: stable only for dt < 2/(|p0|·n_max).
* ``rk4``: classical Runge-Kutta on (3) with x interpolated linearly between the samples; its
  stability limit is larger (dt·|p0|·n < 2.78) but finite.
* ``lowpass``: stable for every dt > 0.  Along the plant, dŵ/dt = p0·n·(w − ŵ) (from 3 and 5),
  so ŵ is a first-order low-pass of w.  The samples give a model-inverse estimate of w over the
  interval, from φ = L_f^(ρ−1)h and dφ/dt = L_(f+g1u)φ + n·w:

      w̃ = [φ(x_(k+1)) − φ(x_k)] / (n̄·dt) − [D(x_k) + D(x_(k+1))] / (2 n̄),   D = L_(f+g1u)φ,

  n̄ = [n(x_k) + n(x_(k+1))]/2, and the low-pass with its exact pole a = exp(−p0·n̄·dt):

      ŵ_(k+1) = a·ŵ_k + (1 − a)·w̃.

  Error recursion: e_(k+1) = a·e_k + (w_(k+1) − w_k) + (1 − a)(w_k − w̃); |a| < 1 for every
  dt > 0 when sign(p0) = sign(n) (Remark 2).  For a ramp w = w0 + r·t, w̃ is the interval mean
  of w up to the quadrature error of D, so e → r·dt/(1 − a) − r·dt/2 → r/(p0·n), the continuous
  steady error (7), as dt → 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..errors import ModelError
from ..symbolic.graph import Graph, finish, substitute

METHODS = ("euler", "rk4", "lowpass")


@dataclass(frozen=True)
class Update:
    """z_next (and w_hat_next) over the symbols: states (new sample), ``previous`` (x_k),
    the design's z (z_k), the input (u_k), ``dt`` and the parameters with p0."""

    method: str
    previous: tuple          # symbols of x_k, one per state
    dt: sp.Symbol
    z_next: sp.Expr
    w_hat_next: sp.Expr


def previous_symbols(design) -> tuple:
    return tuple(sp.Dummy(f"{x.name}_prev", real=True) for x in design.system.states)


def observer_update(design, method: str) -> Update:
    """The update of ``method`` (one of :data:`METHODS`) for ``design``."""
    if method not in METHODS:
        raise ModelError(f"unknown discretization {method!r} (known: {', '.join(METHODS)})")
    g = Graph()
    states = design.system.states
    prev = previous_symbols(design)
    dt = sp.Dummy("dt", positive=True)
    z = design.z_symbol
    at_prev = dict(zip(states, prev))

    def rhs(xs: dict, zz: sp.Expr) -> sp.Expr:
        return substitute(design.z_dot, {**xs, z: zz}, g)

    if method == "euler":
        z_next = z + dt * rhs(at_prev, z)
    elif method == "rk4":
        mid = {x: (xp + x) / 2 for x, xp in zip(states, prev)}
        k1 = rhs(at_prev, z)
        k2 = rhs(mid, z + dt / 2 * k1)
        k3 = rhs(mid, z + dt / 2 * k2)
        k4 = rhs({}, z + dt * k3)
        z_next = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    else:
        phi, n, drift, p = (design.output_derivative, design.n, design.drift_derivative, design.p)
        n_bar = (substitute(n, at_prev, g) + n) / 2
        d_bar = (substitute(drift, at_prev, g) + drift) / 2
        w_tilde = (phi - substitute(phi, at_prev, g)) / (n_bar * dt) - d_bar / n_bar
        a = sp.exp(-design.p0_symbol * n_bar * dt)
        w_hat_prev = z + substitute(p, at_prev, g)
        w_hat_next = a * w_hat_prev + (1 - a) * w_tilde
        z_next = w_hat_next - p
    z_next = finish(z_next, g)
    w_hat_next = finish(substitute(design.w_hat, {z: z_next}, g), g)
    return Update(method, prev, dt, z_next, w_hat_next)
