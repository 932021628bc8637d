"""The design's sections of a report, by shape where the content differs: a scalar model's
n(x), n0 and p0 (Theorem 1), a vector model's (#14) relative degrees ρ_j, the decoupling matrix
D(x), P0 with its certified rate λ0 and the fastest rate ν, G0 and the computed-torque parts
(docs/vector.md).  Each shape is a :class:`Shape`, the strategy :mod:`.document`'s one build
path reads: the expressions it shows (flattened, so that a large design is shown over common
subexpressions of them all, and rebuilt in their shapes), its sections and its simulation's
words.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import sympy as sp

from ..design.discrete import DEFAULT, DISCRETIZATIONS, vector_step_limit
from ..design.gain import nominal_point
from .items import Item, Section, limits_items, model_data, zero_dynamics_item


# --------------------------------------------------------------------------- a scalar model


def _entries(v) -> sp.ImmutableMatrix:
    """The entries of ``v`` as a column."""
    return sp.ImmutableMatrix(list(v))


def _model(design, exprs) -> Section:
    s = design.system
    items = [Item("states", "state x", "eq. 1", _entries(s.states)),
             Item("input", "input and disturbance", "eq. 2", None,
                  f"input {s.input.name}; disturbance {s.disturbance.name}, of bounded "
                  f"variation |d{s.disturbance.name}/dt| ≤ wd"),
             Item("f", "f(x)", "eq. 1", _entries(s.f)),
             Item("g1", "g1(x)", "eq. 1", _entries(s.g1)),
             Item("g2", "g2(x)", "eq. 1", _entries(s.g2)),
             Item("h", "h(x)", "eq. 1", s.h)]
    items += model_data(s, "the box over which n0 and the denominators are certified")
    if s.alpha is not None:
        items.append(Item("alpha_given", "baseline α (given)", "eq. 8", s.alpha))
    elif s.controller_kind == "feedback_linearization":
        what = (f"poles {', '.join(str(p) for p in s.poles)}" if s.poles is not None
                else "coefficients " + ", ".join(str(c) for c in s.coefficients))
        items.append(Item("controller_kind", "baseline α", "", None,
                          f"feedback linearisation with {what}"))
    return Section("The model", tuple(items),
                   "ẋ = f(x) + g1(x)·u + g2(x)·w, y = h(x) (eq. 1), as read from the model file.")


def _chain(design, exprs) -> Section:
    rho = design.relative_degree
    items = [Item(f"lie_derivatives[{k}]", f"L_f^{k} h", "", e)
             for k, e in enumerate(exprs["lie_derivatives"])]
    zeros = ", ".join(f"L_g2 L_f^{k} h ≡ 0" for k in range(rho - 1))
    items += [
        Item("relative_degree", "relative degree ρ from w to h", "Assumption 1", sp.Integer(rho),
             (zeros + "; " if zeros else "") + f"L_g2 L_f^{rho - 1} h ≢ 0"),
        Item("output_derivative", "L_f^(ρ−1) h", "eqs. 5, 6", exprs["output_derivative"]),
        Item("n", "n(x) = L_g2 L_f^(ρ−1) h", "Assumption 1", exprs["n"]),
        Item("n0", "n0 = min |n(x)|", "Assumption 1", design.n0,
             f"{design.n0_method}; sign of n: {'+' if design.n_sign > 0 else '−'}"),
        Item("n_max", "n_max = max |n(x)|", "", design.n_max,
             "the fastest error rate is |p0|·n_max"),
    ]
    return Section("Relative degree and n(x)", tuple(items),
                   "The Lie-derivative chain L_f^k h, k = 0 … ρ−1, and the first L_g2 L_f^k h "
                   "that is not identically zero.")


def _observer(design, exprs) -> Section:
    items = [
        Item("p0", "p0, the observer gain", "Remark 2", design.p0,
             f"{design.p0_source}; it has the sign of n(x)"),
        Item("p", "p(x) = p0·L_f^(ρ−1) h", "eq. 6", exprs["p"]),
        Item("l", "l(x) = ∂p/∂x", "eq. 5", sp.ImmutableMatrix([exprs["l"]])),
        Item("z_dot", "ż = −l g2 (z + p) − l (f + g1 u)", "eq. 3", exprs["z_dot"]),
        Item("w_hat", "ŵ = z + p", "eq. 3", exprs["w_hat"]),
    ]
    if design.estimation_error_bound is not None:
        items.append(Item("estimation_error_bound", "bound on |w − ŵ|: |wd/(p0·n0)|", "eq. 7",
                          design.estimation_error_bound,
                          f"= {float(design.estimation_error_bound):.6g}, with the disturbance "
                          f"rate wd = {design.disturbance_rate}: the "
                          "steady estimation error is at most this (e = w − ŵ obeys "
                          "ė = ẇ − p0·n(x)·e, eq. 10)"))
    else:
        items.append(Item("estimation_error_bound", "bound on |w − ŵ|", "eq. 7", None,
                          "no disturbance_rate given: |wd/(p0·n0)| for a rate bound wd"))
    return Section("The disturbance observer", tuple(items), "Theorem 1.")


def _control(design, exprs) -> Section:
    items = [Item("matched", "matching condition g1·g0 = g2", "eq. 11", None,
                  f"{'holds' if design.matched else 'does not hold'}: {design.matching_reason}")]
    if design.g0 is not None:
        items.append(Item("g0", "g0(x)", "eq. 11", exprs["g0"]))
    if design.input_relative_degree is not None:
        items += [Item("input_relative_degree", "relative degree r from u to h", "",
                       sp.Integer(design.input_relative_degree)),
                  Item("input_gain", "L_g1 L_f^(r−1) h", "", exprs["input_gain"])]
    if design.beta is not None:
        ref = "Theorem 3" if design.beta_kind == "matched" else "Yang, Chen & Li 2011"
        items.append(Item("beta", f"β(x) ({design.beta_kind})", ref, exprs["beta"],
                          design.beta_reason))
    else:
        items.append(Item("beta", "β(x)", "", None, design.beta_reason))
    if design.coefficients is not None:
        items.append(Item("coefficients", "closed loop s^r + … coefficients c0 …", "",
                          _entries(design.coefficients)))
    if design.alpha is not None:
        items += [Item("alpha", "baseline α(x)", "eq. 8", exprs["alpha"]),
                  Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", exprs["control"])]
    else:
        items.append(Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", None,
                          "no [controller]: the observer only"))
    items += limits_items(design)
    items.append(zero_dynamics_item(design))
    return Section("The composite control law", tuple(items), "Eq. (8), Theorem 3.")


def _sampled(design) -> Section:
    items = []
    for d in DISCRETIZATIONS.values():
        default = " (the default)" if d.name == DEFAULT else ""
        if d.step_limit is None:
            items.append(Item(f"max_step.{d.name}", f"{d.title}{default}", "", None,
                              d.summary))
        else:
            limit = sp.Float(d.step_limit, 15) / (abs(design.p0) * design.n_max)
            items.append(Item(f"max_step.{d.name}", f"largest dt, {d.title}{default}", "",
                              sp.Float(limit, 6), f"{d.summary}: stable only for "
                              f"dt < {d.step_limit:g}/(|p0|·n_max)"))
    return Section("Sampled-time limits", tuple(items),
                   "The observer (3) run at a sample time dt (dobc-sym generate --discretization).")


#: the derived expressions a report shows (with l and L_f^k h, entry by entry)
_EXPRESSIONS = ("output_derivative", "n", "p", "z_dot", "w_hat", "g0", "beta", "alpha", "control",
                "input_gain")


def _scalar_expressions(design) -> dict:
    """Every formula a scalar document shows, l and L_f^k h entry by entry."""
    exprs = {k: getattr(design, k) for k in _EXPRESSIONS}
    exprs.update({f"l[{i}]": e for i, e in enumerate(design.l)})
    exprs.update({f"lie[{k}]": e for k, e in enumerate(design.lie_derivatives)})
    return exprs


def _scalar_rebuild(design, exprs: dict) -> dict:
    """l and the Lie derivatives back as lists."""
    exprs = dict(exprs)
    exprs["l"] = [exprs.pop(f"l[{i}]") for i in range(len(design.l))]
    exprs["lie_derivatives"] = [exprs.pop(f"lie[{k}]")
                                for k in range(len(design.lie_derivatives))]
    return exprs


# --------------------------------------------------------------------------- a vector model


def _names(symbols) -> str:
    return ", ".join(x.name for x in symbols)


def _size(m) -> str:
    return f"{m.rows}×{m.cols}"


def _vector_model(design, ex) -> Section:
    s = design.system
    n, m, q = len(s.states), len(s.inputs), len(s.disturbances)
    items = [Item("states", "state x", "eq. 1", _entries(s.states), f"n = {n}"),
             Item("inputs", "inputs u", "eq. 1", _entries(s.inputs), f"m = {m}"),
             Item("disturbances", "disturbances w", "eq. 2", _entries(s.disturbances),
                  f"q = {q}, of bounded variation ‖dw/dt‖₂ ≤ wd"),
             Item("f", "f(x)", "eq. 1", _entries(s.f)),
             Item("g1", f"g1(x), {_size(s.g1)}", "eq. 1", s.g1,
                  "column k multiplies the input u_k: " + _names(s.inputs)),
             Item("g2", f"g2(x), {_size(s.g2)}", "eq. 1", s.g2,
                  "column k multiplies the disturbance w_k: " + _names(s.disturbances)),
             Item("h", "h(x), one output per disturbance", "eq. 1", _entries(s.h))]
    items += model_data(s, "the box over which λ0, ν (and det A(x)) are certified")
    if ex.get("alpha_given") is not None:
        items.append(Item("alpha_given", f"baseline α (given), {m} entries", "eq. 8",
                          ex["alpha_given"]))
    elif s.controller_kind == "feedback_linearization":
        items.append(Item("controller_kind", "baseline α", "", None,
                          "feedback linearisation (computed torque for a robot arm) with "
                          + _vector_poles(s)))
    if s.references:
        items.append(Item("references", "references", "", None, _names(s.references)))
    return Section("The model", tuple(items),
                   "ẋ = f(x) + g1(x)·u + g2(x)·w, y = h(x) (eq. 1) with m inputs, q "
                   "disturbances and q outputs, as read from the model file; the definitions "
                   "are substituted in the fields.")


def _vector_poles(s) -> str:
    """The closed loop of each output: its poles or its coefficients c_j0, c_j1, ..."""
    what, rows = (("poles", s.poles) if s.poles is not None
                  else ("coefficients", s.coefficients))
    return f"the {what} " + "; ".join(", ".join(str(v) for v in row) + f" (output {j + 1})"
                                       for j, row in enumerate(rows))


def _vector_chain(design, ex) -> Section:
    items = []
    for j, chain in enumerate(design.chains):
        out = f"h_{j + 1}"
        items += [Item(f"lie_derivatives[{j}][{k}]", f"L_f^{k} {out}", "", e)
                  for k, e in enumerate(ex[f"lie[{j}][{k}]"] for k in range(chain.rho))]
        zeros = ", ".join(f"L_g2 L_f^{k} {out} ≡ 0" for k in range(chain.rho - 1))
        items += [
            Item(f"relative_degree[{j}]", f"relative degree ρ_{j + 1} from w to {out}",
                 "Assumption 1", sp.Integer(chain.rho),
                 (zeros + " (every column of g2); " if zeros else "")
                 + f"L_g2 L_f^{chain.rho - 1} {out} ≢ 0 (some column)"),
            Item(f"output_derivative[{j}]", f"φ_{j + 1} = L_f^(ρ_{j + 1}−1) {out}",
                 "eqs. 5, 6", ex[f"phi[{j}]"])]
    items.append(Item("n", f"decoupling matrix D(x), {_size(design.n)}", "Assumption 1",
                      ex["n"], "D_jk = L_(g2,k) L_f^(ρ_j−1) h_j: row j is output j, column k "
                      "disturbance k; the scalar n(x) is its 1×1 case"))
    return Section("Relative degrees and the decoupling matrix D(x)", tuple(items),
                   "For each output h_j the Lie-derivative chain L_f^k h_j, k = 0 … ρ_j−1, and "
                   "the first L_g2 L_f^k h_j that is not identically zero.")


def _vector_nominal(s) -> str:
    """x̄ where bandwidth or error_bound designed P0
    (:func:`~dobc_sym.design.gain.nominal_point`)."""
    at = nominal_point(s)
    where = "nominal" if s.nominal is not None else "the domain's centre"
    return ", ".join(f"{x.name} = {float(v):g}" for x, v in at.items()) + f" ({where})"


def _vector_gain(design) -> list:
    s = design.system
    if s.bandwidth is not None:
        source = (f"designed: P0 = λ·D(x̄)⁻¹ with the bandwidth λ = {float(s.bandwidth):g} 1/s "
                  f"at the nominal point x̄: {_vector_nominal(s)}, so that P0·D(x̄) = λ·I")
    elif s.error_bound is not None:
        source = (f"designed: P0 = c·D(x̄)⁻¹ at the nominal point x̄: {_vector_nominal(s)}, "
                  f"the scale c chosen from the certified rate so that wd/λ0 ≤ error_bound = "
                  f"{float(s.error_bound):g}")
    else:
        source = "given in the model file ([observer] P0)"
    q = design.p0.rows
    names = ", ".join(str(e) for e in list(design.p0_symbol)[:min(2, q * q)])
    return [Item("p0", f"P0, the observer gain, {_size(design.p0)}", "Remark 2", design.p0,
                 f"{source}; in the formulas its entries are {names}, … (row, column)")]


def _vector_rates(design) -> list:
    lam = float(design.lambda0)
    beside = (f"; the bandwidth that designed P0 is {float(design.system.bandwidth):g} 1/s"
              if design.system.bandwidth is not None else "")
    return [
        Item("lambda0", "λ0 ≤ min over the domain of λ_min(½(P0·D(x) + (P0·D(x))ᵀ))",
             "eq. 10", design.lambda0,
             f"= {lam:.6g} 1/s, {design.lambda0_method}: the error e = w − ŵ obeys "
             "ė = ẇ − P0·D(x)·e, so d‖e‖²/dt ≤ −2λ0‖e‖² + 2‖ẇ‖‖e‖ and e decays at least at "
             f"the rate λ0{beside}"),
        Item("rate_max", "ν ≥ max over the domain of ‖P0·D(x)‖₂", "", design.rate_max,
             f"= {float(design.rate_max):.6g} 1/s, the fastest error rate (it limits the "
             "sample time)")]


def _vector_observer(design, ex) -> Section:
    items = _vector_gain(design) + _vector_rates(design) + [
        Item("p", "p(x) = P0·φ(x)", "eq. 6", ex["p"]),
        Item("l", f"l(x) = ∂p/∂x, {_size(design.l)}", "eq. 5", ex["l"]),
        Item("z_dot", "ż = −l g2 (z + p) − l (f + g1 u)", "eq. 3", ex["z_dot"],
             "l·g2 = P0·D(x): ż = −P0·D(x)·(z + p) − P0·L_(f+g1 u) φ"),
        Item("w_hat", "ŵ = z + p", "eq. 3", ex["w_hat"])]
    bound = design.estimation_error_bound
    if bound is not None:
        items.append(Item("estimation_error_bound", "bound on ‖w − ŵ‖₂: wd/λ0", "eq. 7", bound,
                          f"= {float(bound):.6g}, with the disturbance rate wd = "
                          f"{design.disturbance_rate}: the steady estimation error is at most "
                          "this (from d‖e‖/dt ≤ −λ0‖e‖ + ‖ẇ‖)"))
    else:
        items.append(Item("estimation_error_bound", "bound on ‖w − ŵ‖₂", "eq. 7", None,
                          "no disturbance_rate given: wd/λ0 for a rate bound ‖ẇ‖₂ ≤ wd"))
    return Section("The disturbance observer", tuple(items),
                   "Theorem 1 with vectors: z and ŵ have q entries, P0 is q×q.")


def _vector_control(design, ex) -> Section:
    m, q = len(design.system.inputs), len(design.system.disturbances)
    items = [Item("matched", f"matching condition g1·G0 = g2, G0 {m}×{q}", "eq. 11", None,
                  f"{'holds' if design.matched else 'does not hold'}: {design.matching_reason}")]
    if design.g0 is not None:
        items.append(Item("g0", "G0(x)", "eq. 11", ex["g0"]))
    items += _vector_linearisation(design, ex)
    if ex.get("beta") is not None:
        kind = design.beta_kind
        ref = "Theorem 3" if kind == "matched" else "Yang, Chen & Li 2011, row by row"
        items.append(Item("beta", f"β(x) ({kind}), {m}×{q}", ref, ex["beta"],
                          design.beta_reason))
    else:
        items.append(Item("beta", "β(x)", "", None, f"none: {design.beta_reason}"))
    if ex.get("alpha") is not None:
        items += [Item("alpha", f"baseline α(x), {m} entries", "eq. 8", ex["alpha"]),
                  Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", ex["control"],
                       "over the states, the parameters, the references and ŵ")]
    else:
        items.append(Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", None,
                          "no [controller]: the observer only"))
    items += limits_items(design)
    if design.input_relative_degree is not None:
        items.append(zero_dynamics_item(design, "none: Σ r_j = n"))
    return Section("The composite control law", tuple(items), "Eq. (8), Theorem 3.")


def _vector_linearisation(design, ex) -> list:
    """The computed-torque baseline's parts: r_j, A(x) and its certificate, the coefficients."""
    degrees = design.input_relative_degree
    if degrees is None:
        return []
    items = [Item(f"input_relative_degree[{j}]", f"relative degree r_{j + 1} from u to h_{j + 1}",
                  "", sp.Integer(r)) for j, r in enumerate(degrees)]
    method = getattr(design.controller, "decoupling_method", None) or ""
    items.append(Item("input_gain", f"input decoupling matrix A(x), {_size(ex['input_gain'])}",
                      "", ex["input_gain"], "A_jk = L_(g1,k) L_f^(r_j−1) h_j; α = A(x)⁻¹(v − b), "
                      f"b_j = L_f^(r_j) h_j; det A(x) ≠ 0: {method}"))
    for j, c in enumerate(design.coefficients or ()):
        items.append(Item(f"coefficients[{j}]", f"closed-loop coefficients of output {j + 1} "
                          f"(c_{j + 1},0, c_{j + 1},1, …)", "", sp.ImmutableMatrix([list(c)])))
    return items


