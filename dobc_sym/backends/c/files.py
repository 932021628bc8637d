"""The files of the C target: the functions chosen per variant, the template context, and the
rendering of ``templates/c/*.j2``."""
from __future__ import annotations

import dataclasses
import math
import re
import textwrap

import sympy as sp

from ...cnames import FMI2_MACROS, is_c_prefix
from ...codegen.cprint import c_number, comment, comment_text
from ...design.discrete import vector_step_limit
from ...errors import ModelError
from ...provenance import provenance
from ...symbolic.graph import Graph, distinct_ops
from ...symbolic.internal import design_spellings, printed_subs, shown
from ...templating import environment
from .assembly import RETURN_CODES, Assembly, CFunction, beta_text, c_names, is_vector, small
from .config import CConfig
from .flags import domain_box, limits_text
from .signatures import FunctionSpec, function_specs
from .lowpass import POLE_CACHE
from .steps import BUILDERS, sampled_functions

#: the functions that return flags and check dt first
_SAMPLED = ("observer_update", "dobc_step")


def _variant(design, config: CConfig, names, use_cse: bool) -> dict[str, CFunction]:
    asm = Assembly(design, config, names, use_cse)
    return {**asm.pieces(), **sampled_functions(asm)}


def choose(design, config: CConfig, names) -> tuple[dict[str, CFunction], dict]:
    """Per function, the fewer operations of the graph-only and the sympy.cse variants (a
    vector design: the graph variant of its builder)."""
    graph = _variant(design, config, names, False)
    chosen = dict(graph)
    how = {k: "graph" for k in graph}
    if not is_vector(design) and small(design, config):
        cse = _variant(design, config, names, True)
        for k, fn in cse.items():
            if fn.ops < graph[k].ops:
                chosen[k] = fn
                how[k] = "sympy.cse"
    return chosen, how


def template_env():
    """The Jinja2 environment of templates/c (:func:`dobc_sym.templating.environment`)."""
    return environment("c")


# ============================================================================ the context

def _uses(body: list[str], ident: str) -> bool:
    """Whether the code of ``body`` (its comments, which may span lines, left out) reads
    ``ident``."""
    pat = re.compile(r"(?<![\w>.])" + re.escape(ident) + r"(?!\w)")
    code = re.sub(r"/\*.*?\*/", "", "\n".join(body), flags=re.S)
    return pat.search(code) is not None


def formula_text(e, subs=None) -> str:
    """A formula of the README's table: in full up to 400 operations (as a tree), else its size.
    ``subs`` (the design's :func:`~...symbolic.internal.printed_subs`) prints the internal
    symbols under their spellings, as derive and the report do: ``w_hat_1_`` for the estimate in
    a model with a parameter ``w_hat_1``, never two different things spelled alike (whose terms
    sympy would order by hash, so the text would depend on the process)."""
    if e is None:
        return "-"
    e = shown(e, subs)
    if Graph().tree_ops(e) <= 400:
        return sp.sstr(e)
    return f"(a shared graph of {distinct_ops([e])} operations)"


def _formula_rows(design) -> list[tuple[str, str]]:
    """A scalar design's formulas, each under the printed spellings (:func:`formula_text`)."""
    subs = printed_subs(design)

    def show(e):
        return formula_text(e, subs)
    rows = [("L_f^(rho-1) h", show(design.output_derivative)),
            ("n = L_g2 L_f^(rho-1) h", show(design.n)),
            ("p0", c_number(float(design.p0))),
            ("p = p0 L_f^(rho-1) h (6)", show(design.p))]
    rows += [(f"l[{i}] = dp/d{x} (5)", show(e)) for i, (x, e) in
             enumerate(zip(design.system.states, design.l))]
    rows += [("dz/dt (3)", show(design.z_dot)), ("w_hat (3)", show(design.w_hat))]
    if design.control is not None:
        rows += [("alpha", show(design.alpha)),
                 (f"beta ({design.beta_kind})", show(design.beta)),
                 ("u = alpha + beta w_hat (8)", show(design.control))]
    return [(k, _code_span(v, cell=True)) for k, v in rows]


