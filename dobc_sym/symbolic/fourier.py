"""The Fourier normal form of a trigonometric polynomial, in exact rational arithmetic.

A mass matrix's determinant or cofactor is a polynomial in sin and cos of integer combinations
of the joint angles, written as products of sums (det M = m11·cof11 + …): its terms are 10–100
times larger than its value, and interval arithmetic on that form overestimates by as much (a
4-link arm's det M ∈ [0.075, 1.16] needs millions of boxes).  Multiplied out with
cos u = (e^{iu} + e^{−iu})/2 and sin u = (e^{iu} − e^{−iu})/(2i), the same function is
c_0 + Σ_a (2 Re c_a cos(a·x) − 2 Im c_a sin(a·x)) over a few frequency vectors a, whose
coefficients are no larger than the function itself: its enclosures are tight.  Every step is
exact (Python's Fraction on the parameters' exact binary values), so the normal form is the same
function, not an approximation of it.
"""
from __future__ import annotations

from fractions import Fraction
from typing import Mapping, Sequence

import sympy as sp

from .. import functions

#: the most terms a normal form may hold (beyond it the caller keeps the expression)
MAX_TERMS = 20_000

_Coeff = tuple  # (real, imaginary) Fractions


class NotTrigonometric(Exception):
    """The expression is not a trigonometric polynomial of the variables (or too large)."""


def scale(p: dict, c: Fraction) -> dict:
    """c·p for a rational c."""
    return {k: (v[0] * c, v[1] * c) for k, v in p.items()} if c else {}


def _cmul(a: _Coeff, b: _Coeff) -> _Coeff:
    return a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]


def add(p: dict, q: dict) -> dict:
    out = dict(p)
    for k, v in q.items():
        w = out.get(k)
        s = v if w is None else (w[0] + v[0], w[1] + v[1])
        if s[0] or s[1]:
            out[k] = s
        else:
            out.pop(k, None)
    return out


def _real(p: dict) -> bool:
    return all(not v[1] for v in p.values())


def mul(p: dict, q: dict) -> dict:
    if len(p) * len(q) > 50 * MAX_TERMS:
        raise NotTrigonometric("too many terms")
    zero = Fraction(0)
    out: dict = {}
    if _real(p) and _real(q):               # cos-only forms: one product per pair of terms
        for ka, va in p.items():
            a = va[0]
            for kb, vb in q.items():
                k = tuple(x + y for x, y in zip(ka, kb))
                out[k] = out.get(k, zero) + a * vb[0]
        out = {k: (v, zero) for k, v in out.items() if v}
    else:
        for ka, va in p.items():
            for kb, vb in q.items():
                k = tuple(x + y for x, y in zip(ka, kb))
                c = _cmul(va, vb)
                w = out.get(k)
                out[k] = c if w is None else (w[0] + c[0], w[1] + c[1])
        out = {k: v for k, v in out.items() if v[0] or v[1]}
    if len(out) > MAX_TERMS:
        raise NotTrigonometric("too many terms")
    return out


def divide(p: dict, d: dict) -> dict | None:
    """p/d when it is again a trigonometric polynomial (exact division of Laurent polynomials
    in z_k = e^{i x_k}: sympy's sparse polynomials over the Gaussian rationals), else None."""
    from sympy.polys.domains import QQ, QQ_I
    from sympy.polys.rings import ring
    if not d or not p:
        return None if not d else {}
    n = len(next(iter(d)))
    low = [min(min(k[v] for k in d), min(k[v] for k in p)) for v in range(n)]
    width = [max(k[v] for k in d) - min(k[v] for k in d) for v in range(n)]
    R = ring([f"z{v}" for v in range(max(n, 1))], QQ_I)[0]

    def poly(form, shift):
        return R.from_dict({tuple(k[v] - low[v] + shift[v] for v in range(n)) or (0,):
                            QQ_I(QQ(c[0].numerator, c[0].denominator),
                                 QQ(c[1].numerator, c[1].denominator))
                            for k, c in form.items()})
    quotient, remainder = poly(p, width).div(poly(d, [0] * n))
    if remainder:
        return None
    out = {}
    for k, c in quotient.items():
        out[tuple(k[v] - width[v] for v in range(n))] = (
            Fraction(int(c.x.numerator), int(c.x.denominator)),
            Fraction(int(c.y.numerator), int(c.y.denominator)))
    return out


