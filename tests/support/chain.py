"""The chain benchmark of the derivation-core issue, shared by the benchmarks.

States x1..xn, ẋi = x(i+1) + sin(xi)·x(i−1) (x0 ≡ 1), ẋn = −Σ xi³ + u + w, h = x1: ρ = n.
"""
import sympy as sp

import dobc_sym


def chain_system(n: int) -> dobc_sym.ControlAffineSystem:
    xs = sp.symbols(f"x1:{n + 1}", real=True)
    f = []
    for i in range(n - 1):
        prev = xs[i - 1] if i > 0 else sp.Integer(1)
        f.append(xs[i + 1] + sp.sin(xs[i]) * prev)
    f.append(-sum(x**3 for x in xs))
    unit = [sp.Integer(0)] * (n - 1) + [sp.Integer(1)]
    return dobc_sym.ControlAffineSystem(states=xs, f=f, g1=unit, g2=unit, h=xs[0], p0=2.0,
                                        name=f"chain{n}")
