"""sign() and the other functions of the table that are not smooth, in the parts the design
differentiates or certifies (audit finding 1): sign is a step, so a Lie derivative through it is
refused as through Heaviside, nothing built from it is called state independent, and the
certificates bound it by its values on both sides of its jump.  Every value below is by hand."""
from __future__ import annotations

import json
import math
import re

import pytest
import sympy as sp

import dobc_sym
from dobc_sym.errors import DerivationError
from dobc_sym.functions import NoDerivative, kink_at
from dobc_sym.symbolic.graph import Graph
from dobc_sym.symbolic.lie import state_dependence

X1, X2 = sp.symbols("x1 x2", real=True)
HALF = sp.S.Half
BOX = {X1: (-1, 1), X2: (-1, 1)}


def oscillator(g2, *, g1=1, f0=X2, domain=BOX, **options):
    """f = [x2, -x1], g1 = [0, 1], g2 = [0, G], h = x1 (the audit's base model)."""
    options.setdefault("bandwidth", 2.0)
    return dobc_sym.ControlAffineSystem(states=[X1, X2], f=[f0, -X1], g1=[0, g1], g2=[0, g2],
                                        h=X1, domain=domain, **options)


def test_n_with_a_sign_jump_inside_the_domain_is_refused():
    # n = sign(x1 - 1/2) is -1 for x1 < 1/2 and 1 above: it changes sign over [-1, 1] (before:
    # "n0 = 1 (exact: n does not depend on the state)", and the observer diverged for x1 > 1/2)
    with pytest.raises(DerivationError, match=r"n\(x\) = sign\(x1 - 1/2\) changes sign over "
                                              r"the domain: 1 at x1 = 1 and -1 at x1 = 0"):
        dobc_sym.derive(oscillator(sp.sign(X1 - HALF)))


def test_n_of_sign_plus_two_takes_its_smallest_and_largest_values():
    # n = sign(x1) + 2 is 1 (x1 < 0), 2 (x1 = 0), 3 (x1 > 0): n0 = 1, n_max = 3, and
    # p0 = bandwidth / n0 = 2 (before: n0 = n_max = 2, its value at the domain's centre)
    d = dobc_sym.derive(oscillator(sp.sign(X1) + 2))
    out = json.loads(d.to_json())
    assert (out["n0"], out["n_max"], out["p0"]) == (1.0, 3.0, 2.0)
    assert "exact" not in out["n0_method"]


def test_n_equal_to_sign_is_not_called_zero():
    # sign(x1) is -1 at x1 = -1 and 1 at x1 = 1 (before: "n = sign(x1) is zero at the model's
    # parameter values", its value at the centre)
    with pytest.raises(DerivationError, match=r"sign\(x1\) changes sign over the domain: 1 at "
                                              r"x1 = 1 and -1 at x1 = -1"):
        dobc_sym.derive(oscillator(sp.sign(X1)))


def test_a_lie_derivative_through_sign_is_refused_like_heaviside():
    # f[0] = x2 + sign(x1)/10: p = p0 (x2 + sign(x1)/10), and l = dp/dx needs d sign/dx1
    # (before: l = [0, p0] was accepted)
    for step in (sp.sign(X1), sp.Heaviside(X1)):
        with pytest.raises(NoDerivative, match=re.escape(f"differentiates {sp.sstr(step)}: a "
                                                          "step has no derivative")):
            dobc_sym.derive(oscillator(1, f0=X2 + step / 10, p0=2.0, bandwidth=None))


def test_an_input_gain_with_a_sign_jump_is_not_certified():
    # L_g1 L_f h = sign(x1 - 1/2) changes sign at x1 = 1/2: the feedback-linearising law
    # divides by it (before: input_gain_certified: true)
    system = oscillator(1, g1=sp.sign(X1 - HALF), p0=3.0, bandwidth=None,
                        controller_kind="feedback_linearization", poles=[-2, -2])
    with pytest.raises(DerivationError, match=r"L_g1 L_f\^1 h = sign\(x1 - 1/2\) changes sign "
                                              r"over the domain: 1 at x1 = 1 and -1 at x1 = 0"):
        dobc_sym.derive(system)


