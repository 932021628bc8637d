"""python-control interop: the plant, the observer and the controller as named
``control.NonlinearIOSystem`` blocks, to be joined with ``control.interconnect``.

Signals are named after the model: the plant's inputs are the input and the disturbance (``u``,
``w``) and its outputs are the states (full-state measurement, as in the paper); the observer
takes the states and ``u`` and outputs ``w_hat``; the static controller takes the states,
``w_hat`` and the references and outputs ``u`` (eq. 8).  ``control.interconnect`` connects
equal names, so::

    blocks = dobc_sym.to_control(design)
    loop = control.interconnect(list(blocks.values()), inplist=["w", "yd"],
                                outlist=["x1", "x2", "w_hat", "u"])

The right-hand sides are the CasADi Functions of :func:`dobc_sym.to_casadi`, evaluated
numerically; the parameter vector is the design's unless ``params`` is given.  Each block also
follows python-control's parameter convention: it is built with ``params`` = {name: value} (the
model's [parameters] and ``p0``), and a ``params`` dict that python-control passes at run time
(``input_output_response(..., params=...)``, ``block.dynamics(..., params=...)``) overrides
those values by name.
"""
from __future__ import annotations

from typing import Mapping

import casadi as ca
import numpy as np

from .codegen.casadi import Translator, to_casadi
from .errors import ModelError


def _control():
    # python-control is optional (dobc-sym[control]): imported only when blocks are asked for
    try:
        import control
    except ImportError:
        raise ModelError("python-control is not installed: pip install 'dobc-sym[control]'") \
            from None
    return control


def to_control(design, params=None) -> dict:
    """{"plant", "observer", "controller"} as python-control NonlinearIOSystems (the controller
    only when the model has one).  ``params`` (a vector: [parameters] in file order, then p0)
    sets each block's default python-control ``params``; see the module docstring."""
    ct = _control()
    fns = to_casadi(design)
    sys_ = design.system
    p = np.asarray(design.default_params() if params is None else params, dtype=float)
    if p.size != len(design.param_symbols):
        raise ModelError(f"params: expected {len(design.param_symbols)} values, got {p.size}")
    defaults = {s.name: float(v) for s, v in zip(design.param_symbols, p)}

    def vector(params: Mapping | None) -> np.ndarray:
        """The parameter vector for python-control's ``params``: its values by name, the
        defaults for the rest; names no block of the model knows are another block's (one dict
        reaches every block of an interconnection) and left alone."""
        if not params:
            return p
        return np.array([float(params.get(k, v)) for k, v in defaults.items()])

    states = [s.name for s in sys_.states]
    u_name, w_name = sys_.input.name, sys_.disturbance.name
    nx = len(states)

    # the plant x' = f + g1 u + g2 w, built once in CasADi
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u")
    w = ca.SX.sym("w")
    pp = ca.SX.sym("p", p.size)
    t = Translator({**dict(zip(sys_.states, ca.vertsplit(x))),
                    **dict(zip(design.param_symbols, ca.vertsplit(pp)))})
    f, g1, g2 = (t.vector(getattr(sys_, k), k) for k in ("f", "g1", "g2"))
    plant_rhs = ca.Function("plant", [x, u, w, pp], [f + g1 * u + g2 * w])

    def plant_update(_t, xs, us, params):
        return np.array(plant_rhs(xs, us[0], us[1], vector(params))).ravel()

    blocks = {"plant": ct.nlsys(
        plant_update, lambda _t, xs, us, _params: np.asarray(xs, float),
        inputs=[u_name, w_name], outputs=states, states=states, name="plant",
        params=dict(defaults))}

    obs_rhs, estimate = fns["observer_rhs"], fns["disturbance_estimate"]

    def observer_update(_t, zs, us, params):
        return np.array(obs_rhs(us[:nx], zs[0], us[nx], vector(params))).ravel()

    def observer_output(_t, zs, us, params):
        return np.array(estimate(us[:nx], zs[0], vector(params))).ravel()

    blocks["observer"] = ct.nlsys(observer_update, observer_output, inputs=[*states, u_name],
                                  outputs=["w_hat"], states=["z"], name="observer",
                                  params=dict(defaults))
    if "control" in fns:
        law = fns["control"]
        refs = [r.name for r in sys_.references]

        def controller_output(_t, _x, us, params):
            return np.array(law(us[:nx], us[nx], us[nx + 1:], vector(params))).ravel()

        blocks["controller"] = ct.nlsys(None, controller_output,
                                        inputs=[*states, "w_hat", *refs], outputs=[u_name],
                                        name="controller", params=dict(defaults))
    return blocks


def initial_observer_state(design, x0, params=None) -> float:
    """z(0) with ŵ(0) = 0: z0 = −p(x0)."""
    p = design.default_params() if params is None else params
    return -float(to_casadi(design)["disturbance_estimate"](x0, 0.0, p))
