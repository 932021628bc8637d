"""Monte-Carlo robustness runs: many plant-parameter samples (the observer and controller keep
the design's nominal values), with and without the observer, in threaded CasADi maps; each run
reduced to its peak output error inside CasADi.
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import ModelError
from .continuous import _Model, _param_vectors
from .scenario import Scenario, scenario_for


@dataclass(frozen=True)
class BatchResult:
    """Peak output errors of many runs (one per row of the plant-parameter samples)."""

    plant_params: np.ndarray
    peak_error_with_observer: np.ndarray
    peak_error_without_observer: np.ndarray

    def spread(self) -> dict:
        def stats(v):
            fin = v[np.isfinite(v)]
            out = {"diverged": int(v.size - fin.size)}
            if fin.size:
                out.update(min=float(fin.min()), median=float(np.median(fin)),
                           p95=float(np.percentile(fin, 95)), max=float(fin.max()))
            return out
        return {"runs": int(self.plant_params.shape[0]),
                "peak_error_with_observer": stats(self.peak_error_with_observer),
                "peak_error_without_observer": stats(self.peak_error_without_observer)}


def parameter_samples(design, runs: int, spread: Mapping[str, float], seed: int = 0) -> np.ndarray:
    """``runs`` plant-parameter vectors, each named parameter uniform within ±spread (relative)."""
    names = [s.name for s in design.system.parameters]
    for k, v in spread.items():
        if k not in names:
            raise ModelError(f"{k!r} is not a parameter of the model")
        if not 0 <= v < 1:
            raise ModelError(f"the spread of {k} must be in [0, 1), not {v}")
    nominal = np.array(design.default_params()[:-1], dtype=float)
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


def _batch_peaks(model: _Model, tag: str, x0: np.ndarray, P: np.ndarray, threads: int):
    """Peak |output error| of each column of P; inf for a run whose integration fails (the
    closed loop diverged: the integrator gives up)."""
    k = P.shape[1]
    peak = model.peak_fn(tag)
    X0 = np.tile(x0.reshape(-1, 1), (1, k))
    with _quiet_native():
        try:
            peaks = peak.map(k, "thread", threads)(X0, P).full().ravel()
            ok = np.ones(k, bool)
        except RuntimeError:  # some run failed: run the chunk one by one to find which
            peaks = np.full(k, np.inf)
            ok = np.zeros(k, bool)
            for j in range(k):
                try:
                    peaks[j] = float(peak(x0, P[:, j]))
                    ok[j] = True
                except RuntimeError:
                    pass
    peaks[~ok | ~np.isfinite(peaks)] = np.inf
    return peaks


def simulate_batch(design, params_samples, scenario: Scenario | None = None, *,
                   threads: int = 2, progress: bool | None = None) -> BatchResult:
    """Many runs at once: one per row of ``params_samples`` (plant parameters; the observer and
    controller keep the design's values), with and without the observer, in threaded CasADi
    maps.  ``progress`` shows a bar on stderr (default: when stderr is a terminal)."""
    samples = np.atleast_2d(np.asarray(params_samples, dtype=float))
    scenario = scenario_for(design, scenario)
    model = _Model(design, scenario)
    _, p_ctrl = _param_vectors(design, None)
    if samples.shape[1] != p_ctrl.size - 1:
        raise ModelError(f"each sample needs {p_ctrl.size - 1} plant parameters")
    if progress is None:
        progress = sys.stderr.isatty()
    runs = samples.shape[0]
    chunk = max(1, min(runs, 50))
    peaks = {"dobc": [], "baseline": []}
    done = 0
    while done < runs:
        part = samples[done:done + chunk]
        k = part.shape[0]
        P = np.vstack([part.T, np.tile(p_ctrl.reshape(-1, 1), (1, k))])
        for tag in peaks:
            x0 = np.concatenate([np.asarray(scenario.x0, float), [0.0]])
            z0 = -float(model.outputs[tag](0.0, x0[:-1], 0.0, P[:, 0])[1])
            x0[-1] = z0
            peaks[tag].append(_batch_peaks(model, tag, x0, P, threads))
        done += k
        if progress:
            bar = int(30 * done / runs)
            sys.stderr.write(f"\r[{'#' * bar}{'.' * (30 - bar)}] {done}/{runs} runs")
            sys.stderr.flush()
    if progress:
        sys.stderr.write("\n")
    return BatchResult(samples, np.concatenate(peaks["dobc"]), np.concatenate(peaks["baseline"]))
