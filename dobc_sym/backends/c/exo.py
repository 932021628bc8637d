"""The C target of an exosystem observer (#22): ``generate --target c`` on a model with a
``[disturbance_model]``, scalar and vector models alike, every discretization.

The functions have the shape of today's (``NAME_init``, ``NAME_observer_update``,
``NAME_dobc_step``, the pieces), with z of size ``NAME_NS`` = S in the state and ξ̂ = z + K φ(x)
written out beside ŵ = C ξ̂.  Each sample evaluates the sampled update of
:mod:`dobc_sym.design.exo_discrete` (the same sympy expressions the sampled simulation runs,
printed as straight-line C over the samples x_k, kept in the state, and x):

* ``lowpass``: the entries of G = [[M dt, K (Δφ − dt a)], [0, 0]], then e^G by
  ``NAME_expm`` (scaling and squaring with a Taylor polynomial of degree 18, exact to double
  precision: |G/2^s|_1 ≤ 1/2 leaves a truncation below 2e-23), ξ̂_next = e^G [ξ̂_k; 1];
* ``euler``: ξ̂_next = e^{A dt} ξ̂_k + K (Δφ − dt a − D C Γ_A ξ̂_k), e^{A dt} and Γ_A printed in
  closed form (cos/sin of ω dt, powers of dt);
* ``rk4``: the registry's tableau on ż, x linear between the samples.

Return values as today's: ``NAME_EDT``, ``NAME_EINPUT``, ``NAME_ERANGE`` (nothing changed), the
warning bits ``NAME_WDOMAIN``, ``NAME_WSTEP`` (dt at or past the certified limit of
:func:`~dobc_sym.design.exo_discrete.step_limit`; never for lowpass) and ``NAME_WSAT``.
"""
from __future__ import annotations

import dataclasses
import re

import sympy as sp

from ...codegen.cprint import Output, c_number, comment, emit
from ...design.discrete import LOWPASS, observer_update
from ...design.exo_discrete import step_limit
from ...design.signals import signals
from ...model.controller import saturated
from .assembly import EXPRESSIONS, Builder, CFunction, c_names, entries, taken_names
from .flags import all_finite, domain_flag, erange_comment
from .signatures import Param


class ExoAssembly:
    """What the functions of an exosystem design share: the design, its signals, the config,
    the C names, the sampled update and its certified limit."""

    def __init__(self, design, config) -> None:
        self.design = design
        self.sig = signals(design)
        self.config = config
        self.method = config.method
        self.names = c_names(design)
        self.taken = taken_names(design, self.names)
        self.update = observer_update(design, self.method.name)
        self.limit, self.limit_why = step_limit(design, self.method)
        self.S, self.q, self.m = self.sig.nz, self.sig.q, self.sig.m
        self.name = design.system.name

    def builder(self, locals_: bool = True) -> Builder:
        return Builder(self.design, self.names, {}, locals_=locals_)

    def emit(self, b: Builder, outputs, taken=frozenset()):
        """``b``'s outputs as one block, its temporaries off the taken names and ``taken``."""
        cfg = self.config
        return emit(b.dag, outputs, [], self.taken | taken, inline_limit=cfg.inline_limit,
                    expressions=EXPRESSIONS, width=cfg.comment_width)

    def symbols(self, b: Builder, xs, z=None, u=None, w_hat=None, prev=None, dt=None) -> dict:
        """The DAG's nodes of the model's symbols and of the update's (x_k, dt)."""
        system = self.design.system
        names = {**b.params, **b.refs, **dict(zip(system.states, xs))}
        for syms, nodes in ((self.sig.z, z), (self.sig.inputs, u),
                            (self.sig.w_hat_symbols, w_hat), (self.update.previous, prev)):
            if nodes is not None:
                names.update(zip(syms, nodes))
        if dt is not None:
            names[self.update.dt] = dt
        return names


def _u_leaves(ex: ExoAssembly, b: Builder, step: bool) -> list[int]:
    """The input over the interval: the state's (dobc_step) or the caller's u_prev."""
    if step:
        return [b.leaf(f"s->u[{k}]") for k in range(ex.m)]
    if not ex.sig.vector:
        return [b.leaf("u_prev")]
    return [b.leaf(f"u_prev[{k}]") for k in range(ex.m)]


