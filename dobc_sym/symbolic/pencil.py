"""λ0 = min λ_min(sym K(x)) for K = N(x)/δ(x) with trigonometric-polynomial N and δ (an n-link
arm's P0·M⁻¹ written as P0·adj M / det M), certified on a well-conditioned congruent pencil.

K's own entries are ill-conditioned: a 3-link arm's P0·M⁻¹ has entries near 500 where its
smallest eigenvalue is 1.8, so any bound from entrywise enclosures (Weyl's inequality) needs them
to a relative 10⁻⁵.  With X = adj N (so N·X = det N·I, an identity of polynomials):

    s·δ·Xᵀ (sym K − t I) X = s·det N·sym X − t·s·δ·XᵀX =: A(x) − t B(x),    s = sign δ,

all in exact Fourier normal forms (:mod:`.fourier`; for K = P0·M⁻¹, X is a power of det M times
M·adj P0: the entries of A and B are of the size of M's).  Where A(x) − t B(x) ≻ 0, X is
non-singular (a null vector of X would give 0) and so λ_min(sym K(x)) > t by Sylvester's law of
inertia.  On a box, with A ∈ Ac ± RA and B ∈ Bc ± RB entrywise (natural ∩ centred double
enclosures, :mod:`.batch_eigen`), A − tB ≻ 0 holds where λ_min(Ac − t Bc) exceeds the row sums
of RA + |t|·RB and the rounding margin: the box's bound is the largest such t (bisection).
"""
from __future__ import annotations

from fractions import Fraction
from itertools import product
from typing import Mapping, Sequence

import numpy as np
import sympy as sp

from . import fourier as F
from .batch_sign import keeps_sign
from .interval_float import compile_exprs, up

_BISECTIONS = 40
_EIG_MARGIN = 1e-12


def _det(rows: list, cols: tuple, N, memo: dict) -> dict:
    """det of N's submatrix on ``rows`` × ``cols`` by expansion along its first row."""
    key = (tuple(rows), cols)
    if key in memo:
        return memo[key]
    if len(rows) == 1:
        got = N[rows[0]][cols[0]]
    else:
        got = {}
        for k, c in enumerate(cols):
            if N[rows[0]][c]:
                minor = _det(rows[1:], cols[:k] + cols[k + 1:], N, memo)
                term = F.mul(N[rows[0]][c], minor)
                got = F.add(got, F.scale(term, Fraction(-1) if k % 2 else Fraction(1)))
    memo[key] = got
    return got


def _adjugate(N) -> tuple[list, dict]:
    """(adj N, det N) in normal forms."""
    q = len(N)
    memo: dict = {}
    full = tuple(range(q))
    X = [[{} for _ in range(q)] for _ in range(q)]
    for i in range(q):
        for j in range(q):
            rows = [r for r in range(q) if r != j]
            cols = tuple(c for c in full if c != i)
            minor = _det(rows, cols, N, memo)
            X[i][j] = F.scale(minor, Fraction(-1) if (i + j) % 2 else Fraction(1))
    return X, _det(list(full), full, N, memo)


def _ratio(p: dict, q: dict) -> Fraction | None:
    """c with p = c·q (both non-zero normal forms), or None."""
    if p.keys() != q.keys():
        return None
    k = next(iter(q))
    c = p[k][0] / q[k][0] if q[k][0] else p[k][1] / q[k][1]
    return c if all(p[a] == (v[0] * c, v[1] * c) for a, v in q.items()) else None


