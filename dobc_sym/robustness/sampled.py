"""The sampled robust analysis (#23 item 5): every corner of the parameter box and N seeded
Latin-hypercube points, each a closed-loop run of the scenario with that true plant (the design
nominal), through the Monte-Carlo runner :func:`dobc_sym.sim.batch.simulate_batch`.

Reported: the worst peak and steady (after settling) output errors of the runs that did not
diverge, the runs that diverged or left the [domain] box with their parameter values (the
witnesses, the worst first), and the fraction of runs within the estimation bound (7).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ModelError
from ..sim.baselines import compared
from ..sim.batch import check_seed, simulate_batch
from ..sim.scenario import FIELDS, scenario_for
from ..sim.measure import BOUND_TOLERANCE

#: corners are run for at most this many uncertain parameters (2^10 runs)
MAX_CORNER_PARAMETERS = 10
#: witnesses listed, at most
LISTED = 100


@dataclass(frozen=True)
class SampledAnalysis:
    """The runs (rows of ``samples``: the uncertain parameters' values; ``kinds``: "corner" or
    "lhs") and their measures with the observer (``peak``, ``steady``, ``estimation``: arrays
    over the runs; ``diverged``, ``left``), and the batch they came from."""

    names: tuple
    samples: np.ndarray
    kinds: tuple
    peak: np.ndarray
    steady: np.ndarray
    estimation: np.ndarray | None
    diverged: np.ndarray
    left: np.ndarray | None
    bound: float | None
    batch: object
    seed: int
    left_out: tuple = ()     # the compared laws ([simulation] compare) the runs leave out

    def order(self) -> np.ndarray:
        """The runs worst first: diverged, then out of the domain, then by peak error."""
        peak = np.where(np.isfinite(self.peak), self.peak, np.inf)
        left = np.zeros_like(self.diverged) if self.left is None else self.left
        return np.lexsort((-peak, ~left, ~self.diverged))

    def witnesses(self) -> list[dict]:
        """The runs that diverged or left the domain, worst first, with their parameters."""
        bad = self.diverged | (False if self.left is None else self.left)
        return [self._row(i) for i in self.order() if bad[i]][:LISTED]

    def worst(self) -> int:
        """The index of the worst run (:meth:`order`)."""
        return int(self.order()[0])

    def _row(self, i: int) -> dict:
        est = None if self.estimation is None else _num(self.estimation[i])
        return {"run": int(i), "kind": self.kinds[i],
                **{k: float(v) for k, v in zip(self.names, self.samples[i])},
                "peak_error": _num(self.peak[i]), "steady_error": _num(self.steady[i]),
                "peak_estimation_error": est, "diverged": bool(self.diverged[i]),
                "left_domain": None if self.left is None else bool(self.left[i])}

    def within_bound(self) -> float | None:
        """The fraction of runs that did not diverge and kept |w − ŵ| within the bound (7)."""
        if self.bound is None or self.estimation is None:
            return None
        with np.errstate(invalid="ignore"):
            ok = ~self.diverged & (self.estimation <= self.bound * (1 + BOUND_TOLERANCE))
        return float(np.mean(ok))

    def to_dict(self) -> dict:
        ok = ~self.diverged
        worst = lambda v: (float(np.max(v[ok & np.isfinite(v)]))  # noqa: E731
                           if (ok & np.isfinite(v)).any() else None)
        return {"runs": int(self.samples.shape[0]), "corners": self.kinds.count("corner"),
                "latin_hypercube": self.kinds.count("lhs"), "seed": self.seed,
                "worst_peak_error": worst(self.peak), "worst_steady_error": worst(self.steady),
                "settle_time": float(self.batch.settle_time),
                "diverged": int(self.diverged.sum()),
                "left_domain": None if self.left is None else int(self.left.sum()),
                "witnesses": self.witnesses(), "estimation_error_bound": self.bound,
                "within_estimation_error_bound": self.within_bound(),
                "compare_not_sampled": list(self.left_out)}

    def left_out_text(self) -> str | None:
        """The words saying which compared laws the runs leave out (None: none)."""
        if not self.left_out:
            return None
        return (f"the compared laws ({', '.join(self.left_out)}) are not part of the sampled "
                "analysis, which runs the DOBC and α alone; simulate runs them at the model's "
                "plant")

    def csv_rows(self) -> list[list]:
        """The CSV's header and one row per run, in run order."""
        keys = ["run", "kind", *self.names, "peak_error", "steady_error",
                "peak_estimation_error", "diverged", "left_domain"]
        rows = [keys]
        for i in range(self.samples.shape[0]):
            row = self._row(i)
            rows.append(["" if row[k] is None else row[k] for k in keys])
        return rows


