"""What the report of a vector model says (issue #14): m inputs, q disturbances, q outputs.

The same kinds of :class:`~.document.Item` and :class:`~.document.Section` as the scalar
document (the templates print both), over a :class:`~dobc_sym.design.vector.VectorDerivation`:
the model with g1 (n×m) and g2 (n×q), each output's relative degree ρ_j and φ_j, the decoupling
matrix D(x), P0 (given, or designed from the bandwidth), the certified rate λ0 and the fastest
rate ν, the observer p, l, ż, ŵ, the bound wd/λ0, matching G0 and β, the controller when the
design has one, the step limits of the registry's methods and the warnings.  docs/vector.md states the design.
"""
from __future__ import annotations

import sympy as sp

from ..design.discrete import DISCRETIZATIONS
from ..design.discrete import vector_step_limit
from ..design.vector import nominal_point
from .document import (Document, Item, Section, assemble, disturbance_item, model_data,
                       run_simulation, scenario_items, simulation_figure, zero_dynamics_item)
from .math import SIZE_LIMIT, over_subexpressions


def _column(v) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(list(v))


def _names(symbols) -> str:
    return ", ".join(x.name for x in symbols)


def _size(m) -> str:
    return f"{m.rows}×{m.cols}"


def _model(design, ex) -> Section:
    s = design.system
    n, m, q = len(s.states), len(s.inputs), len(s.disturbances)
    items = [Item("states", "state x", "eq. 1", _column(s.states), f"n = {n}"),
             Item("inputs", "inputs u", "eq. 1", _column(s.inputs), f"m = {m}"),
             Item("disturbances", "disturbances w", "eq. 2", _column(s.disturbances),
                  f"q = {q}, of bounded variation ‖dw/dt‖₂ ≤ wd"),
             Item("f", "f(x)", "eq. 1", _column(s.f)),
             Item("g1", f"g1(x), {_size(s.g1)}", "eq. 1", s.g1,
                  "column k multiplies the input u_k: " + _names(s.inputs)),
             Item("g2", f"g2(x), {_size(s.g2)}", "eq. 1", s.g2,
                  "column k multiplies the disturbance w_k: " + _names(s.disturbances)),
             Item("h", "h(x), one output per disturbance", "eq. 1", _column(s.h))]
    items += model_data(s, "the box over which λ0, ν (and det A(x)) are certified")
    if ex.get("alpha_given") is not None:
        items.append(Item("alpha_given", f"baseline α (given), {m} entries", "eq. 8",
                          ex["alpha_given"]))
    elif s.controller_kind == "feedback_linearization":
        items.append(Item("controller_kind", "baseline α", "", None,
                          "feedback linearisation (computed torque for a robot arm) with "
                          + _poles(s)))
    if s.references:
        items.append(Item("references", "references", "", None, _names(s.references)))
    return Section("The model", tuple(items),
                   "ẋ = f(x) + g1(x)·u + g2(x)·w, y = h(x) (eq. 1) with m inputs, q "
                   "disturbances and q outputs, as read from the model file; the definitions "
                   "are substituted in the fields.")


def _poles(s) -> str:
    """The closed loop of each output: its poles or its coefficients c_j0, c_j1, ..."""
    what, rows = (("poles", s.poles) if s.poles is not None
                  else ("coefficients", s.coefficients))
    return f"the {what} " + "; ".join(", ".join(str(v) for v in row) + f" (output {j + 1})"
                                       for j, row in enumerate(rows))


def _chain(design, ex) -> Section:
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


def _nominal(s) -> str:
    """x̄ where bandwidth or error_bound designed P0 (:func:`~dobc_sym.design.vector.nominal_point`)."""
    at = nominal_point(s)
    where = "nominal" if s.nominal is not None else "the domain's centre"
    return ", ".join(f"{x.name} = {float(v):g}" for x, v in at.items()) + f" ({where})"


def _gain(design) -> list:
    s = design.system
    if s.bandwidth is not None:
        source = (f"designed: P0 = λ·D(x̄)⁻¹ with the bandwidth λ = {float(s.bandwidth):g} 1/s "
                  f"at the nominal point x̄: {_nominal(s)}, so that P0·D(x̄) = λ·I")
    elif s.error_bound is not None:
        source = (f"designed: P0 = c·D(x̄)⁻¹ at the nominal point x̄: {_nominal(s)}, the scale "
                  f"c chosen from the certified rate so that wd/λ0 ≤ error_bound = "
                  f"{float(s.error_bound):g}")
    else:
        source = "given in the model file ([observer] P0)"
    q = design.p0.rows
    names = ", ".join(str(e) for e in list(design.p0_symbol)[:min(2, q * q)])
    return [Item("p0", f"P0, the observer gain, {_size(design.p0)}", "Remark 2", design.p0,
                 f"{source}; in the formulas its entries are {names}, … (row, column)")]


def _rates(design) -> list:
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


