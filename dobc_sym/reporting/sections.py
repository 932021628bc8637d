"""The design's sections of a report, one function each for every shape: a scalar model's
n(x), n0 and p0 (Theorem 1) are the 1×1 case of a vector model's (#14) relative degrees ρ_j,
the decoupling matrix D(x), P0 with its certified rate λ0 and the fastest rate ν, G0 and the
computed-torque parts (docs/vector.md).  Each shape is a :class:`Shape`, the table
:mod:`.document`'s one build path reads: the expressions it shows (flattened, so that a large
design is shown over common subexpressions of them all, and rebuilt in their shapes), its
sections and its simulation's words; what differs by shape only in words (h or h_j, |w − ŵ| or
‖w − ŵ‖₂, the order of the controller's parts) is a field of it, and what differs for real
reasons (the gain p0 with its certified n0, or P0 with its certified λ0; their step limits) a
strategy it names.  The model's section is the one left per shape: its items differ.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import sympy as sp

from ..design.discrete import DEFAULT, DISCRETIZATIONS
from ..design.gain import nominal_point
from .items import Item, Section, limits_items, model_data, zero_dynamics_item
from .math import flattened, reshaped


def _entries(v) -> sp.ImmutableMatrix:
    """The entries of ``v`` as a column."""
    return sp.ImmutableMatrix(list(v))


def _names(symbols) -> str:
    return ", ".join(x.name for x in symbols)


def _size(m) -> str:
    return f"{m.rows}×{m.cols}"


def _words(design) -> dict:
    """The words of the model's shape (:data:`_WORDS`; an exosystem observer's too)."""
    vector = bool(getattr(design.system, "is_vector", False))
    return {key: pair[vector] for key, pair in _WORDS.items()}


def _sub(w: dict, j: int) -> str:
    """The subscript of output (or entry) ``j``: none for a scalar model."""
    return f"_{j + 1}" if w["vector"] else ""


def _at(w: dict, j: int) -> str:
    """The key suffix of output (or entry) ``j``: none for a scalar model."""
    return f"[{j}]" if w["vector"] else ""


def _sized(w: dict, label: str, m) -> str:
    """``label`` with the size of the matrix ``m`` (a vector model's)."""
    return f"{label}, {_size(m)}" if w["vector"] else label


def _listed(v) -> list:
    """A squeezed quantity's entries: ``v`` itself when a vector, else ``[v]``."""
    return list(v) if isinstance(v, (tuple, list)) else [v]


# --------------------------------------------------------------------------- the sections


def _chain(design, ex) -> Section:
    w = _words(design)
    every, some = w["columns"]
    items = []
    for j, chain in enumerate(design.chains):
        out, at, rho = "h" + _sub(w, j), _at(w, j), chain.rho
        items += [Item(f"lie_derivatives{at}[{k}]", f"L_f^{k} {out}", "", ex[f"lie[{j}][{k}]"])
                  for k in range(rho)]
        zeros = ", ".join(f"L_g2 L_f^{k} {out} ≡ 0" for k in range(rho - 1))
        items += [
            Item(f"relative_degree{at}", f"relative degree ρ{_sub(w, j)} from w to {out}",
                 "Assumption 1", sp.Integer(rho),
                 (zeros + f"{every}; " if zeros else "") + f"L_g2 L_f^{rho - 1} {out} ≢ 0{some}"),
            Item(f"output_derivative{at}", w["phi"].format(j=_sub(w, j)), "eqs. 5, 6",
                 ex[f"phi[{j}]"])]
    items += w["decoupling"](design, ex)
    title, intro = w["chain"]
    return Section(title, tuple(items), intro)


def _observer(design, ex) -> Section:
    w = _words(design)
    items = w["gain"](design) + [
        Item("p", w["p"], "eq. 6", ex["p"]),
        Item("l", _sized(w, "l(x) = ∂p/∂x", design.l), "eq. 5", ex["l"]),
        Item("z_dot", "ż = −l g2 (z + p) − l (f + g1 u)", "eq. 3", ex["z_dot"], w["z_dot"]),
        Item("w_hat", "ŵ = z + p", "eq. 3", ex["w_hat"]),
        _bound(design, w)]
    return Section("The disturbance observer", tuple(items), w["observer"])


def _bound(design, w: dict) -> Item:
    """The bound (7) on the estimation error, or what it needs: the disturbance rate wd."""
    bound, norm, (formula, why, rate) = design.estimation_error_bound, w["norm"], w["bound"]
    if bound is None:
        return Item("estimation_error_bound", f"bound on {norm}", "eq. 7", None,
                    f"no disturbance_rate given: {formula} for a rate bound {rate}")
    return Item("estimation_error_bound", f"bound on {norm}: {formula}", "eq. 7", bound,
                f"= {float(bound):.6g}, with the disturbance rate wd = "
                f"{design.disturbance_rate}: the steady estimation error is at most this ({why})")


def _control(design, ex) -> Section:
    w = _words(design)
    m, q = len(design.system.inputs), len(design.system.disturbances)
    g0 = "G0" if w["vector"] else "g0"
    holds = "holds" if design.matched else "does not hold"
    items = [Item("matched", f"matching condition g1·{g0} = g2" + (f", G0 {m}×{q}" if w["vector"]
                                                                    else ""), "eq. 11", None,
                  f"{holds}: {design.matching_reason}")]
    if ex.get("g0") is not None:
        items.append(Item("g0", f"{g0}(x)", "eq. 11", ex["g0"]))
    for part in w["parts"]:
        items += part(design, ex, w)
    if ex.get("alpha") is not None:
        items += [Item("alpha", "baseline α(x)" + (f", {m} entries" if w["vector"] else ""),
                       "eq. 8", ex["alpha"]),
                  Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", ex["control"], w["control"])]
    else:
        items.append(Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", None,
                          "no [controller]: the observer only"))
    items += limits_items(design)
    none, always = w["zero_dynamics"]
    if always or design.input_relative_degree is not None:
        items.append(zero_dynamics_item(design, none))
    return Section("The composite control law", tuple(items), "Eq. (8), Theorem 3.")


def _input_degrees(design, ex, w: dict) -> list:
    """The relative degree r (r_j of each output) from u, and L_g1 L_f^(r−1) h or A(x)."""
    degrees = design.input_relative_degree
    if degrees is None:
        return []
    items = [Item(f"input_relative_degree{_at(w, j)}",
                  f"relative degree r{_sub(w, j)} from u to h{_sub(w, j)}", "", sp.Integer(r))
             for j, r in enumerate(_listed(degrees))]
    label, text = w["input_gain"]
    method = getattr(design.controller, "decoupling_method", None) or ""
    return items + [Item("input_gain", _sized(w, label, ex["input_gain"]), "", ex["input_gain"],
                         text.format(method=method))]


def _coefficients(design, ex, w: dict) -> list:
    """The closed loop's coefficients (each output's, of a vector model)."""
    label, shown = w["coefficients"]
    rows = design.coefficients if w["vector"] else [design.coefficients]
    return [Item(f"coefficients{_at(w, j)}", label.format(j=j + 1), "", shown(c))
            for j, c in enumerate(rows or ()) if c is not None]


def _beta(design, ex, w: dict) -> list:
    """β of the law: −g0 (Theorem 3) or the mismatched β, or why there is none."""
    ref, none = w["beta"]
    if ex.get("beta") is None:
        return [Item("beta", "β(x)", "", None, none.format(reason=design.beta_reason))]
    kind = design.beta_kind
    return [Item("beta", _sized(w, f"β(x) ({kind})", ex["beta"]),
                 "Theorem 3" if kind == "matched" else ref, ex["beta"], design.beta_reason)]


def _sampled(design) -> Section:
    """The largest dt of each method of the registry (its ``dt_limit`` for this design), and
    those stable for every dt."""
    w = _words(design)
    items = []
    for method in DISCRETIZATIONS.values():
        limit = method.dt_limit(design)
        label, text = w["step"](method, design)
        items.append(Item(f"max_step.{method.name}", label, "",
                          None if limit is None else sp.Float(float(limit), 6), text))
    return Section("Sampled-time limits", tuple(items),
                   f"The observer (3) run at a sample time dt ({w['sampled']}).")


# ------------------------------------------------------------------- a scalar model's parts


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


def _scalar_decoupling(design, ex) -> list:
    """n(x) and its certified bounds n0 (the sign p0 takes) and n_max (Assumption 1)."""
    return [
        Item("n", "n(x) = L_g2 L_f^(ρ−1) h", "Assumption 1", ex["n"]),
        Item("n0", "n0 = min |n(x)|", "Assumption 1", design.n0,
             f"{design.n0_method}; sign of n: {'+' if design.n_sign > 0 else '−'}"),
        Item("n_max", "n_max = max |n(x)|", "", design.n_max,
             "the fastest error rate is |p0|·n_max")]


def _scalar_gain(design) -> list:
    """p0 (Remark 2): how it was chosen."""
    return [Item("p0", "p0, the observer gain", "Remark 2", design.p0,
                 f"{design.p0_source}; it has the sign of n(x)")]


def _scalar_step(method, design) -> tuple:
    """A method's label and text: its summary and its limit c/(|p0|·n_max) (Remark 2)."""
    default = " (the default)" if method.name == DEFAULT else ""
    if method.step_limit is None:
        return f"{method.title}{default}", method.summary
    return (f"largest dt, {method.title}{default}", f"{method.summary}: stable only for "
            f"dt < {method.step_limit:g}/(|p0|·n_max)")


# ------------------------------------------------------------------- a vector model's parts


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


def _vector_decoupling(design, ex) -> list:
    return [Item("n", f"decoupling matrix D(x), {_size(design.n)}", "Assumption 1",
                 ex["n"], "D_jk = L_(g2,k) L_f^(ρ_j−1) h_j: row j is output j, column k "
                 "disturbance k; the scalar n(x) is its 1×1 case")]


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
                 f"{source}; in the formulas its entries are {names}, … (row, column)")
            ] + _vector_rates(design)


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