def header_lines(text: str, width: int = 96) -> list[str]:
    """``text`` as indented lines of the header's opening comment (C-comment safe)."""
    return [f" *     {line}" for line in textwrap.wrap(comment_text(text), width - 7)]


def _code_span(text: str, cell: bool = False) -> str:
    """``text`` inside a Markdown code span: one line, no backtick (it would end the span);
    in a table ``cell``, ``|`` escaped (it would end the cell)."""
    text = " ".join(str(text).split()).replace("`", "'")
    return text.replace("|", "\\|") if cell else text


def _markdown_text(text: str | None) -> str | None:
    """Free text in running Markdown: one line, no code span, no HTML (a saved design is read back
    from a file, so its words are untrusted); our own wording passes through unchanged."""
    if text is None:
        return None
    line = " ".join(str(text).split()).replace("`", "'")
    return line.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _finite(value) -> float | None:
    """A derivation quantity as a finite float, or None (absent, symbolic or infinite)."""
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _summary(design, method) -> str:
    """observer_update's line on the discretization: the step strategy's own, else the
    registry's (whose lowpass summary names the scalar pole)."""
    return BUILDERS[(method.kind, is_vector(design))].summary or method.summary


def _state_fields(design, method) -> list[dict]:
    """The fields of NAME_state (opaque to users): what the step strategy of the method's kind
    and the design's shape keeps between samples (:data:`.steps.BUILDERS`), checked against
    the registry's state where the strategy keeps exactly that (less the lowpass pole's
    cache)."""
    strategy = BUILDERS[(method.kind, is_vector(design))]
    rows = strategy.state(design.system.name, method, design.control is not None)
    kept = tuple(f for f, _, _ in rows if f not in POLE_CACHE)
    if strategy.registry_state and kept != method.state:
        raise AssertionError(f"NAME_state of {method.name} does not hold {method.state}")
    return field_rows([(d, c) for _, d, c in rows])


def field_rows(rows: list[tuple[str, str]]) -> list[dict]:
    """The (declaration, comment) fields of NAME_state, their comments aligned."""
    width = max(len(d) for d, _ in rows) + 2
    return [{"decl": d, "pad": " " * (width - len(d)), "comment": c} for d, c in rows]


def function_rows(name: str, specs: dict[str, FunctionSpec], fns: dict[str, CFunction],
                   how: dict) -> list[dict]:
    """The definitions of the .c, in file order (params_default is the template's own)."""
    rows = []
    for key, spec in specs.items():
        if key not in fns:
            continue
        fn = fns[key]
        prologue, epilogue = [], []
        if key in _SAMPLED:
            prologue = ["if (!(dt >= 0.0 && dt < HUGE_VAL)) {", f"    return {name}_EDT;", "}",
                        *fn.prologue]
            epilogue = list(fn.epilogue)
        code = fn.body + prologue + epilogue
        prologue = [f"(void){prm};" for prm in spec.param_names if not _uses(code, prm)] \
            + prologue
        rows.append({"name": spec.c_name, "key": key, "signature": spec.definition,
                     "doc": spec.doc, "ops": fn.ops, "comparisons": fn.comparisons,
                     "prologue": prologue, "body": fn.body, "epilogue": epilogue,
                     "cse": how[key]})
    return rows


def _why_renamed(name: str) -> str:
    """Why the field of the model's parameter ``name`` is not ``name`` itself."""
    if name in FMI2_MACROS:
        return "a macro of the FMI 2.0 headers or of the FMU's wrapper"
    return "a name C or C++ reserves"


