"""The design as CasADi Functions: the observer (eq. 3) and the composite law (eq. 8).

:func:`to_casadi` translates a :class:`~dobc_sym.design.derivation.Derivation` into SX Functions
with fixed input and output names (the contract other tools rely on):

=====================  ===========================  ================  =======================
name                   inputs                       outputs           when
=====================  ===========================  ================  =======================
observer_rhs           x, z, u, params              z_dot             always (eq. 3)
disturbance_estimate   x, z, params                 w_hat             always (eq. 3)
control                x, w_hat, r, params          u                 with a controller (eq. 8)
closed_loop            x, z, r, w, params           x_dot, z_dot      with a controller
=====================  ===========================  ================  =======================

``params`` is the model's [parameters] in file order followed by p0
(:attr:`Derivation.param_symbols`); every input is a column vector.  For a vector model (#14:
m inputs, q disturbances) x has n entries, z, w_hat and w q, u m, and ``params`` ends with P0's
entries row by row (p0_11, p0_12, ...; :attr:`Derivation.param_symbols`); a scalar model
is the 1×1 case, its Functions unchanged.  ``closed_loop`` is the
plant ẋ = f + g1·u + g2·w (eq. 1) driven by the true w, with u = α + β·ŵ (eq. 8) and
ŵ = z + p(x) the observer's estimate, next to the observer ż of eq. (3) under that u.  With
actuator limits (``[controller] u_min``/``u_max``, #24 item 4) "control" returns the applied
input min(max(u, u_min), u_max), and "closed_loop" feeds that applied u to the plant and to
the observer (so that ŵ stays right while the input saturates).
:func:`closed_loop_mismatch` (#23) is the same loop with the true plant's parameters as a sixth
input ``plant_params``, apart from the design's ``params``.

The expressions are translated by the generic :class:`~dobc_sym.codegen.casadi.Translator`
(codegen/ knows no designs); this module, above design/, is the one that reads a design
(#21 item 4).
"""
from __future__ import annotations

import math
from typing import Mapping

import casadi as ca

from .codegen.casadi import Translator, bind_all
from .design.derivation import Derivation
from .design.signals import Signals, signals
from .errors import DerivationError, ModelError
from .model.controller import bounds, saturated
from .symbolic.internal import design_spellings

#: the Function names, in the order they are built, saved and generated
FUNCTION_NAMES = ("observer_rhs", "disturbance_estimate", "control", "closed_loop")
#: the Functions that exist only when the model has a controller
CONTROLLER_FUNCTIONS = ("control", "closed_loop")
#: input and output names of each Function (the contract)
SIGNATURES: Mapping[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "observer_rhs": (("x", "z", "u", "params"), ("z_dot",)),
    "disturbance_estimate": (("x", "z", "params"), ("w_hat",)),
    "control": (("x", "w_hat", "r", "params"), ("u",)),
    "closed_loop": (("x", "z", "r", "w", "params"), ("x_dot", "z_dot")),
}


def require_design(design) -> None:
    if not isinstance(design, Derivation):
        raise ModelError(f"expected a Derivation (from dobc_sym.derive), not "
                         f"{type(design).__name__}")


def _column(name: str, names) -> ca.SX:
    """A column of scalar symbols, each named after its entry (readable when printed)."""
    names = list(names)
    if not names:
        return ca.SX.sym(name, 0, 1)
    return ca.vertcat(*[ca.SX.sym(str(n)) for n in names])


def has_controller(design) -> bool:
    return design.control is not None