def _vector_sampled(design) -> Section:
    """The largest dt of each method of the registry that has one (r·2λ0/ν², r the radius of
    the largest disc D(−r, r) in its stability region), and those stable for every dt."""
    items = []
    for method in DISCRETIZATIONS.values():
        limit = vector_step_limit(design, method)
        if limit is None:
            text = ("none: a contraction for every dt > 0 (‖(I + dt·P0·D̄)⁻¹‖₂ ≤ 1/(1 + "
                    "dt·λ0))")
        elif method.disc_radius == 1:
            text = ("= 2·λ0/ν²: forward Euler on ė = −P0·D·e contracts for dt below it, since "
                    "‖I − dt·P0·D‖² ≤ 1 − 2·dt·λ0 + dt²·ν² (the scalar 2/(|p0|·n_max) when q = 1)")
        else:
            text = (f"= {method.disc_radius:g}·2·λ0/ν²: the disc D(−r, r), r = "
                    f"{method.disc_radius:g}, lies in the method's stability region, so by von "
                    "Neumann's inequality it contracts while ‖I − (dt/r)·P0·D‖ ≤ 1")
        items.append(Item(f"max_step.{method.name}", f"largest dt, {method.title}", "",
                          None if limit is None else sp.Float(limit, 6), text))
    return Section("Sampled-time limits", tuple(items),
                   "The observer (3) run at a sample time dt (docs/vector.md, sampled-time "
                   "update).")


