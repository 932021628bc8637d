"""What a Monte-Carlo batch varies, and that it is something the runs use (#23 item 3).

A parameter has up to four users in a run: the true plant (f, g1, g2, h, at the plant's own
parameter vector), the observer (ż, ŵ) and the controller (u, α), both at the design's vector,
and the scenario (its references and disturbance, at the model's values).  ``--vary`` spreads
the true plant's parameters: the design keeps its nominal values, as a design deployed on an
uncertain plant does.  ``--vary-design`` spreads the design's values instead: the observer's
and controller's CasADi Functions take them as parameters, so each run re-binds them (nothing
is re-derived); what the design derived exactly from the nominal values stays as derived
(:func:`held_at_nominal` says what).  A name no part of the run uses, or used by another part
than the one asked, is refused in one line.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from ..design.signals import signals
from ..errors import ModelError

PLANT, DESIGN = "plant", "design"
#: what each kind of spread must reach: the parts of a run, and their name in an error
_PARTS = {PLANT: ({"plant"}, "the true plant (f, g1, g2, h)"),
          DESIGN: ({"observer", "controller"}, "the design (observer or controller)")}
_OTHER = {PLANT: DESIGN, DESIGN: PLANT}


def users(design, scenario=None) -> dict[str, set[str]]:
    """{parameter name: the parts of a run that use it}: "plant", "observer", "controller",
    "scenario" (``scenario``: a :class:`~dobc_sym.sim.scenario.Scenario`, or None)."""
    sig = signals(design)
    parts = {"plant": (*design.system.f, *design.system.g1, *design.system.g2, *sig.h),
             "observer": (*sig.z_dot, *sig.w_hat),
             "controller": (*(sig.control or ()), *(sig.alpha or ()))}
    if scenario is not None:
        from .scenario import components
        parts["scenario"] = (*scenario.references,
                             *(d.expression for d in components(scenario)
                               if d.expression is not None))
    out = {s.name: set() for s in design.system.parameters}
    for part, exprs in parts.items():
        for e in exprs:
            for s in getattr(e, "free_symbols", ()):
                if s.name in out and s in design.system.parameters:
                    out[s.name].add(part)
    return out


def _described(used: set[str]) -> str:
    order = ("plant", "observer", "controller", "scenario")
    names = {"plant": "the true plant", "observer": "the observer",
             "controller": "the controller", "scenario": "the scenario's references or "
             "disturbance (which keep the model's values)"}
    return " and ".join(names[p] for p in order if p in used) or "no part of the run"


def check_spread(design, spread: Mapping[str, float], kind: str = PLANT, scenario=None
                 ) -> dict[str, float]:
    """``spread`` {name: relative half-width in [0, 1)} checked: each name a parameter of the
    model that the part ``kind`` ("plant": f, g1, g2, h; "design": the observer or the
    controller) uses; for the design, not one the scenario's signals use too (they are
    computed once at the model's values)."""
    roles = users(design, scenario)
    flag, other = ("--vary", "--vary-design") if kind == PLANT else ("--vary-design", "--vary")
    for name, v in spread.items():
        if name not in roles:
            raise ModelError(f"{name!r} is not a parameter of the model")
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) \
                or not 0 <= v < 1:
            raise ModelError(f"the spread of {name} must be in [0, 1), not {v!r}")
        used = roles[name]
        wanted, target = _PARTS[kind]
        if not used & wanted:
            hint = (f"; vary it with {other} {name}={v:g}" if used & _PARTS[_OTHER[kind]][0]
                    else "")
            raise ModelError(f"{flag} {name}: {name} is used by {_described(used)}, not by "
                             f"{target}: varying it would change nothing{hint}")
        if kind == DESIGN and "scenario" in used:
            raise ModelError(f"--vary-design {name}: {name} is used by the scenario's "
                             "references or disturbance too, which keep the model's values; "
                             "varying it in the design alone is not supported")
    return {k: float(v) for k, v in spread.items()}


def held_at_nominal(design, names) -> dict[str, list[str]]:
    """For each varied design parameter, what the design derived exactly from its nominal
    value and a re-bound run keeps: n0 (λ0 and ν of a vector model), and through them the
    bound (7) and the estimate's settling time, when n(x) (D(x)) depends on it.  The observer's
    gain p0 (P0) is a design parameter of its own and keeps its value."""
    n = getattr(design, "n", None)
    in_n = {s.name for s in getattr(n, "free_symbols", ())}
    held = (["lambda0", "nu (rate_max)"] if signals(design).vector else ["n0"]) + [
        "the estimation error bound (7)", "the estimate's settling time"]
    return {name: list(held) if name in in_n else [] for name in names}


def described(design, plant: Mapping[str, float], design_spread: Mapping[str, float]) -> dict:
    """The summary's account of what the batch varied and how (the JSON key ``varied``)."""
    values = dict(zip((s.name for s in design.system.parameters),
                      design.default_params()))

    def entry(name, v):
        lo, hi = sorted((values[name] * (1 - v), values[name] * (1 + v)))
        return {"nominal": values[name], "relative_spread": v, "range": [lo, hi],
                "distribution": "uniform"}

    out = {PLANT: {k: entry(k, v) for k, v in plant.items()},
           DESIGN: {k: entry(k, v) for k, v in design_spread.items()},
           "plant_note": "the true plant's parameters, per run; the observer and controller "
                         "keep the design's nominal values unless listed under design"}
    if design_spread:
        out["design_binding"] = ("re-bound per run: the observer's and controller's Functions "
                                 "take the sampled values as parameters (not re-derived)")
        out["held_at_nominal"] = held_at_nominal(design, design_spread)
    return out