def common_form(K: sp.Matrix, variables: Sequence[sp.Symbol], fixed: Mapping):
    """(N, δ) in normal forms with K = N/δ entrywise, or None when K's entries are not
    trigonometric-polynomial fractions over one denominator (up to constant factors)."""
    zero = tuple(0 for _ in variables)
    if K.rows < 2:
        return None                 # a 1×1 K is its own bound (bound_abs)
    parts, memo = [], {}
    try:
        for e in K:
            parts.append(tuple(F.normal_form(p, variables, fixed, memo) for p in F.fraction(e)))
    except (F.NotTrigonometric, sp.PolynomialError):
        return None
    delta = next((d for _, d in parts if set(d) != {zero}), None)
    if delta is None:
        return None
    N = []
    for n, d in parts:
        if set(d) == {zero}:                       # a constant denominator c: n·δ/c
            term = F.scale(F.mul(n, delta), 1 / d[zero][0]) if d[zero][1] == 0 else None
        else:
            c = _ratio(d, delta)
            term = None if c is None else F.scale(n, 1 / c)
        if term is None:
            return None
        N.append(term)
    q = K.rows
    return [N[i * q:(i + 1) * q] for i in range(q)], delta


def _reduced(forms: list, delta: dict, most: int) -> tuple[list, int]:
    """(forms/δ^k, k) for the largest k <= ``most`` that divides every form exactly."""
    k = 0
    while k < most:
        quotients = [F.divide(f, delta) for f in forms]
        if any(f is None for f in quotients):
            break
        forms, k = quotients, k + 1
    return forms, k


def _power(form: dict, e: int, variables) -> dict:
    out = {tuple(0 for _ in variables): (Fraction(1), Fraction(0))}
    for _ in range(e):
        out = F.mul(out, form)
    return out


def _factors(N: list, delta: dict):
    """(X̃, ρ, e): adj N = δ^k X̃ and det N = δ^j ρ with the largest powers that divide exactly
    (X̃ = M·adj P0 and ρ = det P0 for K = P0·M⁻¹ = P0·adj M/det M), e = j − 1 − k; then
    K·X̃ = δ^e ρ·I (N·adj N = det N·I)."""
    q = len(N)
    X, detN = _adjugate(N)
    flat, k = _reduced([X[i][j] for i in range(q) for j in range(q)], delta, max(q - 2, 0))
    (rho,), j = _reduced([detN], delta, q - 1)
    return [flat[i * q:(i + 1) * q] for i in range(q)], rho, j - 1 - k


def pencil(X: list, rho: dict, e: int, delta: dict, variables: Sequence[sp.Symbol],
           sign: int):
    """The upper triangles of A = δ^e ρ sym X̃ and B = X̃ᵀX̃ (for e < 0 both multiplied by
    s·δ^(−e) > 0, ``sign`` = s = sign δ over the box): X̃ᵀ (sym K − t I) X̃ = A − t B."""
    q = len(X)
    power = _power(delta, abs(e), variables)
    a_factor = F.mul(rho, power) if e >= 0 else F.scale(rho, Fraction(sign))
    b_factor = _power(delta, 0, variables) if e >= 0 else F.scale(power, Fraction(sign))
    A, B = [], []
    for i in range(q):
        for jj in range(i, q):
            sym = F.scale(F.add(X[i][jj], X[jj][i]), Fraction(1, 2))
            A.append((i, jj, F.as_expression(F.mul(a_factor, sym), variables)))
            gram: dict = {}
            for m in range(q):
                gram = F.add(gram, F.mul(X[m][i], X[m][jj]))
            B.append((i, jj, F.as_expression(F.mul(b_factor, gram), variables)))
    return A, B


def inverse_pencil(X: list, rho: dict, e: int, delta: dict, variables: Sequence[sp.Symbol]):
    """For a symmetric K ≻ 0: K⁻¹ = P/c with P = X̃·δ^(−e), c = ρ (e < 0) or P = X̃, c = ρ·δ^e,
    so K − tI ≻ 0 ⟺ I − t K⁻¹ ≻ 0 ⟺ |c|·I − t·s_c·P ≻ 0 (s_c = sign c): the pencil
    (A, B) = (|c|·I, s_c·P) is tight where K's smallest eigenvalue is (1 − t/λ_i(K) in each
    direction), far better conditioned than X̃ᵀ(K − tI)X̃ when K is.  Returns (c, the entries
    of P) as expressions; the caller certifies c's sign, K ≻ 0 at a point and det K ≠ 0 (the
    inertia is then constant over the box)."""
    q = len(X)
    scale = _power(delta, abs(e), variables)
    P = [[F.mul(X[i][j], scale) if e < 0 else X[i][j] for j in range(q)] for i in range(q)]
    c = rho if e < 0 else F.mul(rho, scale)
    return F.as_expression(c, variables), [(i, j, F.as_expression(P[i][j], variables))
                                           for i in range(q) for j in range(i, q)]