#: the vectors and matrices a document shows, by attribute of the design
_VECTOR_SHAPED = ("n", "p", "l", "z_dot", "w_hat", "g0", "input_gain", "beta", "alpha", "control")


def _vector_shaped(design) -> dict:
    """key -> the vector (tuple) or matrix of each shaped quantity the design has, and the
    model's given α as ``alpha_given``."""
    out = {key: getattr(design, key, None) for key in _VECTOR_SHAPED}
    out["alpha_given"] = design.system.alpha
    return {k: v for k, v in out.items() if v is not None}


def _vector_expressions(design) -> dict:
    """Every formula the document shows, entry by entry (so that a large design is shown over
    common subexpressions of them all)."""
    out = {}
    for j, chain in enumerate(design.chains):
        for k in range(chain.rho):
            out[f"lie[{j}][{k}]"] = chain.lie_derivatives[k]
        out[f"phi[{j}]"] = chain.output_derivative
    for key, value in _vector_shaped(design).items():
        out.update({f"{key}.{i}": e for i, e in enumerate(value)})
    return out


def _vector_rebuild(design, flat: dict) -> dict:
    """The reduced expressions back in their shapes: matrices as matrices, vectors as columns."""
    ex = {k: v for k, v in flat.items() if "." not in k}
    for key, value in _vector_shaped(design).items():
        entries = [flat[f"{key}.{i}"] for i in range(len(value))]
        shape = value.shape if isinstance(value, sp.MatrixBase) else (len(entries), 1)
        ex[key] = sp.ImmutableMatrix(*shape, entries)
    return ex