def param_rows(design, names, gain) -> list[dict]:
    """The fields of NAME_params: the model's parameters in file order, then the observer gain's
    entries (``design.param_symbols``); ``gain(k, value)`` is the comment of the gain's k-th
    entry (p0 of a scalar design, P0's entries row by row of a vector one)."""
    rows = []
    syms, values = design.param_symbols, design.default_params()
    n_file = len(design.system.parameters)
    width = max((len(names.fields[s]) for s in syms), default=0)
    for idx, (sym, value) in enumerate(zip(syms, values)):
        field_ = names.fields[sym]
        value_c = c_number(float(value))
        if idx >= n_file:
            text = gain(idx - n_file, value_c)
        elif field_ != sym.name:
            text = f"the model's \"{sym.name}\" ({_why_renamed(sym.name)}), default {value_c}"
        else:
            text = f"default {value_c}"
        # the text a design carries is free text (a saved design is read back from a file):
        # in a C comment it is made comment-safe like every other comment
        rows.append({"field": field_, "name": sym.name, "value": value_c,
                     "comment": comment_text(text),
                     "pad": " " * (width - len(field_) + 2)})
    return rows


def domain_doc(design, certified: str) -> str:
    """The header's text of NAME_WDOMAIN: the [domain] box over which ``certified`` holds."""
    system = design.system
    box = domain_box(design)
    if not box:
        return "warning bit: x outside the [domain] box; never set: the model has no [domain]"
    where = ", ".join(f"{x.name} in [{c_number(lo)}, {c_number(hi)}]" for _, x, lo, hi in box)
    free = [x.name for x in system.states if x not in (system.domain or {})]
    return (f"warning bit: x lies outside the model's [domain] box, over which {certified} "
            f"are certified: {where}" + (f" ({', '.join(free)} unbounded)" if free else ""))


def _wstep_text(method, limit, vector: bool) -> str:
    """The header's text of NAME_WSTEP: the scalar's limit on dt·|p0 n(x)| at the samples, the
    vector's certified limit on dt (``limit``, None: stable for every dt)."""
    if limit is None:
        return (f"warning bit: dt past the discretization's stability limit; never set by "
                f"{method.name}, which is stable for every dt > 0")
    if vector:
        return (f"warning bit: dt >= {c_number(limit)} s = {c_number(method.disc_radius)}"
                f"*2*lambda0/nu^2, the certified stability limit of {method.name} for the "
                "model file's P0: the estimate may diverge")
    used = ("at the previous or the new sample" if method.tableau.uses_new_sample
            else "at the previous sample, whose rate the step takes")
    return (f"warning bit: dt |p0 n(x)| >= {c_number(limit)}, the stability "
            f"limit of {method.name} on the error dynamics (eq. 10), {used}: the estimate "
            f"may diverge")


def _vector_gain_text(design):
    """The comment of P0's k-th entry in NAME_params (row by row)."""
    q = len(design.z_symbol)
    return lambda k, v: f"P0[{k // q}][{k % q}] of the observer gain, default {v}"


def array_formula_rows(phi, middle: list, gain: str, p, z_dot, w_hat, control, subs
                       ) -> list[tuple[str, str]]:
    """The README's formulas of a design in arrays (a vector or an exosystem one): phi, the
    ``middle`` rows (label, expression), p = ``gain`` phi, dz/dt, w_hat and (unless None) u,
    each under the printed spellings ``subs`` (:func:`formula_text`)."""
    rows = [(f"phi[{j}] = L_f^(rho-1) h[{j}]", e) for j, e in enumerate(phi)] + middle
    rows += [(f"p[{j}] = ({gain} phi)[{j}]", e) for j, e in enumerate(p)]
    rows += [(f"dz/dt[{j}]", e) for j, e in enumerate(z_dot)]
    rows += [(f"w_hat[{j}]", e) for j, e in enumerate(w_hat)]
    rows += [(f"u[{k}]", e) for k, e in enumerate(control if control is not None else ())]
    return [(k, _code_span(formula_text(v, subs), cell=True)) for k, v in rows]


