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
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Iterator, Sequence

import casadi as ca
import numpy as np

from .codegen.casadi import Translator, to_casadi
from .errors import ModelError
from .model.vector import refuse_vector


def _control():
    # python-control is optional (dobc-sym[control]): imported only when blocks are asked for
    try:
        import control
    except ImportError:
        raise ModelError("python-control is not installed: pip install 'dobc-sym[control]'") \
            from None
    return control


class ControlBlocks(Mapping):
    """What :func:`to_control` returns: ``plant``, ``observer``, ``controller`` (None without a
    controller) and ``closed_loop`` (None without a controller), python-control systems.

    It is also the read-only mapping {"plant", "observer", "controller"} (the controller only
    when there is one) that ``to_control`` returned before, so ``blocks["plant"]`` and
    ``control.interconnect(list(blocks.values()), ...)`` still work.
    """

    def __init__(self, plant, observer, controller, closed_loop, *, x0, p_at):
        self.plant, self.observer = plant, observer
        self.controller, self.closed_loop = controller, closed_loop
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

    def observer_state(self, x0: Sequence[float], params: Mapping | None = None) -> float:
        """The observer's state that gives ŵ(0) = 0 when the plant starts at ``x0``:
        p(x0_built) − p(x0), 0 at the ``x0`` the blocks were built for."""
        return self._p_at(self.x0, params) - self._p_at([float(v) for v in x0], params)

    def initial_state(self, x0: Sequence[float] | None = None,
                      params: Mapping | None = None) -> list[float]:
        """``X0`` of ``closed_loop`` for the plant at ``x0`` (default the built-for start) and
        ŵ(0) = 0: the states, then the observer's state."""
        x0 = self.x0 if x0 is None else [float(v) for v in x0]
        return [*x0, self.observer_state(x0, params)]

    def __repr__(self) -> str:
        return f"ControlBlocks({', '.join(self)}, closed_loop={self.closed_loop is not None})"


def _free_name(base: str, taken: set) -> str:
    while base in taken:
        base += "_"
    return base


def to_control(design, params=None, x0: Sequence[float] | None = None) -> ControlBlocks:
    """The design as python-control systems: see the module docstring for the signals, the
    observer's initial state and the parameters.

    ``params`` (a vector: [parameters] in file order, then p0) sets each block's default
    python-control ``params``.  ``x0`` is the plant start at which the observer's zero state
    (python-control's default ``X0``) is ŵ(0) = 0; default the model's ``[simulation] x0``,
    else the origin.  :func:`initial_observer_state` gives z(0) = −p(x0) of eq. (3) itself.
    """
    refuse_vector(design.system, "the python-control export")
    ct = _control()
    fns = to_casadi(design)
    sys_ = design.system
    p = np.asarray(design.default_params() if params is None else params, dtype=float)
    if p.size != len(design.param_symbols):
        raise ModelError(f"params: expected {len(design.param_symbols)} values, got {p.size}")
    defaults = {s.name: float(v) for s, v in zip(design.param_symbols, p)}
    states = [s.name for s in sys_.states]
    x0 = _start(sys_, x0)

    def vector(run: Mapping | None) -> np.ndarray:
        """The parameter vector for python-control's ``params``: its values by name, the
        defaults for the rest; names no block of the model knows are another block's (one dict
        reaches every block of an interconnection) and left alone."""
        if not run:
            return p
        return np.array([float(run.get(k, v)) for k, v in defaults.items()])

    estimate = fns["disturbance_estimate"]

    def p_at(x, run) -> float:   # p(x) = ŵ at z = 0
        return float(estimate(x, 0.0, vector(run)))

    y_name = _free_name("y", {s.name for s in (*sys_.states, *sys_.parameters, sys_.input,
                                               sys_.disturbance, *sys_.references)})
    plant = _plant(ct, design, vector, y_name, defaults)
    observer = _observer(ct, design, fns, vector, lambda run: p_at(x0, run), defaults)
    controller = loop = None
    if "control" in fns:
        controller = _controller(ct, design, fns["control"], vector, defaults)
        inputs = [sys_.disturbance.name, *(r.name for r in sys_.references)]
        outputs = [y_name, *states, "w_hat", sys_.input.name]
        loop = ct.interconnect([plant, observer, controller], name="closed_loop",
                               inplist=inputs, inputs=inputs, outlist=outputs, outputs=outputs,
                               params=dict(defaults))
    return ControlBlocks(plant, observer, controller, loop, x0=x0, p_at=p_at)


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


