"""Closed-loop simulation: the true plant (1) with the observer (3) and the composite law (8),
next to the same plant under the baseline α alone (the observer then runs open loop, its
estimate unused), over [0, t_final].

The right-hand sides are CasADi SX built once from the derivation (through the CasADi backend's
graph translator) and integrated by CVODES on the output grid; the disturbance and references
are functions of t inside the integrator.  The plant and the observer/controller have separate
parameter vectors, so :func:`dobc_sym.sim.batch.simulate_batch` can perturb the plant while the
design keeps its nominal values (a robustness study).
"""
from __future__ import annotations

import warnings
from dataclasses import replace

import casadi as ca
import numpy as np
import sympy as sp

from ..casadi_design import clamp, plant_rhs, translate
from ..codegen.casadi import Translator, bind_all
from ..design.signals import signals
from ..errors import ModelError
from ..model.controller import base_references
from .measure import (DEFAULT_DIVERGENCE_FACTOR, NUMPY, STATS, SettleTimeWarning,
                      SimulationWarning, check_factor, check_settle_time, measures,
                      nominal_scales, problem_size, reduce_fn, warn_run)
from .scenario import (DEFAULT_MAX_SAMPLES, T, Disturbance, Scenario, check_size, components,
                       scenario_for)
from . import noise
from .metrics import AFTER_SETTLE_STATS, transient
from .native import quiet_native
from .references import feedforward
from .result import Measures, Run, SimulationResult, certified_rate
from .baselines import compare_runs, compared, laws as baseline_laws
# the true plant's vector (batch and the tests read `_param_vectors`, `plant_vector` here)
from .plant import differing as _differing, param_vectors as _param_vectors, plant_vector


def tracked(design, refs: list) -> ca.SX:
    """The reference each output is compared with (the error is h(x) − it), ``refs`` the SX of
    the controller's references in order: a scalar model's first reference (0 without one); for
    a vector model the j-th of the references that are not derivatives of another
    (:func:`~dobc_sym.model.controller.base_references`: yd_1, yd_2 of yd_1, yd_1_dot, yd_2),
    0 for an output beyond them."""
    sig = signals(design)
    if not sig.vector:
        return refs[0] if refs else ca.SX(0)
    listed = list(design.system.references)
    base = [refs[listed.index(r)] for r in base_references(listed)]
    return ca.vertcat(*[base[j] if j < len(base) else ca.SX(0) for j in range(sig.q)])


# --------------------------------------------------------------------------- building

FINE_POINTS = 10_000_000   # the grid on which an expression's |dw/dt| is maximised, at most

