"""python-control interop: the plant, the observer and the controller as named
``control.NonlinearIOSystem`` blocks, and their closed loop.

:func:`to_control` returns a :class:`ControlBlocks` with the attributes ``plant``, ``observer``,
``controller`` (None without a controller) and ``closed_loop``.  Signals are named after the
model, and ``control.interconnect`` connects equal names:

* ``plant``: inputs the input and the disturbance (``u``, ``w``); outputs ``y`` = h(x) and the
  states (``x1``, ``x2``, ...: the measurement the observer and the controller use);
* ``observer``: inputs the states and ``u``; output ``w_hat`` (eq. 3); one state, ``zeta`` (below);
* ``controller``: inputs the states, ``w_hat`` and the references; output ``u`` (eq. 8);
* ``closed_loop``: the three joined, inputs the disturbance and the references, outputs ``y``,
  the states, ``w_hat`` and ``u``; states the plant's, then the observer's.

The output ``y`` is called ``y_`` (``y__``, ...) when a model name is ``y``.

**Vector models** (#14: m inputs, q disturbances and outputs) have the same blocks with vector
signals named as python-control names them: the inputs and disturbances after the model
(``tau1``, ``tau2``, ``d1``, ``d2``), the outputs ``y[0]`` ... ``y[q-1]`` = h(x), the estimate
``w_hat[0]`` ... (ŵ_k estimates the k-th disturbance) and the observer's states ``zeta[0]`` ...;
``control.interconnect`` also matches a base name (``outlist=["w_hat"]``) to all of them.

**The model's names for the estimates.**  A python-control signal has one name, and the
estimates keep theirs (``w_hat``, ``w_hat[k]``: the base-name match above needs them);
:attr:`ControlBlocks.estimate_signals` maps the names the CSV and the FMU give them, each
disturbance's name + ``_hat`` (``d1_hat``, or ``F_hat`` for a scalar disturbance ``F``), to the
signal (``{"d1_hat": "w_hat[0]", "d2_hat": "w_hat[1]"}``), e.g.
``closed_loop.output_labels.index(blocks.estimate_signals["d1_hat"])``.

**Initial state.**  python-control starts every state at 0 unless told otherwise (``X0``
defaults to 0, and a short ``X0`` is padded with zeros).  The observer's state is therefore not
z of eq. (3) but ζ = z + p(x0), shifted by the plant's start ``x0`` given to :func:`to_control`
(default: the model's ``[simulation] x0``, else the origin): ζ = 0 is ŵ(0) = 0 when the plant
starts at x0, the start the rest of dobc-sym uses (``simulate``, the C ``NAME_init``).  For
another start ``x0'``, :meth:`ControlBlocks.observer_state` gives the observer state with
ŵ(0) = 0 and :meth:`ControlBlocks.initial_state` the whole ``X0`` of ``closed_loop``;
:func:`initial_observer_state` gives z(0) = −p(x0) of eq. (3) itself.

**Parameters.**  The right-hand sides are the CasADi Functions of :func:`dobc_sym.to_casadi`,
evaluated numerically.  Each block follows python-control's parameter convention: it is built
with ``params`` = {name: value} (the model's [parameters] and ``p0``), and a ``params`` dict that
python-control passes at run time (``input_output_response(..., params=...)``,
``block.dynamics(..., params=...)``) overrides those values by name.

**The true plant (#23).**  A model's name (``m``) sets every block that uses it: the plant, the
observer and the controller together (a perfect model).  ``plant.m`` sets the plant block's
``m`` alone, so ``params={"plant.m": 1.5}`` runs the nominal observer and controller on a plant
whose m is 1.5 (python-control merges parameters by name, and no model name holds a dot, so
``plant.m`` is never another block's).  ``to_control(design, plant={"m": 1.5})`` builds the
blocks with that true plant (the plant block's and the closed loop's ``params`` then hold
``plant.m``); :func:`dobc_sym.simulate` with ``plant={"m": 1.5}`` runs the same loop.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Iterator, Sequence

import casadi as ca
import numpy as np

from .casadi_design import offset_function, plant_rhs, to_casadi
from .codegen.casadi import Translator
from .design.signals import signals
from .errors import ModelError
from .symbolic.internal import design_spellings, model_names, spelling


def _control():
    # python-control is optional (dobc-sym[control]): imported only when blocks are asked for
    try:
        import control
    except ImportError:
        raise ImportError("to_control needs python-control, which is not installed: "
                          "pip install 'dobc-sym[control]'") from None
    return control


class ControlBlocks(Mapping):
    """What :func:`to_control` returns: ``plant``, ``observer``, ``controller`` (None without a
    controller) and ``closed_loop`` (None without a controller), python-control systems.

    It is also the read-only mapping {"plant", "observer", "controller"} (the controller only
    when there is one) that ``to_control`` returned before, so ``blocks["plant"]`` and
    ``control.interconnect(list(blocks.values()), ...)`` still work.
    """

    def __init__(self, plant, observer, controller, closed_loop, *, x0, p_at,
                 estimate_signals=None):
        self.plant, self.observer = plant, observer
        self.controller, self.closed_loop = controller, closed_loop
        #: each disturbance's name + "_hat" (the CSV's and the FMU's) -> the estimate's signal
        self.estimate_signals = dict(estimate_signals or {})
        self.x0 = x0                # the plant start at which ζ = 0 means ŵ(0) = 0
        self._p_at = p_at           # p(x) at python-control's run-time params

    def _blocks(self) -> dict:
        out = {"plant": self.plant, "observer": self.observer}
        if self.controller is not None:
            out["controller"] = self.controller
        return out

    def __getitem__(self, key: str):
        return self._blocks()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._blocks())

    def __len__(self) -> int:
        return len(self._blocks())

    def observer_state(self, x0: Sequence[float], params: Mapping | None = None):
        """The observer's state that gives ŵ(0) = 0 when the plant starts at ``x0``:
        p(x0_built) − p(x0), 0 at the ``x0`` the blocks were built for (a list of q for a
        vector model)."""
        out = self._p_at(self.x0, params) - self._p_at([float(v) for v in x0], params)
        return [float(v) for v in out] if isinstance(out, np.ndarray) else out

    def initial_state(self, x0: Sequence[float] | None = None,
                      params: Mapping | None = None) -> list[float]:
        """``X0`` of ``closed_loop`` for the plant at ``x0`` (default the built-for start) and
        ŵ(0) = 0: the states, then the observer's state."""
        x0 = self.x0 if x0 is None else [float(v) for v in x0]
        zeta = self.observer_state(x0, params)
        return [*x0, *(zeta if isinstance(zeta, list) else [zeta])]

    def __repr__(self) -> str:
        return f"ControlBlocks({', '.join(self)}, closed_loop={self.closed_loop is not None})"