def _plant(ct, design, vector, y_name: str, defaults: dict):
    """x' = f + g1 u + g2 w, outputs y = h(x) and x, built once in CasADi."""
    sys_ = design.system
    nx = len(sys_.states)
    x, u, w = ca.SX.sym("x", nx), ca.SX.sym("u"), ca.SX.sym("w")
    pp = ca.SX.sym("p", len(design.param_symbols))
    t = Translator({**dict(zip(sys_.states, ca.vertsplit(x))),
                    **dict(zip(design.param_symbols, ca.vertsplit(pp)))})
    f, g1, g2 = (t.vector(getattr(sys_, k), k) for k in ("f", "g1", "g2"))
    rhs = ca.Function("plant", [x, u, w, pp], [f + g1 * u + g2 * w])
    out = ca.Function("plant_output", [x, pp], [ca.vertcat(t.vector([sys_.h], "h"), x)])

    def update(_t, xs, us, params):
        return np.array(rhs(xs, us[0], us[1], vector(params))).ravel()

    def output(_t, xs, _us, params):
        return np.array(out(xs, vector(params))).ravel()

    states = [s.name for s in sys_.states]
    return ct.nlsys(update, output, inputs=[sys_.input.name, sys_.disturbance.name],
                    outputs=[y_name, *states], states=states, name="plant",
                    params=dict(defaults))


def _observer(ct, design, fns, vector, offset, defaults: dict):
    """Eq. (3) in the state ζ = z + p(x0): z = ζ − p(x0) (``offset`` gives p(x0))."""
    sys_ = design.system
    nx = len(sys_.states)
    rhs, estimate = fns["observer_rhs"], fns["disturbance_estimate"]

    def update(_t, zs, us, params):
        z = zs[0] - offset(params)
        return np.array(rhs(us[:nx], z, us[nx], vector(params))).ravel()

    def output(_t, zs, us, params):
        z = zs[0] - offset(params)
        return np.array(estimate(us[:nx], z, vector(params))).ravel()

    return ct.nlsys(update, output, inputs=[*(s.name for s in sys_.states), sys_.input.name],
                    outputs=["w_hat"], states=["zeta"], name="observer", params=dict(defaults))


def _controller(ct, design, law, vector, defaults: dict):
    """The static law u = α + β ŵ (eq. 8)."""
    sys_ = design.system
    nx = len(sys_.states)

    def output(_t, _x, us, params):
        return np.array(law(us[:nx], us[nx], us[nx + 1:], vector(params))).ravel()

    return ct.nlsys(None, output,
                    inputs=[*(s.name for s in sys_.states), "w_hat",
                            *(r.name for r in sys_.references)],
                    outputs=[sys_.input.name], name="controller", params=dict(defaults))


def initial_observer_state(design, x0, params=None) -> float:
    """z(0) of eq. (3) with ŵ(0) = 0: z0 = −p(x0) (``params`` a vector, default the design's).

    This is the z of :func:`dobc_sym.simulate` and of the C ``NAME_init``; the observer block of
    :func:`to_control` is shifted (see the module docstring): use
    :meth:`ControlBlocks.observer_state` for it."""
    p = design.default_params() if params is None else params
    return -float(to_casadi(design)["disturbance_estimate"](x0, 0.0, p))