def _vector_formula_rows(design) -> list[tuple[str, str]]:
    """A vector design's formulas: :func:`array_formula_rows` with D's entries and P0."""
    q = len(design.z_symbol)
    d_rows = [(f"D[{i}][{j}]", design.n[i, j]) for i in range(q) for j in range(q)]
    return array_formula_rows(design.output_derivative, d_rows, "P0", design.p, design.z_dot,
                              design.w_hat, design.control, printed_subs(design))


def _scalar_keys(design, method) -> dict:
    """The template variables of a scalar design: its one input and disturbance, p0, n0 and
    n_max, the step limit in dt·|p0 n|."""
    system = design.system
    p0 = abs(float(design.p0))
    n0, n_max = _finite(design.n0), _finite(design.n_max)
    max_euler = _finite(design.max_euler_step) if n_max else None
    limit = method.step_limit
    return {
        "limit": limit, "wstep": _wstep_text(method, limit, vector=False),
        "gain": lambda k, v: f"observer gain of eq. (6), default {v} ({design.p0_source})",
        "input_name": system.input.name, "disturbance_name": system.disturbance.name,
        "rho": design.relative_degree, "formulas": _formula_rows(design),
        "dt_bound": (f"{limit / (p0 * n_max):.6g}" if limit is not None and n_max and p0
                     else None),
        "step_at_new_sample": method.tableau is not None and method.tableau.uses_new_sample,
        "n0": f"{n0:.6g}" if n0 is not None else None,
        "n_max": f"{n_max:.6g}" if n_max is not None else None,
        "p0_value": c_number(float(design.p0)),
        "max_euler_step": f"{max_euler:.6g}" if max_euler is not None else None,
        "n0_method": _markdown_text(design.n0_method),
    }


def _vector_keys(design, method) -> dict:
    """The template variables of a vector design: the sizes and names of its inputs and
    disturbances, P0, lambda0 and nu, the certified step limit in dt."""
    system = design.system
    limit = vector_step_limit(design, method)
    lam0, nu = float(design.lambda0), float(design.rate_max)
    return {
        "limit": limit, "wstep": _wstep_text(method, limit, vector=True),
        "gain": _vector_gain_text(design),
        "input_names": ", ".join(u.name for u in system.inputs),
        "disturbance_names": ", ".join(w.name for w in system.disturbances),
        "rho": list(design.relative_degree), "formulas": _vector_formula_rows(design),
        "disc_radius": c_number(method.disc_radius) if method.disc_radius else None,
        "lambda0": f"{lam0:.6g}", "rate_max": f"{nu:.6g}",
        "lambda0_method": _markdown_text(design.lambda0_method),
        "max_euler_step": f"{2 * lam0 / nu ** 2:.6g}",
    }


#: what the header and the README say differently by the kind of design (one template for
#: every kind): the observer's name, the sizes after the model's name, eq. (8)'s number, the
#: tails of the parameters' and params_default's comments, what NAME_NW counts, what the
#: [domain] box certifies, whether the update solves a linear system (whose singularity is an
#: ERANGE), and the README's words on the .c, the gain's fields, init, observer_update, the
#: errors and the saturation bit.  ``{nw}``, ``{nu}``, ``{ns}`` and the plurals ``{nw_s}``,
#: ``{nu_s}`` are filled in by :func:`words`
WORDS = {
    "scalar": {"sizes": "", "law_eq": " (eq. 8)", "params": ", then the observer gain p0",
               "defaults": " (and the derived p0)", "nw": "", "certified": "n0 and n_max",
               "solve": False, "title": "a nonlinear", "c_file": "straight-line C99",
               "readme_gain": "`p0`", "held": "the input `u_prev`", "writes": "returns w_hat",
               "erange": " (a dt so large that the update overflows, or an x where the formulas "
                         "are not finite)"},
    "vector": {"sizes": " ({nw} disturbances, {nu} inputs)", "law_eq": "",
               "params": ", then P0's entries row by row", "defaults": " (and P0)",
               "nw": "and observer states z, estimates w_hat", "certified": "lambda0 and nu",
               "solve": True, "title": "a vector nonlinear", "c_file": "C99",
               "readme_gain": "P0's entries row by row",
               "held": "the inputs `u_prev` ({nu} values)",
               "writes": "writes the {nw} estimates w_hat",
               "erange": " (a dt so large that the update overflows, an x where the formulas are "
                         "not finite, or a singular low-pass system)"},
    "exo": {"observer": "exosystem",
            "sizes": " ({nw} disturbance{nw_s}, {nu} input{nu_s}, {ns} exosystem states)",
            "law_eq": "", "params": " (K is exact, in the code)", "defaults": "",
            "nw": "estimates w_hat", "certified": "P and lambda0", "solve": False,
            "title": "an exosystem", "c_file": "C99", "readme_gain": "",
            "start": "xi_hat = 0, w_hat = 0 (z = -K phi(x0))", "held": "the input",
            "writes": "writes w_hat and xi_hat", "unchanged": "computed or changed", "erange": "",
            "clamped": ""},
}
#: the words both shapes of Chen & Guo's observer share (the exosystem's are its own)
_CHEN_GUO = {"observer": "nonlinear", "start": "w_hat = 0 (z = -p(x0))", "unchanged": "changed",
             "clamped": ": the law asked for more and was clamped; the observer is fed the "
                        "applied (clamped) input, so w_hat stays right"}
