"""What a report says, independent of its format: the model, every derived quantity with the
paper's equation number, the sampled-time limits, the simulation and where the report comes from.

Items hold sympy objects (formulas) and plain text; :mod:`.render` prints the formulas and
escapes the text for each format.
"""
from __future__ import annotations

import hashlib
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path, PurePath

import sympy as sp

from ..design.discrete import DEFAULT, DISCRETIZATIONS
from ..errors import OutputError
from .math import SIZE_LIMIT, over_subexpressions


@dataclass(frozen=True)
class Item:
    """One quantity: what it is, the paper's reference, its value as a formula and/or text."""

    key: str                  # stable name (the JSON key where there is one)
    label: str                # plain text
    ref: str = ""             # "eq. 6", "Theorem 3", "Assumption 1"
    expr: object = None       # a sympy object, shown as a formula
    text: str = ""            # plain text: how it was found, why


@dataclass(frozen=True)
class Section:
    title: str
    items: tuple
    intro: str = ""
    figure: bool = False      # the figure goes at the end of this section


@dataclass(frozen=True)
class Figure:
    png: bytes
    name: str                 # the file name beside a .md or .tex report
    caption: str


@dataclass(frozen=True)
class Document:
    title: str
    provenance: tuple         # (label, text) pairs
    sections: tuple
    subexpressions: tuple = ()     # (symbol, expression): the large design's shared parts
    figure: Figure | None = None
    notes: tuple = field(default_factory=tuple)


