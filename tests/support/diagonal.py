"""q decoupled channels x_i' = -x_i - x_i³ + u_i + w_i, h_i = x_i, α_i = -x_i over the box
|x_i| ≤ 1: a vector model of any size, for tests of what grows with the number of inputs and
disturbances (names, wrapped tests)."""
from __future__ import annotations

import sympy as sp

import dobc_sym


def diagonal_system(q: int, p0=None) -> dobc_sym.ControlAffineSystem:
    """The q-channel model with observer gain ``p0`` (default 2·I)."""
    x = sp.symbols(f"x1:{q + 1}")
    return dobc_sym.ControlAffineSystem(
        name=f"diag{q}", states=list(x), inputs=list(sp.symbols(f"u1:{q + 1}")),
        disturbances=list(sp.symbols(f"w1:{q + 1}")), f=[-v - v**3 for v in x],
        g1=sp.eye(q), g2=sp.eye(q), h=list(x), p0=2 * sp.eye(q) if p0 is None else p0,
        alpha=[-v for v in x], domain={v: (-1, 1) for v in x})
