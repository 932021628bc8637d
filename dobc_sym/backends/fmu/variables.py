"""The FMU's variables: one table read by modelDescription.xml and by the C wrapper.

Value references are unique over all types (some importers key them without the type): the
Reals first, in the order of the ``real`` array of the wrapper (measured states, references, the
inputs, the estimates, the parameters), then the Integer ``status`` and the two Booleans of the
warning bits.  With a [controller] the inputs are outputs (u = alpha + beta w_hat); without
one they are inputs (the input applied, which the observer needs).

A scalar model's estimate is ``w_hat``, the paper's name, whatever its disturbance is called;
when the disturbance has another name (``F``) the same estimate is also the output ``F_hat``
(the name the CSV and a vector model's FMU give it), unless a model name is already ``F_hat``.
A vector model has q of them, and the FMU's variables are named as in the model file, so each
is named after its disturbance: ``d1_hat``, ``d2_hat``, ... (``NAME_hat``, :data:`HAT`), in
the order of the C's ``w_hat`` array.  As for ``w_hat``, a model name that is also one of
these outputs (a parameter ``d1_hat``, a state ``status``) is a CodegenError naming it: the
model is renamed, the FMU never renames.

An exosystem observer (#22, ``[disturbance_model]``) also outputs ξ̂, the estimate of the
exosystem's state, as ``xi_hat_1`` ... ``xi_hat_S`` (:func:`xi_names`: the C's ``xi_hat``
array in order, after the estimates; each spelled off the model's names as the estimates are).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import cycle

from ...errors import CodegenError
from ...symbolic.internal import design_spellings, model_names, spelling
from ...model.controller import has_limits
from ...design.signals import signals
from ..c.assembly import param_fields

#: the FMU's own outputs besides the control input, and what they say
W_HAT = "w_hat"
#: a vector model's estimate of the disturbance d is the output d + HAT (d1_hat, d2_hat, ...)
HAT = "_hat"
FLAGS = ("status", "domain_warning", "step_warning")
#: the Boolean of the saturation bit, with actuator limits only
SATURATION = "saturation_warning"


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable of modelDescription.xml."""

    name: str
    vr: int
    type: str                 # Real, Integer or Boolean
    causality: str            # input, output or parameter
    variability: str          # continuous, discrete or tunable
    description: str
    initial: str | None = None
    start: str | None = None  # xs:double text (repr of a float)
    field: str | None = None  # parameters: the field of NAME_params
    role: str = ""            # state, reference, input, estimate, parameter or flag


def _number(value) -> str:
    v = float(value)
    if not math.isfinite(v):
        raise CodegenError(f"the start value {value} is not a finite number")
    return repr(v)


def estimate_names(system) -> list[str]:
    """The FMU's names of the disturbance estimates: ``w_hat`` for a scalar model (the paper's
    name, whatever the disturbance is called), ``NAME_hat`` for each disturbance of a vector
    model (d1_hat, d2_hat, ...), in the order of the C's ``w_hat`` array; each with ``_``
    appended while it is a model's name (a state named w_hat leaves the estimate ``w_hat_``)."""
    if not system.is_vector:
        named = f"{system.disturbance.name}{HAT}"
        taken = {s.name for s in (*system.states, *system.parameters, *system.references,
                                  system.input)}
        names = [W_HAT] if named == W_HAT or named in taken else [W_HAT, named]
    else:
        names = [f"{w.name}{HAT}" for w in system.disturbances]
    taken = set(model_names(system))
    out = []
    for n in names:
        out.append(spelling(n, taken))
        taken.add(out[-1])
    return out


def xi_names(design) -> list[str]:
    """The FMU's names of ξ̂'s entries (#22): ``xi_hat_1`` ... ``xi_hat_S`` (the derivation's
    ``xi_hat_i = z_i + p_i``), each with ``_`` appended while it is a model's name or an
    estimate's; none without an exosystem."""
    if getattr(design, "exosystem", None) is None:
        return []
    taken = {*model_names(design.system), *estimate_names(design.system)}
    out = []
    for i in range(signals(design).nz):
        out.append(spelling(f"xi_hat_{i + 1}", taken))
        taken.add(out[-1])
    return out


def _exosystem(design, add) -> None:
    """ξ̂'s entries after the estimates, in the order of the C's ``xi_hat`` array."""
    for i, name in enumerate(xi_names(design)):
        add(name, "Real", "output", "discrete",
            f"estimate of the exosystem state xi[{i}] (xi_hat[{i}] = z[{i}] + (K phi(x))[{i}]; "
            f"w_hat = C xi_hat) at this communication point", initial="calculated",
            role="exosystem")


