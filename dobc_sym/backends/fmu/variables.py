"""The FMU's variables: one table read by modelDescription.xml and by the C wrapper.

Value references are unique over all types (some importers key them without the type): the
Reals first, in the order of the ``real`` array of the wrapper (measured states, references or
the applied input, the outputs u and w_hat, the parameters), then the Integer ``status`` and the
two Booleans of the warning bits.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ...errors import CodegenError

#: the FMU's own outputs besides the control input, and what they say
W_HAT = "w_hat"
FLAGS = ("status", "domain_warning", "step_warning")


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


def param_fields(header: str, name: str) -> list[str]:
    """The fields of ``NAME_params`` in the C header, in order (the model's parameters in file
    order, then p0, as the header documents).  Read from the generated header, which is the C
    target's contract, so that a parameter the C target renames (a C keyword) is set right."""
    block = re.search(r"typedef struct \{\n(.*?)\n\} " + re.escape(name) + r"_params;", header,
                      flags=re.S)
    if block is None:
        raise CodegenError(f"the C header declares no {name}_params")
    return re.findall(r"^\s*double (\w+);", block.group(1), flags=re.M)


def _number(value) -> str:
    v = float(value)
    if not math.isfinite(v):
        raise CodegenError(f"the start value {value} is not a finite number")
    return repr(v)


def variables(design, header: str) -> list[Variable]:
    """Every variable of the FMU of ``design``, in modelDescription order (the wrapper's
    ``real`` array is the Reals in this order)."""
    system = design.system
    has_ctrl = design.control is not None
    u_name = system.input.name
    w_name = system.disturbance.name
    rows: list[Variable] = []

    def add(name, type_, causality, variability, text, **kw):
        rows.append(Variable(name, len(rows), type_, causality, variability, text, **kw))

    for i, x in enumerate(system.states):
        add(x.name, "Real", "input", "continuous",
            f"measured state {x.name} (x[{i}]) at this communication point", start="0.0")
    if has_ctrl:
        for i, r in enumerate(system.references):
            add(r.name, "Real", "input", "continuous",
                f"reference {r.name} (r[{i}]) of the controller at this communication point",
                start="0.0")
        add(u_name, "Real", "output", "discrete",
            f"control input {u_name} = alpha + beta w_hat (eq. 8) from this communication "
            f"point on (held)", initial="calculated")
    else:
        add(u_name, "Real", "input", "continuous",
            f"input {u_name} applied from this communication point on (held over the step)",
            start="0.0")
    add(W_HAT, "Real", "output", "discrete",
        f"estimate of the disturbance {w_name} (eq. 3) at this communication point",
        initial="calculated")
    fields = param_fields(header, system.name)
    params = [*system.parameters.items(), (design.p0_symbol, design.p0)]
    if len(fields) != len(params):
        raise CodegenError(f"the C header has {len(fields)} parameters, the design "
                           f"{len(params)}")
    for (sym, value), field_ in zip(params, fields):
        text = ("observer gain p0 of eqs. (5)-(6), "
                f"{design.p0_source}" if sym is design.p0_symbol else
                f"model parameter {sym.name}")
        add(sym.name, "Real", "parameter", "tunable", text, initial="exact",
            start=_number(value), field=field_)
    add(FLAGS[0], "Integer", "output", "discrete",
        f"return value of the last sample: 0, or the warning bits 1 (domain) and 2 (step); "
        f"-1 bad step, -2 input not finite, -3 result not finite (outputs held)",
        initial="calculated")
    add(FLAGS[1], "Boolean", "output", "discrete",
        "the measured state lies outside the model's [domain] box (warning bit 1)",
        initial="calculated")
    add(FLAGS[2], "Boolean", "output", "discrete",
        "the step is past the discretization's stability limit (warning bit 2)",
        initial="calculated")
    _check_unique(rows)
    return rows


def _check_unique(rows: list[Variable]) -> None:
    seen: set[str] = set()
    for v in rows:
        if v.name in seen:
            raise CodegenError(f"the model's name {v.name!r} is also an output of the FMU "
                               f"({', '.join((W_HAT, *FLAGS))}): rename it in the model")
        seen.add(v.name)


def structure(rows: list[Variable]) -> dict:
    """ModelStructure: each output (1-based indices) and the inputs it depends on directly
    (u and w_hat are computed from the inputs at the same communication point)."""
    inputs = [i + 1 for i, v in enumerate(rows) if v.causality == "input"]
    outputs = [i + 1 for i, v in enumerate(rows) if v.causality == "output"]
    return {"outputs": outputs, "dependencies": " ".join(map(str, inputs))}


__all__ = ["FLAGS", "W_HAT", "Variable", "param_fields", "structure", "variables"]