#: the prefix of the names that set the plant block's parameters alone (``plant.m``)
PLANT = "plant."


def to_control(design, params=None, x0: Sequence[float] | None = None, *,
               plant: Mapping[str, float] | Sequence[float] | None = None) -> ControlBlocks:
    """The design as python-control systems: see the module docstring for the signals, the
    observer's initial state and the parameters.

    ``params`` (a vector: [parameters] in file order, then p0, or P0's entries row by row for a
    vector model) sets each block's default python-control ``params``.  ``x0`` is the plant
    start at which the observer's zero state (python-control's default ``X0``) is ŵ(0) = 0;
    default the model's ``[simulation] x0``, else the origin.  :func:`initial_observer_state`
    gives z(0) = −p(x0) of eq. (3) itself.  ``plant`` ({name: value}, or every parameter in
    file order) is the true plant's parameters, the plant block's alone (``plant.NAME``
    entries of its ``params``; the module docstring), each within its range.
    """
    ct = _control()
    fns = to_casadi(design)
    sys_ = design.system
    sig = signals(design)
    p = np.asarray(design.default_params() if params is None else params, dtype=float)
    if p.size != len(design.param_symbols):
        raise ModelError(f"params: expected {len(design.param_symbols)} values, got {p.size}")
    spelled = design_spellings(design)    # p0 is p0_ in a model with a parameter p0
    defaults = {spelled.get(s, s.name): float(v) for s, v in zip(design.param_symbols, p)}
    states = [s.name for s in sys_.states]
    x0 = _start(sys_, x0)

    def vector(run: Mapping | None) -> np.ndarray:
        """The parameter vector for python-control's ``params``: its values by name, the
        defaults for the rest; names no block of the model knows are another block's (one dict
        reaches every block of an interconnection) and left alone."""
        if not run:
            return p
        return np.array([float(run.get(k, v)) for k, v in defaults.items()])

    offset = offset_function(design)

    def p_at(x, run):   # p(x): a float, an array of q for a vector model (#22: of S entries)
        value = np.array(offset(x, vector(run))).ravel()
        return value if sig.vector or sig.nz != 1 else float(value[0])

    names = _names(design, sig)
    true = _true_plant(design, defaults, plant)
    plant = _plant(ct, design, _plant_vector(vector, defaults), names, {**defaults, **true})
    observer = _observer(ct, design, fns, vector, lambda run: p_at(x0, run), defaults, names)
    controller = loop = None
    if "control" in fns:
        controller = _controller(ct, design, fns["control"], vector, defaults, names)
        inputs = [*names["w"], *(r.name for r in sys_.references)]
        outputs = [*names["y"], *states, *names["w_hat"], *names["u"]]
        loop = ct.interconnect([plant, observer, controller], name="closed_loop",
                               inplist=inputs, inputs=inputs, outlist=outputs, outputs=outputs,
                               params={**defaults, **true})
    return ControlBlocks(plant, observer, controller, loop, x0=x0, p_at=p_at,
                         estimate_signals=dict(zip(sig.named_estimates(), names["w_hat"])))