def test_a_vector_d_with_sign_is_not_constant():
    # /tmp/audit/vsgn.toml: D = [[1, 1/2], [0, sign(x1 + 1/2)]], P0 = 5 I.  At x1 = -1/2,
    # sign = 0 and sym(P0 D) = 5 [[1, 1/4], [1/4, 0]], whose smallest eigenvalue is
    # 5 (1/2 - sqrt(1/4 + 1/16)) = 2.5 - 1.25 sqrt(5) = -0.295085 (before: "lambda0 = 3.75
    # (exact: P0·D does not depend on the state)", its value at the centre)
    x3, x4, k = sp.symbols("x3 x4 k", real=True)
    u1, u2, d1, d2, r1, r2 = sp.symbols("u1 u2 d1 d2 r1 r2", real=True)
    system = dobc_sym.ControlAffineSystem(
        states=[X1, X2, x3, x4], inputs=[u1, u2], disturbances=[d1, d2], parameters={k: 2.0},
        f=[X2, -k * X1, x4, -x3], g1=[[0, 0], [1, 0], [0, 0], [0, 1]],
        g2=[[0, 0], [1, HALF], [0, 0], [0, sp.sign(X1 + HALF)]], h=[X1, x3],
        p0=5.0, disturbance_rate=1.0, domain={x: (-1, 1) for x in (X1, X2, x3, x4)})
    # the witness is the jump itself, exactly (x1 = -1/2, where sign(x1 + 1/2) = 0), found
    # before the search; D = [[1, 1/2], [0, 0]] is singular there
    with pytest.raises(DerivationError) as info:
        dobc_sym.derive(system)
    assert f"is not positive at x1 = -1/2: its smallest eigenvalue is " \
           f"{2.5 - 1.25 * math.sqrt(5):.6g}; D(x) is singular" in str(info.value)


def _depends(expr, domain=BOX):
    system = oscillator(expr + 5, domain=domain)
    return state_dependence(system.g2[1], system, Graph(), "n")


@pytest.mark.parametrize("expr, states", [
    (sp.sign(X1), [X1]),
    (sp.sign(X1) ** 3, [X1]),                       # = sign(x1): -1, 0, 1
    (sp.Abs(sp.sign(X2)), [X2]),                    # 0 at x2 = 0, 1 elsewhere
    (sp.Heaviside(X1), [X1]),
    (sp.Abs(X1), [X1]),
    (sp.Abs(X1) ** 2 - X1 ** 2, []),                # |x1|^2 = x1^2: constant (Abs is continuous)
    (sp.sin(X1) ** 2 + sp.cos(X1) ** 2, []),        # smooth and constant
])
def test_state_dependence_of_the_non_smooth_functions(expr, states):
    assert _depends(expr) == states


def test_atan2_across_its_branch_cut_is_not_constant():
    # atan2(sin x1, cos x1) - x1 has a zero derivative but is 0 on (-pi, pi) and -2 pi above pi:
    # not constant on [-4, 4] (before: n = 10 "exact"); on [-1, 1] it stays off the cut (cos > 0)
    # and is the constant 0
    wrapped = sp.atan2(sp.sin(X1), sp.cos(X1)) - X1
    assert _depends(wrapped, {X1: (-4, 4), X2: (-1, 1)}) == [X1]
    assert _depends(wrapped, {X1: (-1, 1), X2: (-1, 1)}) == []
    assert _depends(wrapped, {}) == [X1]            # no bounds: it may reach the cut


def test_a_linearisation_at_the_jump_of_sign_is_refused():
    # sign(x1) jumps at x1 = 0: no Jacobian there; at x1 = 1/2 it is flat
    assert kink_at([X2 + sp.sign(X1)], {X1: sp.S.Zero, X2: sp.S.Zero}, [X1, X2]) == sp.sign(X1)
    assert kink_at([X2 + sp.sign(X1)], {X1: HALF, X2: sp.S.Zero}, [X1, X2]) is None
