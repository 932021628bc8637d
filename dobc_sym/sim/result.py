"""What a simulation returns and how it is reported: the runs, their measures, the --json
summary and the CSV, one code path for every shape (a scalar model is the 1×1 case).

A run's arrays have a column per signal (samples × q or m) for a vector model and are flat for
a scalar one (the squeezed edge users read); the summary and the CSV read them as columns.
What differs by shape is data: the certificate the bound (7) rests on (|p0|·n0, or λ0 of P0),
the summary's figures as a number (one output) or a list per output, and the CSV's names (a
scalar model keeps its legacy columns ``w``, ``z``, ``w_hat``, ``u``, ``error`` beside the
model's names; a vector model's are the model's, ``z_k`` and ``error_j``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..design.signals import signals
from ..symbolic.internal import spelling
from .measure import BOUND_TOLERANCE, NUMPY
from .metrics import error_figures, peak_input, windows
from .scenario import Scenario

#: the runs of a simulation: tag -> the summary's and the CSV's suffix
RUNS = (("dobc", "with_observer"), ("baseline", "without_observer"))
#: the output error's figures after settling added by #24 item 5 (:mod:`.metrics`)
AFTER_SETTLE = ("iae_after_settle", "ise_after_settle", "steady_state_error")


@dataclass(frozen=True)
class Run:
    """One simulated run: samples at ``t``; ``u`` the input applied, ``error`` = h(x) − y_ref.
    For a vector model z, w, w_hat, u and error have a column per signal (samples × q or m)."""

    t: np.ndarray
    x: np.ndarray          # (samples, states)
    z: np.ndarray
    w: np.ndarray
    w_hat: np.ndarray
    u: np.ndarray
    error: np.ndarray


@dataclass(frozen=True)
class Measures:
    """What one run is measured by (:mod:`.measure`): the :data:`~.measure.STATS`, max |x_i|
    per state, and whether it diverged or left the [domain] box (None: the model has none)."""

    stats: dict
    state_peaks: np.ndarray
    diverged: bool
    left_domain: bool | None


def certified_rate(design) -> float:
    """The rate the estimation error is certified to decay at: |p0|·n0 (eq. 7), λ0 for a vector
    model (the smallest eigenvalue of the symmetric part of P0·D over the domain)."""
    if signals(design).vector or design.exosystem is not None:
        return float(design.lambda0)       # (#22: of A − K D C)
    return abs(float(design.p0)) * float(design.n0)


def _certificate(design) -> dict:
    """The summary's gain and certified rate: p0 and n0, or P0 as rows and λ0."""
    sig = signals(design)
    if design.exosystem is not None:       # #22: K and λ0 of A − K D C in place of p0
        return {"p0": None, "K": [[float(v) for v in design.exosystem.K.row(i)]
                                  for i in range(design.exosystem.K.rows)],
                "lambda0": float(design.lambda0)}
    if not sig.vector:
        return {"p0": float(design.p0), "n0": float(design.n0)}
    return {"p0": [[float(design.p0[i, j]) for j in range(sig.q)] for i in range(sig.q)],
            "lambda0": float(design.lambda0)}


def _columns(values: np.ndarray) -> np.ndarray:
    """A run's signal as columns (samples × signals): a scalar model's flat array is one."""
    return values.reshape(values.shape[0], -1)


def _finite(value):
    """``value`` with every non-finite number None (a diverged run's figures; JSON has no NaN)."""
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _num(value) -> float | None:
    return None if value is None else float(value)