def _true_plant(design, defaults: dict, plant) -> dict:
    """``plant`` as the plant block's ``plant.NAME`` entries (those that differ or were given),
    checked like :func:`dobc_sym.simulate`'s."""
    if plant is None:
        return {}
    from .sim.continuous import plant_vector    # numpy only; the check of simulate's plant
    names = [s.name for s in design.system.parameters]
    given = plant if isinstance(plant, Mapping) else dict(zip(names, plant))
    values = plant_vector(design, plant)
    return {PLANT + k: float(v) for k, v in zip(names, values) if k in given}


def _plant_vector(vector, defaults: dict):
    """The plant block's parameter vector: ``plant.NAME`` where given, else ``NAME``."""
    def plant_vector(run: Mapping | None) -> np.ndarray:
        if not run:
            return vector(run)
        return vector({k: run.get(PLANT + k, run.get(k, v)) for k, v in defaults.items()})
    return plant_vector


def _names(design, sig) -> dict[str, list[str]]:
    """The signal names: u and w after the model's inputs and disturbances; y = h(x), the
    estimate ``w_hat`` and the observer's state ``zeta`` (each with ``_`` appended while a
    model name is spelled so: ``y_`` when a state is y), with python-control's ``[k]``
    suffixes for a vector model."""
    taken = set(model_names(design.system))
    y, w_hat, zeta = (spelling(base, taken) for base in ("y", "w_hat", "zeta"))

    def indexed(base: str, size: int = sig.q) -> list[str]:
        return [f"{base}[{k}]" for k in range(size)] if sig.vector or size != 1 else [base]
    return {"u": [s.name for s in sig.inputs], "w": [s.name for s in sig.disturbances],
            "y": indexed(y), "w_hat": indexed(w_hat), "zeta": indexed(zeta, sig.nz)}