def to_casadi(design, *, applied: bool = True) -> dict[str, ca.Function]:
    """The design as CasADi SX Functions (see the module docstring for names and signatures).

    "observer_rhs" is ż of eq. (3) and "disturbance_estimate" ŵ = z + p(x) of eq. (3);
    "control" (u = α + β·ŵ, eq. 8) and "closed_loop" are present only when the model has a
    controller.  Each Function is called ``NAME_<key>``.  A vector model (#14) has the same
    Functions with z, w_hat and w of size q and u of size m; a scalar model is its 1×1 case.
    With actuator limits, ``applied=False`` gives "control" and "closed_loop" the law as
    commanded, unclamped (what a loop that adds to the law clamps afterwards).
    """
    require_design(design)
    sys_ = design.system
    sig = signals(design)
    name = design.name
    spelled = design_spellings(design)   # SX names as derive prints them (w_hat_1_, ...)
    label = lambda syms: (spelled.get(s, s.name) for s in syms)  # noqa: E731
    x = _column("x", label(sys_.states))
    z = _column("z", label(sig.z))
    u = _column("u", label(sig.inputs))
    w = _column("w", label(sig.disturbances))
    w_hat = _column("w_hat", label(sig.w_hat_symbols))
    r = _column("r", label(sys_.references))
    params = _column("params", label(design.param_symbols))

    base = {**dict(zip(sys_.states, ca.vertsplit(x))),
            **dict(zip(design.param_symbols, ca.vertsplit(params))),
            **dict(zip(sig.z, ca.vertsplit(z)))}

    def make(key: str, inputs: list, outputs: list) -> ca.Function:
        in_names, out_names = SIGNATURES[key]
        return ca.Function(f"{name}_{key}", inputs, outputs, list(in_names), list(out_names))

    out: dict[str, ca.Function] = {}
    t = Translator({**base, **dict(zip(sig.inputs, ca.vertsplit(u)))})
    out["observer_rhs"] = make("observer_rhs", [x, z, u, params],
                               [translate(t, sig, sig.z_dot, "z_dot")])
    t = Translator(base)
    out["disturbance_estimate"] = make("disturbance_estimate", [x, z, params],
                                       [translate(t, sig, sig.w_hat, "w_hat")])
    if has_controller(design):
        refs = dict(zip(sys_.references, ca.vertsplit(r)))
        t = Translator({**base, **refs, **dict(zip(sig.w_hat_symbols, ca.vertsplit(w_hat)))})
        law = saturated(sys_, sig.control) if applied else sig.control   # the actuator limits
        out["control"] = make("control", [x, w_hat, r, params],
                              [translate(t, sig, law, "control")])
        # the closed loop: u = α + β ŵ with ŵ = z + p(x), plant driven by the true w
        t = Translator({**base, **refs})
        bind_all(t, sig.w_hat_symbols, translate(t, sig, sig.w_hat, "w_hat"))
        u_law = translate(t, sig, law, "control")
        bind_all(t, sig.inputs, u_law)
        x_dot = plant_rhs(t, sys_, sig, u_law, w)
        out["closed_loop"] = make("closed_loop", [x, z, r, w, params],
                                  [x_dot, translate(t, sig, sig.z_dot, "z_dot")])
    return out


def clamp(system, u: ca.SX) -> ca.SX:
    """``u`` (a column of the inputs) clamped to the actuator limits entry by entry, as
    :func:`~dobc_sym.model.controller.saturated` does in sympy; ``u`` itself without limits."""
    limits = bounds(system)
    if not limits:
        return u
    parts = ca.vertsplit(u) if u.numel() > 1 else [u]
    for k, (lo, hi) in enumerate(limits):
        if math.isfinite(lo):
            parts[k] = ca.fmax(parts[k], lo)
        if math.isfinite(hi):
            parts[k] = ca.fmin(parts[k], hi)
    return ca.vertcat(*parts)


#: the mismatched closed loop's signature (#23 item 2): ``closed_loop``'s inputs and the true
#: plant's parameters (the model's [parameters] in file order), kept apart from the design's
MISMATCH_SIGNATURE = (("x", "z", "r", "w", "params", "plant_params"), ("x_dot", "z_dot"))


