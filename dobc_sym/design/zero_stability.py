"""The zero dynamics' stability decided exactly (issue #20 item 2), not from rounded eigenvalues.

Floating-point eigenvalues cannot tell a root on the imaginary axis from one beside it: a
quarter-car with output zs − zu has zeros ±j·sqrt(kt/(ms + mu)) exactly, computed with real
parts of −8e-16.  Here the linearisation at the equilibrium is taken in rational arithmetic (the
parameters' and the equilibrium's floats are the rationals they hold), and

* the zero dynamics' matrix Q is A − B·D⁻¹·[C_j A^(r_j)] restricted to the output-zeroing
  subspace ker [C_j A^k, k < r_j] (the normal form; D = [C_j A^(r_j−1) B] non-singular);
* its characteristic polynomial p is split, exactly, into the part on the imaginary axis — the
  real roots ω of gcd(Re p(jω), Im p(jω)), for the square-free part of p — and the rest, which
  has no root on the axis, so that the Routh–Hurwitz test (all first-column entries positive)
  tells the open left half-plane from a root in the right one without any tie;
* roots on the axis are marginal when each is semisimple (ker H(Q) = ker H(Q)², H the axis
  factor), and make the linearisation unstable when one has a Jordan block (it grows like t).

Roots on the axis (none in the right half-plane) decide only linear zero dynamics: for
x3' = ±x3³ the linearisation is x3' = 0 either way, yet x3³ escapes in finite time and −x3³ is
globally asymptotically stable.  So the axis verdicts stand only where the restricted vector
field is exactly linear (checked symbolically, :func:`_exactly_linear`); elsewhere the verdict is
"inconclusive": the nonlinear terms decide.

Whatever cannot be decided so (an irrational entry, a singular D) is "undecided", with the reason.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .. import functions

from ..budget import limited
from ..symbolic.internal import spoken
from ..symbolic.lie import exact_parameter_values

S_ = sp.Symbol("s")
W_ = sp.Symbol("omega", real=True)


@dataclass(frozen=True)
class Verdict:
    """How the zero dynamics' linearisation behaves: ``stability`` is "stable", "marginal",
    "unstable", "inconclusive" or "undecided"; ``axis`` the roots on the imaginary axis as
    numbers ω (s = jω); ``by_axis`` what was found on the axis, in words, when those roots
    decided it (none in the open right half-plane): that holds for the nonlinear zero dynamics
    only where they are linear."""

    stability: str
    reason: str
    axis: tuple = ()
    by_axis: str = ""


class _Undecided(Exception):
    """The exact test does not apply; the message says why."""


def exact_verdict(system, degrees: tuple) -> Verdict:
    """The exact :class:`Verdict` of the zero dynamics of ``system`` with the input relative
    degrees ``degrees`` (one per output) at its equilibrium (module docstring)."""
    try:
        with limited("deciding the zero dynamics' stability exactly"):
            Q = _zero_dynamics_matrix(*_linearisation(system), degrees)
            verdict = _classify(Q)
            if verdict.by_axis and not _exactly_linear(system, degrees):
                return _inconclusive(verdict, system)
            return verdict
    except _Undecided as exc:
        return Verdict("undecided", f"the stability of the zero dynamics is not decided "
                                    f"exactly: {exc}")


def _rational(value: sp.Expr, what: str, system) -> sp.Rational:
    value = sp.Rational(value) if value.is_Float else value
    if not value.is_Rational:
        shown = sp.sstr(spoken(value, system))
        shown = shown if len(shown) <= 120 else shown[:117] + "..."
        raise _Undecided(f"{what} = {shown} is not a rational number at the equilibrium (the "
                         "test is exact in rational arithmetic; from Python an equilibrium "
                         "can be given exactly, e.g. sympy.pi)")
    return value


def _exact_point(system) -> tuple:
    """The equilibrium (default the origin), each value the exact number it holds: a float as
    its rational, a sympy number as it is, an int as a sympy Integer."""
    xe = system.equilibrium or tuple(0 for _ in system.states)
    return tuple(sp.Rational(v) if getattr(v, "is_Float", False) or isinstance(v, float)
                 else v if isinstance(v, sp.Basic) else sp.Integer(v) for v in xe)


def _linearisation(system):
    """A, B, C at the equilibrium, with the input that holds it, in rational numbers."""
    at = {**exact_parameter_values(system), **dict(zip(system.states, _exact_point(system)))}
    X = sp.Matrix(system.states)
    f, g1 = sp.Matrix(system.f), sp.Matrix(system.g1)
    n = len(system.states)
    outputs = sp.Matrix(system.outputs)

    def value(M, what):
        return M.xreplace(at).applyfunc(lambda e: _rational(e, what, system))
    f0, B = value(f, "f"), value(g1, "g1")
    ue = (B.T * B).pinv() * B.T * (-f0)
    if f0 + B * ue != sp.zeros(n, 1):
        raise _Undecided("the point is not exactly an equilibrium (f + g1 u = 0 has no exact "
                         "solution u)")
    kink = functions.kink_at([*f, *outputs], at, system.states)
    if kink is not None:
        raise _Undecided(f"the model has no linearisation at the equilibrium: "
                         f"{spoken(kink, system)} jumps "
                         "or kinks there")
    A = value((f + g1 * ue).jacobian(X), "the Jacobian of f + g1 u")
    C = value(outputs.jacobian(X), "the Jacobian of h")
    return A, B, C


def _zero_dynamics_matrix(A, B, C, degrees) -> sp.Matrix:
    """Q: the closed loop that holds y ≡ 0, on the subspace where y and its derivatives vanish."""
    n = A.rows
    rows = [C[j, :] * A**k for j, r in enumerate(degrees) for k in range(r)]
    D = sp.Matrix([C[j, :] * A**(r - 1) * B for j, r in enumerate(degrees)])
    if D.rows != D.cols or D.det() == 0:
        raise _Undecided("the linearisation's decoupling matrix [C_j A^(r_j-1) B] is singular "
                         "at the equilibrium (its relative degrees differ from the model's)")
    K = D.inv() * sp.Matrix([C[j, :] * A**r for j, r in enumerate(degrees)])
    closed = A - B * K
    V = sp.Matrix.hstack(*sp.Matrix.vstack(*rows).nullspace()) if rows else sp.eye(n)
    if V.cols != n - sum(degrees):
        raise _Undecided("the outputs and their derivatives are not independent at the "
                         "equilibrium")
    Q = (V.T * V).inv() * V.T * closed * V
    if V * Q != closed * V:
        raise _Undecided("the output-zeroing subspace is not invariant")
    return Q


def _classify(Q: sp.Matrix) -> Verdict:
    """The verdict of the linear zero dynamics η' = Q η (module docstring)."""
    if Q.rows == 0:
        return Verdict("stable", "no zero dynamics")
    p = sp.Poly(Q.charpoly(S_).as_expr(), S_)
    square_free = sp.Poly(sp.sqf_part(p.as_expr()), S_)
    on_axis = sp.expand(square_free.as_expr().subs(S_, sp.I * W_))
    re, im = (sp.Poly(part, W_) for part in on_axis.as_real_imag())
    g = sp.gcd(re, im) if not im.is_zero else re
    omegas = tuple(sp.Poly(g, W_).real_roots()) if g.degree() > 0 else ()
    axis = _axis_factor(g) if omegas else sp.Poly(1, S_, domain="QQ")
    rest, remainder = sp.div(square_free, axis)
    if not remainder.is_zero:
        raise _Undecided("the imaginary-axis factor does not divide the polynomial exactly")
    if not _hurwitz(rest):
        return Verdict("unstable", "a zero in the open right half-plane", _numbers(omegas))
    if not omegas:
        return Verdict("stable", "every zero is in the open left half-plane")
    shown = f"{_axis_text(omegas)}: the roots of {sp.sstr(axis.as_expr())}"
    if not _semisimple(Q, axis):
        return Verdict("unstable", f"a repeated zero on the imaginary axis ({shown}) with a "
                                   "Jordan block: the linearised zero dynamics grow like t",
                       _numbers(omegas), f"a repeated eigenvalue on the imaginary axis "
                                         f"({shown}) with a Jordan block")
    return Verdict("marginal", f"zeros on the imaginary axis ({shown}), none in the right "
                               "half-plane: bounded, not asymptotically stable", _numbers(omegas),
                   f"eigenvalues on the imaginary axis ({shown})")


