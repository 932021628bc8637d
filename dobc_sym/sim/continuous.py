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

from dataclasses import dataclass
from typing import Any, Sequence

import casadi as ca
import numpy as np
import sympy as sp

from ..codegen.casadi import Translator
from ..errors import DerivationError, ModelError
from .scenario import T, Scenario, scenario_for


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
        w = self._disturbance(t, tt)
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

    def _disturbance(self, t, tt):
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
    scenario = scenario_for(design, scenario, overrides)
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