def _date() -> str:
    """Today (UTC), or the day of ``SOURCE_DATE_EPOCH`` when set (reproducible builds)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    try:
        t = int(epoch) if epoch is not None else time.time()
    except ValueError:
        raise OutputError(f"SOURCE_DATE_EPOCH must be an integer, not {epoch!r}") from None
    try:
        return time.strftime("%Y-%m-%d", time.gmtime(t))
    except (OverflowError, OSError, ValueError):   # past what the C library's dates hold
        raise OutputError(f"SOURCE_DATE_EPOCH {epoch} is not a date this system can print "
                          "(seconds since 1970, within the year 9999)") from None


def code_listing(folder) -> tuple:
    """(name, SHA-256, size) of each file of a generated folder, by name."""
    path = Path(folder)
    if not path.is_dir():
        raise OutputError(f"--code {folder}: not a folder")
    out = []
    for p in sorted(path.iterdir(), key=lambda p: p.name):
        if p.is_file():
            data = p.read_bytes()
            out.append((p.name, hashlib.sha256(data).hexdigest(), len(data)))
    return tuple(out)


def provenance(design, version: str) -> tuple:
    s = design.system
    source = PurePath(s.source).name if s.source else "(built in Python, no model file)"
    return (("model", s.name), ("model file", source),
            ("SHA-256 of the model file", s.source_sha256 or "(none: no model file)"),
            ("dobc-sym", version),
            ("date", _date() + " (UTC; SOURCE_DATE_EPOCH fixes it for reproducible reports)"))


def _vector(v) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(list(v))


def model_data(s, certified: str) -> list:
    """The parameters, the domain (``certified`` says what is certified over it) and the
    definitions of the system ``s``."""
    items = []
    if s.parameters:
        items.append(Item("parameters", "parameters", "", sp.Tuple(
            *(sp.Eq(sym, value, evaluate=False) for sym, value in s.parameters.items()))))
    if s.domain:
        items.append(Item("domain", "domain", "", sp.Tuple(
            *(sp.Contains(x, sp.Interval(sp.Float(lo, 15), sp.Float(hi, 15)), evaluate=False)
              for x, (lo, hi) in s.domain.items())), certified))
    for name, value in dict(getattr(s, "definitions", None) or {}).items():
        items.append(Item(f"definition.{name}", f"definition {name}", "", value))
    return items


def _model(design, exprs) -> Section:
    s = design.system
    items = [Item("states", "state x", "eq. 1", _vector(s.states)),
             Item("input", "input and disturbance", "eq. 2", None,
                  f"input {s.input.name}; disturbance {s.disturbance.name}, of bounded "
                  f"variation |d{s.disturbance.name}/dt| ≤ wd"),
             Item("f", "f(x)", "eq. 1", _vector(s.f)),
             Item("g1", "g1(x)", "eq. 1", _vector(s.g1)),
             Item("g2", "g2(x)", "eq. 1", _vector(s.g2)),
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
                          _vector(design.coefficients)))
    if design.alpha is not None:
        items += [Item("alpha", "baseline α(x)", "eq. 8", exprs["alpha"]),
                  Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", exprs["control"])]
    else:
        items.append(Item("control", "u = α(x) + β(x)·ŵ", "eq. 8", None,
                          "no [controller]: the observer only"))
    items.append(zero_dynamics_item(design))
    return Section("The composite control law", tuple(items), "Eq. (8), Theorem 3.")


def zero_dynamics_item(design) -> Item:
    zd = design.zero_dynamics
    if zd is None:
        why = ("none: r = n" if design.input_relative_degree is not None
               else "not computed: no input relative degree")
        return Item("zero_dynamics", "zero dynamics", "", None, why)
    if not zd["computed"]:
        return Item("zero_dynamics", "zero dynamics", "", None, zd["reason"])
    values = ", ".join(f"{complex(a, b):.4g}" for a, b in zd["eigenvalues"]) or "none"
    return Item("zero_dynamics", "zero dynamics (linearised)", "", None,
                f"at x = {zd['equilibrium']}: eigenvalues {values} "
                f"({_stability_words(zd)})")


def _stability_words(zd: dict) -> str:
    """How the report names the exact verdict (design.zero_stability)."""
    if zd.get("stability") == "marginal":
        return f"marginally stable: {zd['reason']}"
    if zd.get("stability") == "undecided":
        return zd["reason"]
    return "asymptotically stable" if zd["stable"] else "not asymptotically stable"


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


def warning_section(design, extra) -> Section:
    texts = (*design.warnings, *extra)
    items = tuple(Item(f"warning[{i}]", "warning", "", None, w) for i, w in enumerate(texts))
    return Section("Warnings", items or (Item("warnings", "warnings", "", None, "none"),))


def _simulation(design, with_figure: bool):
    """The section and the figure of the [simulation] table, and the simulation's warnings."""
    result, notes = run_simulation(design)
    sc, summary = result.scenario, result.summary()
    s = design.system
    items = scenario_items(s, sc)
    items.append(disturbance_item("disturbance", s.disturbance.name, sc.disturbance))
    for key, label in _SUMMARY:
        value = summary.get(key)
        if value is not None:
            items.append(Item(f"summary.{key}", label, "", None,
                              f"{value:.6g}" if isinstance(value, float) else str(value)))
    figure, more = simulation_figure(result, design) if with_figure else (None, ())
    return Section("Closed-loop simulation", tuple(items),
                   "The plant (1) with the observer (3) and the law (8), and with the baseline α "
                   "alone, over the model's [simulation] scenario.", figure=True), figure, \
        notes + more


def scenario_items(s, sc) -> list:
    """The scenario ``sc`` of the system ``s``: its times, x0 and the references."""
    items = [Item("scenario", "scenario", "", None,
                  f"t from 0 to {sc.t_final:g}, output every {sc.dt:g}, x0 = "
                  f"({', '.join(f'{v:g}' for v in sc.x0)})")]
    for r, e in zip(s.references, sc.references):
        items.append(Item(f"reference.{r.name}", f"reference {r.name}(t)", "", e))
    return items


_CAPTION = "The disturbance and its estimate ŵ; the output error with and without the observer."


def run_simulation(design):
    """The run of the model's [simulation] table and the simulation's warnings, one line each."""
    from ..sim import SimulationWarning, simulate  # lazy: numpy and CasADi
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SimulationWarning)
        result = simulate(design)
    return result, tuple(" ".join(str(w.message).split()) for w in caught
                         if issubclass(w.category, SimulationWarning))