def _inconclusive(linear: Verdict, system) -> Verdict:
    """The verdict on nonlinear zero dynamics whose linearisation ``linear`` has roots on the
    imaginary axis and none in the right half-plane: it decides nothing (module docstring)."""
    point = [float(v) for v in system.equilibrium or tuple(0 for _ in system.states)]
    return Verdict("inconclusive", f"inconclusive: the linearisation at x = {point} has "
                                   f"{linear.by_axis} and none in the open right half-plane; "
                                   "the zero dynamics are not linear, and their nonlinear terms "
                                   "decide their stability", linear.axis)


def _exactly_linear(system, degrees) -> bool:
    """Whether the zero dynamics are exactly linear: the output-zeroing manifold Z* = {L_f^k h_j
    = their values at xe, k < r_j} is an affine subspace xe + V·η (each L_f^k h_j affine in x),
    the decoupling matrix D = [L_g1 L_f^(r_j−1) h_j] is constant on it, and the closed loop
    f + g1·u*, u* = −D⁻¹[L_f^(r_j) h_j] (the input that holds y constant), is affine in η there.
    Exact: floats become the rationals they hold; what does not cancel to such a form is not
    linear (the verdict is then inconclusive, never wrong)."""
    X = sp.Matrix(system.states)
    exact = exact_parameter_values(system)
    f = _exact_numbers(sp.Matrix(system.f).xreplace(exact))
    g1 = _exact_numbers(sp.Matrix(system.g1).xreplace(exact))
    zeroed, D, top = [], [], []
    for h, r in zip(system.outputs, degrees):
        lie = _exact_numbers(h.xreplace(exact))
        for _ in range(r):
            zeroed.append(lie)
            grad = sp.Matrix([lie]).jacobian(X)
            lie = sp.expand((grad * f)[0])
        D.append(grad * g1)
        top.append(lie)
    if not all(_affine(e, X) for e in zeroed):
        return False
    V = sp.Matrix(zeroed).jacobian(X).nullspace()
    if len(V) != len(X) - sum(degrees):
        return False
    eta = [sp.Dummy(f"eta{i}") for i in range(len(V))]
    xe = _exact_point(system)
    on = dict(zip(X, (sp.Matrix(xe) + sp.Matrix.hstack(*V) * sp.Matrix(eta)
                      if V else sp.Matrix(xe))))
    D = sp.Matrix.vstack(*D).xreplace(on).applyfunc(sp.cancel)
    if any(e.free_symbols & set(eta) for e in D) or D.det() == 0:
        return False
    field = (f - g1 * D.LUsolve(sp.Matrix(top))).xreplace(on)
    return all(_affine(e, eta) for e in field)


