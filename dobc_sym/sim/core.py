"""Closed-loop simulation: the true plant (1) with the observer (3) and the composite law (8),
next to the same plant under the baseline α alone (the observer then runs open loop, its
estimate unused), over [0, t_final].

The right-hand sides are CasADi SX built once from the derivation (through the CasADi backend's
graph translator) and integrated by CVODES on the output grid; the disturbance and references
are functions of t inside the integrator.  The plant and the observer/controller have separate
parameter vectors, so :func:`simulate_batch` can perturb the plant while the design keeps its
nominal values (a robustness study), many runs in one mapped, threaded integrator call.
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from ..errors import DerivationError, ModelError
from ..model.parse import number, parse_expression

T = sp.Symbol("t", real=True)


# --------------------------------------------------------------------------- the scenario

@dataclass(frozen=True)
class Disturbance:
    """w(t): a piecewise-linear table (held constant beyond its ends) or an expression of t,
    plus optional seeded Gaussian noise (sampled every ``noise_dt``, interpolated linearly)."""

    table_t: tuple = ()
    table_w: tuple = ()
    expression: sp.Expr | None = None
    noise_std: float = 0.0
    noise_dt: float | None = None
    seed: int = 0


@dataclass(frozen=True)
class Scenario:
    t_final: float = 10.0
    x0: tuple = ()
    dt: float = 0.01
    references: tuple = ()                 # one expression of t per controller reference
    disturbance: Disturbance = field(default_factory=Disturbance)
    rtol: float = 1e-8
    atol: float = 1e-10


def _positive(value: Any, where: str) -> float:
    v = float(number(value, what=where))
    if not v > 0:
        raise ModelError(f"must be positive, not {value}", field=where)
    return v


def scenario_from_table(system, table: Mapping | None) -> Scenario:
    """Validate a model's [simulation] table (untrusted data) into a :class:`Scenario`."""
    table = dict(table or {})
    known = ("t_final", "x0", "dt", "references", "disturbance", "rtol", "atol")
    for k in table:
        if k not in known:
            raise ModelError(f"unknown key {k!r} (known: {', '.join(known)})", field="simulation")
    try:
        return _scenario(system, table)
    except ModelError as exc:
        raise exc.located(source=system.source) from None


def _scenario(system, table: Mapping) -> Scenario:
    n = len(system.states)
    names = {s.name: s for s in system.parameters}
    names["t"] = T
    kw: dict[str, Any] = {}
    if "t_final" in table:
        kw["t_final"] = _positive(table["t_final"], "simulation.t_final")
    if "dt" in table:
        kw["dt"] = _positive(table["dt"], "simulation.dt")
    for k in ("rtol", "atol"):
        if k in table:
            kw[k] = _positive(table[k], f"simulation.{k}")
    x0 = table.get("x0", [0.0] * n)
    kw["x0"] = _x0(x0, n, "simulation.x0")
    refs_raw = table.get("references", {})
    if not isinstance(refs_raw, Mapping):
        raise ModelError("must be a table: reference name = expression of t",
                         field="simulation.references")
    ref_names = [r.name for r in system.references]
    for k in refs_raw:
        if k not in ref_names:
            raise ModelError(f"{k!r} is not a reference of the controller",
                             field="simulation.references")
    kw["references"] = tuple(
        _time_expr(refs_raw.get(r, 0), names, f"simulation.references.{r}") for r in ref_names)
    kw["disturbance"] = _disturbance(table.get("disturbance", {}), names)
    return Scenario(**kw)


def _x0(raw: Any, n: int, where: str) -> tuple:
    if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
        raise ModelError(f"must be a list of {n} numbers", field=where)
    if len(raw) != n:
        raise ModelError(f"has {len(raw)} entries, expected {n} (one per state)", field=where)
    return tuple(float(number(v, what=f"{where}[{i}]")) for i, v in enumerate(raw))