def closed_loop_mismatch(design) -> ca.Function:
    """``NAME_closed_loop_mismatch``: ``closed_loop`` with the plant ẋ = f + g1·u + g2·w at
    ``plant_params`` (the true plant) while the observer and the law u = α + β·ŵ keep
    ``params`` (the design's vector, p0 last): the run of a nominal design on a true plant,
    the law clamped to the actuator limits as in ``closed_loop``.
    With ``plant_params`` the first entries of ``params`` it is ``closed_loop``.  Not one of
    :func:`to_casadi`'s Functions (whose set and signatures are a contract): built on its own."""
    require_design(design)
    if not has_controller(design):
        raise DerivationError("model has no controller: 'closed_loop_mismatch' needs a "
                              "[controller] with alpha (the composite law, eq. 8)")
    sys_, sig = design.system, signals(design)
    spelled = design_spellings(design)
    label = lambda syms: (spelled.get(s, s.name) for s in syms)  # noqa: E731
    x, z = _column("x", label(sys_.states)), _column("z", label(sig.z))
    w, r = _column("w", label(sig.disturbances)), _column("r", label(sys_.references))
    params = _column("params", label(design.param_symbols))
    plant = ca.SX.sym("plant_params", len(sys_.parameters))
    base = {**dict(zip(sys_.states, ca.vertsplit(x))), **dict(zip(sig.z, ca.vertsplit(z))),
            **dict(zip(design.param_symbols, ca.vertsplit(params))),
            **dict(zip(sys_.references, ca.vertsplit(r)))}
    t = Translator(base)
    bind_all(t, sig.w_hat_symbols, translate(t, sig, sig.w_hat, "w_hat"))
    u_law = translate(t, sig, saturated(sys_, sig.control), "control")   # the applied u
    bind_all(t, sig.inputs, u_law)
    z_dot = translate(t, sig, sig.z_dot, "z_dot")
    tp = Translator({**dict(zip(sys_.states, ca.vertsplit(x))),
                     **dict(zip(sys_.parameters, ca.vertsplit(plant)))})
    x_dot = plant_rhs(tp, sys_, sig, u_law, w)
    ins, outs = MISMATCH_SIGNATURE
    return ca.Function(f"{design.name}_closed_loop_mismatch", [x, z, r, w, params, plant],
                       [x_dot, z_dot], list(ins), list(outs))


def translate(t: Translator, sig: Signals, exprs: tuple, what: str) -> ca.SX:
    """The column of ``exprs`` (one of the design's signals); a scalar model's single entry
    is translated as one expression (its errors name ``what`` alone)."""
    return t.vector(exprs, what) if sig.vector or len(exprs) != 1 else t(exprs[0], what)



def plant_rhs(t: Translator, sys_, sig: Signals, u: ca.SX, w: ca.SX) -> ca.SX:
    """ẋ = f + Σ_k g1_k·u_k + Σ_k g2_k·w_k (eq. 1), the columns of g1 and g2 over ``t``'s
    symbols; for a scalar model f + g1·u + g2·w as before."""
    if not sig.vector:
        f, g1, g2 = (t.vector(getattr(sys_, k), k) for k in ("f", "g1", "g2"))
        return f + g1 * u + g2 * w[0]
    acc = t.vector(sys_.f, "f")
    for key, cols, v in (("g1", sig.g1, u), ("g2", sig.g2, w)):
        for k, (col, vk) in enumerate(zip(cols, ca.vertsplit(v))):
            acc = acc + t.vector(col, f"{key} column {k + 1}") * vk
    return acc


def offset_function(design) -> ca.Function:
    """p(x) of the observer, (x, params) -> p: z = −p(x0) starts it at ŵ = 0 (an exosystem
    observer's p = K φ has S entries, its ŵ = C (z + p): #22)."""
    sys_, sig = design.system, signals(design)
    x = _column("x", (s.name for s in sys_.states))
    params = _column("params", (s.name for s in design.param_symbols))
    t = Translator({**dict(zip(sys_.states, ca.vertsplit(x))),
                    **dict(zip(design.param_symbols, ca.vertsplit(params)))})
    return ca.Function(f"{design.name}_p", [x, params], [translate(t, sig, sig.p, "p")])


def function(design, name: str) -> ca.Function:
    """One Function of :func:`to_casadi` by name; a clear error when the model lacks it."""
    if name not in SIGNATURES:
        raise ModelError(f"unknown CasADi function {name!r} (known: {', '.join(FUNCTION_NAMES)})")
    require_design(design)
    if name in CONTROLLER_FUNCTIONS and not has_controller(design):
        raise DerivationError(
            f"model has no controller: {name!r} needs a [controller] with alpha "
            f"(the composite law u = alpha + beta*w_hat, eq. 8)")
    return to_casadi(design)[name]


__all__ = ["CONTROLLER_FUNCTIONS", "FUNCTION_NAMES", "MISMATCH_SIGNATURE", "SIGNATURES",
           "clamp", "closed_loop_mismatch", "function", "has_controller", "offset_function",
           "plant_rhs", "require_design", "to_casadi", "translate"]
