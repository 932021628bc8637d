"""The files of the C target for an exosystem observer (#22): the functions of :mod:`.exo` and
the template context, rendered by every design's templates (:func:`.files.render`)."""
from __future__ import annotations

import sympy as sp

from ...codegen.cprint import c_number
from ...design.discrete import LOWPASS
from ...symbolic.internal import printed_subs
from .exo import ExoAssembly, expm_function, exo_specs, init_function, piece_functions, \
    sampled_function
from .files import array_formula_rows, checked_name, design_specs, field_rows, frame, \
    function_rows, header_lines, param_rows, render

#: observer_update's line on each discretization
SUMMARY = {
    "lowpass": "the exact zero-order hold of the frozen observer, [xi_hat; 1] <- e^G [xi_hat; 1], "
               "stable for every dt > 0",
    "euler": "xi_hat <- e^(A dt) xi_hat + K (phi(x) - phi(x_prev) - dt L_(f+g1 u) phi(x_prev) - "
             "D(x_prev) C Gamma_A xi_hat), the exosystem's transition exact",
    "rk4": "classic RK4 on dz/dt, x linear between the samples",
}


def _matrix(m) -> str:
    """A constant matrix as rows of exact numbers: ``[[0, 2], [-2, 0]]``."""
    m = sp.Matrix(m)
    return "[" + ", ".join("[" + ", ".join(sp.sstr(e) for e in m.row(i)) + "]"
                           for i in range(m.rows)) + "]"


def _state_fields(ex: ExoAssembly) -> list[dict]:
    """NAME_state: z, the previous sample and (with a controller) the input over the next
    interval."""
    name = ex.name
    rows = [(f"double z[{name}_NS];", "the observer state z (xi_hat = z + K phi(x))"),
            (f"double x[{name}_NX];", "the previous sample")]
    if ex.design.control is not None:
        rows.append((f"double u[{name}_NU];", "the input over the next interval: the last u of "
                                              "dobc_step, 0 after init"))
    return field_rows(rows)


def _wstep_doc(ex: ExoAssembly) -> str:
    if ex.limit is None:
        return (f"warning bit: dt past the discretization's stability limit; never set by "
                f"{ex.method.name}, which is stable for every dt > 0 ({ex.limit_why})")
    return (f"warning bit: dt >= {c_number(ex.limit)} s, the certified stability limit of "
            f"{ex.method.name} ({ex.limit_why}): the estimate may diverge")


def _phi(design) -> tuple:
    phi = design.output_derivative
    return tuple(phi) if isinstance(phi, (tuple, list, sp.MatrixBase)) else (phi,)


def context(design, config, version: str) -> dict:
    """The template variables of the three files: what every design shares
    (:func:`.files.frame`) and the exosystem's own (A, C, K, its models' kinds, lambda0)."""
    ex = ExoAssembly(design, config)
    name = checked_name(design.system)
    summary = SUMMARY[ex.method.name]
    specs = exo_specs(design_specs(design, summary, ex.sig.vector), name)
    fns = {"init": init_function(ex), "observer_update": sampled_function(ex, False),
           **piece_functions(ex)}
    if design.control is not None:
        fns["dobc_step"] = sampled_function(ex, True)
    rows = function_rows(name, specs, fns, {k: "graph" for k in fns})
    if ex.method.kind == LOWPASS:
        rows.insert(0, expm_function(name, ex.S))
    gain = design.exosystem
    return {
        **frame(design, "exo", specs, version, ex.method.name, ex.limit, _wstep_doc(ex),
                {"nw": ex.q, "nu": ex.m, "ns": ex.S}),
        "vector": ex.sig.vector, "discretization_text": summary,
        "update_doc": header_lines(f"{summary}."), "lowpass": ex.method.kind == LOWPASS,
        "A": _matrix(gain.exo.A), "C": _matrix(gain.exo.C), "K": _matrix(gain.K),
        "kinds": ", ".join(m.kind for m in gain.exo.models),
        "lambda0": f"{float(gain.lambda0):.6g}", "lambda0_method": gain.lambda0_method,
        "params": param_rows(design, ex.names, lambda k, v: f"default {v}"),
        "renamed": ex.names.renamed, "functions": rows, "formulas": array_formula_rows(
            _phi(design), [], "K", ex.sig.p, ex.sig.z_dot, ex.sig.w_hat, ex.sig.control,
            printed_subs(design)),
        "state_fields": _state_fields(ex),
        "wstep_text": _wstep_doc(ex).removeprefix("warning bit: ").replace("|", "\\|"),
    }


def generate(design, config, version: str) -> dict[str, str]:
    """``{NAME_dobc.h, NAME_dobc.c, README.md}`` of an exosystem design, as text."""
    return render(context(design, config, version))


__all__ = ["context", "generate"]