def _time_expr(raw: Any, names: Mapping, where: str) -> sp.Expr:
    try:
        return parse_expression(raw, names)
    except ModelError as exc:
        raise exc.located(field=where) from None


def _disturbance(raw: Any, names: Mapping) -> Disturbance:
    where = "simulation.disturbance"
    if isinstance(raw, (int, float, str)) and not isinstance(raw, bool):
        return Disturbance(expression=_time_expr(raw, names, where))
    if not isinstance(raw, Mapping):
        raise ModelError("must be a table (t, w) or (expression), or an expression", field=where)
    known = ("t", "w", "expression", "noise_std", "noise_dt", "seed")
    for k in raw:
        if k not in known:
            raise ModelError(f"unknown key {k!r} (known: {', '.join(known)})", field=where)
    kw: dict[str, Any] = {}
    if "expression" in raw:
        if "t" in raw or "w" in raw:
            raise ModelError("give a table (t, w) or an expression, not both", field=where)
        kw["expression"] = _time_expr(raw["expression"], names, f"{where}.expression")
    elif "t" in raw or "w" in raw:
        ts, ws = raw.get("t"), raw.get("w")
        if not isinstance(ts, list) or not isinstance(ws, list) or not ts:
            raise ModelError("t and w must be non-empty lists of numbers", field=where)
        if len(ts) != len(ws):
            raise ModelError(f"t has {len(ts)} entries and w {len(ws)}", field=where)
        tv = [float(number(v, what=f"{where}.t[{i}]")) for i, v in enumerate(ts)]
        wv = [float(number(v, what=f"{where}.w[{i}]")) for i, v in enumerate(ws)]
        for i in range(1, len(tv)):
            if not tv[i] > tv[i - 1]:
                raise ModelError(f"t is not increasing at entry {i} ({tv[i - 1]} then {tv[i]})",
                                 field=f"{where}.t")
        kw["table_t"], kw["table_w"] = tuple(tv), tuple(wv)
    if "noise_std" in raw:
        v = float(number(raw["noise_std"], what=f"{where}.noise_std"))
        if v < 0:
            raise ModelError("must not be negative", field=f"{where}.noise_std")
        kw["noise_std"] = v
    if "noise_dt" in raw:
        kw["noise_dt"] = _positive(raw["noise_dt"], f"{where}.noise_dt")
    if "seed" in raw:
        seed = raw["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ModelError("must be a non-negative integer", field=f"{where}.seed")
        kw["seed"] = seed
    return Disturbance(**kw)


# --------------------------------------------------------------------------- results

@dataclass(frozen=True)
class Run:
    """One simulated run: samples at ``t``; ``u`` the input applied, ``error`` = h(x) − y_ref."""

    t: np.ndarray
    x: np.ndarray          # (samples, states)
    z: np.ndarray
    w: np.ndarray
    w_hat: np.ndarray
    u: np.ndarray
    error: np.ndarray


@dataclass(frozen=True)
class SimulationResult:
    design: Any
    scenario: Scenario
    with_observer: Run
    without_observer: Run
    disturbance_rate: float          # wd: the largest |dw/dt| of the simulated disturbance
    settle_time: float               # five time constants 5/(|p0| n0)

    def summary(self) -> dict:
        """The --json summary (output errors are |h(x) − reference|)."""
        a, b = self.with_observer, self.without_observer
        after = a.t >= self.settle_time
        est = np.abs(a.w - a.w_hat)
        p0, n0 = float(self.design.p0), float(self.design.n0)
        return {
            "model": self.design.name,
            "t_final": self.scenario.t_final,
            "samples": int(a.t.size),
            "peak_error_with_observer": float(np.max(np.abs(a.error))),
            "peak_error_without_observer": float(np.max(np.abs(b.error))),
            "final_error_with_observer": float(abs(a.error[-1])),
            "final_error_without_observer": float(abs(b.error[-1])),
            "peak_estimation_error": float(np.max(est[after])) if after.any() else None,
            "estimation_error_bound": abs(self.disturbance_rate / (p0 * n0)),
            "disturbance_rate": self.disturbance_rate,
            "estimation_settle_time": self.settle_time,
            "p0": p0,
            "n0": n0,
        }

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of the CSV, by header name."""
        names = [s.name for s in self.design.system.states]
        cols: dict[str, np.ndarray] = {"t": self.with_observer.t, "w": self.with_observer.w}
        for tag, run in (("dobc", self.with_observer), ("baseline", self.without_observer)):
            for i, nm in enumerate(names):
                cols[f"{nm}_{tag}"] = run.x[:, i]
            cols[f"z_{tag}"] = run.z
            cols[f"w_hat_{tag}"] = run.w_hat
            cols[f"u_{tag}"] = run.u
            cols[f"error_{tag}"] = run.error
        return cols

    def to_csv(self) -> str:
        cols = self.columns()
        data = np.column_stack(list(cols.values()))
        lines = [",".join(cols)]
        lines += [",".join(repr(float(v)) for v in row) for row in data]
        return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- building

class _Model:
    """The CasADi pieces of a design for simulation, built once."""

    def __init__(self, design, scenario: Scenario):
        import casadi as ca

        from ..codegen.casadi import Translator

        if design.control is None:
            raise ModelError("simulation needs a [controller] with alpha (the baseline law)",
                             source=design.system.source, field="controller")
        sys_ = design.system
        self.design, self.scenario = design, scenario
        nx = len(sys_.states)
        if len(scenario.x0) != nx:
            raise ModelError(f"x0 has {len(scenario.x0)} entries, expected {nx}",
                             field="simulation.x0")
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", nx)
        z = ca.SX.sym("z")
        n_par = len(sys_.parameters)
        p_plant = ca.SX.sym("p_plant", n_par)
        p_ctrl = ca.SX.sym("p_ctrl", n_par + 1)
        xs = dict(zip(sys_.states, ca.vertsplit(x)))
        tt = Translator({T: t, **dict(zip(sys_.parameters, ca.vertsplit(p_ctrl)[:n_par]))})
        refs = [tt(r, "simulation.references") for r in scenario.references]
        w = self._disturbance(ca, t, tt)
        # observer and controller at the design's (nominal) parameters
        tc = Translator({**xs, **dict(zip(design.param_symbols, ca.vertsplit(p_ctrl))),
                         design.z_symbol: z, **dict(zip(sys_.references, refs))})
        w_hat = tc(design.w_hat, "w_hat")
        alpha = tc(design.alpha, "alpha")
        tc.bind(design.w_hat_symbol, w_hat)
        u_dobc = tc(design.control, "control")
        # the true plant at its own parameters
        tp = Translator({**xs, **dict(zip(sys_.parameters, ca.vertsplit(p_plant)))})
        f, g1, g2 = (tp.vector(getattr(sys_, k), k) for k in ("f", "g1", "g2"))
        y = tp(sys_.h, "h")
        y_ref = refs[0] if refs else ca.SX(0)

        def zdot(u):
            tz = Translator({**xs, **dict(zip(design.param_symbols, ca.vertsplit(p_ctrl))),
                             design.z_symbol: z, sys_.input: u})
            return tz(design.z_dot, "z_dot")

        self.nx = nx
        self.integrators = {}
        grid = self.grid
        p = ca.vertcat(p_plant, p_ctrl)
        opts = {"reltol": scenario.rtol, "abstol": scenario.atol, "max_num_steps": 5000,
                "disable_internal_warnings": True, "show_eval_warnings": False}
        outputs = {}
        for tag, u in (("dobc", u_dobc), ("baseline", alpha)):
            ode = ca.vertcat(f + g1 * u + g2 * w, zdot(u))
            dae = {"x": ca.vertcat(x, z), "p": p, "t": t, "ode": ode}
            self.integrators[tag] = ca.integrator(f"{design.name}_{tag}", "cvodes", dae,
                                                  float(grid[0]), grid, opts)
            outputs[tag] = ca.Function(f"{design.name}_{tag}_out", [t, x, z, p],
                                       [w, w_hat, u, y - y_ref])
        self.outputs = outputs
        error_fn = ca.Function(f"{design.name}_error", [t, x, p], [y - y_ref])
        # over the output grid, p shared by all samples
        self.error_map = error_fn.map(f"{design.name}_error_map", "serial", grid.size, [2], [])
        self._peak_fns: dict = {}
        self._n_params = p.numel()
        self.w_fn = ca.Function("w", [t, p_ctrl], [w])

    def peak_fn(self, tag: str):
        """One run -> its peak |output error|, all inside CasADi (mapped over threads by a
        batch); built on first use, so a single simulation does not pay for it."""
        if tag not in self._peak_fns:
            import casadi as ca

            x0s, ps = ca.MX.sym("x0", self.nx + 1), ca.MX.sym("p", self._n_params)
            traj = self.integrators[tag](x0=x0s, p=ps)["xf"]
            err = self.error_map(ca.DM(self.grid).T, traj[:self.nx, :], ps)
            self._peak_fns[tag] = ca.Function(f"{self.design.name}_{tag}_peak", [x0s, ps],
                                              [ca.mmax(ca.fabs(err))])
        return self._peak_fns[tag]

    @property
    def grid(self) -> np.ndarray:
        s = self.scenario
        steps = max(1, int(round(s.t_final / s.dt)))
        return np.linspace(0.0, s.t_final, steps + 1)

    def _noise(self):
        d = self.scenario.disturbance
        if d.noise_std <= 0:
            return None
        ndt = d.noise_dt or self.scenario.dt
        tn = np.arange(0.0, self.scenario.t_final + ndt, ndt)
        rng = np.random.default_rng(d.seed)
        return tn, rng.normal(0.0, d.noise_std, tn.size)

    def _disturbance(self, ca, t, tt):
        d = self.scenario.disturbance
        if d.expression is not None:
            w = tt(d.expression, "simulation.disturbance")
        elif d.table_t:
            ts, ws = list(d.table_t), list(d.table_w)
            if len(ts) == 1:
                w = ca.SX(ws[0])
            else:  # flat beyond both ends
                ts = [ts[0] - 1.0] + ts + [ts[-1] + 1.0]
                ws = [ws[0]] + ws + [ws[-1]]
                w = ca.pw_lin(t, ts, ws)
        else:
            w = ca.SX(0)
        noise = self._noise()
        if noise is not None:
            w = w + ca.pw_lin(t, list(noise[0]), list(noise[1]))
        return w

    def disturbance_rate(self, p_ctrl: np.ndarray) -> float:
        """wd = max |dw/dt| of the simulated disturbance (exact for tables and noise; on a grid
        100 times finer than the output for an expression)."""
        d = self.scenario.disturbance
        rate = 0.0
        if d.table_t and len(d.table_t) > 1:
            tv, wv = np.array(d.table_t), np.array(d.table_w)
            rate = float(np.max(np.abs(np.diff(wv) / np.diff(tv))))
        elif d.expression is not None:
            import casadi as ca
            from ..codegen.casadi import Translator
            ts = ca.SX.sym("t")
            pc = ca.SX.sym("p", len(p_ctrl))
            tt = Translator({T: ts, **dict(zip(self.design.system.parameters,
                                                ca.vertsplit(pc)[:len(p_ctrl) - 1]))})
            dw = ca.Function("dw", [ts, pc], [tt(sp.diff(d.expression, T), "dw/dt")])
            fine = np.linspace(0.0, self.scenario.t_final, 100 * (self.grid.size - 1) + 1)
            rate = float(np.max(np.abs(np.array(dw.map(fine.size)(fine.reshape(1, -1), p_ctrl)))))
        noise = self._noise()
        if noise is not None:
            rate += float(np.max(np.abs(np.diff(noise[1]) / np.diff(noise[0]))))
        return rate


def _param_vectors(design, plant: Sequence[float] | None):
    nominal = np.array(design.default_params(), dtype=float)
    p_plant = nominal[:-1] if plant is None else np.asarray(plant, dtype=float)
    if p_plant.shape != nominal[:-1].shape:
        raise ModelError(f"plant parameters: expected {nominal.size - 1} values, got "
                         f"{p_plant.size}")
    return p_plant, nominal


def _run(model: _Model, tag: str, p: np.ndarray) -> Run:
    x0 = np.concatenate([np.asarray(model.scenario.x0, float), [0.0]])
    # z(0) = -p(x0): the observer starts with w_hat = 0
    z0 = -float(model.outputs[tag](0.0, x0[:-1], 0.0, p)[1])
    x0[-1] = z0
    try:
        res = model.integrators[tag](x0=x0, p=p)
    except RuntimeError as exc:
        raise DerivationError(f"the integrator failed ({str(exc).splitlines()[-1][:200]})") from None
    traj = res["xf"].full()                         # (nx+1, samples)
    grid = model.grid
    out = model.outputs[tag].map(grid.size)(grid.reshape(1, -1), traj[:-1], traj[-1:], p)
    w, w_hat, u, e = (np.array(o).ravel() for o in out)
    return Run(t=grid, x=traj[:-1].T.copy(), z=traj[-1].copy(), w=w, w_hat=w_hat, u=u, error=e)


def simulate(design, scenario: Scenario | None = None, *, plant_params=None,
             **overrides) -> SimulationResult:
    """Simulate ``design`` with and without the observer in the loop.

    ``scenario`` defaults to the model's [simulation] table; keyword ``overrides`` (t_final,
    x0, dt, references, disturbance, rtol, atol) replace single fields.  ``plant_params``
    (the model's [parameters] order) perturbs the true plant while the design keeps its values.
    """
    if scenario is None:
        scenario = scenario_from_table(design.system, design.system.simulation)
    if overrides:
        scenario = replace(scenario, **overrides)
    if scenario.t_final <= 0:
        raise ModelError(f"t_final must be positive, not {scenario.t_final}")
    model = _Model(design, scenario)
    p_plant, p_ctrl = _param_vectors(design, plant_params)
    p = np.concatenate([p_plant, p_ctrl])
    with_obs = _run(model, "dobc", p)
    without = _run(model, "baseline", p)
    settle = 5.0 / (abs(float(design.p0)) * float(design.n0))
    return SimulationResult(design, scenario, with_obs, without, model.disturbance_rate(p_ctrl),
                            settle)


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
    if scenario is None:
        scenario = scenario_from_table(design.system, design.system.simulation)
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


# --------------------------------------------------------------------------- sampled time

class EulerStepWarning(UserWarning):
    """A forward-Euler observer was asked for a sample time above 2/(|p0|·n_max)."""


def simulate_sampled(design, dt: float, method: str = "lowpass", scenario: Scenario | None = None,
                     *, feedback: bool = True, params=None, **overrides) -> Run:
    """The observer run at sample time ``dt`` with ``method`` (see :mod:`dobc_sym.discrete`),
    the plant exact between samples under zero-order hold of u, the control computed at each
    sample: u_k = α(x_k, r_k) + β(x_k)·ŵ_k with ``feedback``, else α alone (the observer then
    runs open loop).  ``params`` replaces the design's parameter vector (p0 last)."""
    import warnings

    import casadi as ca

    from ..codegen.casadi import Translator, to_casadi
    from ..design.discrete import observer_update

    if scenario is None:
        scenario = scenario_from_table(design.system, design.system.simulation)
    if overrides:
        scenario = replace(scenario, **overrides)
    if not dt > 0:
        raise ModelError(f"dt must be positive, not {dt}")
    p = np.asarray(design.default_params() if params is None else params, dtype=float)
    limit = 2.0 / (abs(p[-1]) * float(design.n_max))
    if method == "euler" and dt >= limit:
        warnings.warn(f"forward Euler on the observer is unstable for dt >= 2/(|p0| n_max) = "
                      f"{limit:.6g}; dt = {dt:g}", EulerStepWarning, stacklevel=2)
    model = _Model(design, scenario)      # checks the controller and x0
    sys_ = design.system
    upd = observer_update(design, method)
    nx = len(sys_.states)
    xs, xp = ca.SX.sym("x", nx), ca.SX.sym("x_prev", nx)
    z, u, h = ca.SX.sym("z"), ca.SX.sym("u"), ca.SX.sym("dt")
    pc = ca.SX.sym("p", p.size)
    tr = Translator({**dict(zip(sys_.states, ca.vertsplit(xs))),
                     **dict(zip(upd.previous, ca.vertsplit(xp))),
                     **dict(zip(design.param_symbols, ca.vertsplit(pc))),
                     design.z_symbol: z, sys_.input: u, upd.dt: h})
    step = ca.Function("step", [xp, xs, z, u, h, pc], [tr(upd.z_next), tr(upd.w_hat_next)])
    fns = to_casadi(design)
    law, estimate = fns["control"], fns["disturbance_estimate"]
    # the plant over one sample interval, u held, w(t0 + tau)
    tau, t0 = ca.SX.sym("tau"), ca.SX.sym("t0")
    tp = Translator({**dict(zip(sys_.states, ca.vertsplit(xs))),
                     **dict(zip(sys_.parameters, ca.vertsplit(pc)[:-1]))})
    f, g1, g2 = (tp.vector(getattr(sys_, k), k) for k in ("f", "g1", "g2"))
    w_of_t = model.w_fn(t0 + tau, pc)
    dae = {"x": xs, "p": ca.vertcat(u, t0, pc), "t": tau, "ode": f + g1 * u + g2 * w_of_t}
    plant = ca.integrator("plant_step", "cvodes", dae, 0.0, dt,
                          {"reltol": scenario.rtol, "abstol": scenario.atol,
                           "disable_internal_warnings": True, "show_eval_warnings": False})
    tr_ref = Translator({T: t0, **dict(zip(sys_.parameters, ca.vertsplit(pc)[:-1]))})
    ref_fn = ca.Function("r", [t0, pc], [ca.vertcat(*[tr_ref(r) for r in scenario.references])
                                         if scenario.references else ca.SX(0, 1)])
    steps = max(1, int(round(scenario.t_final / dt)))
    ts = np.arange(steps + 1) * dt
    X = np.zeros((steps + 1, nx))
    Z, WH, U, W = (np.zeros(steps + 1) for _ in range(4))
    x = np.asarray(scenario.x0, float)
    zk = -float(estimate(x, 0.0, p))
    P2 = np.concatenate([p[:-1], p])
    for k in range(steps + 1):
        X[k], Z[k] = x, zk
        WH[k] = float(estimate(x, zk, p))
        W[k] = float(model.w_fn(ts[k], p))
        r = np.array(ref_fn(ts[k], p)).ravel()
        uk = float(law(x, WH[k] if feedback else 0.0, r, p))
        U[k] = uk
        if k == steps:
            break
        try:
            x_new = plant(x0=x, p=np.concatenate([[uk, ts[k]], p]))["xf"].full().ravel()
        except RuntimeError:
            raise DerivationError(f"the plant diverged at t = {ts[k]:g}") from None
        zk = float(step(x, x_new, zk, uk, dt, p)[0])
        x = x_new
        if not (np.all(np.isfinite(x)) and np.isfinite(zk)):
            raise DerivationError(f"the sampled loop diverged at t = {ts[k + 1]:g}")
    out = model.outputs["dobc"].map(ts.size)(ts.reshape(1, -1), X.T, Z.reshape(1, -1),
                                             np.tile(P2.reshape(-1, 1), (1, ts.size)))
    err = np.array(out[3]).ravel()
    return Run(t=ts, x=X, z=Z, w=W, w_hat=WH, u=U, error=err)
