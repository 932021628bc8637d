"""Monte-Carlo robustness runs: many plant-parameter samples (the observer and controller keep
the design's nominal values, or are re-bound to design samples: :mod:`.vary` says what may
vary), with and without the observer, each run reduced to its measures inside CasADi; the runs
go to worker processes or a Dask cluster in chunks (:mod:`.parallel`) and come back in run
order, into preallocated arrays (the envelope samples on disk for a long batch) and an
optional CSV stream.
"""
from __future__ import annotations

import os
import sys
import warnings
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from ..errors import ModelError
from . import noise, vary
from .continuous import _Model, _param_vectors, check_output_step, nominal_scale, plant_vector
from .measure import (BOUND_TOLERANCE, DEFAULT_DIVERGENCE_FACTOR, STATS, DivergenceWarning,
                      check_factor, diverged, envelope_index, problem_size)
from .metrics import AFTER_SETTLE_STATS, windows
from .parallel import CHUNK, Progress, check_jobs, executor, ordered
from .scenario import DEFAULT_MAX_SAMPLES, Scenario, check_size, scenario_for


DEFAULT_MAX_RUNS = 10_000      # refused above this before anything is allocated
LISTED = 100                   # diverged (or out-of-domain) runs listed by sample, at most
CONFIGS = {"dobc": "with_observer", "baseline": "without_observer"}
DESIGN_STREAM = 1              # the design samples' generator: default_rng([seed, this])
IN_MEMORY = 256 * 2 ** 20      # bytes of envelope samples kept in memory; beyond, on disk
STOP = 10.0                    # a run stops at this many times the divergence limit (below)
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
    design_params: np.ndarray | None = None   # the design's vector per run, when it varied
    #: why the default settle time cannot account for every mode the output sees, else None
    settle_time_incomplete: str | None = None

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
        out.update(settle_time=self.settle_time,
                   settle_time_incomplete=self.settle_time_incomplete,
                   divergence_factor=self.divergence_factor,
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
        d = self.design_params
        varied = [] if d is None else [j for j, _ in enumerate(self.parameter_names)
                                        if np.ptp(d[:, j]) > 0]     # the design's that vary
        return [{"run": int(i), **dict(zip(self.parameter_names,
                                           map(float, self.plant_params[i]))),
                 **{f"design.{self.parameter_names[j]}": float(d[i, j]) for j in varied}}
                for i in rows]


def parameter_samples(design, runs: int, spread: Mapping[str, float], seed: int = 0, *,
                      max_runs: int = DEFAULT_MAX_RUNS, scenario=None) -> np.ndarray:
    """``runs`` plant-parameter vectors, each named parameter uniform within ±spread (relative)
    of the true plant's value (``scenario``'s ``plant`` over the model's values; None: the
    model's [simulation] table: :func:`.vary.centre`), the others at it.  Refused before
    anything is allocated: more than ``max_runs``, a name the true plant (f, g1, g2, h) does
    not use (varying it would change nothing), a spread of a parameter at 0, and one that
    reaches outside the parameter's declared range (:func:`.vary.check_within`)."""
    check_runs(runs, max_runs)
    check_seed(seed)
    names = [s.name for s in design.system.parameters]
    spread = vary.check_spread(design, spread, vary.PLANT)
    centre = vary.centre(design, scenario)
    vary.check_within(design, spread, dict(zip(names, centre)))
    return _drawn(np.random.default_rng(seed), centre, names, spread, runs)


def _drawn(rng, centre: np.ndarray, names: list, spread: Mapping[str, float], runs: int
           ) -> np.ndarray:
    """``runs`` copies of ``centre``, each named entry times 1 + uniform(-v, v), one draw of
    ``rng`` per name in ``spread``'s order (so a seed gives the same numbers everywhere)."""
    out = np.tile(centre, (runs, 1))
    for k, v in spread.items():
        out[:, names.index(k)] *= 1.0 + rng.uniform(-v, v, runs)
    return out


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


def design_parameter_samples(design, runs: int, spread: Mapping[str, float], seed: int = 0, *,
                             max_runs: int = DEFAULT_MAX_RUNS, scenario=None) -> np.ndarray:
    """``runs`` design-parameter vectors (the design's whole vector, :meth:`default_params`
    order), each named parameter uniform within ±spread (relative) of its design value, for
    ``simulate_batch(design_samples=)``: the observer and controller are re-bound to them per
    run (:mod:`.vary`).  Drawn from their own stream of ``seed`` (the plant's samples of the
    same seed are unchanged by asking for these)."""
    check_runs(runs, max_runs)
    check_seed(seed)
    spread = vary.check_spread(design, spread, vary.DESIGN, scenario)
    names = [s.name for s in design.system.parameters]
    values = np.array(design.default_params(), dtype=float)
    vary.check_within(design, spread, dict(zip(names, values)), vary.DESIGN)
    return _drawn(np.random.default_rng([seed, DESIGN_STREAM]), values, names, spread, runs)


def _threads(threads) -> int:
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ModelError(f"threads must be a positive integer, not {threads!r}")
    return int(threads)


def simulate_batch(design, params_samples, scenario: Scenario | None = None, *,
                   threads: int = 1, jobs: int | None = None, scheduler=None,
                   progress: bool | None = None, design_samples=None, runs_csv=None,
                   settle_time: float | None = None, max_runs: int = DEFAULT_MAX_RUNS,
                   max_samples: int = DEFAULT_MAX_SAMPLES,
                   divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR,
                   **overrides) -> BatchResult:
    """Many runs: one per row of ``params_samples`` (plant parameters; the observer and
    controller keep the design's values, or those of the same row of ``design_samples``: the
    design's whole parameter vector per run, :func:`design_parameter_samples`), with and
    without the observer, each reduced to its measures (:mod:`.measure`) inside CasADi.
    A row is every plant parameter in the model's order, or a mapping {name: value} of those
    that differ.  The scenario and its keyword ``overrides`` (t_final, x0, dt, references,
    disturbance, rtol, atol) are :func:`~dobc_sym.sim.continuous.simulate`'s.

    Where the runs go (:mod:`.parallel`): ``jobs`` worker processes (default: every core;
    1: this process), or the Dask cluster of ``scheduler`` (an address or a
    ``dask.distributed.Client``); ``threads`` CasADi threads per worker.  The results are the
    same bytes whichever: each run depends on its own row only.  ``progress`` shows a bar with
    the time left on stderr (default: when stderr is a terminal); ``runs_csv`` (a text stream)
    receives one line per run in run order as the chunks finish.  Runs that diverge are counted
    and listed, and a :class:`~dobc_sym.sim.measure.DivergenceWarning` says how many."""
    samples = _rows(design, params_samples)
    runs = check_runs(samples.shape[0], max_runs)
    scenario = scenario_for(design, scenario, overrides)
    _refuse_compare(scenario)
    check_size(scenario, max_samples)
    check_output_step(design, scenario)
    factor = check_factor(divergence_factor)
    jobs, threads = check_jobs(jobs), _threads(threads)
    model = _Model(design, scenario)
    _, p_ctrl = _param_vectors(design, None)
    n_par = model.n_par
    if samples.shape[1] != n_par:
        raise ModelError(f"each sample needs {n_par} plant parameters")
    designs = _design_rows(design, scenario, design_samples, runs, p_ctrl)
    if progress is None:
        progress = sys.stderr.isatty()
    settle, est_settle = model.settle_times(p_ctrl, settle_time)
    nominal = np.concatenate([p_ctrl[:n_par], p_ctrl])
    scale = nominal_scale(model, nominal, problem_size(design, scenario.x0, model.signals()),
                          factor)
    x0 = model.initial_state(nominal)          # z0 = -p(x0) at the design's parameters
    # a run is stopped (its right-hand side set to 0) once some |x_i| passes STOP times the
    # size it is said to diverge at: it has diverged by then, and grinding on would cost
    # CVODES its step limit (continuous._Model.stopping)
    stop = STOP * factor * scale
    per_run = bool(scenario.noise)             # each run draws its own measurement noise
    fns = {tag: model.run_fn(tag, settle, est_settle, stop, per_run) for tag in CONFIGS}
    chunk = max(1, min(CHUNK, -(-runs // jobs)))
    starts = range(0, runs, chunk)

    def task(i):
        part = samples[i:i + chunk]
        ctrl = np.tile(p_ctrl, (part.shape[0], 1)) if designs is None else designs[i:i + chunk]
        if per_run:
            return _noisy_task(model, scenario, i, part, ctrl, p_ctrl[:n_par])
        X0 = np.column_stack([x0 if designs is None else
                              model.initial_state(np.concatenate([p_ctrl[:n_par], c]))
                              for c in ctrl])
        return X0, np.vstack([part.T, ctrl.T])

    store = _Store(runs, model.nx, model.grid.size, scale, factor, design.system.domain, stop)
    unmeasured = ({"peak_estimation_error"} if est_settle > scenario.t_final else set()) | (
        set(AFTER_SETTLE_STATS) if not settle < scenario.t_final else set())
    csv = None if runs_csv is None else _RunsCsv(runs_csv, design, designs is not None,
                                                 unmeasured)
    bar = Progress(runs, progress)
    try:
        with executor(fns, jobs=jobs, chunks=len(starts), scheduler=scheduler,
                      threads=threads) as (submit, width):
            for i, out in zip(starts, ordered(submit, map(task, starts), width)):
                k = store.put(i, out)
                if csv is not None:
                    csv.write(i, samples[i:i + k], None if designs is None else
                              designs[i:i + k], store)
                bar.update(i + k)
    finally:
        bar.close()
    result = _result(design, samples, designs, store, settle, est_settle > scenario.t_final,
                     model.grid)
    win = {k: v for k, v in windows(scenario.t_final, settle, est_settle, model.grid).items()
           if k in SPREAD or k == "peak_error"}
    if not settle < scenario.t_final:          # the transient outlasts the run
        for m in result.measures.values():
            m.update(dict.fromkeys(AFTER_SETTLE_STATS))
    model.warn_settle(p_ctrl, settle_time, not all(d.all() for d in result.diverged.values()))
    return replace(result, windows=win, settle_time_incomplete=model.settle_rule(
        p_ctrl, settle_time).get("incomplete"))


def _refuse_compare(scenario) -> None:
    """A Monte Carlo runs the DOBC and α alone only: a PID or ADRC it was asked to compare
    is refused, never silently left out (α alone, "baseline", is run anyway)."""
    if set(scenario.compare) - {"baseline"}:
        raise ModelError("compare is not run in a Monte Carlo (run simulate without "
                         "--monte-carlo)", field="simulation.compare")


def _noisy_task(model, scenario, first: int, part: np.ndarray, ctrl: np.ndarray,
                p_nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(X0, P) of runs first, first+1, ... with measurement noise: each run's own realisation
    (:func:`.noise.samples` of its index, so the same seed gives the same runs however the
    chunks are spread), its first sample in z0, all of it after the parameters in P."""
    X0, P = [], []
    for j in range(part.shape[0]):
        n = noise.samples(scenario, model.grid.size, model.nx, run=first + j)
        X0.append(model.initial_state(np.concatenate([p_nominal, ctrl[j]]), n[0]))
        P.append(np.concatenate([part[j], ctrl[j], n.ravel()]))
    return np.column_stack(X0), np.column_stack(P)


def _design_rows(design, scenario, design_samples, runs: int, p_ctrl: np.ndarray
                 ) -> np.ndarray | None:
    """The design's parameter vector per run (runs × its length), or None (nominal); a
    parameter the scenario's signals use keeps its value (they are computed once)."""
    if design_samples is None:
        return None
    try:
        rows = np.atleast_2d(np.asarray(design_samples, dtype=float))
    except (TypeError, ValueError):
        raise ModelError("design_samples must be rows of numbers (the design's parameter "
                         "vector, default_params() order)") from None
    if rows.shape != (runs, p_ctrl.size):
        raise ModelError(f"design_samples must be {runs} rows of {p_ctrl.size} values, not "
                         f"{rows.shape[0]} of {rows.shape[1]}")
    if not np.isfinite(rows).all():
        raise ModelError("design_samples must be finite numbers")
    used = vary.users(design, scenario)
    for j, s in enumerate(design.system.parameters):
        if "scenario" in used[s.name] and np.any(rows[:, j] != p_ctrl[j]):
            raise ModelError(f"design_samples vary {s.name}, which the scenario's references "
                             "or disturbance use too (they keep the model's values)")
    return rows


class _Store:
    """The measures of every run, filled chunk by chunk: per configuration the stats and state
    peaks (a row per run) and the envelope samples (a column per run; on disk beyond
    :data:`IN_MEMORY` bytes, so a long batch holds a few chunks in memory, not every run)."""

    def __init__(self, runs, nx, samples, scale, factor, domain, stop):
        self.scale, self.factor, self.domain, self.stop = scale, factor, domain, stop
        points = envelope_index(samples).size
        self._tmp = None
        if 2 * runs * points * 8 > IN_MEMORY:
            import tempfile
            self._tmp = tempfile.TemporaryDirectory(prefix="dobc-sym-batch-")
        self.stats, self.peaks, self.env, self.div = {}, {}, {}, {}
        for tag in CONFIGS:
            self.stats[tag] = np.empty((runs, len(STATS)))
            self.peaks[tag] = np.empty((runs, nx))
            self.div[tag] = np.empty(runs, bool)
            self.env[tag] = (np.empty((points, runs)) if self._tmp is None else np.lib.format
                             .open_memmap(os.path.join(self._tmp.name, f"{tag}.npy"), "w+",
                                          float, (points, runs)))

    def put(self, i: int, out: dict) -> int:
        """Store a chunk's outputs (starting at run ``i``); return its number of runs."""
        for tag in CONFIGS:
            stats, env, peaks = out[tag]
            k = stats.shape[1]
            with np.errstate(invalid="ignore"):
                stopped = (peaks.T > self.stop).any(axis=1)
            stats[:, stopped] = np.nan        # stopped, as a failed run: not measured
            self.stats[tag][i:i + k] = stats.T
            self.peaks[tag][i:i + k] = peaks.T
            self.env[tag][:, i:i + k] = env
            self.div[tag][i:i + k] = diverged(stats.T, peaks.T, self.scale, self.factor)
        return k

    def envelope(self, tag: str, keep: np.ndarray) -> dict:
        """min, median and max of the kept runs' envelope samples, a block of times at once."""
        env, rows = self.env[tag], []
        for r in range(0, env.shape[0], 16):
            block = np.asarray(env[r:r + 16])[:, keep]
            rows.append((block.min(axis=1), np.median(block, axis=1), block.max(axis=1)))
        return {k: np.concatenate([r[j] for r in rows]) for j, k in
                enumerate(("min", "median", "max"))}


class _RunsCsv:
    """One CSV line per run, written in run order: the run, its plant parameters
    (``plant.NAME``; a model's names cannot contain a dot, so no column of ours can take
    one), the design's when they vary (``design.NAME``), and per configuration the
    :data:`STATS`, whether it diverged and whether it left the [domain] box.  A measure with
    no sample in its window (``unmeasured``: the summary's null) is an empty cell."""

    def __init__(self, stream, design, varied_design: bool, unmeasured=frozenset()):
        self.stream = stream
        self.blank = [k in unmeasured for k in STATS]
        names = [s.name for s in design.system.parameters]
        self.n_design = len(names) if varied_design else 0
        cols = ["run", *(f"plant.{n}" for n in names),
                *(f"design.{n}" for n in names[:self.n_design])]
        for which in CONFIGS.values():
            cols += [*(f"{k}_{which}" for k in STATS), f"diverged_{which}",
                     f"left_domain_{which}"]
        stream.write(",".join(cols) + "\n")

    def write(self, i: int, plant: np.ndarray, design_rows, store: _Store) -> None:
        lines = []
        for j in range(plant.shape[0]):
            r = i + j
            cells = [str(r), *map(repr, plant[j].tolist())]
            if self.n_design:
                cells += map(repr, design_rows[j][:self.n_design].tolist())
            for tag in CONFIGS:
                stats = store.stats[tag][r]
                excess = stats[STATS.index("domain_excess")]
                left = "" if not store.domain else str(int(not excess <= 0))
                cells += [*("" if b else repr(v) for b, v in zip(self.blank, stats.tolist())),
                          str(int(store.div[tag][r])), left]
            lines.append(",".join(cells) + "\n")
        self.stream.write("".join(lines))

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


def _result(design, samples, designs, store: _Store, settle, unsettled, grid) -> BatchResult:
    """The BatchResult of the stored measures; warns when runs diverged."""
    measures, left, env = {}, {}, {}
    t_env = grid[envelope_index(grid.size)]
    for tag in CONFIGS:
        stats = store.stats[tag]
        m = {k: stats[:, i] for i, k in enumerate(STATS)}
        if unsettled:
            m["peak_estimation_error"] = None
        measures[tag] = m
        with np.errstate(invalid="ignore"):
            left[tag] = ~(m["domain_excess"] <= 0) if design.system.domain else None
        keep = ~store.div[tag]
        env[tag] = {"t": t_env, **(store.envelope(tag, keep) if keep.any() else {})}
    div = store.div
    if any(d.any() for d in div.values()):
        warnings.warn(f"of {samples.shape[0]} runs, {int(div['dobc'].sum())} diverged with the "
                      f"observer and {int(div['baseline'].sum())} under the baseline alone "
                      "(listed in the summary by sample)", DivergenceWarning, stacklevel=3)
    bound = design.estimation_error_bound
    return BatchResult(samples, measures["dobc"]["peak_error"], measures["baseline"]["peak_error"],
                       tuple(s.name for s in design.system.parameters), settle,
                       None if bound is None else float(bound), store.factor, measures,
                       dict(div), left, env, design_params=designs)
