"""The files of the C target for a vector design (#14): the template context of
``templates/c/NAME_dobc_vector.h.j2``, ``NAME_dobc.c.j2`` (shared with the scalar target) and
``README_vector.md.j2``."""
from __future__ import annotations

from ...cnames import is_c_identifier
from ...codegen.cprint import c_number, comment, comment_text
from ...design import discrete
from ...errors import ModelError
from ...provenance import provenance
from .assembly import RETURN_CODES, beta_text, c_names, domain_box
from .files import (_code_span, _function_rows, _header_lines, _markdown_text, domain_doc,
                    formula_text, param_rows, template_env)
from .signatures import function_specs
from .steps import sampled_functions
from .vector import VectorAssembly
from .vector_steps import pieces


def _state_fields(name: str, method, has_ctrl: bool) -> list[dict]:
    """NAME_state: what the method keeps between samples (the registry's state, as arrays)."""
    nw, nu, nx = f"{name}_NW", f"{name}_NU", f"{name}_NX"
    u_text = ("the inputs over the next interval: the last u of dobc_step, 0 after init"
              if has_ctrl else "the inputs the stored values assume: 0 (no controller)")
    if method.kind == discrete.LOWPASS:
        rows = [("w_hat", f"double w_hat[{nw}];", "w_hat at the last sample"),
                ("phi", f"double phi[{nw}];", "phi = L_f^(rho-1) h at the last sample"),
                ("n", f"double n[{nw}][{nw}];", "D(x) at the last sample"),
                ("drift_0", f"double drift_0[{nw}];",
                 "L_(f+g1 u) phi at the last sample = drift_0 + drift_u u"),
                ("drift_u", f"double drift_u[{nw}][{nu}];", ""),
                ("u", f"double u[{nu}];", u_text)]
        expected = method.state
    else:
        rows = [("z", f"double z[{nw}];", "observer state z at the last sample"),
                ("rate_0", f"double rate_0[{nw}];",
                 "D(x) w_hat + L_f phi(x) at the last sample: dz/dt = -P0 (rate_0 + drift_u u)"),
                ("drift_u", f"double drift_u[{nw}][{nu}];", "L_g1 phi at the last sample")]
        if has_ctrl:
            rows.append(("u", f"double u[{nu}];", u_text))
        if any(c != 1 for c in method.tableau.c[1:]):
            rows.append(("x", f"double x[{nx}];", "the last sample"))
        # the registry's state, as the vector step keeps it: P0 outside the rate (drift_u, not
        # rate_u: the input enters when it is applied), no |p0 n| (the vector WSTEP test is a
        # constant), no rate_z (z is known at the sample), x only for stages inside the interval
        expected = tuple(f for f, _, _ in rows)
    if tuple(f for f, _, _ in rows) != expected:
        raise AssertionError(f"NAME_state of {method.name} does not hold {expected}")
    width = max(len(d) for _, d, _ in rows) + 2
    return [{"decl": d, "pad": " " * (width - len(d)), "comment": c} for _, d, c in rows]


def _gain_text(design):
    """The comment of P0's k-th entry in NAME_params (row by row)."""
    q = len(design.z_symbol)
    return lambda k, v: f"P0[{k // q}][{k % q}] of the observer gain, default {v}"


def _warning_docs(design, method, limit) -> tuple[str, str]:
    """The header's texts of NAME_WDOMAIN and NAME_WSTEP."""
    wdomain = domain_doc(design, "lambda0 and nu")
    if limit is not None:
        wstep = (f"warning bit: dt >= {c_number(limit)} s = {c_number(method.disc_radius)}"
                 f"*2*lambda0/nu^2, the certified stability limit of {method.name} for the "
                 "model file's P0: the estimate may diverge")
    else:
        wstep = (f"warning bit: dt past the discretization's stability limit; never set by "
                 f"{method.name}, which is stable for every dt > 0")
    return wdomain, wstep


def _formula_rows(design) -> list[tuple[str, str]]:
    show = formula_text
    q = len(design.z_symbol)
    rows = [(f"phi[{j}] = L_f^(rho-1) h[{j}]", show(e))
            for j, e in enumerate(design.output_derivative)]
    rows += [(f"D[{i}][{j}]", show(design.n[i, j])) for i in range(q) for j in range(q)]
    rows += [(f"p[{j}] = (P0 phi)[{j}]", show(e)) for j, e in enumerate(design.p)]
    rows += [(f"dz/dt[{j}]", show(e)) for j, e in enumerate(design.z_dot)]
    rows += [(f"w_hat[{j}]", show(e)) for j, e in enumerate(design.w_hat)]
    if design.control is not None:
        rows += [(f"u[{k}]", show(e)) for k, e in enumerate(design.control)]
    return [(k, _code_span(v, cell=True)) for k, v in rows]


