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
numerically; the parameter vector is the design's unless ``params`` is given.
"""
from __future__ import annotations

import numpy as np

from .errors import ModelError


def _control():
    try:
        import control
    except ImportError:
        raise ModelError("python-control is not installed: pip install 'dobc-sym[control]'") \
            from None
    return control


def to_control(design, params=None) -> dict:
    """{"plant", "observer", "controller"} as python-control NonlinearIOSystems (the controller
    only when the model has one)."""
    ct = _control()
    import casadi as ca

    from .codegen.casadi import Translator, to_casadi

    fns = to_casadi(design)
    sys_ = design.system
    p = np.asarray(design.default_params() if params is None else params, dtype=float)
    if p.size != len(design.param_symbols):
        raise ModelError(f"params: expected {len(design.param_symbols)} values, got {p.size}")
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

    def plant_update(_t, xs, us, _params):
        return np.array(plant_rhs(xs, us[0], us[1], p)).ravel()

    blocks = {"plant": ct.nlsys(
        plant_update, lambda _t, xs, us, _params: np.asarray(xs, float),
        inputs=[u_name, w_name], outputs=states, states=states, name="plant")}

    obs_rhs, estimate = fns["observer_rhs"], fns["disturbance_estimate"]

    def observer_update(_t, zs, us, _params):
        return np.array(obs_rhs(us[:nx], zs[0], us[nx], p)).ravel()

    def observer_output(_t, zs, us, _params):
        return np.array(estimate(us[:nx], zs[0], p)).ravel()

    blocks["observer"] = ct.nlsys(observer_update, observer_output, inputs=[*states, u_name],
                                  outputs=["w_hat"], states=["z"], name="observer")
    if "control" in fns:
        law = fns["control"]
        refs = [r.name for r in sys_.references]

        def controller_output(_t, _x, us, _params):
            return np.array(law(us[:nx], us[nx], us[nx + 1:], p)).ravel()

        blocks["controller"] = ct.nlsys(None, controller_output,
                                        inputs=[*states, "w_hat", *refs], outputs=[u_name],
                                        name="controller")
    return blocks


def initial_observer_state(design, x0, params=None) -> float:
    """z(0) with ŵ(0) = 0: z0 = −p(x0)."""
    from .codegen.casadi import to_casadi

    p = design.default_params() if params is None else params
    return -float(to_casadi(design)["disturbance_estimate"](x0, 0.0, p))