def _num(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def box_samples(box: dict, n: int, seed: int) -> tuple[np.ndarray, tuple]:
    """The corners of ``box`` ({name: (lo, hi)}) and ``n`` seeded Latin-hypercube points
    (each parameter's range cut in n equal strata, one point in each, the strata paired at
    random), as (rows, kinds)."""
    check_seed(seed, "the seed")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ModelError(f"the number of samples must be a non-negative integer, not {n!r}")
    lo = np.array([b[0] for b in box.values()], dtype=float)
    hi = np.array([b[1] for b in box.values()], dtype=float)
    corners = np.empty((0, lo.size))
    if lo.size <= MAX_CORNER_PARAMETERS:
        corners = np.array(list(itertools.product(*zip(lo, hi))), dtype=float)
    rng = np.random.default_rng(seed)
    strata = np.column_stack([rng.permutation(n) for _ in range(lo.size)]) if n else \
        np.empty((0, lo.size))
    lhs = lo + (hi - lo) * (strata + rng.uniform(size=strata.shape)) / max(n, 1)
    kinds = ("corner",) * corners.shape[0] + ("lhs",) * int(n)
    return np.vstack([corners, lhs]), kinds


def plant_rows(design, names: tuple, rows: np.ndarray) -> np.ndarray:
    """Every plant parameter per run: the uncertain ones from ``rows``, the others nominal."""
    params = [s.name for s in design.system.parameters]
    full = np.tile(np.array(design.default_params()[:len(params)], dtype=float),
                   (rows.shape[0], 1))
    for j, name in enumerate(names):
        full[:, params.index(name)] = rows[:, j]
    return full


def _column(measures, key: str, rows: np.ndarray) -> np.ndarray:
    """A measure over the runs; NaN for every run where the batch has none (an after-settle
    figure when the transient outlasts the run)."""
    value = measures[key]
    if value is None:
        return np.full(rows.shape[0], np.nan)
    return np.asarray(value, float).reshape(rows.shape[0])


def analyse(design, box: dict, scenario=None, *, samples: int = 32, seed: int = 0,
            **batch_options) -> SampledAnalysis:
    """Run the corners and ``samples`` Latin-hypercube points of ``box`` ({name: (lo, hi)})
    through :func:`~dobc_sym.sim.batch.simulate_batch` (``batch_options`` are its keywords:
    settle_time, max_runs, max_samples, divergence_factor, progress, ...)."""
    names = tuple(box)
    rows, kinds = box_samples(box, samples, seed)
    scenario, left_out = _without_compared(design, scenario, batch_options)
    batch = simulate_batch(design, plant_rows(design, names, rows), scenario, **batch_options)
    m = batch.measures["dobc"]
    est = m["peak_estimation_error"]
    return SampledAnalysis(names, rows, kinds, _column(m, "peak_error", rows),
                           _column(m, "peak_error_after_settle", rows),
                           None if est is None else _column(m, "peak_estimation_error", rows),
                           np.asarray(batch.diverged["dobc"], bool),
                           batch.left_domain["dobc"], batch.estimation_error_bound, batch, seed,
                           left_out)


def _without_compared(design, scenario, batch_options: dict) -> tuple:
    """(the scenario with ``compare`` kept to "baseline", the laws taken out): the runs over
    the box ask how the DOBC (and α alone, run anyway) fare on every true plant; a PID or an
    ADRC the model compares at its one plant is simulate's, not part of the sampled analysis,
    and the summary says so.  The scenario's fields among ``batch_options`` (t_final=,
    compare=, ...) are applied here and taken out of them."""
    overrides = {k: batch_options.pop(k) for k in list(batch_options) if k in FIELDS}
    scenario = scenario_for(design, scenario, overrides)
    left_out = compared(scenario)
    if left_out:
        scenario = replace(scenario, compare=tuple(k for k in scenario.compare
                                                   if k not in left_out))
    return scenario, left_out


__all__ = ["SampledAnalysis", "analyse", "box_samples", "plant_rows"]
