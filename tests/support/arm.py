"""The n-link planar arm of issue #25 item 1 as a model file (TOML text), shared by the tests and
the benchmarks (``bench/arm.py`` imports it as the chain benchmarks import ``support.chain``).

Uniform rods (mass 1 kg, length 1 m: centre of mass at 0.5 m, inertia 1/12 kg m² about it) in
the vertical plane, joint angles q1 (from the horizontal) and q_k relative to link k−1, torques
tau_k and unknown disturbance torques d_k on every joint, h = (q1, …, qn): ρ = (2, …, 2) and
D(x) = M(q)⁻¹, written out as the adjugate over det M (the style of examples/arm2_torques.toml).

With absolute angles θ_a = q1 + … + qa the kinetic energy is ½ Σ_ab H_ab θ̇_a θ̇_b cos(θ_a − θ_b),
    H_aa = I_a + m_a r_a² + l_a² Σ_{k>a} m_k,   H_ab = l_a (m_b r_b + l_b Σ_{k>b} m_k)  (a < b),
so M(q) = Sᵀ (H_ab cos(θ_a − θ_b)) S with S the lower triangle of ones (θ̇ = S q̇); the
potential is Σ_a G_a sin θ_a with G_a = g (m_a r_a + l_a Σ_{k>a} m_k); the velocity terms come
from M's Christoffel symbols.  For n = 2, M = [[a + 2b cos q2, d + b cos q2], [d + b cos q2, d]]
with a = H11 + H22 = 5/3, b = H12 = 1/2, d = H22 = 1/3 and (G1, G2) = (14.715, 4.905): the
example's numbers.
"""
from __future__ import annotations

import sympy as sp

MASS, LENGTH, GRAVITY = 1.0, 1.0, 9.81


def coefficients(n: int) -> tuple[dict, dict]:
    """H_ab (a <= b, 1-based keys) and G_a of n uniform rods, as exact rationals times g."""
    m, l = sp.Rational(1), sp.Rational(1)
    r, inertia = l / 2, m * l**2 / 12
    beyond = {a: m * (n - a) for a in range(1, n + 1)}          # Σ_{k>a} m_k
    H = {}
    for a in range(1, n + 1):
        H[a, a] = inertia + m * r**2 + l**2 * beyond[a]
        for b in range(a + 1, n + 1):
            H[a, b] = l * (m * r + l * beyond[b])
    G = {a: (m * r + l * beyond[a]) * sp.Float(GRAVITY) for a in range(1, n + 1)}
    return H, G


def mass_matrix(n: int, values: bool = False):
    """M(q) (sympy Matrix over the symbols q1..qn and the parameters h_ab; their values with
    ``values``), and the joint symbols."""
    q = sp.symbols(f"q1:{n + 1}", real=True)
    H, _ = coefficients(n)
    h = {k: (v if values else sp.Symbol(f"h{k[0]}{k[1]}", real=True)) for k, v in H.items()}
    inner = sp.zeros(n, n)
    for a in range(n):
        for b in range(n):
            lo, hi = min(a, b), max(a, b)
            inner[a, b] = h[lo + 1, hi + 1] * sp.cos(sum(q[lo + 1:hi + 1]))
    S = sp.Matrix(n, n, lambda i, j: 1 if j <= i else 0)
    return (S.T * inner * S).applyfunc(sp.expand), q


def _bias(n: int, M, q) -> list:
    """−(C(q, q̇) q̇ + G(q)) per joint: Christoffel symbols of M and the gravity torques."""
    qd = sp.symbols(" ".join(f"{s}d" for s in map(str, q)), real=True)
    qd = qd if isinstance(qd, tuple) else (qd,)
    theta = [sum(q[:a + 1]) for a in range(n)]
    grav = [sp.Symbol(f"G{a + 1}", real=True) for a in range(n)]
    V = sum(G * sp.sin(t) for G, t in zip(grav, theta))
    out = []
    for i in range(n):
        c = sum(sp.Rational(1, 2) * (M[i, j].diff(q[k]) + M[i, k].diff(q[j]) - M[j, k].diff(q[i]))
                * qd[j] * qd[k] for j in range(n) for k in range(n))
        out.append(sp.factor_terms(sp.expand(-(c + V.diff(q[i])))))
    return out


def _text(e) -> str:
    return sp.sstr(e, order="none")


def arm_toml(n: int, p0: float = 20.0) -> str:
    """The model file of the n-link arm: M's entries m_ij, det M (a Laplace expansion along the
    first row over the cofactors cof_ij of m_ij) and M⁻¹ = adj M / det M as ``[definitions]``."""
    M, q = mass_matrix(n)
    H, G = coefficients(n)
    qn = [str(s) for s in q]
    states = qn + [f"{s}d" for s in qn]
    m = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"m{min(i, j) + 1}{max(i, j) + 1}"))
    cof = sp.Matrix(n, n, lambda i, j: (-1) ** (i + j) * m.minor_submatrix(i, j).det())
    lines = [f"# The {n}-link planar arm of tests/support/arm.py (uniform 1 kg, 1 m rods, gravity).",
             f'name = "arm{n}_links"',
             f"states = {states!r}".replace("'", '"'),
             f"inputs = {[f'tau{k}' for k in range(1, n + 1)]!r}".replace("'", '"'),
             f"disturbances = {[f'd{k}' for k in range(1, n + 1)]!r}".replace("'", '"'),
             "", "[parameters]"]
    lines += [f"h{a}{b} = {float(v)!r}" for (a, b), v in sorted(H.items())]
    lines += [f"G{a} = {float(v)!r}" for a, v in sorted(G.items())]
    lines += ["", "[definitions]"]
    lines += [f'm{i + 1}{j + 1} = "{_text(M[i, j])}"' for i in range(n) for j in range(i, n)]
    lines += [f'cof{i + 1}{j + 1} = "{_text(sp.expand(cof[i, j]))}"'
              for i in range(n) for j in range(i, n)]
    lines.append('det = "' + " + ".join(f"m1{j + 1}*cof1{j + 1}" for j in range(n)) + '"')
    lines += [f'i{i + 1}{j + 1} = "cof{i + 1}{j + 1}/det"' for i in range(n) for j in range(i, n)]
    lines += [f'c{i + 1} = "{_text(e)}"' for i, e in enumerate(_bias(n, M, q))]
    inv = [[f"i{min(i, j) + 1}{max(i, j) + 1}" for j in range(n)] for i in range(n)]
    acc = [" + ".join(f"{inv[i][j]}*c{j + 1}" for j in range(n)) for i in range(n)]
    zero = [["0"] * n for _ in range(n)]
    g = "[" + ", ".join(_row(r) for r in zero + inv) + "]"
    P0 = [[p0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    lines += ["", "[dynamics]", "f = " + _row([f"{s}d" for s in qn] + acc),
              f"g1 = {g}", f"g2 = {g}", "h = " + _row(qn), "", "[observer]",
              f"P0 = {P0!r}",
              "disturbance_rate = 2.0", "", "[domain]"]
    lines += [f"{s} = [-3.2, 3.2]" for s in qn] + [f"{s}d = [-5.0, 5.0]" for s in qn]
    return "\n".join(lines) + "\n"


def _row(items) -> str:
    return "[" + ", ".join(f'"{t}"' for t in items) + "]"