def _vector_step(method, design) -> tuple:
    """A method's label and the proof of its limit r·2λ0/ν² (r the radius of the largest disc
    D(−r, r) in its stability region), or why it is stable for every dt."""
    if method.disc_radius is None:
        text = ("none: a contraction for every dt > 0 (‖(I + dt·P0·D̄)⁻¹‖₂ ≤ 1/(1 + "
                "dt·λ0))")
    elif method.disc_radius == 1:
        text = ("= 2·λ0/ν²: forward Euler on ė = −P0·D·e contracts for dt below it, since "
                "‖I − dt·P0·D‖² ≤ 1 − 2·dt·λ0 + dt²·ν² (the scalar 2/(|p0|·n_max) when q = 1)")
    else:
        text = (f"= {method.disc_radius:g}·2·λ0/ν²: the disc D(−r, r), r = "
                f"{method.disc_radius:g}, lies in the method's stability region, so by von "
                "Neumann's inequality it contracts while ‖I − (dt/r)·P0·D‖ ≤ 1")
    return f"largest dt, {method.title}", text


# --------------------------------------------------------------------------- the formulas


def _quantities(design) -> dict:
    """The shape's quantities by key in its order (the model's given α as ``alpha_given``)."""
    return {key: design.system.alpha if key == "alpha_given" else getattr(design, key, None)
            for key in _words(design)["order"] if isinstance(key, str)}


