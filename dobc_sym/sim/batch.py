"""Monte-Carlo robustness runs: many plant-parameter samples (the observer and controller keep
the design's nominal values), with and without the observer, in threaded CasADi maps; each run
reduced to its peak output error inside CasADi.
"""
from __future__ import annotations

import os
import sys
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from ..errors import ModelError
from .continuous import _Model, _param_vectors, check_output_step, nominal_peaks, plant_vector
from .measure import (BOUND_TOLERANCE, DEFAULT_DIVERGENCE_FACTOR, STATS, DivergenceWarning,
                      check_factor, diverged, divergence_scale, envelope_index)
from .metrics import AFTER_SETTLE_STATS, windows
from .scenario import DEFAULT_MAX_SAMPLES, Scenario, check_size, scenario_for


DEFAULT_MAX_RUNS = 10_000      # refused above this before anything is allocated
LISTED = 100                   # diverged (or out-of-domain) runs listed by sample, at most
CONFIGS = {"dobc": "with_observer", "baseline": "without_observer"}
SPREAD = tuple(k for k in STATS if k != "domain_excess")    # the measures spread() reports


@dataclass(frozen=True)
class BatchResult:
    """Peak output errors of many runs (one per row of the plant-parameter samples), and per
    configuration ("dobc", "baseline") the measures of :mod:`.measure` of every run."""

    plant_params: np.ndarray
    peak_error_with_observer: np.ndarray
    peak_error_without_observer: np.ndarray
    parameter_names: tuple = ()
    settle_time: float = 0.0
    estimation_error_bound: float | None = None     # the model's bound (7), if it has wd
    divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR
    measures: Mapping = field(default_factory=dict)  # tag -> {STATS name: array over runs}
    diverged: Mapping = field(default_factory=dict)  # tag -> bool array
    left_domain: Mapping = field(default_factory=dict)  # tag -> bool array, None: no box
    envelope: Mapping = field(default_factory=dict)  # tag -> {"t", "min", "median", "max"}
    windows: Mapping = field(default_factory=dict)   # measure -> [start, end] (as simulate's)

    def plot(self, design=None, *, dpi: int = 120):
        """The envelopes of the output error over the runs, one panel per configuration (a
        matplotlib ``Figure``; ``design`` names a vector model's norm); needs dobc-sym[plot]."""
        from ..plot import batch_figure     # deferred: matplotlib is optional
        return batch_figure(self, design, dpi=dpi)

    def spread(self) -> dict:
        """The summary: per configuration, the divergent and out-of-domain runs (counted and
        listed by sample), and the spread of each measure over the runs that did not diverge."""
        def stats(v, ok, count=False):
            fin = v[ok & np.isfinite(v)]
            out = {"diverged": int(v.size - fin.size)} if count else {}
            if fin.size:
                out.update(min=float(fin.min()), median=float(np.median(fin)),
                           p95=float(np.percentile(fin, 95)), max=float(fin.max()))
            return out

        runs = int(self.plant_params.shape[0])
        out = {"runs": runs}
        for tag, which in CONFIGS.items():
            ok = ~self.diverged.get(tag, np.zeros(runs, bool))
            out[f"peak_error_{which}"] = stats(getattr(self, f"peak_error_{which}"), ok, True)
        out.update(settle_time=self.settle_time, divergence_factor=self.divergence_factor,
                   estimation_error_bound=self.estimation_error_bound)
        if self.windows:
            out["windows"] = dict(self.windows)
        for tag, which in CONFIGS.items():
            if tag in self.measures:
                out[which] = self._config(tag, stats)
        return out

    def _config(self, tag: str, stats) -> dict:
        m, div, left = self.measures[tag], self.diverged[tag], self.left_domain[tag]
        ok = ~div
        est, bound = m["peak_estimation_error"], self.estimation_error_bound
        within = None if bound is None or est is None else float(
            np.mean(ok & (est <= bound * (1 + BOUND_TOLERANCE))))
        return {"diverged": int(div.sum()), "diverged_runs": self._listed(div),
                "left_domain": None if left is None else int(left.sum()),
                "left_domain_runs": None if left is None else self._listed(left),
                **{k: None if m[k] is None else stats(m[k], ok) for k in SPREAD},
                "within_estimation_error_bound": within}

    def _listed(self, which: np.ndarray) -> list[dict]:
        rows = np.flatnonzero(which)[:LISTED]
        return [{"run": int(i), **dict(zip(self.parameter_names,
                                           map(float, self.plant_params[i])))} for i in rows]


