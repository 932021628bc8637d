"""The files of the C target for an exosystem observer (#22): the functions of :mod:`.exo`,
the template context, and the rendering of ``templates/c/exo/*.j2`` (the header and the
README, the exosystem's own) and ``templates/c/NAME_dobc.c.j2`` (the .c, shared)."""
from __future__ import annotations

import sympy as sp

from ...cnames import is_c_identifier
from ...codegen.cprint import c_number, comment
from ...design.discrete import LOWPASS
from ...errors import ModelError
from ...provenance import provenance
from .assembly import RETURN_CODES, beta_text
from .exo import ExoAssembly, expm_function, exo_specs, init_function, piece_functions, \
    sampled_function
from .files import _code_span, _function_rows, _header_lines, clamped, domain_doc, formula_text, \
    param_rows, template_env
from .flags import domain_box, limits_text
from .signatures import function_specs

#: the (template, output) pairs of an exosystem design
OUTPUTS = (("exo/NAME_dobc.h.j2", "{name}_dobc.h"), ("NAME_dobc.c.j2", "{name}_dobc.c"),
           ("exo/README.md.j2", "README.md"))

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
    width = max(len(d) for d, _ in rows) + 2
    return [{"decl": d, "pad": " " * (width - len(d)), "comment": c} for d, c in rows]


def _wstep_doc(ex: ExoAssembly) -> str:
    if ex.limit is None:
        return (f"warning bit: dt past the discretization's stability limit; never set by "
                f"{ex.method.name}, which is stable for every dt > 0 ({ex.limit_why})")
    return (f"warning bit: dt >= {c_number(ex.limit)} s, the certified stability limit of "
            f"{ex.method.name} ({ex.limit_why}): the estimate may diverge")


def _formulas(ex: ExoAssembly) -> list[tuple[str, str]]:
    d = ex.design
    rows = [(f"phi[{j}] = L_f^(rho-1) h[{j}]", formula_text(e)) for j, e in enumerate(_phi(d))]
    rows += [(f"p[{i}] = (K phi)[{i}]", formula_text(e)) for i, e in enumerate(ex.sig.p)]
    rows += [(f"dz/dt[{i}]", formula_text(e)) for i, e in enumerate(ex.sig.z_dot)]
    rows += [(f"w_hat[{k}]", formula_text(e)) for k, e in enumerate(ex.sig.w_hat)]
    if ex.sig.control is not None:
        rows += [(f"u[{k}]", formula_text(e)) for k, e in enumerate(ex.sig.control)]
    return [(k, _code_span(v, cell=True)) for k, v in rows]


def _phi(design) -> tuple:
    phi = design.output_derivative
    return tuple(phi) if isinstance(phi, (tuple, list, sp.MatrixBase)) else (phi,)


def context(design, config, version: str) -> dict:
    """The template variables of the three files."""
    ex = ExoAssembly(design, config)
    system, name = design.system, ex.name
    if not is_c_identifier(name):
        raise ModelError(f"the model name {name!r} is not a C identifier", field="name")
    has_ctrl = design.control is not None
    n_refs = len(system.references) if has_ctrl else 0
    specs = function_specs(name, n_refs, has_ctrl, SUMMARY[ex.method.name], vector=ex.sig.vector)
    if has_ctrl and limits_text(system):
        specs = clamped(specs, limits_text(system))
    specs = exo_specs(specs, name)
    fns = {"init": init_function(ex), "observer_update": sampled_function(ex, False),
           **piece_functions(ex)}
    if has_ctrl:
        fns["dobc_step"] = sampled_function(ex, True)
    rows = _function_rows(name, specs, fns, {k: "graph" for k in fns})
    if ex.method.kind == LOWPASS:
        rows.insert(0, expm_function(name, ex.S))
    gain = design.exosystem
    origin = provenance(system)
    states = [x.name for x in system.states]
    return {
        "name": name, "vector": ex.sig.vector, "guard": f"{name.upper()}_DOBC_H",
        "version": version, "source": origin.text, "source_sha256": origin.sha256,
        "discretization": ex.method.name, "discretization_text": SUMMARY[ex.method.name],
        "update_doc": _header_lines(f"{SUMMARY[ex.method.name]}."),
        "nx": len(states), "nr": n_refs, "nu": ex.m, "nw": ex.q, "ns": ex.S,
        "lowpass": ex.method.kind == LOWPASS,
        "state_list": ", ".join(f"x[{i}] = {s}" for i, s in enumerate(states)),
        "ref_list": ", ".join(f"r[{i}] = {r.name}" for i, r in enumerate(system.references)),
        "input_list": ", ".join(f"u[{i}] = {u.name}" for i, u in enumerate(system.inputs)),
        "disturbance_list": ", ".join(f"w_hat[{i}] = {w.name}"
                                      for i, w in enumerate(system.disturbances)),
        "state_names": ", ".join(states), "has_control": has_ctrl,
        "A": _matrix(gain.exo.A), "C": _matrix(gain.exo.C), "K": _matrix(gain.K),
        "kinds": ", ".join(m.kind for m in gain.exo.models),
        "lambda0": f"{float(gain.lambda0):.6g}", "lambda0_method": gain.lambda0_method,
        "params": param_rows(design, ex.names, lambda k, v: f"default {v}"),
        "renamed": ex.names.renamed, "specs": specs,
        "api": [specs[k] for k in ("init", "observer_update", "dobc_step") if k in specs],
        "pieces": [specs[k] for k in ("observer_rhs", "disturbance_estimate", "control")
                   if k in specs],
        "functions": rows, "formulas": _formulas(ex), "state_fields": _state_fields(ex),
        "beta_doc": _header_lines(beta_text(design)) if has_ctrl else [],
        "codes": RETURN_CODES, "wdomain_doc": comment("", domain_doc(design, "P and lambda0")),
        "wstep_doc": comment("", _wstep_doc(ex)),
        "wstep_text": _wstep_doc(ex).removeprefix("warning bit: ").replace("|", "\\|"),
        "step_limit": c_number(ex.limit) if ex.limit is not None else None,
        "domain": [{"state": x.name, "lo": c_number(lo), "hi": c_number(hi)}
                   for _, x, lo, hi in domain_box(design)],
        "limits": limits_text(system) if has_ctrl else None,
        "wsat_doc": comment("", f"warning bit (dobc_step): the input applied is at an actuator "
                                f"limit ({limits_text(system)}): the law was clamped, and the "
                                "observer is fed the applied input"),
    }


def generate(design, config, version: str) -> dict[str, str]:
    """``{NAME_dobc.h, NAME_dobc.c, README.md}`` of an exosystem design, as text."""
    ctx = context(design, config, version)
    env = template_env()
    return {out.format(name=ctx["name"]): env.get_template(template).render(**ctx)
            for template, out in OUTPUTS}


__all__ = ["OUTPUTS", "context", "generate"]