def disturbance_item(key: str, name: str, dist) -> Item:
    """A scenario's disturbance ``name``: its expression of t, or the table it interpolates."""
    if dist.expression is not None:
        return Item(key, f"disturbance {name}(t)", "", dist.expression)
    pts = ", ".join(f"({t:g}, {w:g})" for t, w in zip(dist.table_t, dist.table_w))
    return Item(key, f"disturbance {name}(t)", "", None,
                f"piecewise linear through (t, {name}) = {pts}")


def simulation_figure(result, design, caption: str = _CAPTION) -> tuple:
    """The run's figure (None without matplotlib) and the note that says why there is none."""
    figure = _figure(result, design, caption)
    if figure is None:
        return None, ("no figure: matplotlib is not installed (pip install 'dobc-sym[plot]')",)
    return figure, ()


_SUMMARY = (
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
)


def _figure(result, design, caption: str) -> Figure | None:
    import importlib.util
    if importlib.util.find_spec("matplotlib") is None:
        return None
    from ..plot import figure_png  # deferred: matplotlib is optional and slow to import
    # the name holds only letters, digits and "-": safe in a LaTeX or Markdown file name
    return Figure(figure_png(result, dpi=96), design.name.replace("_", "-") + "-figure.png",
                  caption)


#: the derived expressions a report shows (with l and L_f^k h, entry by entry)
_EXPRESSIONS = ("output_derivative", "n", "p", "z_dot", "w_hat", "g0", "beta", "alpha", "control",
                "input_gain")


def build(design, *, version: str, simulation: bool = True, code=None,
          limit: int = SIZE_LIMIT) -> Document:
    """The document of ``design``: ``simulation`` runs the model's [simulation] table (if any)
    for the figure and the summary; ``code`` lists the files of a generated folder.  A vector
    model's document is :func:`.vector.build`'s."""
    if getattr(design.system, "is_vector", False):
        from . import vector
        return vector.build(design, version=version, simulation=simulation, code=code,
                            limit=limit)
    exprs = {k: getattr(design, k) for k in _EXPRESSIONS}
    exprs.update({f"l[{i}]": e for i, e in enumerate(design.l)})
    exprs.update({f"lie[{k}]": e for k, e in enumerate(design.lie_derivatives)})
    exprs, subs = over_subexpressions(exprs, limit)
    exprs["l"] = [exprs.pop(f"l[{i}]") for i in range(len(design.l))]
    exprs["lie_derivatives"] = [exprs.pop(f"lie[{k}]")
                                for k in range(len(design.lie_derivatives))]
    sections = [_model(design, exprs), _chain(design, exprs), _observer(design, exprs),
                _control(design, exprs), _sampled(design)]
    simulated = (_simulation(design, True) if simulation and design.system.simulation is not None
                 else None)
    return assemble(design, sections, simulated, version=version, code=code, subs=subs,
                    limit=limit)


def assemble(design, sections: list, simulated, *, version: str, code, subs,
             limit: int) -> Document:
    """The document: the design's ``sections``, the simulation's (``simulated``: None, or its
    section, figure and warnings), the warnings, the listing of ``code`` and the provenance."""
    figure, notes = None, ()
    if simulated is not None:
        section, figure, notes = simulated
        sections = [*sections, section]
    sections = [*sections, warning_section(design, notes)]
    if code is not None:
        sections.append(code_section(code))
    return Document(f"DOBC design: {design.name}", provenance(design, version),
                    tuple(sections), tuple(subs), figure, large_note(subs, limit))


def code_section(code) -> Section:
    """The files of the generated folder ``code``, each with its SHA-256 and size."""
    files = code_listing(code)
    return Section("Generated code", tuple(
        Item(f"code.{name}", name, "", None, f"SHA-256 {digest}, {size} bytes")
        for name, digest, size in files) or (Item("code", "files", "", None, "none"),))


def large_note(subs, limit: int) -> tuple:
    """The note of a design shown over common subexpressions (none otherwise)."""
    return ((f"The design's expressions exceed {limit} operations: they are shown over the "
             f"{len(subs)} common subexpressions σ_k listed first (as the JSON does).",)
            if subs else ())