def _basic(e) -> sp.Basic:
    """A design's entry as a sympy object: a plain int or float of a matrix built in Python
    becomes a sympy number (the entries are the design's, never text: no sympify)."""
    if isinstance(e, sp.Basic):
        return e
    if isinstance(e, int):
        return sp.Integer(e)
    if isinstance(e, float):
        return sp.Float(e)
    raise TypeError(f"not a sympy expression: {type(e).__name__}")


def _update_block(ex: ExoAssembly, step: bool):
    """The first block of a sample: p_x = K φ(x) and xi_new (euler, rk4) or gen and xi
    (lowpass), with the lines after it that finish xi_new."""
    b = ex.builder()
    d = b.dag
    xs = b.states()
    prev = b.states("s->x", local=False)
    z = [b.leaf(f"s->z[{i}]") for i in range(ex.S)]
    names = ex.symbols(b, xs, z=z, u=_u_leaves(ex, b, step), prev=prev, dt=b.leaf("dt"))
    node = lambda e: d.from_sympy(_basic(e), names)  # noqa: E731
    px = [node(e) for e in ex.sig.p]
    outs = entries("p_x", px, "p(x) = K phi(x) at the new sample")
    upd, S = ex.update, ex.S
    if ex.method.kind == LOWPASS:
        rows = [[node(upd.exponent[i, j]) for j in range(S + 1)] for i in range(S + 1)]
        outs += entries("gen", rows, "G = [[(A - K D(x_prev) C) dt, K (phi(x) - phi(x_prev) - dt "
                                     "L_(f+g1 u) phi(x_prev))], [0, 0]]")
        outs += entries("xi", [node(e) for e in upd.xi],
                        "xi_hat at the previous sample: z + K phi(x_prev)")
        after = [f"    {ex.name}_expm(gen);",
                 *comment("    ", "the exact zero-order hold: [xi_new; 1] = e^G [xi; 1]"),
                 f"    for (int i = 0; i < {ex.name}_NS; ++i) {{",
                 f"        xi_new[i] = gen[i][{ex.name}_NS];",
                 f"        for (int j = 0; j < {ex.name}_NS; ++j) {{",
                 "            xi_new[i] += gen[i][j]*xi[j];", "        }", "    }"]
    else:
        text = ("euler with e^(A dt) exact: xi_new = e^(A dt) xi + K (phi(x) - phi(x_prev) - "
                "dt L_(f+g1 u) phi(x_prev) - D(x_prev) C Gamma_A xi)" if ex.method.name == "euler"
                else f"{ex.method.title} on z_dot, x linear between the samples, u held; "
                     "xi_new = z_new + p(x)")
        outs += entries("xi_new", [d.add(node(zn), p) for zn, p in zip(upd.z_next, px)], text)
        after = []
    return ex.emit(b, outs), after


def _c_row(ex: ExoAssembly, k: int) -> str:
    """(C xi_new)[k] as C text (C is constant)."""
    terms = [(j, c) for j, c in enumerate(ex.design.exosystem.exo.C.row(k)) if c != 0]
    parts = [f"xi_new[{j}]" if c == 1 else f"{c_number(float(c))}*xi_new[{j}]" for j, c in terms]
    return " + ".join(parts) or "0.0"


def _law_block(ex: ExoAssembly, before: list[str]):
    """dobc_step's u_new = alpha(x, r) + beta(x) w_new (clamped), printed after the lines
    ``before`` (its temporaries off theirs)."""
    b = ex.builder(locals_=False)
    xs = b.states(local=False)
    names = ex.symbols(b, xs, w_hat=[b.leaf(f"w_new[{k}]") for k in range(ex.q)])
    law = saturated(ex.design.system, ex.sig.control)
    return ex.emit(b, entries("u_new", [b.dag.from_sympy(e, names) for e in law],
                              "u = alpha(x, r) + beta(x) w_hat"),
                   frozenset(re.findall(r"\bconst double (\w+) =", "\n".join(before))))


def _stores(ex: ExoAssembly, step: bool) -> list[str]:
    """The state and the outputs, once every new value is known to be finite."""
    nx = len(ex.design.system.states)
    out = [f"    s->z[{i}] = z_new[{i}];" for i in range(ex.S)]
    out += [f"    s->x[{i}] = x[{i}];" for i in range(nx)]
    if step:
        out += [f"    s->u[{k}] = u_new[{k}];" for k in range(ex.m)]
        out += [f"    {'u' if ex.sig.vector else '*u'}{f'[{k}]' if ex.sig.vector else ''} = "
                f"u_new[{k}];" for k in range(ex.m)]
    out += [f"    {'w_hat' if ex.sig.vector else '*w_hat'}{f'[{k}]' if ex.sig.vector else ''} = "
            f"w_new[{k}];" for k in range(ex.q)]
    return out + [f"    xi_hat[{i}] = xi_new[{i}];" for i in range(ex.S)]


