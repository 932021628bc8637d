"""The true plant's parameters of a run (#23): the vector the plant of
:mod:`.continuous` and :mod:`.batch` runs at (the argument ``plant_params``, else the
scenario's ``plant`` table, else the model's values), checked against the parameters and their
ranges, and the entries that differ from the model's (what a run's summary names)."""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..errors import ModelError
from ..model.uncertain import check_plant


def param_vectors(design, plant: Sequence[float] | Mapping[str, float] | None,
                   scenario=None):
    """(the plant's parameters: ``plant``, else the scenario's ``plant`` table over the model's
    values, else the model's; the design's whole vector)."""
    nominal = np.array(design.default_params(), dtype=float)
    n_par = len(design.system.parameters)
    if plant is None and scenario is not None and scenario.plant:
        plant = dict(scenario.plant)
    return (nominal[:n_par] if plant is None else plant_vector(design, plant)), nominal


def differing(design, p_plant: np.ndarray) -> tuple:
    """((name, value), ...) of the plant parameters that differ from the model's values."""
    names = [s.name for s in design.system.parameters]
    nominal = design.default_params()[:len(names)]
    return tuple((k, float(v)) for k, v, n in zip(names, p_plant, nominal) if v != n)


def plant_vector(design, plant: Sequence[float] | Mapping[str, float]) -> np.ndarray:
    """The plant's parameter vector (the model's [parameters] order) from ``plant``: a
    sequence of every value, or a mapping {name: value} of those that differ from the model's
    (the others keep theirs).  Each value a finite number."""
    names = [s.name for s in design.system.parameters]
    if isinstance(plant, Mapping):
        unknown = [k for k in plant if k not in names]
        if unknown:
            raise ModelError(f"plant parameters: {unknown[0]!r} is not a parameter of the model "
                             f"(its parameters: {', '.join(names) or 'none'})")
        given = dict(zip(names, design.default_params()[:len(names)]))
        given.update(plant)
        plant = [given[k] for k in names]
    try:
        out = np.asarray(plant, dtype=float)
    except (TypeError, ValueError):
        raise ModelError("plant parameters must be numbers: a sequence in the model's "
                         "[parameters] order or a mapping {name: value}") from None
    if out.shape != (len(names),):
        raise ModelError(f"plant parameters: expected {len(names)} values, got {out.size}")
    if not np.isfinite(out).all():
        raise ModelError("plant parameters must be finite numbers")
    check_plant(design.system, dict(zip(names, out)))    # within the ranges (#23)
    return out


__all__ = ["differing", "param_vectors", "plant_vector"]
