"""What a report says, independent of its format and of the model's shape: one build path —
the design's formulas over common subexpressions, the sections of its shape's
:class:`~.sections.Shape`, the [simulation] table's section and figure, the warnings, the
generated code and the provenance (:func:`~.items.assemble`).

Items hold sympy objects (formulas) and plain text; :mod:`.render` prints the formulas and
escapes the text for each format.
"""
from __future__ import annotations

import warnings

from .items import (Document, Figure, Item, Section, assemble, code_listing, code_section,
                    large_note, model_data, provenance, warning_section, zero_dynamics_item)
from . import robustness
from .math import SIZE_LIMIT, over_subexpressions
from .sections import Shape, shape_of


def build(design, *, version: str, simulation: bool = True, code=None,
          limit: int = SIZE_LIMIT) -> Document:
    """The document of ``design``, of any shape: ``simulation`` runs the model's [simulation]
    table (if any) for the figure and the summary; ``code`` lists the files of a generated
    folder; a design over ``limit`` operations is shown over common subexpressions."""
    shape = shape_of(design)
    flat, subs = over_subexpressions(shape.expressions(design), limit)
    exprs = shape.rebuild(design, flat)
    sections = [section(design, exprs) for section in shape.sections]
    if (robust := robustness.section(design, simulation)) is not None:   # ranges given (#23)
        sections.append(robust)
    simulated = (_simulation(design, shape) if simulation and design.system.simulation is not None
                 else None)
    return assemble(design, sections, simulated, version=version, code=code, subs=subs,
                    limit=limit)


def _value(v) -> str:
    if isinstance(v, list):
        return "(" + ", ".join(_value(x) for x in v) + ")"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _simulation(design, shape: Shape):
    """The section and the figure of the [simulation] table (one disturbance panel per
    disturbance, one error panel per output), and the simulation's warnings."""
    from ..sim.scenario import components
    result, notes = run_simulation(design)
    sc, summary, s = result.scenario, result.summary(), design.system
    items = scenario_items(s, sc)
    items += [disturbance_item(shape.disturbance_key(w.name), w.name, dist)
              for w, dist in zip(s.disturbances, components(sc))]
    items += [Item(f"summary.{key}", label, "", None, _value(summary[key]))
              for key, label in shape.summary if summary.get(key) is not None]
    items += compared_items(summary)
    from . import noise_gain
    points = noise_gain.sweep(design, result)     # the noise's price of speed (#24 item 3)
    if points is not None:
        from ..design.signals import signals
        items += noise_gain.items(points, signals(design).named_estimates())
    figure, more = simulation_figure(result, design, shape.caption, points)
    also = ", and with each law of [simulation] compare" if summary.get("compare") else ""
    return Section("Closed-loop simulation", tuple(items),
                   "The plant (1) with the observer (3) and the law (8), and with the baseline α "
                   f"alone{also}, over the model's [simulation] scenario.", figure=True), figure, \
        notes + more


def compared_items(summary: dict) -> list:
    """One item per law of the scenario's ``compare`` (#24 item 7): its output error's figures,
    its peak |u| and how it was tuned (the rule is in the JSON)."""
    def g(v):
        return "n/a" if v is None else f"{v:.4g}"
    out = []
    for tag, c in (summary.get("compare") or {}).items():
        tuned = (f"kp = {g(c['kp'])}, ki = {g(c['ki'])}" + (f", kd = {g(c['kd'])}" if "kd" in c
                                                          else "") if tag == "pid" else
                 f"omega_c = {g(c['controller_bandwidth'])}, omega_o = "
                 f"{g(c['observer_bandwidth'])}, b0 = {g(c['b0'])}")
        out.append(Item(f"summary.compare.{tag}", f"compared: {c['label']}", "", None,
                        f"peak error {g(c['peak_error'])}, final error {g(c['final_error'])}, "
                        f"after the settle time peak {g(c['peak_error_after_settle'])} and RMS "
                        f"{g(c['rms_error_after_settle'])}, peak |u| {g(c['peak_input'])}"
                        f"{' (diverged)' if c['diverged'] else ''}; {tuned}"))
    return out


def scenario_items(s, sc) -> list:
    """The scenario ``sc`` of the system ``s``: its times, x0 and the references."""
    items = [Item("scenario", "scenario", "", None,
                  f"t from 0 to {sc.t_final:g}, output every {sc.dt:g}, x0 = "
                  f"({', '.join(f'{v:g}' for v in sc.x0)})")]
    for r, e in zip(s.references, sc.references):
        items.append(Item(f"reference.{r.name}", f"reference {r.name}(t)", "", e))
    return items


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


def simulation_figure(result, design, caption: str, noise_gain=None) -> tuple:
    """The run's figure (None without matplotlib) and the note that says why there is none;
    with ``noise_gain`` its last panel is the noise on the estimate against the gain."""
    figure = _figure(result, design, caption, noise_gain)
    if figure is None:
        return None, ("no figure: matplotlib is not installed (pip install 'dobc-sym[plot]')",)
    return figure, ()


def _figure(result, design, caption: str, noise_gain=None) -> Figure | None:
    """The PNG of the run; an exosystem observer's (which has no noise sweep: its gain is
    placed) ends with the panel of |S(jω)| (#22 item 3)."""
    import importlib.util
    if importlib.util.find_spec("matplotlib") is None:
        return None
    from ..plot import figure_png  # deferred: matplotlib is optional and slow to import
    response = None
    if noise_gain is None and design.exosystem is not None:
        from .exo_section import response_curve
        response = response_curve(design)
    png = figure_png(result, dpi=96, noise_gain=noise_gain, response=response)
    # the name holds only letters, digits and "-": safe in a LaTeX or Markdown file name
    return Figure(png, design.name.replace("_", "-") + "-figure.png", caption)


__all__ = ["Document", "Figure", "Item", "Section", "assemble", "build", "code_listing",
           "code_section", "compared_items", "disturbance_item", "large_note", "model_data",
           "provenance", "run_simulation", "scenario_items", "simulation_figure", "warning_section",
           "zero_dynamics_item"]