def _flags(ex: ExoAssembly, step: bool, text) -> tuple[list[str], list[str], int]:
    """(prologue, epilogue, comparisons): EINPUT on x and u_prev or r, WSTEP at the certified
    limit, then WSAT and WDOMAIN."""
    system, name = ex.design.system, ex.name
    width = ex.config.flag_comment_width
    values = [f"x[{i}]" for i in range(len(system.states))]
    if step:
        values += [f"r[{i}]" for i in range(len(system.references))]
    else:
        values += ([f"u_prev[{k}]" for k in range(ex.m)] if ex.sig.vector else ["u_prev"])
    pro = comment("", f"{name}_EINPUT: a NaN or an infinity in x or {'r' if step else 'u_prev'}; "
                      "nothing is computed or changed", width)
    lines, _ = all_finite(values, f"return {name}_EINPUT;")
    pro += lines
    var = ex.limit is not None
    if var:
        title = "euler (e^(A dt) exact)" if ex.method.name == "euler" else ex.method.title
        pro += comment("", f"{name}_WSTEP: {title} on the exosystem observer is "
                           f"certified to contract for dt < {c_number(ex.limit)} s only: "
                           f"{ex.limit_why}", width)
        pro.append(f"int flags = dt >= {c_number(ex.limit)} ? {name}_WSTEP : 0;")
    applied = ([f"u[{k}]" for k in range(ex.m)] if ex.sig.vector else ["*u"]) if step else []
    epi, cmp = domain_flag(ex.design, text, width, var, fabs_symmetric=True, applied=applied)
    return pro, epi, cmp + len(values) + int(var)


def sampled_function(ex: ExoAssembly, step: bool) -> CFunction:
    """observer_update (``step`` False) or dobc_step: the update block, e^G (lowpass), z_new,
    w_new, the law (dobc_step), one finite check of every new value, the stores, the flags."""
    name, S, q, m = ex.name, ex.S, ex.q, ex.m
    blk, after = _update_block(ex, step)
    decl = [f"    double p_x[{name}_NS];", f"    double xi_new[{name}_NS];",
            f"    double z_new[{name}_NS];", f"    double w_new[{name}_NW];"]
    if ex.method.kind == LOWPASS:
        decl += [f"    double gen[{name}_NE][{name}_NE];", f"    double xi[{name}_NS];"]
    body = decl + blk.lines + after
    body += [f"    z_new[{i}] = xi_new[{i}] - p_x[{i}];" for i in range(S)]
    body += comment("    ", "w_hat = C xi_hat")
    body += [f"    w_new[{k}] = {_c_row(ex, k)};" for k in range(q)]
    ops = blk.ops + S + (S * (2 * S + 1) + ExpmOps.fixed(S) if ex.method.kind == LOWPASS else 0)
    held = [f"z_new[{i}]" for i in range(S)] + [f"w_new[{k}]" for k in range(q)]
    if step:
        law = _law_block(ex, body)
        body += [f"    double u_new[{name}_NU];"] + law.lines
        ops += law.ops
        held += [f"u_new[{k}]" for k in range(m)]
    check, check_ops = all_finite(held, f"return {name}_ERANGE;")
    body += erange_comment(_Named(ex)) + ["    " + line for line in check] + _stores(ex, step)
    pro, epi, cmp = _flags(ex, step, blk.text)
    return CFunction(body, ops + check_ops, pro, epi, cmp)


class _Named:
    """The two attributes :func:`.flags.erange_comment` reads."""

    def __init__(self, ex: ExoAssembly) -> None:
        self.design, self.config = ex.design, ex.config


class ExpmOps:
    """The arithmetic of ``NAME_expm`` at its largest degree, without its squarings (each adds
    2·NS·NE² operations): an upper bound, the degree follows |G/2^s|_1."""

    DEGREE = 18

    @classmethod
    def fixed(cls, S: int) -> int:
        n = S + 1
        return 3 * n * n + 3 * cls.DEGREE + cls.DEGREE * (2 * S * n * n + S * n + 1)


def _loop(ne: str, rows: str, inner: list[str]) -> list[str]:
    """``for i < rows, for j < ne: inner`` at the indent of a function body."""
    return [f"    for (int i = 0; i < {rows}; ++i) {{", f"        for (int j = 0; j < {ne}; ++j) {{",
            *(f"            {line}" for line in inner), "        }", "    }"]