def _start(system, x0) -> list[float]:
    n = len(system.states)
    if x0 is None:
        table = system.simulation or {}
        x0 = table.get("x0", [0.0] * n) if isinstance(table, Mapping) else [0.0] * n
    try:
        out = [float(v) for v in x0]
    except (TypeError, ValueError):
        raise ModelError(f"x0 must be {n} numbers, not {x0!r}") from None
    if len(out) != n:
        raise ModelError(f"x0 has {len(out)} values, expected {n}")
    return out


def _plant(ct, design, vector, names: dict, defaults: dict):
    """x' = f + g1 u + g2 w, outputs y = h(x) and x, built once in CasADi."""
    sys_ = design.system
    sig = signals(design)
    nx, m = len(sys_.states), sig.m
    x = ca.SX.sym("x", nx)
    u, w = ca.SX.sym("u", m), ca.SX.sym("w", sig.q)
    pp = ca.SX.sym("p", len(design.param_symbols))
    t = Translator({**dict(zip(sys_.states, ca.vertsplit(x))),
                    **dict(zip(design.param_symbols, ca.vertsplit(pp)))})
    rhs = ca.Function("plant", [x, u, w, pp], [plant_rhs(t, sys_, sig, u, w)])
    out = ca.Function("plant_output", [x, pp], [ca.vertcat(t.vector(sig.h, "h"), x)])

    def update(_t, xs, us, params):
        return np.array(rhs(xs, us[:m], us[m:], vector(params))).ravel()

    def output(_t, xs, _us, params):
        return np.array(out(xs, vector(params))).ravel()

    states = [s.name for s in sys_.states]
    return ct.nlsys(update, output, inputs=[*names["u"], *names["w"]],
                    outputs=[*names["y"], *states], states=states, name="plant",
                    params=dict(defaults))


def _observer(ct, design, fns, vector, offset, defaults: dict, names: dict):
    """Eq. (3) in the state ζ = z + p(x0): z = ζ − p(x0) (``offset`` gives p(x0))."""
    sys_ = design.system
    nx, q = len(sys_.states), len(names["zeta"])
    rhs, estimate = fns["observer_rhs"], fns["disturbance_estimate"]

    def update(_t, zs, us, params):
        z = zs[:q] - offset(params)
        return np.array(rhs(us[:nx], z, us[nx:], vector(params))).ravel()

    def output(_t, zs, us, params):
        z = zs[:q] - offset(params)
        return np.array(estimate(us[:nx], z, vector(params))).ravel()

    return ct.nlsys(update, output, inputs=[*(s.name for s in sys_.states), *names["u"]],
                    outputs=names["w_hat"], states=names["zeta"], name="observer",
                    params=dict(defaults))


def _controller(ct, design, law, vector, defaults: dict, names: dict):
    """The static law u = α + β ŵ (eq. 8)."""
    sys_ = design.system
    nx, q = len(sys_.states), len(names["w_hat"])

    def output(_t, _x, us, params):
        return np.array(law(us[:nx], us[nx:nx + q], us[nx + q:], vector(params))).ravel()

    return ct.nlsys(None, output,
                    inputs=[*(s.name for s in sys_.states), *names["w_hat"],
                            *(r.name for r in sys_.references)],
                    outputs=names["u"], name="controller", params=dict(defaults))


def initial_observer_state(design, x0, params=None):
    """z(0) of eq. (3) with ŵ(0) = 0: z0 = −p(x0) (``params`` a vector, default the design's);
    a list of q for a vector model.

    This is the z of :func:`dobc_sym.simulate` and of the C ``NAME_init``; the observer block of
    :func:`to_control` is shifted (see the module docstring): use
    :meth:`ControlBlocks.observer_state` for it."""
    p = design.default_params() if params is None else params
    sig = signals(design)
    value = [-float(v) for v in np.array(offset_function(design)(x0, p)).ravel()]
    # a list of S for an exosystem observer (#22), of q for a vector model
    return value if sig.vector or sig.nz != sig.q else value[0]