def _exact_numbers(e):
    """``e`` with each float replaced by the rational it holds."""
    return e.xreplace({v: sp.Rational(v) for v in e.atoms(sp.Float)})


def _affine(expr, symbols) -> bool:
    """Whether ``expr`` cancels to a polynomial of degree at most one in ``symbols`` with
    numeric coefficients (anything else — a function of them, another symbol — is not)."""
    num, den = sp.fraction(sp.cancel(sp.together(expr)))
    if (num.free_symbols | den.free_symbols) - set(symbols) or den.free_symbols:
        return False
    try:
        return sp.Poly(num, *symbols).total_degree() <= 1
    except sp.PolynomialError:
        return False


def _axis_factor(g: sp.Poly) -> sp.Poly:
    """The monic real polynomial in s whose roots are jω for the roots ω of g (s = jω: g(−js));
    g's roots come in pairs ±ω (the polynomial is real), so its coefficients are rational."""
    axis = sp.Poly(sp.expand(g.as_expr().subs(W_, -sp.I * S_)), S_)
    axis = sp.Poly(sp.expand(axis.as_expr() / axis.LC()), S_)
    if not all(a.is_Rational for a in axis.all_coeffs()):
        raise _Undecided("the imaginary-axis factor has coefficients that are not rational")
    return sp.Poly(axis.as_expr(), S_, domain="QQ")


def _hurwitz(poly: sp.Poly) -> bool:
    """Every root in the open left half-plane: every entry of the Routh array's first column
    has the leading coefficient's sign (exact arithmetic; a zero entry is not Hurwitz)."""
    c = list(poly.all_coeffs())
    if len(c) == 1:
        return True
    if c[0] < 0:
        c = [-a for a in c]
    rows = [c[0::2], c[1::2]]
    while len(rows[-1]) and any(rows[-1]):
        above, row = rows[-2], rows[-1]
        if row[0] <= 0:
            return False
        row = row + [sp.Integer(0)] * (len(above) - len(row))
        rows.append([(row[0] * above[i + 1] - above[0] * row[i + 1]) / row[0]
                     for i in range(len(above) - 1)])
    return len(rows) - 1 == len(c)


def _semisimple(Q: sp.Matrix, axis: sp.Poly) -> bool:
    """ker H(Q) = ker H(Q)²: each root of H is a semisimple eigenvalue of Q."""
    H = sp.zeros(Q.rows, Q.rows)
    for a in axis.all_coeffs():                   # Horner, with the real coefficients of the axis factor
        H = H * Q + a * sp.eye(Q.rows)
    return H.rank() == (H * H).rank()


def _numbers(omegas) -> tuple:
    return tuple(float(w) for w in omegas)


def _axis_text(omegas) -> str:
    """±23.33j for a pair, 0 for the origin."""
    shown = []
    for w in omegas:
        value = float(w)
        if value == 0:
            shown.append("0")
        elif value > 0:
            shown.append(f"±{value:.4g}j")
    return ", ".join(shown)