def _product(ne: str, ns: str, a: str, b: str, store: str, k_loop: str | None = None) -> list[str]:
    """w = a·b over the first NS rows (the last row of G, X and T is fixed), then t = w."""
    body = [f"for (int i = 0; i < {ns}; ++i) {{", f"    for (int j = 0; j < {ne}; ++j) {{",
            "        double acc = 0.0;", f"        for (int l = 0; l < {ne}; ++l) {{",
            f"            acc += {a}[i][l]*{b}[l][j];", "        }", f"        w[i][j] = {store};",
            "    }", "}", f"for (int i = 0; i < {ns}; ++i) {{",
            f"    for (int j = 0; j < {ne}; ++j) {{", "        t[i][j] = w[i][j];", "    }", "}"]
    return [f"    for ({k_loop}) {{"] + [f"        {line}" for line in body] + ["    }"]


def expm_function(name: str, S: int) -> dict:
    """The row of the static ``NAME_expm`` in the .c's function list (the template prints it
    like the others): e^G of a G whose last row is zero, by scaling and squaring.  With
    ν = |G/2^s|_1 ≤ 1/2 the Taylor polynomial of degree N leaves at most
    Σ_(k>N) ν^k/k! ≤ 2 ν^(N+1)/(N+1)! (ν/(N+2) ≤ 1/2), so N is the smallest degree with that
    below 2^-53 (at most 14 at ν = 1/2; 18 caps it); the last rows of X, T and e^G are e_S."""
    ne, ns = f"{name}_NE", f"{name}_NS"
    d = ExpmOps.DEGREE
    body = [
        f"    double x[{ne}][{ne}], t[{ne}][{ne}], w[{ne}][{ne}];",
        "    double norm = 0.0;",
        "    int s = 0;",
        "    /* |G|_1, the largest column sum */",
        f"    for (int j = 0; j < {ne}; ++j) {{",
        "        double col = 0.0;",
        f"        for (int i = 0; i < {ne}; ++i) {{",
        "            col += fabs(g[i][j]);", "        }",
        "        norm = col > norm ? col : norm;", "    }",
        "    /* s with |G/2^s|_1 <= 1/2: norm = f 2^e, f in [0.5, 1), so s = e + 1 (an infinite",
        "       norm keeps s = 0: frexp's exponent of an infinity is unspecified; the result is",
        "       then not finite, which the caller's range check reports) */",
        "    if (norm > 0.5 && norm < HUGE_VAL) {", "        (void)frexp(norm, &s);", "        s += 1;", "    }",
        "    /* 1/k, k = 1 ... 18: no division below */",
        f"    static const double inv[{d + 1}] = {{0.0, "
        + ", ".join(c_number(1.0 / k) for k in range(1, d + 1)) + "};",
        "    const double scale = ldexp(1.0, -s);    /* a power of 2: exact products */",
        "    const double nu = norm*scale;",
        f"    /* the degree n: the smallest with 2 nu^(n+1)/(n+1)! <= 2^-53 (at most {d}) */",
        "    int n = 1;",
        "    double term = nu;",
        f"    while (n < {d} && 2.0*term*nu*inv[n + 1] > 0x1p-53) {{",
        "        term *= nu*inv[n + 1];", "        n += 1;", "    }",
        *_loop(ne, ne, ["x[i][j] = g[i][j]*scale;",
                        "t[i][j] = (i == j ? 1.0 : 0.0) + x[i][j]*inv[n];"]),
        "    /* Horner: T = I + X T/k for k = n - 1, ..., 1 */",
        *_product(ne, ns, "x", "t", "(i == j ? 1.0 : 0.0) + inv[k]*acc",
                  "int k = n - 1; k >= 1; --k"),
        "    /* undo the scaling: e^G = (e^(G/2^s))^(2^s) */",
        *_product(ne, ns, "t", "t", "acc", "int k = 0; k < s; ++k"),
        *_loop(ne, ne, ["g[i][j] = t[i][j];"]),
    ]
    return {"name": f"{name}_expm", "key": "expm",
            "signature": f"static void {name}_expm(double g[{ne}][{ne}])",
            "doc": (f"g = e^g for a g whose last row is zero, by scaling and squaring (a Taylor "
                    f"polynomial of degree at most {d} at |g/2^s|_1 <= 1/2, exact to double "
                    f"precision; ops at degree {d}, each squaring adds 2*{ns}*{ne}^2)"),
            "ops": ExpmOps.fixed(S), "comparisons": 0, "prologue": [], "body": body,
            "epilogue": [], "cse": "graph"}