WORDS["scalar"].update(_CHEN_GUO)
WORDS["vector"].update(_CHEN_GUO)


def words(kind: str, nw: int, nu: int, ns: int = 0) -> dict:
    """:data:`WORDS` of ``kind``, its sizes filled in."""
    fill = {"nw": nw, "nu": nu, "ns": ns, "nw_s": "s" if nw > 1 else "",
            "nu_s": "s" if nu > 1 else ""}
    return {k: v.format(**fill) if isinstance(v, str) else v for k, v in WORDS[kind].items()}


def checked_name(system) -> str:
    """The model's name, which prefixes every C identifier: a ModelError unless it is one."""
    if not is_c_prefix(system.name):
        raise ModelError(f"the model name {system.name!r} is not a C identifier", field="name")
    return system.name


def design_specs(design, update_text: str, vector: bool) -> dict:
    """The function specs of ``design`` (:func:`.signatures.function_specs`), clamped to the
    actuator limits where the controller has them."""
    system = design.system
    has_ctrl = design.control is not None
    specs = function_specs(system.name, len(system.references) if has_ctrl else 0, has_ctrl,
                           update_text, vector=vector)
    return clamped(specs, limits_text(system)) if has_ctrl and limits_text(system) else specs


def frame(design, kind: str, specs: dict, version: str, discretization: str, limit,
          wstep: str, sizes: dict) -> dict:
    """The template variables every kind of design shares (``kind``: a key of :data:`WORDS`;
    ``sizes``: nw, nu and an exosystem's ns): the model, its sizes and names, the functions'
    specs, the return codes and the texts of the warning bits (NAME_WSTEP's is ``wstep``, for
    the step limit ``limit``)."""
    system = design.system
    name = system.name
    has_ctrl = design.control is not None
    origin = provenance(system)
    states = [x.name for x in system.states]
    said = words(kind, **sizes)
    return {
        "name": name, "guard": f"{name.upper()}_DOBC_H", "version": version,
        "source": origin.text, "source_sha256": origin.sha256, "discretization": discretization,
        "exo": kind == "exo", "arrays": kind != "scalar", "words": said, **sizes,
        "nx": len(states), "nr": len(system.references) if has_ctrl else 0,
        "state_list": ", ".join(f"x[{i}] = {s}" for i, s in enumerate(states)),
        "ref_list": ", ".join(f"r[{i}] = {r.name}" for i, r in enumerate(system.references)),
        "input_list": ", ".join(f"u[{i}] = {u.name}" for i, u in enumerate(system.inputs)),
        "disturbance_list": ", ".join(f"w_hat[{i}] = {w.name}"
                                      for i, w in enumerate(system.disturbances)),
        "state_names": ", ".join(states), "has_control": has_ctrl, "specs": specs,
        "api": [specs[k] for k in ("init", *_SAMPLED) if k in specs],
        "pieces": [specs[k] for k in ("observer_rhs", "disturbance_estimate", "control")
                   if k in specs],
        "beta_doc": header_lines(beta_text(design)) if has_ctrl else [],
        "beta_md": _code_span(beta_text(design)) if has_ctrl else None,
        "internal_names": [(s.name, n) for s, n in design_spellings(design).items()
                           if n != s.name],
        "codes": RETURN_CODES, "wdomain_doc": comment("", domain_doc(design, said["certified"])),
        "wstep_doc": comment("", wstep),
        "step_limit": c_number(limit) if limit is not None else None,
        "domain": [{"state": x.name, "index": i, "lo": c_number(lo), "hi": c_number(hi)}
                   for i, x, lo, hi in domain_box(design)],
        "unbounded": [x.name for x in system.states if x not in (system.domain or {})],
        "limits": limits_text(system) if has_ctrl else None,
        "wsat_doc": comment("", f"warning bit (dobc_step): the input applied is at an actuator "
                                f"limit ({limits_text(system)}): the law was clamped, and the "
                                "observer is fed the applied input"),
    }