class _Model:
    """The CasADi pieces of a design for simulation, built once.  A vector model (#14) has z, w,
    ŵ and the outputs of size q and u of size m; a scalar model builds what it built before."""

    def __init__(self, design, scenario: Scenario):
        if design.control is None:
            raise ModelError("simulation needs a [controller] with alpha (the baseline law)",
                             source=design.system.source, field="controller")
        sys_ = design.system
        self.design, self.scenario = design, scenario
        self.sig = sig = signals(design)
        nx, self.q, self.n_par = len(sys_.states), sig.q, len(sys_.parameters)
        if len(scenario.x0) != nx:
            raise ModelError(f"x0 has {len(scenario.x0)} entries, expected {nx}",
                             field="simulation.x0")
        t, x = ca.SX.sym("t"), ca.SX.sym("x", nx)
        self._fns: dict = {}
        #: the measurement noise at the output samples (samples × states), zeros without
        self.noise_values = noise.samples(scenario, self.grid.size, nx)
        z = ca.SX.sym("z", sig.nz) if sig.vector or sig.nz != 1 else ca.SX.sym("z")  # nz: #22
        p_plant = ca.SX.sym("p_plant", self.n_par)
        p_ctrl = ca.SX.sym("p_ctrl", len(design.param_symbols))
        xs = dict(zip(sys_.states, ca.vertsplit(x)))
        nz = ca.SX.sym("n", nx)            # the measurement noise: the observer and law read
        self._noise_symbol = nz
        xm = dict(zip(sys_.states, ca.vertsplit(x + nz))) if scenario.noise else xs  # x + n
        design_params = dict(zip(design.param_symbols, ca.vertsplit(p_ctrl)))
        zs = dict(zip(sig.z, ca.vertsplit(z)))
        tt = Translator({T: t, **dict(zip(sys_.parameters, ca.vertsplit(p_ctrl)[:self.n_par]))})
        refs = [tt(r, "simulation.references") for r in scenario.references]
        w = self._disturbance(t, tt)
        # observer and controller at the design's (nominal) parameters
        tc = Translator({**xm, **design_params, **zs, **dict(zip(sys_.references, refs))})
        w_hat = translate(tc, sig, sig.w_hat, "w_hat")
        alpha = translate(tc, sig, sig.alpha, "alpha")
        bind_all(tc, sig.w_hat_symbols, w_hat)
        u_dobc = translate(tc, sig, sig.control, "control")
        ff = feedforward(design, scenario, tt, tc)      # reference derivatives not listed
        if ff is not None:
            alpha, u_dobc = alpha + ff, u_dobc + ff
        self.feedforward = None if ff is None else ca.Function("ff", [t, x, p_ctrl], [ff])
        alpha, u_dobc = clamp(sys_, alpha), clamp(sys_, u_dobc)   # the applied u (limits)
        # the true plant at its own parameters
        tp = Translator({**xs, **dict(zip(sys_.parameters, ca.vertsplit(p_plant)))})
        y = translate(tp, sig, sig.h, "h")
        y_ref = tracked(design, refs)

        def zdot(u):
            tz = Translator({**xm, **design_params, **zs})
            bind_all(tz, sig.inputs, u)
            return translate(tz, sig, sig.z_dot, "z_dot")

        self.nx = nx
        # the symbols a compared law (:mod:`.baselines`) closes its own loop over
        self.sx = {"t": t, "x": x, "p_plant": p_plant, "p_ctrl": p_ctrl, "w": w, "y": y,
                   "y_ref": y_ref, "nz": nz}
        self.integrators = {}
        self._daes = {}
        grid = self.grid
        p = ca.vertcat(p_plant, p_ctrl)
        opts = {"reltol": scenario.rtol, "abstol": scenario.atol, "max_num_steps": 5000,
                "disable_internal_warnings": True, "show_eval_warnings": False}
        self.sx["opts"] = opts
        outputs = {}
        for tag, u in (("dobc", u_dobc), ("baseline", alpha)):
            ode = ca.vertcat(plant_rhs(tp, sys_, sig, u, w), zdot(u))
            dae = {"x": ca.vertcat(x, z), "p": p, "t": t, "ode": ode}
            if scenario.noise:       # held noise: one integration per sample interval
                self.integrators[tag], self._fns[("step", tag)] = noise.held_integrator(
                    f"{design.name}_{tag}", dae, nz, grid, opts, self.noise_values)
            else:
                self.integrators[tag] = ca.integrator(f"{design.name}_{tag}", "cvodes", dae,
                                                      float(grid[0]), grid, opts)
            self._daes[tag] = (dae, opts)
            outputs[tag] = ca.Function(f"{design.name}_{tag}_out", [t, x, z, p, nz],
                                       [w, w_hat, u, y - y_ref])
        self.outputs = outputs
        # h(x) and w_hat over the output grid, p shared by all samples; the signals of t (the
        # reference and w, at the design's parameters) are the same for every run
        self.observed = ca.Function(f"{design.name}_observed", [x, z, p, nz], [y, w_hat])
        self.signals_fn = ca.Function(f"{design.name}_signals", [t, p_ctrl], [y_ref, w])
        self.n_params = p.numel()
        self.w_fn = ca.Function("w", [t, p_ctrl], [w])
        self.p_fn = ca.Function("p", [x, p_ctrl, nz], [translate(tc, sig, sig.p, "p")])

    def reached(self, tag: str, x0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The trajectory (nx+q, samples) of a run whose integration over the whole grid failed:
        the samples up to the last one the integrator reaches (found by bisection over the
        grid's length, each try a new integrator on the first samples), NaN after it."""
        if self.scenario.noise:
            return noise.reached(self._fns[("step", tag)], x0, p, self.grid, self.noise_values)
        dae, opts = self._daes[tag]
        grid, good = self.grid, x0.reshape(-1, 1)
        lo, hi = 1, self.grid.size              # grid[:lo] is reached, grid[:hi] is not
        while hi - lo > 1:
            mid = (lo + hi) // 2
            try:
                good = ca.integrator("reach", "cvodes", dae, float(grid[0]), grid[:mid],
                                     opts)(x0=x0, p=p)["xf"].full()
                lo = mid
            except RuntimeError:
                hi = mid
        out = np.full((x0.size, grid.size), np.nan)
        out[:, :lo] = good[:, :lo]
        return out

    def initial_state(self, p: np.ndarray, n0: np.ndarray | None = None) -> np.ndarray:
        """[x0, z0] with z0 = -p(x0) (measured, with the noise ``n0``: the run's first sample,
        the single run's by default): ŵ = 0 at the start (ξ̂ = z + p = 0, #22)."""
        x0 = np.concatenate([np.asarray(self.scenario.x0, float), np.zeros(self.sig.nz)])
        n0 = self.noise_values[0] if n0 is None else n0
        x0[self.nx:] = -np.array(self.p_fn(x0[:self.nx], p[self.n_par:], n0)).ravel()
        return x0

    def signals(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference y_ref(t) and w(t) on the output grid, at the design's parameters (as
        in every run: the plant's parameters do not enter them)."""
        if "signals" not in self._fns:
            p_ctrl = np.array(self.design.default_params(), dtype=float)
            out = self.signals_fn.map(self.grid.size)(self.grid.reshape(1, -1), p_ctrl)
            self._fns["signals"] = tuple(np.array(v) for v in out)   # (outputs, samples)
        return self._fns["signals"]

    def measure_fn(self, settle: float, est_settle: float, per_run: bool = False
                   ) -> ca.Function:
        key = ("measure", settle, est_settle, per_run)
        if key not in self._fns:
            self._fns[key] = reduce_fn(self, settle, est_settle, per_run)
        return self._fns[key]

    def run_fn(self, tag: str, settle: float, est_settle: float, stop=None,
               per_run: bool = False) -> ca.Function:
        """(x0, p) -> the measures of one run (:func:`.measure.reduce_fn`), all inside CasADi
        (mapped over threads by a batch); built on first use.  ``stop`` (one bound per state,
        or None) freezes a run once some |x_i| passes its bound (:meth:`stopping`).  With
        ``per_run`` (measurement noise in a Monte Carlo) p is followed by the run's own noise,
        its samples × states values row by row (:func:`.noise.samples` raveled)."""
        key = (tag, settle, est_settle, None if stop is None else tuple(stop), per_run)
        if key not in self._fns:
            N = self.grid.size
            x0s = ca.MX.sym("x0", self.nx + self.sig.nz)
            pe = ca.MX.sym("p", self.n_params + (self.nx * N if per_run else 0))
            ps, extra = pe[:self.n_params], []
            if per_run:
                extra = [ca.reshape(pe[self.n_params:], self.nx, N)]
                traj = self.stopping(tag, stop, per_run=True)(x0s, ps, *extra)
            elif stop is None:
                traj = self.integrators[tag](x0=x0s, p=ps)["xf"]
            else:
                traj = self.stopping(tag, stop)(x0=x0s, p=ps)["xf"]
            out = self.measure_fn(settle, est_settle, per_run)(
                traj[:self.nx, :], traj[self.nx:, :], ps, *extra)
            self._fns[key] = ca.Function(f"{self.design.name}_{tag}_run", [x0s, pe], out)
        return self._fns[key]

    def stopping(self, tag: str, stop, per_run: bool = False) -> ca.Function:
        """The integrator of ``tag`` whose right-hand side is 0 once some |x_i| > stop_i: a
        diverging run of a batch stops growing there (CVODES would otherwise grind to its
        step limit: 30 ms against 2.5 ms a run on Duffing) and then costs next to nothing.
        Below the bounds the right-hand side is the same expression, so a run that stays
        below them gives the same numbers."""
        dae, opts = self._daes[tag]
        x = dae["x"][:self.nx]
        frozen = dae
        if stop is not None:
            beyond = ca.mmax(ca.fabs(x) / ca.DM(list(stop))) > 1
            frozen = dict(dae, ode=ca.if_else(beyond, ca.SX.zeros(dae["ode"].shape),
                                              dae["ode"]))
        if self.scenario.noise:           # held noise: one integration per sample interval
            return noise.held_integrator(f"{self.design.name}_{tag}_stopping", frozen,
                                         self._noise_symbol, self.grid, opts,
                                         None if per_run else self.noise_values)[0]
        return ca.integrator(f"{self.design.name}_{tag}_stopping", "cvodes", frozen,
                             float(self.grid[0]), self.grid, opts)

    def settle_times(self, p_ctrl: np.ndarray, settle: float | None) -> tuple[float, float]:
        """(the output error's settling time: ``settle``, else when the initial-condition
        transient is over (:func:`.metrics.transient`, #24 item 5); the estimate's: five time
        constants 5/(|p0| n0), 5/λ0 for a vector model)."""
        if settle is None:
            settle = self.settle_rule(p_ctrl, None)["settle_time"]
        else:
            settle = check_settle_time(settle, self.scenario.t_final)
        return settle, 5.0 / certified_rate(self.design)

    def settle_rule(self, p_ctrl: np.ndarray, given: float | None) -> dict:
        """Where the settle time comes from (:func:`.metrics.transient`), for the summary."""
        if given is not None:
            return {"source": "given (settle_time= or --settle-time)"}
        if self.scenario.noise:          # the loop's own transient, without the noise
            return self.clean().settle_rule(p_ctrl, None)
        if "settle_rule" not in self._fns:
            n = self.n_par
            rule = transient(self, np.concatenate([p_ctrl[:n], p_ctrl]),
                             certified_rate(self.design))
            self._fns["settle_rule"] = {"source": "default: the initial-condition transient",
                                        **rule}
        return self._fns["settle_rule"]

    def warn_settle(self, p_ctrl: np.ndarray, given: float | None, measured: bool) -> None:
        """A :class:`~.measure.SettleTimeWarning` when the default settle time cannot account
        for every mode the output sees and some run was ``measured`` (did not diverge: a
        diverged run's figures are null, and its warning says why)."""
        rule = self.settle_rule(p_ctrl, given)
        if measured and "incomplete" in rule:
            warnings.warn(f"the default settle time {rule['settle_time']:.3g} s: "
                          f"{rule['incomplete']}", SettleTimeWarning, stacklevel=3)

    def clean(self) -> "_Model":
        """The same model without measurement noise (what the noise costs is measured against
        it); built on first use, its warnings already given by this one."""
        if "clean" not in self._fns:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SimulationWarning)
                self._fns["clean"] = _Model(self.design, replace(self.scenario, noise=()))
        return self._fns["clean"]

    @property
    def grid(self) -> np.ndarray:
        s = self.scenario
        steps = max(1, int(round(s.t_final / s.dt)))
        return np.linspace(0.0, s.t_final, steps + 1)

    def _noise(self, d: Disturbance):
        if d.noise_std <= 0:
            return None
        ndt = d.noise_dt or self.scenario.dt
        tn = np.arange(0.0, self.scenario.t_final + ndt, ndt)
        rng = np.random.default_rng(d.seed if d.stream is None else [d.seed, d.stream])
        return tn, rng.normal(0.0, d.noise_std, tn.size)

    def _disturbance(self, t, tt):
        """w(t): the column of the disturbances (a scalar model's one SX)."""
        return ca.vertcat(*[self._component(d, t, tt, "simulation.disturbance"
                                            + (f".{w.name}" if self.sig.vector else ""))
                            for d, w in zip(components(self.scenario), self.sig.disturbances)])

    def _component(self, d: Disturbance, t, tt, where: str):
        if d.expression is not None:
            w = tt(d.expression, where)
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
        noise = self._noise(d)
        if noise is not None:
            w = w + ca.pw_lin(t, list(noise[0]), list(noise[1]))
        return w

    def disturbance_rate(self, p_ctrl: np.ndarray) -> float:
        """wd = max |dw/dt| of the simulated disturbance (exact for tables and noise; on a grid
        100 times finer than the output, at most FINE_POINTS points, for an expression).  For a
        vector model max ‖dw/dt‖₂: exact when the disturbances are tables (they share t) without
        noise, else the 2-norm of the per-disturbance maxima (an upper bound)."""
        comps = components(self.scenario)
        rates = [self._rate(d, p_ctrl) for d in comps]
        if not self.sig.vector:
            return rates[0]
        tables = [d for d in comps if d.table_t]
        if all(d.expression is None and d.noise_std <= 0 for d in comps) and tables:
            tv = np.diff(np.array(tables[0].table_t))
            if tv.size:
                slopes = np.array([np.diff(np.array(d.table_w)) / tv for d in tables])
                return float(np.max(np.linalg.norm(slopes, axis=0)))
        return float(np.linalg.norm(rates))

    def _rate(self, d: Disturbance, p_ctrl: np.ndarray) -> float:
        rate = 0.0
        if d.table_t and len(d.table_t) > 1:
            rate = float(np.max(np.abs(np.diff(d.table_w) / np.diff(d.table_t))))
        elif d.expression is not None and sp.diff(d.expression, T).has(sp.DiracDelta):
            return float("inf")      # a step (Heaviside): a jump has no finite rate
        elif d.expression is not None:
            ts, pc = ca.SX.sym("t"), ca.SX.sym("p", len(p_ctrl))
            tt = Translator({T: ts, **dict(zip(self.design.system.parameters,
                                                ca.vertsplit(pc)[:self.n_par]))})
            dw = ca.Function("dw", [ts, pc], [tt(sp.diff(d.expression, T), "dw/dt")])
            steps = self.grid.size - 1
            fine = np.linspace(0.0, self.scenario.t_final,
                               max(1, min(100, FINE_POINTS // steps)) * steps + 1)
            for part in np.array_split(fine, -(-fine.size // 1_000_000)):  # bounded memory
                val = np.array(dw.map(part.size)(part.reshape(1, -1), p_ctrl))
                rate = max(rate, float(np.max(np.abs(val))))
        noise = self._noise(d)
        if noise is not None:
            rate += float(np.max(np.abs(np.diff(noise[1]) / np.diff(noise[0]))))
        return rate


def check_output_step(design, scenario: Scenario) -> None:
    """Refuse an output step that undersamples the run.  Every measure of a run (the peak
    errors, the peak |w − ŵ| against the bound (7), divergence) is taken at the output samples,
    so ``dt`` must be at most the estimate's settling time 5/(|p0|·n0) (5/λ0 for a vector
    model): at least one sample falls while the estimate settles, and a coarser grid cannot
    step over the whole transient (at dt = 100 s a 30 s run has two samples, and a peak error of
    1e-11 would be reported where the true one is 0.008)."""
    settle = 5.0 / certified_rate(design)
    if not scenario.dt <= settle:
        rate = "λ0" if signals(design).vector or design.exosystem is not None else "(|p0| n0)"
        raise ModelError(f"the output step dt = {scenario.dt:g} undersamples the run: its "
                         f"measures are taken at the samples, and the estimate settles in "
                         f"5/{rate} = {settle:.4g}; give dt <= {settle:.4g}")


def _run(model: _Model, tag: str, p: np.ndarray) -> Run:
    x0 = model.initial_state(p)
    with quiet_native():     # a failing noisy run's nested Functions print their inputs in C
        try:
            traj = model.integrators[tag](x0=x0, p=p)["xf"].full()      # (nx+q, samples)
        except RuntimeError:  # the closed loop diverged (README): the samples up to it, NaN after
            traj = model.reached(tag, x0, p)
    grid, nx = model.grid, model.nx
    out = model.outputs[tag].map(grid.size)(grid.reshape(1, -1), traj[:nx], traj[nx:], p,
                                            model.noise_values.T)
    if model.sig.vector:     # a column per signal: (samples, q) and (samples, m)
        w, w_hat, u, e = (np.array(o).T.copy() for o in out)
        z = traj[nx:].T.copy()
    else:
        w, w_hat, u, e = (np.array(o).ravel() for o in out)
        z = traj[-1].copy() if model.sig.nz == 1 else traj[nx:].T.copy()
    return Run(t=grid, x=traj[:nx].T.copy(), z=z, w=w, w_hat=w_hat, u=u, error=e)


LABELS = {"dobc": "with the observer", "baseline": "under the baseline alone"}


def nominal_scale(model: _Model, p_nominal: np.ndarray, size: float, factor: float
                  ) -> np.ndarray:
    """The scale a run of a perturbed plant is judged against: that of
    :func:`.measure.nominal_scales` from the nominal runs (with and without the observer)."""
    runs = {tag: _run(model, tag, p_nominal).x for tag in LABELS}
    peaks = np.array([np.max(np.abs(x), axis=0) for x in runs.values()])
    return nominal_scales(runs, peaks, model.design, size, factor)[1]


def _measured(model: _Model, run: Run, settle: float, est_settle: float):
    """(stats, state peaks) of one run, from its arrays (:func:`.measure.measures`)."""
    err, est = run.error, run.w - run.w_hat
    if model.sig.vector:      # outputs as rows; the estimation error ‖w − ŵ‖₂ per sample
        err, est = err.T, np.sqrt(np.sum(np.square(est), axis=1))
    stats, peaks = measures(NUMPY, model.design, run.t, err, est, run.x.T, settle, est_settle)
    return np.array(stats, dtype=float), np.array(peaks, dtype=float)


def simulate(design, scenario: Scenario | None = None, *, plant_params=None,
             settle_time: float | None = None, max_samples: int = DEFAULT_MAX_SAMPLES,
             divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR, **overrides
             ) -> SimulationResult:
    """Simulate ``design`` with and without the observer in the loop.

    ``scenario`` defaults to the model's [simulation] table; keyword ``overrides`` (t_final,
    x0, dt, references, disturbance, rtol, atol) replace single fields, in the forms that table
    takes; an output step dt above the estimate's time constant is refused
    (:func:`check_output_step`).  ``plant_params`` (every value in the model's [parameters]
    order, or a mapping {name: value}) perturbs the true plant while the design keeps its
    values; so does the override ``plant={name: value}`` (the [simulation] table's ``plant``,
    #23), each value within its parameter's range.  ``compare`` (a list of "baseline", "pid",
    "ladrc") adds the runs of a PID and of a linear ADRC tuned to the baseline's bandwidth
    (:mod:`.baselines`), and ``ladrc`` (a table: observer_bandwidth, controller_bandwidth, b0)
    the ADRC's tuning.  ``settle_time`` (default: the initial-condition transient's 2 % settling
    time, :func:`~dobc_sym.sim.metrics.transient`) starts the after-settling error measures; a
    grid above ``max_samples`` is refused before anything is allocated.  A run that diverges
    (some |x_i| above ``divergence_factor`` times its scale: the nominal runs' peaks, or the
    largest of x0, the references, the disturbance and the [domain] extents for a state a
    nominal run blew up, :func:`~dobc_sym.sim.measure.nominal_scales`) or leaves the [domain]
    box is returned with a
    :class:`~dobc_sym.sim.measure.DivergenceWarning` or ``DomainWarning``.
    """
    scenario = scenario_for(design, scenario, overrides)
    if scenario.t_final <= 0:
        raise ModelError(f"t_final must be positive, not {scenario.t_final}")
    check_size(scenario, max_samples)
    check_output_step(design, scenario)
    factor = check_factor(divergence_factor)
    model = _Model(design, scenario)
    laws = _laws(model)          # the compared laws, tuned (or refused) before any run
    p_plant, p_ctrl = _param_vectors(design, plant_params, scenario)
    scenario = replace(scenario, plant=_differing(design, p_plant))   # what the summary names
    p = np.concatenate([p_plant, p_ctrl])
    runs = {"dobc": _run(model, "dobc", p), "baseline": _run(model, "baseline", p)}
    settle, est_settle = model.settle_times(p_ctrl, settle_time)
    out = {tag: _measured(model, r, settle, est_settle) for tag, r in runs.items()}
    stats = {tag: o[0] for tag, o in out.items()}
    peaks = {tag: o[1] for tag, o in out.items()}
    n_par = model.n_par
    nominal = np.array_equal(p_plant, p_ctrl[:n_par])
    size = problem_size(design, scenario.x0, model.signals())
    if nominal:
        scales, scale = nominal_scales({tag: r.x for tag, r in runs.items()},
                                       np.array(list(peaks.values())), design, size, factor)
    else:
        scale = nominal_scale(model, np.concatenate([p_ctrl[:n_par], p_ctrl]), size, factor)
        scales = dict.fromkeys(runs, scale)
    per_run = {}
    for tag in runs:
        div, left = warn_run(design, LABELS[tag], stats[tag], peaks[tag], scales[tag], factor)
        values = dict(zip(STATS, map(float, stats[tag])))
        if est_settle > scenario.t_final:
            values["peak_estimation_error"] = None     # no sample after the estimate settled
        if settle >= scenario.t_final:                 # the transient outlasts the run
            values.update(dict.fromkeys(AFTER_SETTLE_STATS))
        per_run[tag] = Measures(values, peaks[tag], div, left)
    model.warn_settle(p_ctrl, settle_time, not all(m.diverged for m in per_run.values()))
    noisy = None
    if scenario.noise:
        clean = {tag: _run(model.clean(), tag, p) for tag in runs}
        noisy = noise.figures(scenario, [s.name for s in design.system.states], runs, clean,
                              settle, model.sig.vector)
    return SimulationResult(design, scenario, runs["dobc"], runs["baseline"],
                            model.disturbance_rate(p_ctrl), est_settle, settle, per_run,
                            model.settle_rule(p_ctrl, settle_time), noisy,
                            compared=_compare(model, laws, p, settle, est_settle, scale, factor))


def _compare(model: _Model, laws: list, *args) -> dict | None:
    """The runs of ``laws`` (:func:`.baselines.compare_runs`), None without any."""
    return compare_runs(model, laws, *args) if laws else None


def _laws(model: _Model) -> list:
    """The scenario's ``compare`` laws beyond α alone (:mod:`.baselines`), tuned; none when
    it lists none (the summary is then what it always was)."""
    if not compared(model.scenario):
        return []
    return baseline_laws(model.design, model.scenario)