class _Linear:
    """The entries of a symmetric matrix function compiled with their gradients: on each box
    its value and gradient at the centre and the entrywise bound of the first-order remainder
    Σ_k |∂_k E(ξ) − ∂_k E(c)|·h_k (the mean value theorem, entry by entry)."""

    def __init__(self, entries, q: int, variables):
        self.index, self.q, self.d = [(i, j) for i, j, _ in entries], q, len(variables)
        exprs = [e for _, _, e in entries]
        self.program = compile_exprs(exprs + [sp.diff(e, x) for e in exprs for x in variables],
                                     variables, {})

    def expand(self, lo: np.ndarray, hi: np.ndarray):
        """(E(c), ∂_k E(c) as N×d×q×q, the remainder bound R) on each box (NaN: undefined)."""
        n, d, q, m = len(lo), self.d, self.q, len(self.index)
        mid = 0.5 * (lo + hi)
        h = np.maximum(mid - lo, hi - mid)
        over, at = self.program.evaluate(lo, hi), self.program.evaluate(mid, mid)
        c0, rem = np.zeros((n, q, q)), np.zeros((n, q, q))
        ck = np.zeros((n, d, q, q))
        for e, (i, j) in enumerate(self.index):
            value = 0.5 * (at[e][0] + at[e][1])
            r = at[e][1] - value
            for k in range(d):
                g = at[m + e * d + k]
                gm = 0.5 * (g[0] + g[1])
                box = over[m + e * d + k]
                r = r + np.maximum(box[1] - gm, gm - box[0]) * h[:, k]
                for a, b in {(i, j), (j, i)}:
                    ck[:, k, a, b] = gm
            for a, b in {(i, j), (j, i)}:
                c0[:, a, b], rem[:, a, b] = value, up(up(r) * (1 + 1e-12))
        return c0, ck, rem, h


def _corners(d: int) -> np.ndarray:
    return np.array(list(product((-1.0, 1.0), repeat=d))) if d else np.zeros((1, 0))


def holds(a, b, tau: np.ndarray) -> np.ndarray:
    """A(x) − τ B(x) ≻ 0 certified on each box, from ``a`` and ``b`` (:meth:`_Linear.expand`):
    λ_min of the linearised A − τB is concave in the offset, so its least value over the box is
    at a corner; Weyl's inequality takes off the row sums of the remainders and the rounding
    margin of the eigenvalues."""
    (a0, ak, ar, h), (b0, bk, br, _) = a, b
    t = tau[:, None, None]
    c0, ck = a0 - t * b0, ak - t[:, None] * bk
    spread = (ar + np.abs(t) * br).sum(axis=2).max(axis=1) * (1 + 1e-15 * a0.shape[1])
    least = np.full(len(a0), np.inf)
    offsets = _corners(h.shape[1])
    for corner in offsets:
        m = c0 + np.einsum("nk,nkij->nij", corner * h, ck)
        least = np.minimum(least, np.linalg.eigvalsh(np.nan_to_num(m))[:, 0])
    scale = np.abs(c0).max(axis=(1, 2)) + (np.abs(ck).max(axis=(2, 3)) * h).sum(axis=1) + 1.0
    margin = _EIG_MARGIN * scale * a0.shape[1]
    bad = np.isnan(a0).any(axis=(1, 2)) | np.isnan(b0).any(axis=(1, 2)) | np.isnan(spread)
    return ~bad & (least - spread - margin > 0)