def context(design, config: CConfig, version: str) -> dict:
    """The template variables of the three files, for every shape: what every design shares
    (:func:`frame`), and the shape's own (``vector``: :func:`_vector_keys`, else
    :func:`_scalar_keys`)."""
    method = config.method
    name = checked_name(design.system)
    vector = is_vector(design)
    names = c_names(design)
    fns, how = choose(design, config, names)
    own = (_vector_keys if vector else _scalar_keys)(design, method)
    limit, gain, wstep = own.pop("limit"), own.pop("gain"), own.pop("wstep")
    text = _summary(design, method)
    specs = design_specs(design, text, vector)
    sizes = {"nw": len(design.system.disturbances), "nu": len(design.system.inputs)}
    return {
        **frame(design, "vector" if vector else "scalar", specs, version, method.name, limit,
                wstep, sizes),
        "vector": vector, "discretization_text": text,
        "state_fields": _state_fields(design, method), "params": param_rows(design, names, gain),
        "renamed": names.renamed, "functions": function_rows(name, specs, fns, how), **own,
    }


def clamped(specs: dict, limits: str) -> dict:
    """The function specs with control and dobc_step saying that they clamp u to ``limits``."""
    out = dict(specs)
    law = out["control"]
    out["control"] = dataclasses.replace(
        law, doc=law.doc + ", clamped to the actuator limits",
        header_doc=(f"/* u = alpha(x, r) + beta(x) w_hat, eq. (8), clamped to the actuator "
                    "limits:", f"   {limits} */"))
    step = out["dobc_step"]
    name = step.c_name[:-len("dobc_step")]
    out["dobc_step"] = dataclasses.replace(step, header_doc=(
        step.header_doc[0],
        "   (0 after init), then u = alpha(x, r) + beta(x) w_hat (eq. 8) clamped to the actuator",
        "   limits: the applied input, which the observer is fed next.  The same return values,",
        f"   and {name}WSAT when u is at a limit. */"))
    return out


#: the C target's (template, output) pairs, the output a format of the model's name: one set
#: of templates for every shape (a vector model's context has ``vector`` true)
OUTPUTS = (("NAME_dobc.h.j2", "{name}_dobc.h"), ("NAME_dobc.c.j2", "{name}_dobc.c"),
           ("README.md.j2", "README.md"))


def render(ctx: dict, outputs=OUTPUTS) -> dict[str, str]:
    """The files of ``outputs`` (template, output) for the template context ``ctx``, as text."""
    env = template_env()
    return {out.format(name=ctx["name"]): env.get_template(template).render(**ctx)
            for template, out in outputs}
