"""What a simulation of a vector model (#14) adds to the scalar one: the references each output
tracks, the certified rate, and the summary and CSV columns per output, disturbance and input.

A scalar model is the 1×1 case: :func:`tracked` and :func:`certified_rate` give what the scalar
simulation used before (the first reference, |p0|·n0), and its summary and CSV are built by
:class:`~.continuous.SimulationResult` itself, unchanged.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..design.signals import signals
from ..model.controller import base_references
from ..symbolic.internal import spelling
from .measure import BOUND_TOLERANCE


def tracked(design, refs: list) -> ca.SX:
    """The reference each output is compared with (the error is h(x) − it), ``refs`` the SX of
    the controller's references in order: a scalar model's first reference (0 without one); for
    a vector model the j-th of the references that are not derivatives of another
    (:func:`~dobc_sym.model.controller.base_references`: yd_1, yd_2 of yd_1, yd_1_dot, yd_2),
    0 for an output beyond them."""
    sig = signals(design)
    if not sig.vector:
        return refs[0] if refs else ca.SX(0)
    listed = list(design.system.references)
    base = [refs[listed.index(r)] for r in base_references(listed)]
    return ca.vertcat(*[base[j] if j < len(base) else ca.SX(0) for j in range(sig.q)])


def certified_rate(design) -> float:
    """The rate the estimation error is certified to decay at: |p0|·n0 (eq. 7), λ0 for a vector
    model (the smallest eigenvalue of the symmetric part of P0·D over the domain)."""
    if signals(design).vector:
        return float(design.lambda0)
    return abs(float(design.p0)) * float(design.n0)


def _num(value) -> float | None:
    return None if value is None else float(value)


def _after(run, mask) -> tuple[list, list]:
    """Per output: the peak and RMS of |error| over the samples of ``mask``."""
    e = np.abs(run.error[mask]) if mask.any() else np.zeros((1, run.error.shape[1]))
    return ([float(v) for v in e.max(axis=0)],
            [float(v) for v in np.sqrt(np.mean(np.square(e), axis=0))])


def vector_summary(result) -> dict:
    """The --json summary of a vector model's run: the scalar's keys, each output's figures as
    a list (outputs in the order of h), the estimation error as ‖w − ŵ‖₂ (the norm the bound
    wd/λ0 holds for) and per disturbance, P0 as rows and λ0 in place of p0 and n0."""
    design, sig = result.design, signals(result.design)
    a, b = result.with_observer, result.without_observer
    m = result.measures
    est = m["dobc"].stats["peak_estimation_error"]
    settled = a.t >= result.estimation_settle_time
    per = (None if est is None else
           [float(v) for v in np.abs(a.w - a.w_hat)[settled].max(axis=0)])
    bound = _num(design.estimation_error_bound)
    lam0 = float(design.lambda0)
    after = a.t >= result.settle_time
    out = {
        "model": design.name,
        "t_final": result.scenario.t_final,
        "samples": int(a.t.size),
        "outputs": [str(h) for h in sig.h],
        "disturbances": [w.name for w in sig.disturbances],
        "inputs": [u.name for u in sig.inputs],
        "peak_error_with_observer": [float(v) for v in np.abs(a.error).max(axis=0)],
        "peak_error_without_observer": [float(v) for v in np.abs(b.error).max(axis=0)],
        "final_error_with_observer": [float(v) for v in np.abs(a.error[-1])],
        "final_error_without_observer": [float(v) for v in np.abs(b.error[-1])],
        "peak_estimation_error": est,
        "peak_estimation_error_per_disturbance": per,
        "estimation_error_bound": bound,
        "disturbance_rate": _num(design.disturbance_rate),
        "estimation_settle_time": result.estimation_settle_time,
        "p0": [[float(design.p0[i, j]) for j in range(sig.q)] for i in range(sig.q)],
        "lambda0": lam0,
        "scenario_max_disturbance_rate": result.scenario_max_disturbance_rate,
        "scenario_error_bound": result.scenario_max_disturbance_rate / lam0,
        "within_estimation_error_bound": None if bound is None or est is None
        else bool(est <= bound * (1 + BOUND_TOLERANCE)),
        "settle_time": result.settle_time,
    }
    peaks = {which: _after(run, after) for which, run in
             (("with_observer", a), ("without_observer", b))}
    for i, key in enumerate(("peak_error_after_settle", "rms_error_after_settle")):
        for which in ("with_observer", "without_observer"):
            out[f"{key}_{which}"] = peaks[which][i]
    for tag, which in (("dobc", "with_observer"), ("baseline", "without_observer")):
        out[f"diverged_{which}"] = m[tag].diverged
        out[f"left_domain_{which}"] = m[tag].left_domain
    return out


def vector_columns(result) -> dict[str, np.ndarray]:
    """The CSV columns of a vector model's run: t, each disturbance (by name), then per run
    ("dobc", "baseline") the states, z_1..z_q, the estimates d1_hat, ..., the inputs (by name)
    and the output errors error_1..error_q, each suffixed with the run."""
    design, sig = result.design, signals(result.design)
    a = result.with_observer
    q = sig.q
    # dobc-sym's own columns, each with _ appended while a model's column takes it: t beside
    # the disturbances, the rest beside the states and inputs (all suffixed with the run)
    t = own_names({w.name for w in sig.disturbances}, ["t"])[0]
    own = own_names({s.name for s in (*design.system.states, *sig.inputs)},
                    [*(zk.name for zk in sig.z), *sig.estimate_names(),
                     *(f"error_{j + 1}" for j in range(q))])
    zs, est_names, errors = own[:q], own[q:2 * q], own[2 * q:]
    cols: dict[str, np.ndarray] = {t: a.t}
    for k, w in enumerate(sig.disturbances):
        cols[w.name] = a.w[:, k]
    for tag, run in (("dobc", a), ("baseline", result.without_observer)):
        for i, s in enumerate(design.system.states):
            cols[f"{s.name}_{tag}"] = run.x[:, i]
        for k, zk in enumerate(zs):
            cols[f"{zk}_{tag}"] = run.z[:, k]
        for k, nm in enumerate(est_names):
            cols[f"{nm}_{tag}"] = run.w_hat[:, k]
        for k, u in enumerate(sig.inputs):
            cols[f"{u.name}_{tag}"] = run.u[:, k]
        for j, err in enumerate(errors):
            cols[f"{err}_{tag}"] = run.error[:, j]
    return cols


def own_names(taken: set, bases) -> list[str]:
    """The CSV's own column names ``bases``, each spelled by the one renaming rule
    (:func:`~dobc_sym.symbolic.internal.spelling`): with ``_`` appended while it is in
    ``taken`` (the model's names that make columns of the same form), so a state named z or a
    disturbance named t never shares a column with dobc-sym's own."""
    taken = set(taken)
    out = []
    for b in bases:
        out.append(spelling(b, taken))
        taken.add(out[-1])
    return out


__all__ = ["certified_rate", "own_names", "tracked", "vector_columns", "vector_summary"]