@dataclass(frozen=True)
class SimulationResult:
    design: Any
    scenario: Scenario
    with_observer: Run
    without_observer: Run
    scenario_max_disturbance_rate: float   # the largest |dw/dt| of the simulated disturbance
    estimation_settle_time: float          # five time constants 5/(|p0| n0)
    settle_time: float = 0.0               # the output error is measured after it too
    measures: Mapping | None = None        # "dobc" and "baseline": Measures
    settle_rule: Mapping | None = None     # how the default settle time was found (metrics)
    measurement_noise: Mapping | None = None   # what the noise costs (:func:`.noise.figures`)
    compared: Mapping | None = None        # the ``compare`` laws: tag -> baselines.Compared

    def plot(self, batch=None, *, dpi: int = 120):
        """The figure (a matplotlib ``Figure``: one panel per disturbance with its estimate,
        one per output error, and ``batch``'s envelopes when given); needs dobc-sym[plot]."""
        from ..plot import figure       # deferred: matplotlib is optional and slow to import
        return figure(self, batch, dpi=dpi)

    def summary(self) -> dict:
        """The --json summary (output errors are |h(x) − reference|): a vector model's output
        figures are lists (outputs in the order of h), its estimation error ‖w − ŵ‖₂ (the norm
        the bound wd/λ0 holds for) and per disturbance, P0 as rows and λ0 in place of p0, n0."""
        design, sig = self.design, signals(self.design)
        est = self.measures["dobc"].stats["peak_estimation_error"]
        bound = _num(design.estimation_error_bound)
        names = ({"outputs": [str(h) for h in sig.h],
                  "disturbances": [w.name for w in sig.disturbances],
                  "inputs": [u.name for u in sig.inputs]} if sig.vector else {})
        out = {"model": design.name, "t_final": self.scenario.t_final,
               "samples": int(self.with_observer.t.size), **names}
        out.update(self._per_output("peak_error", "final_error"))
        out["peak_estimation_error"] = est
        if sig.vector:
            out["peak_estimation_error_per_disturbance"] = self._per_disturbance(est)
        out.update({
            "estimation_error_bound": bound,
            "disturbance_rate": _num(design.disturbance_rate),
            "estimation_settle_time": self.estimation_settle_time,
            **_certificate(design),
            "scenario_max_disturbance_rate": self.scenario_max_disturbance_rate,
            "scenario_error_bound": None if design.exosystem is not None else   # (#22: δ ≠ ẇ)
            self.scenario_max_disturbance_rate / certified_rate(design),
            "within_estimation_error_bound": None if bound is None or est is None
            else bool(est <= bound * (1 + BOUND_TOLERANCE)),
            "settle_time": self.settle_time,
        })
        # the after-settle figures: a scalar summary lists them run by run, a vector one key by
        # key (each shape's key order as its JSON has always had it)
        after = ("peak_error_after_settle", "rms_error_after_settle")
        if sig.vector:
            out.update(self._per_output(*after))
        else:
            for tag, which in RUNS:
                out.update(self._per_output(*after, runs=((tag, which),)))
        for tag, which in RUNS:
            out[f"diverged_{which}"] = self.measures[tag].diverged
            out[f"left_domain_{which}"] = self.measures[tag].left_domain
        out.update(self._windowed())
        if self.scenario.plant:           # the true plant's parameters that differ (#23)
            out["plant"] = dict(self.scenario.plant)
        out = {k: _finite(v) for k, v in out.items()}
        if self.compared:      # the compared laws (#24 item 7): a key of its own, only then
            out["compare"] = {tag: c.record() for tag, c in self.compared.items()}
        return out

    def _windowed(self) -> dict:
        """The figures of #24 item 5 (IAE, ISE and steady-state error of the output error, the
        peak |u|), where the settle time comes from, and every figure's window."""
        out = self._per_output(*AFTER_SETTLE)
        for tag, which in RUNS:
            run = self.with_observer if tag == "dobc" else self.without_observer
            peaks = peak_input(run.u)
            out[f"peak_input_{which}"] = peaks if signals(self.design).vector else peaks[0]
        out["settle_time_rule"] = dict(self.settle_rule or {"source": "settle_time (given)"})
        out["windows"] = windows(self.scenario.t_final, self.settle_time,
                                 self.estimation_settle_time, self.with_observer.t)
        if self.measurement_noise is not None:
            out["measurement_noise"] = dict(self.measurement_noise)
        return out

    def _per_output(self, *keys: str, runs=RUNS) -> dict:
        """``key_with_observer`` and ``key_without_observer`` of each of ``keys`` (of the
        ``runs``): a number for one output (the run's measure), else a list, one per output."""
        out = {}
        vector = signals(self.design).vector
        for key in keys:
            for tag, which in runs:
                figures = self._output_figures(tag)[key]
                out[f"{key}_{which}"] = figures if vector else figures[0]
        return out

    def _output_figures(self, tag: str) -> dict:
        """Per output j of run ``tag``: the peak and final |e_j|, and the peak and RMS of |e_j|
        after the settle time (a single output's are the run's measures themselves)."""
        run = self.with_observer if tag == "dobc" else self.without_observer
        if not signals(self.design).vector:
            stats = self.measures[tag].stats
            return {"peak_error": [stats["peak_error"]],
                    "final_error": [float(abs(run.error[-1]))],
                    **{k: [stats[k]] for k in ("peak_error_after_settle",
                                               "rms_error_after_settle", *AFTER_SETTLE)}}
        e = np.abs(_columns(run.error))
        after = run.t >= self.settle_time
        late = e[after] if after.any() else np.zeros((1, e.shape[1]))
        each = [error_figures(NUMPY, run.t, e[:, j], self.settle_time) for j in range(e.shape[1])]
        if not self.settle_time < self.scenario.t_final:    # the transient outlasts the run
            late, each = np.full((1, e.shape[1]), np.nan), [[np.nan] * 3] * e.shape[1]
        return {"peak_error": [float(v) for v in e.max(axis=0)],
                "final_error": [float(v) for v in e[-1]],
                "peak_error_after_settle": [float(v) for v in late.max(axis=0)],
                "rms_error_after_settle": [float(v) for v in
                                           np.sqrt(np.mean(np.square(late), axis=0))],
                **{k: [float(f[i]) for f in each] for i, k in enumerate(AFTER_SETTLE)}}

    def _per_disturbance(self, est) -> list | None:
        """peak |w_k − ŵ_k| after the estimate settled, per disturbance (None when it never
        did within the run)."""
        if est is None:
            return None
        a = self.with_observer
        settled = a.t >= self.estimation_settle_time
        return [float(v) for v in np.abs(_columns(a.w) - _columns(a.w_hat))[settled].max(axis=0)]

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of the CSV, by header name: t, each disturbance, then per run
        ("dobc", "baseline") the states, the observer's states, the estimates, the inputs and
        the output errors, each suffixed with the run; a scalar model's legacy columns are
        followed by the model's names of its signals (:func:`_named_columns`), then those of
        the ``compare`` laws (:meth:`_compared_columns`)."""
        design = self.design
        t, dist, zs, ests, inputs, errors = _csv_names(design)
        a = self.with_observer
        cols: dict[str, np.ndarray] = {t: a.t}
        cols.update(zip(dist, _columns(a.w).T))
        for tag, run in (("dobc", a), ("baseline", self.without_observer)):
            for i, s in enumerate(design.system.states):
                cols[f"{s.name}_{tag}"] = run.x[:, i]
            for names, values in ((zs, run.z), (ests, run.w_hat), (inputs, run.u),
                                  (errors, run.error)):
                cols.update((f"{n}_{tag}", v) for n, v in zip(names, _columns(values).T))
        cols = _named_columns(self, cols) if not signals(design).vector else cols
        return {**cols, **{k: v for k, v in self._compared_columns().items() if k not in cols}}

    def _compared_columns(self) -> dict:
        """Per law of the scenario's ``compare`` (#24 item 7; one input and one output): its
        states, input and output error, suffixed with the law (``x1_pid``, ``u_ladrc``)."""
        if not self.compared:
            return {}
        states = self.design.system.states
        _, _, _, _, (u,), (error,) = _csv_names(self.design)
        cols = {}
        for tag, c in (self.compared or {}).items():
            cols.update((f"{s.name}_{tag}", c.run.x[:, i]) for i, s in enumerate(states))
            cols.update({f"{u}_{tag}": c.run.u, f"{error}_{tag}": c.run.error})
        return cols

    def to_csv(self) -> bytes:
        """The CSV as bytes, built a block of rows at a time (no list of every row's text)."""
        cols = self.columns()
        data = np.column_stack(list(cols.values()))
        out = bytearray((",".join(cols) + "\n").encode())
        for start in range(0, data.shape[0], 4096):
            block = data[start:start + 4096].tolist()
            out += "".join(",".join(map(repr, row)) + "\n" for row in block).encode()
        return bytes(out)


def _csv_names(design) -> tuple:
    """(t, the disturbances', the observer states', the estimates', the inputs' and the
    errors' column names).  dobc-sym's own names are spelled by :func:`own_names` beside the
    model's names that make columns of the same form; a scalar model's are its legacy ``w``,
    ``z``, ``w_hat``, ``u``, ``error``."""
    sig = signals(design)
    states = {s.name for s in design.system.states}
    if not sig.vector:
        zs = ["z"] if sig.nz == 1 else [zk.name for zk in sig.z]   # z_1..z_S (#22)
        *z, w_hat, u, error = own_names(states, (*zs, "w_hat", "u", "error"))
        return "t", ["w"], z, [w_hat], [u], [error]
    q = sig.q
    t = own_names({w.name for w in sig.disturbances}, ["t"])[0]
    own = own_names(states | {u.name for u in sig.inputs},
                    [*(zk.name for zk in sig.z), *sig.estimate_names(),
                     *(f"error_{j + 1}" for j in range(q))])
    return (t, [w.name for w in sig.disturbances], own[:q], own[q:2 * q],
            [u.name for u in sig.inputs], own[2 * q:])


def _named_columns(result, cols: dict) -> dict:
    """A scalar run's columns with, after today's (``w``, ``w_hat_<run>``, ``u_<run>``), the
    same signals under the model's names where those differ: the disturbance ``F``, its
    estimate ``F_hat_<run>`` (the FMU's and the vector CSV's form) and the input ``<u>_<run>``.
    A header a column already has (a state named ``F_hat``) is not repeated."""
    system = result.design.system
    _, _, _, (w_hat,), (u_col,), _ = _csv_names(result.design)
    w, u = system.disturbance.name, system.input.name
    hat = signals(result.design).named_estimates()[0]
    extra = {} if w == "w" else {w: cols["w"]}
    for tag in ("dobc", "baseline"):
        if w != "w":
            extra[f"{hat}_{tag}"] = cols[f"{w_hat}_{tag}"]
        if u != "u":
            extra[f"{u}_{tag}"] = cols[f"{u_col}_{tag}"]
    return {**cols, **{k: v for k, v in extra.items() if k not in cols}}


def own_names(taken: set, bases) -> list[str]:
    """The CSV's own column names ``bases``, each spelled by the one renaming rule
    (:func:`~dobc_sym.symbolic.internal.spelling`): with ``_`` appended while it is in
    ``taken`` (the model's names that make columns of the same form), so a state named z or a
    disturbance named t never shares a column with dobc-sym's own."""
    taken = set(taken)
    out = []
    for b in bases:
        out.append(spelling(b, taken))
        taken.add(out[-1])
    return out


__all__ = ["Measures", "Run", "SimulationResult", "certified_rate", "own_names"]
