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

Where the plant's samples lie (#31 item 1): centred on the scenario's true plant
(``[simulation] plant``, else the model's values: :func:`centre`), as the single run is; a
spread that reaches outside a parameter's declared ``range`` is refused (never clipped), and so
is a spread of a parameter whose value is 0 (a relative spread of 0 varies nothing).  The
command's default spread, 20 % of every parameter of f, g1 and g2, is narrowed to what fits in
a declared range and leaves out a parameter at 0 or at the end of its range
(:func:`default_spread`), each said in the summary.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from ..design.signals import signals
from ..errors import ModelError

PLANT, DESIGN = "plant", "design"
DEFAULT_SPREAD = 0.2     # the command's spread of each plant parameter without --vary
OUTSIDE_RANGE = ("refused: a spread that reaches outside a parameter's declared range is an "
                 "error, never clipped; the default 20 % is narrowed to fit in it")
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


def centre(design, scenario=None) -> np.ndarray:
    """The plant vector a batch's samples are centred on: the scenario's true plant
    (``plant``; ``scenario`` None: the model's [simulation] table) over the model's values,
    the plant the single run of the same scenario uses."""
    from .plant import param_vectors
    from .scenario import scenario_from_table
    if scenario is None:
        scenario = scenario_from_table(design.system, design.system.simulation)
    return param_vectors(design, None, scenario)[0]


def _declared(design) -> dict[str, tuple[float, float]]:
    """{name: (lower, upper)} of the parameters with a declared range."""
    return {s.name: (float(r[0]), float(r[1]))
            for s, r in design.system.parameter_ranges.items()}


def _spans(c: float, v: float) -> tuple[float, float]:
    """[lower, upper] of c·(1 ± v): every sample c·(1 + u), |u| ≤ v, lies in it (the product
    is monotone in u, rounding included)."""
    return tuple(sorted((c * (1.0 - v), c * (1.0 + v))))


def _fits(c: float, v: float, rng) -> bool:
    lo, hi = _spans(c, v)
    return rng is None or rng[0] <= lo and hi <= rng[1]


def widest(c: float, rng) -> float:
    """The largest relative spread v ≤ 1 with c·(1 ± v) inside ``rng`` (c inside it)."""
    if rng is None:
        return 1.0
    v = min(1.0, *(abs(c - end) / abs(c) for end in rng)) if c else 0.0
    for _ in range(8):                     # an ulp or two of rounding at the end
        if _fits(c, v, rng):
            return v
        v = float(np.nextafter(v, 0.0))
    return 0.0                             # c outside the range: nothing fits


def _floor4(v: float) -> str:
    """``v`` to four significant digits, rounded down (a spread shown as the widest that fits
    must fit when typed back)."""
    if v <= 0:
        return "0"
    step = 10.0 ** (math.floor(math.log10(v)) - 3)
    return f"{math.floor(v / step) * step:.4g}"


def check_within(design, spread: Mapping[str, float], at: Mapping[str, float],
                 kind: str = PLANT) -> None:
    """Each spread of a non-zero value (``at``: {name: the value it is relative to}) and, for
    the plant, inside the parameter's declared range: else a one-line error naming the
    parameter, the spread and the range."""
    flag, where, hint = (("--vary", "the true plant", "[simulation] plant") if kind == PLANT
                         else ("--vary-design", "the design", "[parameters]"))
    ranges = _declared(design) if kind == PLANT else {}
    for name, v in spread.items():
        c, rng = float(at[name]), ranges.get(name)
        if v and c == 0:
            raise ModelError(f"{flag} {name}={v:g}: {name} is 0 in {where}, and a fraction "
                             f"of 0 varies nothing (a non-zero {name} in {hint} would)")
        if not _fits(c, v, rng):
            lo, hi = _spans(c, v)
            raise ModelError(
                f"{flag} {name}={v:g}: {name} = {c:g} ± {100 * v:g} % spans [{lo:g}, {hi:g}], "
                f"outside its declared range [{rng[0]:g}, {rng[1]:g}] (the widest spread "
                f"within it: {name}={_floor4(widest(c, rng))})")


def default_spread(design, scenario=None) -> tuple[dict[str, float], dict[str, str]]:
    """The command's spread without ``--vary``: :data:`DEFAULT_SPREAD` of every parameter of
    f, g1 and g2 about the true plant (:func:`centre`), narrowed to fit in a declared range;
    and {name: why it is left out} of those it cannot vary (0, or at the end of its range)."""
    system = design.system
    used = set().union(*(e.free_symbols for e in (*system.f, *system.g1, *system.g2)))
    at = dict(zip((s.name for s in system.parameters), centre(design, scenario)))
    ranges, spread, left_out = _declared(design), {}, {}
    for s in system.parameters:
        if s not in used:
            continue
        c, rng = at[s.name], ranges.get(s.name)
        v = min(DEFAULT_SPREAD, widest(c, rng))
        if c == 0:
            left_out[s.name] = "its value is 0: a relative spread varies nothing"
        elif v == 0:
            left_out[s.name] = (f"its value {c:g} is at the end of its declared range "
                                f"[{rng[0]:g}, {rng[1]:g}]")
        else:
            spread[s.name] = v
    return spread, left_out


def described(design, plant: Mapping[str, float], design_spread: Mapping[str, float],
              scenario=None, left_out: Mapping[str, str] | None = None) -> dict:
    """The summary's account of what the batch varied and how (the JSON key ``varied``):
    each parameter's design value (``nominal``), the value its samples are centred on
    (``centre``: the true plant's for the plant), the spread and the range it spans, and the
    declared range; ``left_out`` (the default spread's, else None: the spread was given)."""
    values = dict(zip((s.name for s in design.system.parameters),
                      design.default_params()))
    true = dict(zip(values, centre(design, scenario)))
    ranges = _declared(design)

    def entry(name, v, c, source):
        rng = ranges.get(name)
        return {"nominal": values[name], "centre": float(c), "relative_spread": v,
                "range": list(_spans(c, v)), "distribution": "uniform",
                "declared_range": None if rng is None else list(rng), "source": source}

    default = left_out is not None
    out = {PLANT: {k: entry(k, v, true[k], _source(v, default)) for k, v in plant.items()},
           DESIGN: {k: entry(k, v, values[k], "--vary-design")
                    for k, v in design_spread.items()},
           "plant_note": "the true plant's parameters, per run; the observer and controller "
                         "keep the design's nominal values unless listed under design",
           "plant_centre": "the scenario's true plant ([simulation] plant) over the model's "
                           "values: the plant of the single run",
           "outside_declared_range": OUTSIDE_RANGE,
           "plant_left_out": dict(left_out or {})}
    if design_spread:
        out["design_binding"] = ("re-bound per run: the observer's and controller's Functions "
                                 "take the sampled values as parameters (not re-derived)")
        out["held_at_nominal"] = held_at_nominal(design, design_spread)
    return out


def _source(v: float, default: bool) -> str:
    if not default:
        return "--vary"
    if v < DEFAULT_SPREAD:
        return "default, narrowed to fit in the declared range"
    return "default"
