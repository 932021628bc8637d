"""The robust observer gain (#23 item 5): the smallest p0 (or bandwidth) for which every
sampled run stays within a wanted peak output error.

Each gain tried is an honest new design: the model with that p0 (or bandwidth) re-derived, and
the same runs (the corners and Latin-hypercube points of the box) simulated with it.  The search
doubles or halves from the model's gain until it brackets the change from failing to passing,
then bisects the bracket geometrically: it finds the smallest passing gain under the
assumption that larger gains keep passing there (the gains tried are reported, so the
assumption can be checked).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

from ..design.derivation import derive
from ..errors import DobcError, ModelError
from ..sim.measure import SimulationWarning
from .sampled import analyse

#: doublings (or halvings) from the model's gain before the search gives up, and bisections
STEPS, BISECTIONS = 8, 6


@dataclass(frozen=True)
class GainSearch:
    key: str                 # "p0" or "bandwidth"
    max_error: float
    gain: float | None       # the smallest passing gain found, None when none passed
    tried: tuple             # (gain, worst peak error or None, diverged runs, passed)
    reason: str

    def to_dict(self) -> dict:
        return {"gain": self.key, "max_error": self.max_error, "smallest_passing": self.gain,
                "reason": self.reason,
                "tried": [{"value": g, "worst_peak_error": e, "diverged": d, "passed": ok}
                          for g, e, d, ok in self.tried]}


def gain_of(design) -> tuple[str, float]:
    """The gain a search varies: a model's ``bandwidth`` when it gives one, else a scalar
    model's p0 (chosen by ``error_bound`` or given; its sign is kept)."""
    system = design.system
    if system.bandwidth is not None:
        return "bandwidth", float(system.bandwidth)
    if system.is_vector:
        raise ModelError("the gain search of a vector model varies its bandwidth: give "
                         "[observer] bandwidth (P0 = bandwidth·D(x̄)⁻¹)")
    return "p0", float(design.p0)


def _with_gain(system, key: str, value: float):
    """The model with this gain alone (p0 or bandwidth), validated again."""
    cleared = {"p0": None, "bandwidth": None, "error_bound": None}
    return replace(system, **{**cleared, key: value})


def search(design, box: dict, scenario, max_error: float, *, samples: int, seed: int,
           time_budget: float = 60.0, **batch_options) -> GainSearch:
    """The search of the module docstring over the runs of ``box``."""
    if not (isinstance(max_error, (int, float)) and math.isfinite(max_error) and max_error > 0):
        raise ModelError(f"the wanted error must be a positive number, not {max_error!r}")
    key, nominal = gain_of(design)
    sign = -1.0 if nominal < 0 else 1.0
    tried: dict[float, tuple] = {}

    def passes(magnitude: float) -> bool:
        if magnitude not in tried:
            try:
                trial = derive(_with_gain(design.system, key, sign * magnitude),
                               time_budget=time_budget)
                with warnings.catch_warnings():   # the tries' diverged runs: in the result
                    warnings.simplefilter("ignore", SimulationWarning)
                    got = analyse(trial, box, scenario, samples=samples, seed=seed,
                                  **batch_options)
            except DobcError as exc:      # e.g. dt undersamples the faster estimate
                tried[magnitude] = (sign * magnitude, None, None, False, str(exc))
                return False
            d = got.to_dict()
            ok = d["diverged"] == 0 and d["worst_peak_error"] is not None \
                and d["worst_peak_error"] <= max_error
            tried[magnitude] = (sign * magnitude, d["worst_peak_error"], d["diverged"], ok, "")
        return tried[magnitude][3]

    lo, hi = _bracket(passes, abs(nominal))
    if hi is None:
        last = next((t[4] for t in reversed(tried.values()) if t[4]), "")
        return _result(key, max_error, None, tried, "no gain tried kept every run within the "
                       "wanted error" + (f" (the last refused: {last})" if last else ""))
    if lo is not None:
        for _ in range(BISECTIONS):
            mid = math.sqrt(lo * hi)
            lo, hi = (lo, mid) if passes(mid) else (mid, hi)
    reason = ("the smallest gain tried that kept every run within the wanted error" +
              ("" if lo is not None else "; every smaller gain tried passed too"))
    return _result(key, max_error, sign * hi, tried, reason)


def _bracket(passes, start: float) -> tuple[float | None, float | None]:
    """(a failing magnitude, the passing one just above it): halving from a passing start,
    doubling from a failing one; None where the search did not find one."""
    if passes(start):
        hi = start
        for _ in range(STEPS):
            if not passes(hi / 2):
                return hi / 2, hi
            hi /= 2
        return None, hi
    lo = start
    for _ in range(STEPS):
        if passes(lo * 2):
            return lo, lo * 2
        lo *= 2
    return lo, None


def _result(key, max_error, gain, tried: dict, reason: str) -> GainSearch:
    rows = tuple((g, e, d, ok) for g, e, d, ok, _ in sorted(tried.values(),
                                                            key=lambda t: abs(t[0])))
    return GainSearch(key, float(max_error), None if gain is None else float(gain), rows,
                      reason)


__all__ = ["GainSearch", "gain_of", "search"]