def vector_context(design, config, version: str) -> dict:
    method = config.method
    system = design.system
    name = system.name
    if not is_c_identifier(name):
        raise ModelError(f"the model name {name!r} is not a C identifier", field="name")
    names = c_names(design)
    asm = VectorAssembly(design, config, names)
    fns = {**pieces(asm), **sampled_functions(asm)}
    has_ctrl = design.control is not None
    n_refs = len(system.references) if has_ctrl else 0
    summary = (VECTOR_LOWPASS_SUMMARY if method.kind == discrete.LOWPASS else method.summary)
    specs = function_specs(name, n_refs, has_ctrl, summary, vector=True)
    wdomain, wstep = _warning_docs(design, method, asm.limit)
    origin = provenance(system)
    states = [x.name for x in system.states]
    refs = [r.name for r in system.references]
    inputs = [u.name for u in system.inputs]
    dists = [w.name for w in system.disturbances]
    lam0, nu = float(design.lambda0), float(design.rate_max)
    return {
        "name": name, "guard": f"{name.upper()}_DOBC_H", "version": version,
        "source": origin.text, "source_sha256": origin.sha256, "discretization": method.name,
        "discretization_text": summary,
        "nx": len(states), "nr": n_refs, "nu": len(inputs), "nw": len(dists),
        "state_list": ", ".join(f"x[{i}] = {s}" for i, s in enumerate(states)),
        "ref_list": ", ".join(f"r[{i}] = {r}" for i, r in enumerate(refs)),
        "input_list": ", ".join(f"u[{i}] = {u}" for i, u in enumerate(inputs)),
        "disturbance_list": ", ".join(f"w_hat[{i}] = {w}" for i, w in enumerate(dists)),
        "state_names": ", ".join(states), "input_names": ", ".join(inputs),
        "disturbance_names": ", ".join(dists), "rho": list(design.relative_degree),
        "has_control": has_ctrl, "params": param_rows(design, names, _gain_text(design)),
        "renamed": names.renamed, "specs": specs,
        "api": [specs[k] for k in ("init", "observer_update", "dobc_step") if k in specs],
        "pieces": [specs[k] for k in ("observer_rhs", "disturbance_estimate", "control")
                   if k in specs],
        "functions": _function_rows(name, specs, fns, {k: "graph" for k in fns}),
        "formulas": _formula_rows(design),
        "beta_doc": _header_lines(beta_text(design)) if has_ctrl else [],
        "beta_md": _code_span(beta_text(design)) if has_ctrl else None,
        "state_fields": _state_fields(name, method, has_ctrl),
        "codes": RETURN_CODES, "wdomain_doc": comment("", wdomain),
        "wstep_doc": comment("", wstep),
        "step_limit": c_number(asm.limit) if asm.limit is not None else None,
        "disc_radius": c_number(method.disc_radius) if method.disc_radius else None,
        "domain": [{"state": x.name, "index": i, "lo": c_number(lo), "hi": c_number(hi)}
                   for i, x, lo, hi in domain_box(design)],
        "unbounded": [x.name for x in system.states if x not in (system.domain or {})],
        "lambda0": f"{lam0:.6g}", "rate_max": f"{nu:.6g}",
        "lambda0_method": _markdown_text(design.lambda0_method),
        "max_euler_step": f"{2 * lam0 / nu ** 2:.6g}",
    }


#: observer_update's line for the vector low-pass (the registry's summary names the scalar pole)
VECTOR_LOWPASS_SUMMARY = ("the backward-Euler low-pass (I + dt P0 D_bar) w_hat = w_hat_prev + "
                          "dt P0 D_bar w_tilde, stable for every dt > 0")


def render_vector(design, config, version: str) -> dict[str, str]:
    """``{NAME_dobc.h, NAME_dobc.c, README.md}`` of a vector design, as text."""
    ctx = vector_context(design, config, version)
    env = template_env()
    name = ctx["name"]
    return {
        f"{name}_dobc.h": env.get_template("NAME_dobc_vector.h.j2").render(**ctx),
        f"{name}_dobc.c": env.get_template("NAME_dobc.c.j2").render(**ctx),
        "README.md": env.get_template("README_vector.md.j2").render(**ctx),
    }