def parameter_samples(design, runs: int, spread: Mapping[str, float], seed: int = 0, *,
                      max_runs: int = DEFAULT_MAX_RUNS) -> np.ndarray:
    """``runs`` plant-parameter vectors, each named parameter uniform within ±spread (relative);
    more than ``max_runs`` is refused before anything is allocated."""
    check_runs(runs, max_runs)
    check_seed(seed)
    names = [s.name for s in design.system.parameters]
    for k, v in spread.items():
        if k not in names:
            raise ModelError(f"{k!r} is not a parameter of the model")
        if not 0 <= v < 1:
            raise ModelError(f"the spread of {k} must be in [0, 1), not {v}")
    nominal = np.array(design.default_params()[:len(names)], dtype=float)
    rng = np.random.default_rng(seed)
    out = np.tile(nominal, (runs, 1))
    for k, v in spread.items():
        i = names.index(k)
        out[:, i] *= 1.0 + rng.uniform(-v, v, runs)
    return out


@contextmanager
def _quiet_native():
    """Silence what CasADi and CVODES print from C when a run fails (the failure itself is
    recorded: the run counts as diverged)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def check_seed(seed, what: str = "the seed") -> int:
    """A Monte-Carlo seed: a non-negative integer (what numpy's generators take)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ModelError(f"{what} must be a non-negative integer, not {seed!r}")
    return int(seed)


def check_runs(runs, max_runs: int) -> int:
    for what, v in (("the number of runs", runs), ("max_runs", max_runs)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ModelError(f"{what} must be a positive integer, not {v!r}")
    if runs > max_runs:
        raise ModelError(f"{runs} runs are more than the limit of {max_runs} (raise it with "
                         "max_runs= or --max-runs)")
    return int(runs)


def _batch_runs(fn, x0: np.ndarray, P: np.ndarray, threads: int) -> list[np.ndarray]:
    """The measures of each column of P (stats, envelope samples, state peaks: one column per
    run); NaN for a run whose integration fails (the closed loop diverged: the integrator gives
    up), so it counts as diverged."""
    k = P.shape[1]
    X0 = np.tile(x0.reshape(-1, 1), (1, k))
    with _quiet_native():
        try:
            return [np.array(o) for o in fn.map(k, "thread", threads)(X0, P)]
        except RuntimeError:  # some run failed: run the chunk one by one to find which
            cols = []
            for j in range(k):
                try:
                    cols.append([np.array(o) for o in fn(x0, P[:, j])])
                except RuntimeError:
                    cols.append([np.full(fn.size_out(i), np.nan) for i in range(fn.n_out())])
            return [np.hstack([c[i] for c in cols])
                    for i in range(fn.n_out())]


def simulate_batch(design, params_samples, scenario: Scenario | None = None, *,
                   threads: int = 2, progress: bool | None = None,
                   settle_time: float | None = None, max_runs: int = DEFAULT_MAX_RUNS,
                   max_samples: int = DEFAULT_MAX_SAMPLES,
                   divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR,
                   **overrides) -> BatchResult:
    """Many runs at once: one per row of ``params_samples`` (plant parameters; the observer and
    controller keep the design's values), with and without the observer, in threaded CasADi
    maps, each reduced to its measures (:mod:`.measure`) there.  A row is every plant
    parameter in the model's order, or a mapping {name: value} of those that differ.  The
    scenario and its keyword ``overrides`` (t_final, x0, dt, references, disturbance, rtol,
    atol) are :func:`~dobc_sym.sim.continuous.simulate`'s.  ``progress`` shows a bar on
    stderr (default: when stderr is a terminal).  Runs that diverge are counted and listed, and
    a :class:`~dobc_sym.sim.measure.DivergenceWarning` says how many."""
    samples = _rows(design, params_samples)
    check_runs(samples.shape[0], max_runs)
    scenario = scenario_for(design, scenario, overrides)
    check_size(scenario, max_samples)
    check_output_step(design, scenario)
    factor = check_factor(divergence_factor)
    model = _Model(design, scenario)
    _, p_ctrl = _param_vectors(design, None)
    n_par = model.n_par
    if samples.shape[1] != n_par:
        raise ModelError(f"each sample needs {n_par} plant parameters")
    if progress is None:
        progress = sys.stderr.isatty()
    settle, est_settle = model.settle_times(p_ctrl, settle_time)
    nominal = np.concatenate([p_ctrl[:n_par], p_ctrl])
    scale = divergence_scale(nominal_peaks(model, nominal), design)
    x0 = model.initial_state(nominal)          # z0 = -p(x0) at the design's parameters
    runs = samples.shape[0]
    chunk = max(1, min(runs, 50))
    parts: dict = {tag: [] for tag in CONFIGS}
    done = 0
    while done < runs:
        part = samples[done:done + chunk]
        k = part.shape[0]
        P = np.vstack([part.T, np.tile(p_ctrl.reshape(-1, 1), (1, k))])
        for tag in CONFIGS:
            parts[tag].append(_batch_runs(model.run_fn(tag, settle, est_settle), x0, P, threads))
        done += k
        if progress:
            bar = int(30 * done / runs)
            sys.stderr.write(f"\r[{'#' * bar}{'.' * (30 - bar)}] {done}/{runs} runs")
            sys.stderr.flush()
    if progress:
        sys.stderr.write("\n")
    result = _result(design, samples, parts, scale, factor, settle,
                     est_settle > scenario.t_final, model.grid)
    win = {k: v for k, v in windows(scenario.t_final, settle, est_settle, model.grid).items()
           if k in SPREAD or k == "peak_error"}
    if not settle < scenario.t_final:          # the transient outlasts the run
        for m in result.measures.values():
            m.update(dict.fromkeys(AFTER_SETTLE_STATS))
    return replace(result, windows=win)


def _rows(design, params_samples) -> np.ndarray:
    """The plant-parameter samples as a runs × parameters array: rows of numbers (one row
    alone is one run), or mappings {name: value} as
    :func:`~dobc_sym.sim.continuous.plant_vector` takes them."""
    if isinstance(params_samples, Mapping):
        params_samples = [params_samples]
    try:
        return np.atleast_2d(np.asarray(params_samples, dtype=float))   # numbers: as they are
    except (TypeError, ValueError):       # mappings, or not numbers: row by row
        rows = list(params_samples)
    if not rows:
        raise ModelError("the number of runs must be a positive integer, not 0")
    return np.vstack([plant_vector(design, r) for r in rows])


def _result(design, samples, parts, scale, factor, settle, unsettled, grid) -> BatchResult:
    """The BatchResult of the chunks' measures; warns when runs diverged."""
    measures, div, left, env = {}, {}, {}, {}
    t_env = grid[envelope_index(grid.size)]
    for tag in CONFIGS:
        stats, errs, peaks = (np.hstack([c[i] for c in parts[tag]]).T for i in range(3))
        div[tag] = diverged(stats, peaks, scale, factor)
        m = {k: stats[:, i] for i, k in enumerate(STATS)}
        if unsettled:
            m["peak_estimation_error"] = None
        measures[tag] = m
        with np.errstate(invalid="ignore"):
            left[tag] = ~(m["domain_excess"] <= 0) if design.system.domain else None
        good = errs[~div[tag]]
        env[tag] = {"t": t_env, **({"min": good.min(axis=0), "median": np.median(good, axis=0),
                                    "max": good.max(axis=0)} if good.size else {})}
    if any(d.any() for d in div.values()):
        warnings.warn(f"of {samples.shape[0]} runs, {int(div['dobc'].sum())} diverged with the "
                      f"observer and {int(div['baseline'].sum())} under the baseline alone "
                      "(listed in the summary by sample)", DivergenceWarning, stacklevel=3)
    bound = design.estimation_error_bound
    return BatchResult(samples, measures["dobc"]["peak_error"], measures["baseline"]["peak_error"],
                       tuple(s.name for s in design.system.parameters), settle,
                       None if bound is None else float(bound), factor, measures, div, left, env)