# --------------------------------------------------------------------------- the layouts

@dataclass(frozen=True)
class Shape:
    """What a document of one shape says: its formulas (``expressions`` flattened,
    ``rebuild`` back in their shapes), its design sections (each (design, expressions) ->
    Section), the simulation summary's labels (key, label), the figure's caption and the
    key of a scenario disturbance's item (by the disturbance's name)."""

    expressions: Callable
    rebuild: Callable
    sections: tuple
    summary: tuple
    caption: str
    disturbance_key: Callable


SCALAR = Shape(_scalar_expressions, _scalar_rebuild,
                (_model, _chain, _observer, _control, lambda design, ex: _sampled(design)), (
    ("peak_error_with_observer", "peak |h(x) − reference| with the observer"),
    ("peak_error_without_observer", "peak |h(x) − reference| without the observer"),
    ("final_error_with_observer", "final |h(x) − reference| with the observer"),
    ("final_error_without_observer", "final |h(x) − reference| without the observer"),
    ("peak_estimation_error", "peak |w − ŵ|"),
    ("estimation_error_bound", "bound (7) |wd/(p0·n0)|"),
    ("scenario_max_disturbance_rate", "largest |dw/dt| of the scenario"),
    ("scenario_error_bound", "bound (7) at the scenario's rate"),
    ("within_estimation_error_bound", "peak |w − ŵ| within the bound (7)"),
    ("estimation_settle_time", "estimation settle time 5/(|p0|·n0)"),
), "The disturbance and its estimate ŵ; the output error with and without the observer.",
    lambda name: "disturbance")

