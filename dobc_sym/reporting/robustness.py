"""The report's robustness section (#23 items 2, 4, 5), for a model with parameter ranges: the
box, the lumped disturbance the nominal observer estimates on the true plant and what it
means, the local (linearised) certificate and, with the [simulation] table, the sampled runs
over the box and their witnesses.  A model without ranges has no such section (its reports
are unchanged)."""
from __future__ import annotations

import warnings

from .items import Item, Section

#: the Latin-hypercube points a report runs beside the box's corners
REPORT_SAMPLES = 8

_LUMPED = ("What the nominal observer estimates on the true plant: ŵ' = p0·n̂·(w_eq − ŵ), so ŵ "
           "follows w_eq, which holds the disturbance and the model error Δf + Δg1·u (true "
           "minus nominal, over the uncertain parameters).  The composite law compensates "
           "both: this is why a DOBC is robust to model error.  The compensation closes a "
           "loop through u = α + β·ŵ, so it is robust only as far as that loop is stable: the "
           "certificate and the sampled runs below say where.")


def section(design, simulation: bool) -> Section | None:
    """The section, or None for a model without parameter ranges."""
    from ..design.lumped import lumped_disturbance
    lumped = lumped_disturbance(design)
    if lumped is None:
        return None
    from ..budget import remaining
    from ..robustness import certificate, uncertain_box
    box = uncertain_box(design)
    items = [Item("robust.box", "uncertain parameters", "", None,
                  ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in box.items())
                  + " (the design uses the nominal values)")]
    many = len(lumped.w_eq) > 1
    items += [Item(f"robust.w_eq[{k}]" if many else "robust.w_eq",
                   f"lumped disturbance w_eq{f'[{k}]' if many else ''}", "", e,
                   _LUMPED if k == 0 else "") for k, e in enumerate(lumped.w_eq)]
    cert = certificate(design, remaining() or 60.0)    # within the report's budget
    at = ", ".join(f"{k} = {v:g}" for k, v in cert.operating_point.items())
    items.append(Item("robust.local", f"{cert.label} certificate", "", None,
                      f"{cert.status}{f' at {at}' if at else ''}: {cert.reason}" + _eigen(cert)))
    if simulation and design.system.simulation is not None:
        items += _sampled(design, box)
    return Section("Robustness over the parameter box", tuple(items),
                   "The true plant may have any parameter values in the box; the observer and "
                   "the law keep the nominal ones.")


def _eigen(cert) -> str:
    e = cert.eigenvalue
    return "" if e is None else f" (eigenvalue {e.real:.4g}{e.imag:+.4g}j there)"


def _worst(d: dict) -> str:
    """The worst peak error, with the worst steady one when a run lasted past the settle time
    (a scenario shorter than it has none: say so rather than print a number it lacks)."""
    steady = d["worst_steady_error"]
    return f"{d['worst_peak_error']:.4g} " + (
        f"(steady {steady:.4g})" if steady is not None else
        f"(no steady error: no run lasts past the settle time t = {d['settle_time']:.4g})")


def _sampled(design, box: dict) -> list:
    """The sampled runs of ``dobc-sym robust --samples REPORT_SAMPLES`` over the box."""
    from ..robustness.sampled import analyse
    from ..sim import SimulationWarning
    with warnings.catch_warnings():          # the diverged runs are the section's content
        warnings.simplefilter("ignore", SimulationWarning)
        sampled = analyse(design, box, samples=REPORT_SAMPLES, seed=0, progress=False)
    d, note = sampled.to_dict(), sampled.left_out_text()
    worst = "none of them" if d["worst_peak_error"] is None else _worst(d)
    items = [Item("robust.sampled", "sampled runs", "", None,
                  f"{d['runs']} runs of the [simulation] scenario ({d['corners']} corners, "
                  f"{d['latin_hypercube']} Latin-hypercube points, seed 0): {d['diverged']} "
                  f"diverged; worst peak output error of the others {worst}"
                  + ("" if note is None else f"; {note}"))]
    for i, w in enumerate(d["witnesses"][:5]):
        values = ", ".join(f"{k} = {w[k]:.6g}" for k in box)
        items.append(Item(f"robust.witness[{i}]", "witness", "", None,
                          f"{values} ({w['kind']}): "
                          f"{'diverged' if w['diverged'] else 'left the domain'}"))
    return items


__all__ = ["REPORT_SAMPLES", "section"]