def _signals(design, add) -> None:
    """The states, the references or the applied inputs, the control inputs and the estimates,
    in the order of the ``real`` array (the wrapper passes the states, the references and, for
    a vector model without a controller, the inputs as slices of it)."""
    system = design.system
    vector = system.is_vector
    has_ctrl = design.control is not None
    for i, x in enumerate(system.states):
        add(x.name, "Real", "input", "continuous",
            f"measured state {x.name} (x[{i}]) at this communication point", start="0.0",
            role="state")
    if has_ctrl:
        for i, r in enumerate(system.references):
            add(r.name, "Real", "input", "continuous",
                f"reference {r.name} (r[{i}]) of the controller at this communication point",
                start="0.0", role="reference")
    for k, u in enumerate(system.inputs):
        which = f" (u[{k}])" if vector else ""
        if has_ctrl:
            add(u.name, "Real", "output", "discrete",
                f"control input {u.name}{which} = alpha + beta w_hat (eq. 8) from this "
                f"communication point on (held)", initial="calculated", role="input")
        else:
            add(u.name, "Real", "input", "continuous",
                f"input {u.name}{which} applied from this communication point on (held over "
                f"the step)", start="0.0", role="input")
    names = estimate_names(system)
    for k, (w, est) in enumerate(zip(cycle(system.disturbances), names)):
        which = _estimate_text(design, k, vector)
        add(est, "Real", "output", "discrete",
            f"estimate of the disturbance {w.name}{which} at this communication point",
            initial="calculated", role="estimate")


def _estimate_text(design, k: int, vector: bool) -> str:
    """How estimate ``k`` is computed: eq. (3)'s z + p, or C ξ̂ of an exosystem observer (#22)."""
    if design.exosystem is not None:
        return f" (w_hat[{k}] = (C xi_hat)[{k}])" if vector else " (w_hat = C xi_hat)"
    return (f" (w_hat[{k}] = z[{k}] + p[{k}])" if vector else " (eq. 3)" if k == 0 else
            f" (eq. 3; the output {W_HAT} under the disturbance's name)")


def _gain_text(design, index: int) -> str:
    """The description of the observer gain's entry at ``index`` of the parameter vector."""
    if not design.system.is_vector:
        return f"observer gain p0 of eqs. (5)-(6), {design.p0_source}"
    q = len(design.p0_symbol.tolist())
    i, j = divmod(index - len(design.system.parameters), q)
    return (f"entry P0[{i}][{j}] of the observer gain: dz/dt = -P0 D(x) (z + p) - P0 "
            f"L_(f+g1 u) phi, p = P0 phi (the design's value, certified with lambda0)")


def variables(design) -> list[Variable]:
    """Every variable of the FMU of ``design``, in modelDescription order (the wrapper's
    ``real`` array is the Reals in this order); a parameter's field of NAME_params is the one
    the C target names it (:func:`~dobc_sym.backends.c.assembly.param_fields`), so that a
    parameter the C target renames (a C keyword) is set right."""
    system = design.system
    rows: list[Variable] = []

    def add(name, type_, causality, variability, text, **kw):
        rows.append(Variable(name, len(rows), type_, causality, variability, text, **kw))

    _signals(design, add)
    _exosystem(design, add)
    fields = param_fields(design)
    params = list(zip(design.param_symbols, design.default_params()))
    n_file = len(system.parameters)
    spelled = design_spellings(design)     # the gain p0 is p0_ in a model with a parameter p0
    for index, ((sym, value), field_) in enumerate(zip(params, fields)):
        text = (f"model parameter {sym.name}" if index < n_file else
                _gain_text(design, index))
        add(spelled.get(sym, sym.name), "Real", "parameter", "tunable", text, initial="exact",
            start=_number(value), field=field_, role="parameter")
    limited = design.control is not None and has_limits(system)
    bits = "1 (domain), 2 (step) and 4 (saturation)" if limited else "1 (domain) and 2 (step)"
    add(FLAGS[0], "Integer", "output", "discrete",
        f"return value of the last sample: 0, or the warning bits {bits}; "
        f"-1 bad step, -2 input not finite, -3 result not finite (outputs held)",
        initial="calculated", role="flag")
    add(FLAGS[1], "Boolean", "output", "discrete",
        "the measured state lies outside the model's [domain] box (warning bit 1)",
        initial="calculated", role="flag")
    add(FLAGS[2], "Boolean", "output", "discrete",
        "the step is past the discretization's stability limit (warning bit 2)",
        initial="calculated", role="flag")
    if limited:          # the actuator limits (#24 item 4): u is the applied, clamped input
        add(SATURATION, "Boolean", "output", "discrete",
            "the input applied is at an actuator limit u_min/u_max (warning bit 4)",
            initial="calculated", role="flag")
    _check_unique(rows, [*estimate_names(system), *xi_names(design)])
    return rows


def _check_unique(rows: list[Variable], estimates: list[str]) -> None:
    """Each name once: a model name (state, reference, input, parameter) that is also one of
    the FMU's own outputs (the estimates, the flags) is an error naming it."""
    seen: set[str] = set()
    for v in rows:
        if v.name in seen:
            raise CodegenError(f"the model's name {v.name!r} is also an output of the FMU "
                               f"({', '.join((*estimates, *FLAGS))}): rename it in the model")
        seen.add(v.name)


def structure(rows: list[Variable]) -> dict:
    """ModelStructure: each output (1-based indices) and the inputs it depends on directly
    (u and w_hat are computed from the inputs at the same communication point)."""
    inputs = [i + 1 for i, v in enumerate(rows) if v.causality == "input"]
    outputs = [i + 1 for i, v in enumerate(rows) if v.causality == "output"]
    return {"outputs": outputs, "dependencies": " ".join(map(str, inputs))}


__all__ = ["FLAGS", "HAT", "SATURATION", "W_HAT", "Variable", "estimate_names", "structure",
           "variables", "xi_names"]
