"""A fast certificate that an expression keeps one sign over a box: branch and bound over batches
of boxes in double interval arithmetic (:mod:`.interval_float`).

It decides only "certified" or "not certified" — no bound is reported — so it is the first try
of :func:`~dobc_sym.symbolic.certify.check_denominators` (a denominator such as det M(q) of an
n-link arm must be non-zero over the domain: 10⁴–10⁶ boxes with mpmath's intervals); what it
cannot certify goes to :func:`~dobc_sym.symbolic.certify.bound_abs`, whose witnesses say why.

On a box B with centre c and half-widths r, e(B) lies in the natural interval enclosure and in
the centred (mean-value) form e(c) + Σ_k ∂e/∂x_k(B)·[−r_k, r_k]; the intersection of both is
used (the centred form's overestimate shrinks with the square of the width, the natural one's
only linearly).  A box whose enclosure excludes 0 on the sign of e at the domain's centre is
done; the others are halved along their widest side (relative to the domain).
"""
from __future__ import annotations

import time
from typing import Mapping

import numpy as np
import sympy as sp

from .fourier import trigonometric_form
from .interval_float import Unsupported, add, compile_exprs, mul

#: boxes evaluated together (numpy's per-call cost is amortised over them)
BATCH = 4096


def _enclose(program, lo: np.ndarray, hi: np.ndarray):
    """The intersection of the natural and the centred enclosures of e over the boxes, and e's
    enclosure at their centres."""
    d = lo.shape[1]
    mid = 0.5 * (lo + hi)
    rad = np.maximum(mid - lo, hi - mid)
    over = program.evaluate(lo, hi)
    at = program.evaluate(mid, mid)[0]
    centred = at
    for k in range(d):
        spread = mul(over[1 + k], (-rad[:, k], rad[:, k]))
        centred = add(centred, spread)
    enc_lo = np.fmax(over[0][0], centred[0])
    enc_hi = np.fmin(over[0][1], centred[1])
    undefined = np.isnan(over[0][0]) | np.isnan(centred[0])
    return np.where(undefined, np.nan, enc_lo), np.where(undefined, np.nan, enc_hi), at


def keeps_sign(expr: sp.Expr, box: Mapping[sp.Symbol, tuple], fixed: Mapping[sp.Symbol, object],
               *, seconds: float = 60.0, max_boxes: int = 2_000_000) -> bool:
    """True when ``expr`` is certified non-zero (of one sign) over ``box``; False when it is not
    (a centre of the other sign or without a certain sign, a box down to 1e-9 of the domain's
    widths, or the time or box limit) or has a node without a double-interval rule."""
    variables = sorted(box, key=lambda s: s.name)
    expr = trigonometric_form(expr, variables, fixed) or expr
    try:
        program = compile_exprs([expr, *(sp.diff(expr, x) for x in variables)], variables, fixed)
    except Unsupported:
        return False
    lo = np.array([[float(box[x][0]) for x in variables]])
    hi = np.array([[float(box[x][1]) for x in variables]])
    widths = hi[0] - lo[0]
    mid = 0.5 * (lo + hi)
    centre = program.evaluate(mid, mid)[0]
    sign = 1.0 if centre[0][0] > 0 else -1.0 if centre[1][0] < 0 else 0.0
    if sign == 0.0 or not np.all(widths > 0):
        return False
    deadline = time.monotonic() + seconds
    count = 0
    pending = [(lo, hi)]
    while pending:
        lo, hi = pending.pop()
        if len(lo) > BATCH:
            pending.append((lo[BATCH:], hi[BATCH:]))
            lo, hi = lo[:BATCH], hi[:BATCH]
        count += len(lo)
        if count > max_boxes or time.monotonic() > deadline:
            return False
        enc_lo, enc_hi, at = _enclose(program, lo, hi)
        certain = (at[0] > 0) if sign > 0 else (at[1] < 0)
        if not np.all(certain):
            return False                      # a centre without e's sign (or undefined)
        done = (enc_lo > 0) if sign > 0 else (enc_hi < 0)
        lo, hi = lo[~done], hi[~done]
        if not len(lo):
            continue
        rel = (hi - lo) / widths
        if np.any(rel.max(axis=1) <= 1e-9):
            return False
        pending.append(_halve(lo, hi, np.argmax(rel, axis=1)))
    return True


def _halve(lo: np.ndarray, hi: np.ndarray, axis: np.ndarray):
    """Both halves of each box, cut at the middle of side ``axis[i]`` of box i."""
    rows = np.arange(len(lo))
    cut = 0.5 * (lo[rows, axis] + hi[rows, axis])
    lo2, hi1 = lo.copy(), hi.copy()
    hi1[rows, axis] = cut
    lo2[rows, axis] = cut
    return np.concatenate([lo, lo2]), np.concatenate([hi1, hi])


__all__ = ["keeps_sign"]