def _frequency(arg: sp.Expr, variables: Sequence[sp.Symbol]) -> tuple:
    """The integer vector a with arg = a·x, or NotTrigonometric."""
    poly = sp.Poly(arg, *variables) if arg.free_symbols <= set(variables) else None
    if poly is None or poly.total_degree() > 1 or poly.coeff_monomial(1) != 0:
        raise NotTrigonometric(f"argument {arg}")
    a = tuple(poly.coeff_monomial(x) for x in variables)
    if not all(c.is_Integer for c in a):
        raise NotTrigonometric(f"argument {arg}")
    return tuple(int(c) for c in a)


def _number(v) -> Fraction:
    if isinstance(v, sp.Basic):
        if not (v.is_Rational or v.is_Float):
            raise NotTrigonometric(f"constant {v}")
        r = sp.Rational(v)
        return Fraction(int(r.p), int(r.q))
    return Fraction(v)


def normal_form(expr: sp.Expr, variables: Sequence[sp.Symbol],
                fixed: Mapping[sp.Symbol, object], memo: dict | None = None) -> dict:
    """{frequency vector: (Re, Im) coefficient} of ``expr`` = Σ_a c_a e^{i a·x}, the ``fixed``
    symbols at their exact values; NotTrigonometric when ``expr`` is not such a polynomial.
    ``memo`` (node -> form) may be shared between calls over the same variables and values."""
    zero = tuple(0 for _ in variables)
    memo = {} if memo is None else memo

    def walk(e) -> dict:
        if e in memo:
            return memo[e]
        if e.is_Number or (e.is_Symbol and e in fixed):
            c = _number(e if e.is_Number else fixed[e])
            got = {zero: (c, Fraction(0))} if c else {}
        elif e.is_Add:
            got = {}
            for a in e.args:
                got = add(got, walk(a))
        elif e.is_Mul:
            got = {zero: (Fraction(1), Fraction(0))}
            for a in e.args:
                got = mul(got, walk(a))
        elif e.is_Pow and e.args[1].is_Integer and e.args[1] >= 0:
            got, base = {zero: (Fraction(1), Fraction(0))}, walk(e.args[0])
            for _ in range(int(e.args[1])):
                got = mul(got, base)
        elif (spec := functions.of(e)) is not None and spec.name in ("sin", "cos"):
            a = _frequency(e.args[0], variables)
            minus = tuple(-k for k in a)
            half = Fraction(1, 2)
            if spec.name == "cos":
                got = add({a: (half, Fraction(0))}, {minus: (half, Fraction(0))})
            else:
                got = add({a: (Fraction(0), -half)}, {minus: (Fraction(0), half)})
        else:
            raise NotTrigonometric(type(e).__name__)
        memo[e] = got
        return got

    return walk(expr)


def fraction(e: sp.Expr) -> tuple:
    """(numerator, denominator) of ``e``: sympy's ``fraction`` of a product (P0·adj M/det M),
    ``together`` first only where a sum holds fractions."""
    n, d = sp.fraction(e)
    if any(p.is_Pow and p.exp.is_negative for p in sp.preorder_traversal(n)):
        n, d = sp.fraction(sp.together(e))
    return n, d


def as_expression(form: dict, variables: Sequence[sp.Symbol]) -> sp.Expr:
    """The real expression c_0 + Σ_a (2 Re c_a cos(a·x) − 2 Im c_a sin(a·x)), one term per pair
    ±a (a's first non-zero entry positive).  The form must be real (c_−a = conj c_a)."""
    terms = []
    for a, (re, im) in form.items():
        if form.get(tuple(-k for k in a)) != (re, -im):
            raise NotTrigonometric("not a real function")
    for a, (re, im) in sorted(form.items()):
        first = next((k for k in a if k), 0)
        if first < 0:
            continue
        if first == 0:
            terms.append(sp.Rational(re.numerator, re.denominator))
            continue
        u = sum((k * x for k, x in zip(a, variables)), sp.Integer(0))
        if re:
            terms.append(sp.Rational(2 * re.numerator, re.denominator) * sp.cos(u))
        if im:
            terms.append(sp.Rational(-2 * im.numerator, im.denominator) * sp.sin(u))
    return sp.Add(*terms)


def trigonometric_form(expr: sp.Expr, variables: Sequence[sp.Symbol],
                       fixed: Mapping[sp.Symbol, object]) -> sp.Expr | None:
    """``expr`` in its Fourier normal form (the same function, tighter enclosures), or None
    when it is not a trigonometric polynomial of ``variables``."""
    try:
        return as_expression(normal_form(expr, variables, fixed), variables)
    except NotTrigonometric:
        return None


__all__ = ["MAX_TERMS", "NotTrigonometric", "add", "divide", "fraction", "as_expression", "mul", "normal_form", "scale",
           "trigonometric_form"]