VECTOR = Shape(_vector_expressions, _vector_rebuild,
                (_vector_model, _vector_chain, _vector_observer, _vector_control,
                 lambda design, ex: _vector_sampled(design)), (
    ("peak_error_with_observer", "peak |h_j(x) − reference_j| with the observer, per output"),
    ("peak_error_without_observer", "peak |h_j(x) − reference_j| without the observer"),
    ("final_error_with_observer", "final |h_j(x) − reference_j| with the observer"),
    ("final_error_without_observer", "final |h_j(x) − reference_j| without the observer"),
    ("peak_estimation_error", "peak ‖w − ŵ‖₂ after the estimation settle time"),
    ("peak_estimation_error_per_disturbance", "peak |w_k − ŵ_k|, per disturbance"),
    ("estimation_error_bound", "bound (7) wd/λ0"),
    ("scenario_max_disturbance_rate", "largest ‖dw/dt‖₂ of the scenario"),
    ("scenario_error_bound", "bound (7) at the scenario's rate"),
    ("within_estimation_error_bound", "peak ‖w − ŵ‖₂ within the bound (7)"),
    ("estimation_settle_time", "estimation settle time 5/λ0"),
), "Each disturbance and its estimate; each output's error with and without the observer.",
    lambda name: f"disturbance.{name}")


def shape_of(design) -> Shape:
    """The :class:`Shape` of ``design``'s document (a scalar or a vector model; an exosystem
    observer's, #22, is that shape with its own observer section)."""
    shape = VECTOR if getattr(design.system, "is_vector", False) else SCALAR
    if getattr(design, "exosystem", None) is not None:
        from .exo_section import exo_shape
        return exo_shape(shape)
    return shape


__all__ = ["Shape", "SCALAR", "VECTOR", "shape_of"]