def _observer(design, ex) -> Section:
    items = _gain(design) + _rates(design) + [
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


def _control(design, ex) -> Section:
    m, q = len(design.system.inputs), len(design.system.disturbances)
    items = [Item("matched", f"matching condition g1·G0 = g2, G0 {m}×{q}", "eq. 11", None,
                  f"{'holds' if design.matched else 'does not hold'}: {design.matching_reason}")]
    if design.g0 is not None:
        items.append(Item("g0", "G0(x)", "eq. 11", ex["g0"]))
    items += _linearisation(design, ex)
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
    if design.input_relative_degree is not None:
        items.append(_zero_dynamics(design))
    return Section("The composite control law", tuple(items), "Eq. (8), Theorem 3.")


def _linearisation(design, ex) -> list:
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


def _zero_dynamics(design) -> Item:
    if design.zero_dynamics is None:
        return Item("zero_dynamics", "zero dynamics", "", None, "none: Σ r_j = n")
    return zero_dynamics_item(design)


def _sampled(design) -> Section:
    """The largest dt of each method of the registry that has one (r·2λ0/ν², r the radius of
    the largest disc D(−r, r) in its stability region), and those stable for every dt."""
    items = []
    for method in DISCRETIZATIONS.values():
        limit = vector_step_limit(design, method)
        if limit is None:
            items.append(Item(f"max_step.{method.name}", f"largest dt, {method.title}", "", None,
                              "none: a contraction for every dt > 0 (‖(I + dt·P0·D̄)⁻¹‖₂ ≤ "
                              "1/(1 + dt·λ0))"))
        elif method.disc_radius == 1:
            items.append(Item(f"max_step.{method.name}", f"largest dt, {method.title}", "",
                              sp.Float(limit, 6),
                              "= 2·λ0/ν²: forward Euler on ė = −P0·D·e contracts for dt below "
                              "it, since ‖I − dt·P0·D‖² ≤ 1 − 2·dt·λ0 + dt²·ν² (the scalar "
                              "2/(|p0|·n_max) when q = 1)"))
        else:
            items.append(Item(f"max_step.{method.name}", f"largest dt, {method.title}", "",
                              sp.Float(limit, 6),
                              f"= {method.disc_radius:g}·2·λ0/ν²: the disc D(−r, r), r = "
                              f"{method.disc_radius:g}, lies in the method's stability region, "
                              "so by von Neumann's inequality it contracts while ‖I − "
                              "(dt/r)·P0·D‖ ≤ 1"))
    return Section("Sampled-time limits", tuple(items),
                   "The observer (3) run at a sample time dt (docs/vector.md, sampled-time "
                   "update).")


#: the summary a vector run reports: key, label (lists are per output or per disturbance)
_SUMMARY = (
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
)


def _value(v) -> str:
    if isinstance(v, list):
        return "(" + ", ".join(_value(x) for x in v) + ")"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _simulation(design):
    """The section and the figure of the [simulation] table (one panel per disturbance and per
    output), and the simulation's warnings."""
    from ..sim.scenario import components
    result, notes = run_simulation(design)
    sc, summary, s = result.scenario, result.summary(), design.system
    items = scenario_items(s, sc)
    items += [disturbance_item(f"disturbance.{w.name}", w.name, dist)
              for w, dist in zip(s.disturbances, components(sc))]
    items += [Item(f"summary.{key}", label, "", None, _value(summary[key]))
              for key, label in _SUMMARY if summary.get(key) is not None]
    figure, more = simulation_figure(result, design, "Each disturbance and its estimate; each "
                                     "output's error with and without the observer.")
    return Section("Closed-loop simulation", tuple(items),
                   "The plant (1) with the observer (3) and the law (8), and with the baseline α "
                   "alone, over the model's [simulation] scenario.", figure=True), figure, \
        notes + more


#: the vectors and matrices a document shows, by attribute of the design
_SHAPED = ("n", "p", "l", "z_dot", "w_hat", "g0", "input_gain", "beta", "alpha", "control")


def _shaped(design) -> dict:
    """key -> the vector (tuple) or matrix of each shaped quantity the design has, and the
    model's given α as ``alpha_given``."""
    out = {key: getattr(design, key, None) for key in _SHAPED}
    out["alpha_given"] = design.system.alpha
    return {k: v for k, v in out.items() if v is not None}


def _expressions(design) -> dict:
    """Every formula the document shows, entry by entry (so that a large design is shown over
    common subexpressions of them all)."""
    out = {}
    for j, chain in enumerate(design.chains):
        for k in range(chain.rho):
            out[f"lie[{j}][{k}]"] = chain.lie_derivatives[k]
        out[f"phi[{j}]"] = chain.output_derivative
    for key, value in _shaped(design).items():
        out.update({f"{key}.{i}": e for i, e in enumerate(value)})
    return out


def _rebuild(design, flat: dict) -> dict:
    """The reduced expressions back in their shapes: matrices as matrices, vectors as columns."""
    ex = {k: v for k, v in flat.items() if "." not in k}
    for key, value in _shaped(design).items():
        entries = [flat[f"{key}.{i}"] for i in range(len(value))]
        shape = value.shape if isinstance(value, sp.MatrixBase) else (len(entries), 1)
        ex[key] = sp.ImmutableMatrix(*shape, entries)
    return ex


def build(design, *, version: str, simulation: bool = True, code=None,
          limit: int = SIZE_LIMIT) -> Document:
    """The document of the vector design ``design`` (the scalar :func:`.document.build`'s
    arguments)."""
    flat, subs = over_subexpressions(_expressions(design), limit)
    ex = _rebuild(design, flat)
    sections = [_model(design, ex), _chain(design, ex), _observer(design, ex),
                _control(design, ex), _sampled(design)]
    simulated = (_simulation(design) if simulation and design.system.simulation is not None
                 else None)
    return assemble(design, sections, simulated, version=version, code=code, subs=subs,
                    limit=limit)