def init_function(ex: ExoAssembly) -> CFunction:
    """z = −K φ(x0) so that ξ̂ = ŵ = 0; x0 kept as the previous sample, u = 0."""
    b = ex.builder()
    xs = b.states("x0")
    names = ex.symbols(b, xs)
    px = [b.dag.from_sympy(_basic(e), names) for e in ex.sig.p]
    outs = entries("s->z", [b.dag.scale(p, -1.0) for p in px],
                   "xi_hat = z + K phi(x0) = 0: z = -K phi(x0)")
    outs += entries("s->x", xs, "the previous sample")
    if ex.design.control is not None:
        outs += entries("s->u", [b.dag.const(0.0)] * ex.m, "the input over the first interval")
    blk = ex.emit(b, outs)
    return CFunction(blk.lines, blk.ops)


def piece_functions(ex: ExoAssembly) -> dict[str, CFunction]:
    """observer_rhs (ż, S entries), disturbance_estimate (ŵ = C (z + K φ)) and control."""
    vec = ex.sig.vector
    out = {}
    b = ex.builder()
    xs = b.states()
    u = ([b.leaf(f"u[{k}]") for k in range(ex.m)] if vec else [b.leaf("u")])
    names = ex.symbols(b, xs, z=[b.leaf(f"z[{i}]") for i in range(ex.S)], u=u)
    blk = ex.emit(b, entries("z_dot", [b.dag.from_sympy(e, names) for e in ex.sig.z_dot],
                             "z_dot = A xi_hat - K (D(x) C xi_hat + L_(f+g1 u) phi(x)), "
                             "xi_hat = z + K phi(x)"))
    out["observer_rhs"] = CFunction(blk.lines, blk.ops)
    b = ex.builder()
    xs = b.states()
    names = ex.symbols(b, xs, z=[b.leaf(f"z[{i}]") for i in range(ex.S)])
    w = [b.dag.from_sympy(e, names) for e in ex.sig.w_hat]
    text = "w_hat = C (z + K phi(x))"
    blk = ex.emit(b, entries("w_hat", w, text) if vec else [Output("return {};", w[0], text)])
    out["disturbance_estimate"] = CFunction(blk.lines, blk.ops)
    if ex.design.control is not None:
        b = ex.builder()
        xs = b.states()
        wl = [b.leaf(f"w_hat[{k}]") for k in range(ex.q)] if vec else [b.leaf("w_hat")]
        names = ex.symbols(b, xs, w_hat=wl)
        law = [b.dag.from_sympy(e, names) for e in saturated(ex.design.system, ex.sig.control)]
        text = "u = alpha(x, r) + beta(x) w_hat"
        blk = ex.emit(b, entries("u", law, text) if vec else [Output("return {};", law[0], text)])
        out["control"] = CFunction(blk.lines, blk.ops)
    return out


def exo_specs(specs: dict, name: str) -> dict:
    """Today's function specs with z and z_dot of ``NAME_NS`` entries and ξ̂ written out by the
    sampled functions (after w_hat)."""
    ns = f"{name}_NS"
    xi = Param("xi_hat", "double", "out: the exosystem state's estimate xi_hat = z + K phi(x)",
               size=ns)
    z = Param("z", "const double", "the observer state z", size=ns)
    z_dot = Param("z_dot", "double", "out: dz/dt", size=ns)
    swap = {"z": z, "z_dot": z_dot}
    out = {}
    for key, spec in specs.items():
        params = tuple(swap.get(p.name, p) for p in spec.params)
        if key in ("observer_update", "dobc_step"):
            params += (xi,)
        doc = tuple(line.replace(" of eq. (3)", "").replace(", eq. (3)", "")
                    .replace(" (eq. 8)", "").replace(", eq. (8)", "") for line in spec.header_doc)
        out[key] = dataclasses.replace(spec, params=params, header_doc=doc, wrap=100,
                                       doc=spec.doc.replace(", eqs. (3) and (6)", "")
                                       .replace(", eq. (3)", "").replace(", eq. (8)", "")
                                       .replace("then eq. (8)", "then the law"))
    return out


__all__ = ["ExoAssembly", "expm_function", "exo_specs", "init_function",
           "piece_functions", "sampled_function"]