def centre_values(a_val: np.ndarray, b_val: np.ndarray) -> np.ndarray:
    """λ_min of the pencil (A, B) at the box centres (−inf where B is not positive definite)."""
    out = np.full(len(a_val), -np.inf)
    good = np.all(np.isfinite(a_val), axis=(1, 2)) & np.all(np.isfinite(b_val), axis=(1, 2))
    safe = np.where(good[:, None, None], b_val, np.eye(b_val.shape[1]))
    good &= np.linalg.eigvalsh(safe)[:, 0] > 0
    if good.any():
        L = np.linalg.inv(np.linalg.cholesky(b_val[good]))
        out[good] = np.linalg.eigvalsh(L @ a_val[good] @ np.swapaxes(L, 1, 2))[:, 0]
    return out


def _positive_at(P: "_Linear", point: np.ndarray) -> bool:
    """P ≻ 0 certified at one point (its enclosure there, Weyl's inequality)."""
    c0, _, rem, _ = P.expand(point, point)
    margin = _EIG_MARGIN * (np.abs(c0).max() + 1.0) * c0.shape[1]
    return bool(np.linalg.eigvalsh(c0)[0, 0] - rem.sum(axis=2).max() - margin > 0)


def _pair(K: sp.Matrix, box: Mapping, fixed: Mapping, variables):
    """(A, B entries, their name in words) with λ_min(sym K(x)) > t ⟺ A(x) − t B(x) ≻ 0
    over the box, or None."""
    got = common_form(K, variables, fixed)
    if got is None:
        return None
    N, delta = got
    centre = {x: sp.Rational((float(lo) + float(hi)) / 2) for x, (lo, hi) in box.items()}
    delta_expr = F.as_expression(delta, variables)
    at = delta_expr.xreplace(centre)
    if at == 0 or not keeps_sign(delta_expr, box, {}):
        return None
    X, rho, e = _factors(N, delta)
    q = K.rows
    symmetric = all(N[i][j] == N[j][i] for i in range(q) for j in range(i))
    if symmetric:
        c, P = inverse_pencil(X, rho, e, delta, variables)
        s = 1 if c.xreplace(centre) > 0 else -1
        rho_expr = F.as_expression(rho, variables)
        B = [(i, j, s * p) for i, j, p in P]
        point = np.array([[float(v) for v in (centre[x] for x in variables)]])
        if keeps_sign(c, box, {}) and (rho_expr.is_number or keeps_sign(rho_expr, box, {})) \
                and _positive_at(_Linear(B, q, variables), point):
            return ([(i, j, s * c if i == j else sp.Integer(0)) for i, j, _ in P], B,
                    "the pencil |c|·I − t·s·P of K⁻¹ = P/c, K = P0·D symmetric")
    return (*pencil(X, rho, e, delta, variables, 1 if at > 0 else -1),
            "the congruent pencil adj(N)ᵀ·(sym K − t·I)·adj(N), K = P0·D = N/δ")


def pencil_bounds(K: sp.Matrix, box: Mapping, fixed: Mapping, tolerance: float):
    """(bounds, words): bounds(lo, hi, best) -> (lower bounds of λ_min(sym K) on each box, its
    values at the centres) through the pencil (A, B) of :func:`inverse_pencil` (K symmetric) or
    :func:`pencil`, for :func:`.batch_eigen.lambda_min`: a box is certified at
    τ = (1 − tolerance)·(the least centre value so far), the bound it gets (−inf: not certified,
    to be halved).  B ⪰ 0 on the box, so a box certified at τ stays so at any smaller τ.  None
    when K is not of the form N/δ or δ is not certified non-zero over the box."""
    variables = sorted(box, key=lambda s: s.name)
    got = _pair(K, box, fixed, variables)
    if got is None:
        return None
    parts = [_Linear(E, K.rows, variables) for E in got[:2]]

    def bounds(lo, hi, best):
        a, b = (p.expand(lo, hi) for p in parts)
        values = centre_values(a[0], b[0])
        tau = np.full(len(lo), (1 - tolerance) * min(best, float(np.min(values))))
        return np.where(holds(a, b, tau), tau, -np.inf), values
    return bounds, got[2]


__all__ = ["centre_values", "common_form", "holds", "inverse_pencil", "pencil", "pencil_bounds"]