def _expressions(design) -> dict:
    """Every formula the document shows, entry by entry (so that a large design is shown over
    common subexpressions of them all), in the shape's order: the output chains' L_f^k h_j
    (``lie[j][k]``) and φ_j (``phi[j]``), and each quantity (:func:`.math.flattened`)."""
    values, out = _quantities(design), {}
    for key in _words(design)["order"]:
        if isinstance(key, str):
            out.update(flattened({key: values[key]}))
            continue
        for j, chain in enumerate(design.chains):
            if "lie" in key:
                out.update({f"lie[{j}][{k}]": chain.lie_derivatives[k] for k in range(chain.rho)})
            if "phi" in key:
                out[f"phi[{j}]"] = chain.output_derivative
    return out


def _rebuild(design, flat: dict) -> dict:
    """The reduced expressions back in their shapes: matrices as matrices, vectors as
    columns."""
    ex = {k: v for k, v in flat.items() if "." not in k}
    return ex | reshaped(flat, _quantities(design))


# --------------------------------------------------------------------------- the layouts

#: what the sections every shape shares say, (a scalar model's, a vector model's): templates
#: whose ``{j}`` is an output's subscript (none for a scalar model), and the strategies where
#: the content differs
_WORDS = {
    "vector": (False, True),     # outputs numbered (h_1, key[0]) and quantities sized (, 2×2)
    "order": (                   # the flattening order of the formulas: it numbers their σ_k
        (("phi",), "n", "p", "z_dot", "w_hat", "g0", "beta", "alpha", "control", "input_gain",
         "l", ("lie",)),
        (("lie", "phi"), "n", "p", "l", "z_dot", "w_hat", "g0", "input_gain", "beta", "alpha",
         "control", "alpha_given")),
    "chain": (("Relative degree and n(x)", "The Lie-derivative chain L_f^k h, k = 0 … ρ−1, and "
               "the first L_g2 L_f^k h that is not identically zero."),
              ("Relative degrees and the decoupling matrix D(x)", "For each output h_j the "
               "Lie-derivative chain L_f^k h_j, k = 0 … ρ_j−1, and the first L_g2 L_f^k h_j "
               "that is not identically zero.")),
    "phi": ("L_f^(ρ−1) h", "φ{j} = L_f^(ρ{j}−1) h{j}"),
    "columns": (("", ""), (" (every column of g2)", " (some column)")),   # of ≡ 0 and ≢ 0
    "decoupling": (_scalar_decoupling, _vector_decoupling),     # (design, ex) -> n(x) or D(x)
    "gain": (_scalar_gain, _vector_gain),                       # design -> the gain's items
    "p": ("p(x) = p0·L_f^(ρ−1) h", "p(x) = P0·φ(x)"),
    "z_dot": ("", "l·g2 = P0·D(x): ż = −P0·D(x)·(z + p) − P0·L_(f+g1 u) φ"),
    "norm": ("|w − ŵ|", "‖w − ŵ‖₂"),
    "bound": (("|wd/(p0·n0)|", "e = w − ŵ obeys ė = ẇ − p0·n(x)·e, eq. 10", "wd"),  # (7), why
              ("wd/λ0", "from d‖e‖/dt ≤ −λ0‖e‖ + ‖ẇ‖", "‖ẇ‖₂ ≤ wd")),   # it holds, the rate bound
    "observer": ("Theorem 1.", "Theorem 1 with vectors: z and ŵ have q entries, P0 is q×q."),
    "parts": ((_input_degrees, _beta, _coefficients),    # the controller's parts before α
              (_input_degrees, _coefficients, _beta)),
    "input_gain": (("L_g1 L_f^(r−1) h", ""),
                   ("input decoupling matrix A(x)", "A_jk = L_(g1,k) L_f^(r_j−1) h_j; "
                    "α = A(x)⁻¹(v − b), b_j = L_f^(r_j) h_j; det A(x) ≠ 0: {method}")),
    "coefficients": (("closed loop s^r + … coefficients c0 …", _entries),   # label, a row shown
                     ("closed-loop coefficients of output {j} (c_{j},0, c_{j},1, …)",
                      lambda c: sp.ImmutableMatrix([list(c)]))),
    "beta": (("Yang, Chen & Li 2011", "{reason}"),       # the mismatched β's reference; no β
             ("Yang, Chen & Li 2011, row by row", "none: {reason}")),
    "control": ("", "over the states, the parameters, the references and ŵ"),
    "zero_dynamics": (("none: r = n", True), ("none: Σ r_j = n", False)),  # shown without r?
    "step": (_scalar_step, _vector_step),      # (method, design) -> the item's label and text
    "sampled": ("dobc-sym generate --discretization", "docs/vector.md, sampled-time update"),
}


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


#: the sections after the model's, the same for every shape
_SECTIONS = (_chain, _observer, _control, lambda design, ex: _sampled(design))

SCALAR = Shape(_expressions, _rebuild, (_model, *_SECTIONS), (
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

VECTOR = Shape(_expressions, _rebuild, (_vector_model, *_SECTIONS), (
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
