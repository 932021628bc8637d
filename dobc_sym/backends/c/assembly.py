"""The DOBC's functions as straight-line C: the pieces of eqs. (3) and (8), the return flags,
and the choice between the graph-only and the sympy.cse variant of each function.

The sampled functions (``init``, ``observer_update``, ``dobc_step``) are built by the builder of
the discretization's kind (:mod:`.steps`), from the :class:`Assembly` of one variant.
"""
from __future__ import annotations

import re
from fractions import Fraction
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import sympy as sp

from ...cnames import MATH_H, RESERVED, c_identifiers
from ...codegen.cprint import Named, Output, c_number, comment, emit
from ...codegen.ir import Dag, NotAffine
from ...design import discrete
from ...errors import TranslationError
from ...symbolic.graph import Graph
from ...symbolic.internal import design_spellings
from .config import CConfig
from .signatures import function_specs

#: the return values of the int functions: the negative ones are errors (nothing changed), the
#: others warning bits
RETURN_CODES = {"EDT": -1, "EINPUT": -2, "ERANGE": -3, "WDOMAIN": 1, "WSTEP": 2}

#: names the generated functions use for their own parameters and locals
#: (``stageN`` for each stage of the longest Runge-Kutta tableau)
FIXED_NAMES = frozenset("""s p x x0 r z z_dot u u_prev dt w_hat z_new u_new w_est p_x
flags lam phi_x n_x n_bar neg_q decay decay_m1 ratio gain drift_sum innovation drift_0
drift_u""".split()) | frozenset(
    f"stage{i + 1}" for i in range(max(len(m.tableau.c) for m in discrete.DISCRETIZATIONS.values()
                                       if m.tableau is not None)))
FIXED_NAMES = FIXED_NAMES | frozenset("neg_" + n for n in FIXED_NAMES)

#: calls the sampled functions print as C expressions (``{i}``: argument i).  ``cached_decay``
#: and ``cached_ratio`` of b = -p0 n_bar dt are the locals ``decay`` = exp(b) and ``ratio`` =
#: expm1(b)/b that the lowpass step sets before (:data:`~.steps.POLE_BLOCK`): b is their
#: argument so that they are printed after it
EXPRESSIONS = {"cached_decay": "decay", "cached_ratio": "ratio"}

ZDOT_COMMENT = "eq. (3): z_dot = -l(x) g2(x) (z + p(x)) - l(x) (f(x) + g1(x) u)"
LAM_COMMENT = ("|p0 n(x)| at this sample: the error of eq. (10) decays at this rate; "
               "dt times it is checked against the step's stability limit")


@dataclass
class CNames:
    """C names of the model's symbols: struct fields and function locals."""
    fields: dict          # parameter Symbol (and p0) -> struct field
    locals: dict          # Symbol -> local variable name in the generated functions
    renamed: list         # (model name, C field) for parameters whose names C or C++ reserves


#: the locals, arrays and loop counters the functions of a vector design declare besides
#: :data:`FIXED_NAMES` (its solve, its local arrays of new values, its loops)
VECTOR_NAMES = frozenset("""sys w_new z_new u_new phi_new n_new lie0_new lieu_new rate_z_new
rate_0_new rate_u_new drift_0_new drift_u_new piv row col k i j f acc swap w0""".split())


def is_vector(design) -> bool:
    """The shape of ``design``'s C: arrays of NAME_NU inputs and NAME_NW estimates (a vector
    model, #14), or the scalar's single values."""
    return bool(getattr(design.system, "is_vector", False))


def generated_names(name: str, vector: bool = False) -> frozenset[str]:
    """Every identifier the C target declares for the model ``name``: its macros (sizes, return
    codes, the include guard), its types and its functions (a ``vector`` model's also the sizes
    NU and NW)."""
    macros = ("NX", "NR", *(("NU", "NW") if vector else ()), *RETURN_CODES)
    specs = function_specs(name, 1, True, "", vector=vector)
    return frozenset({f"{name}_{m}" for m in macros} | {f"{name}_params", f"{name}_state"}
                     | {spec.c_name for spec in specs.values()} | {f"{name.upper()}_DOBC_H"})


def fixed_names(vector: bool) -> frozenset[str]:
    """The generated functions' own parameters and locals, for the shape ``vector``."""
    return FIXED_NAMES | VECTOR_NAMES if vector else FIXED_NAMES


def taken_names(design, names: "CNames") -> frozenset[str]:
    """What the printer may not name a temporary: C's and the generated names, <math.h>, the
    functions' own names and the model's locals."""
    vector = is_vector(design)
    return (RESERVED | generated_names(design.system.name, vector) | MATH_H
            | fixed_names(vector) | frozenset(names.locals.values()))


def c_names(design) -> CNames:
    """The C names of the model's symbols (every shape), through
    :func:`~dobc_sym.cnames.c_identifiers`: the fields of the parameter vector
    (``design.param_symbols``: the model's parameters, then p0 or P0's entries) avoid C and C++
    keywords, object-like macros and the generated names; locals also <math.h>, the functions'
    own names and the temporaries ``tN``.  The FMU names its parameters' fields by this too."""
    vector = is_vector(design)
    return symbol_names(design, design.param_symbols,
                        generated_names(design.system.name, vector), fixed_names(vector))


def param_fields(design) -> list[str]:
    """The fields of ``NAME_params`` in order (the parameter vector's): what the FMU sets."""
    fields = c_names(design).fields
    return [fields[sym] for sym in design.param_symbols]


def symbol_names(design, params: Sequence, generated: frozenset, fixed: frozenset) -> CNames:
    """The fields of ``params`` and the locals of the states, references and ``params``, by
    object: each symbol under its printed spelling first (p0 is ``p0_`` in a model with a
    parameter ``p0``, :func:`~dobc_sym.symbolic.internal.spellings`), then through
    :func:`~dobc_sym.cnames.c_identifiers`, which keeps them off ``fixed``, the generated
    functions' own parameters and locals."""
    system = design.system
    spelled = design_spellings(design)
    label = lambda sym: spelled.get(sym, sym.name)  # noqa: E731
    by_name = c_identifiers([label(sym) for sym in params], RESERVED | generated)
    fields = {sym: by_name[label(sym)] for sym in params}
    renamed = [(label(sym), f) for sym, f in fields.items() if f != label(sym)]
    symbols = (*system.states, *system.references, *params)
    by_name = c_identifiers([label(sym) for sym in symbols],
                            RESERVED | generated | MATH_H | fixed, pattern=r"t[0-9]+")
    return CNames(fields=fields, locals={sym: by_name[label(sym)] for sym in symbols},
                  renamed=renamed)


class Builder:
    """The DAG of one function, for every shape: the model's symbols as leaves (the parameters
    and p0 or P0's entries, ``design.param_symbols``), the derivation's expressions
    instantiated at given values of the state, z, u and ŵ (a vector design's as sequences of
    nodes, its expressions one per key ``z_dot.0``, ``n.0.1``, ...).

    With ``replacements`` (from sympy.cse) the expressions contain the cse symbols, resolved in
    order at each instantiation.  Without ``locals_`` the leaves are read in place (a block
    printed after another one).
    """

    def __init__(self, design, names: CNames, exprs: Mapping[str, sp.Expr],
                 replacements: Sequence = (), locals_: bool = True) -> None:
        self.design = design
        self.names = names
        self.exprs = exprs
        self.replacements = list(replacements)
        self.dag = Dag()
        system = design.system
        nx, nr = len(system.states), len(system.references)
        self.params = {sym: self.dag.leaf(f"p->{names.fields[sym]}",
                                          names.locals[sym] if locals_ else None, nx + nr + i)
                       for i, sym in enumerate(design.param_symbols)}
        self.refs = {sym: self.dag.leaf(f"r[{i}]", names.locals[sym] if locals_ else None,
                                        nx + i)
                     for i, sym in enumerate(system.references)}

    def states(self, array: str = "x", local: bool = True) -> list[int]:
        """The state vector read from the C array ``array`` (into locals if ``local``)."""
        return [self.dag.leaf(f"{array}[{i}]", self.names.locals[x] if local else None, i)
                for i, x in enumerate(self.design.system.states)]

    def leaf(self, cexpr: str) -> int:
        return self.dag.leaf(cexpr)

    def instantiate(self, key: str, xs: Sequence[int], z=None, u=None, w_hat=None) -> int:
        """The expression ``key`` of the derivation at the state ``xs`` (and z, u, ŵ: one
        node each for a scalar design, a sequence for a vector one)."""
        d = self.design
        system = d.system
        names = dict(self.params)
        names.update(self.refs)
        names.update(zip(system.states, xs))
        vector = is_vector(d)
        for syms, nodes in ((d.z_symbol, z), (system.inputs, u), (d.w_hat_symbol, w_hat)):
            if nodes is not None:
                names.update(zip(syms, nodes) if vector else
                             [(syms[0] if isinstance(syms, tuple) else syms, nodes)])
        expr = self.exprs[key]
        if self.replacements:
            needed = expr.free_symbols
            for sym, e in reversed(self.replacements):  # only the replacements this one uses
                if sym in needed:
                    needed |= e.free_symbols
            for sym, e in self.replacements:
                if sym in needed:
                    names[sym] = self.dag.from_sympy(e, names)
        return self.dag.from_sympy(expr, names)

    def vector(self, key: str, count: int, xs, **kw) -> list[int]:
        """The entries ``key.0`` ... of a vector design's expression ``key`` at ``xs``."""
        return [self.instantiate(f"{key}.{i}", xs, **kw) for i in range(count)]

    def split(self, root: int, variable: int) -> tuple[int, int]:
        """(part free of ``variable``, its coefficient): the observer is affine in z and u."""
        try:
            return self.dag.split(root, variable)
        except NotAffine as e:
            reason = f" ({e.reason})" if e.reason else ""
            raise TranslationError(f"the observer is not affine in the input{reason}: the C "
                                  "backend cannot split it") from None

    def lam(self, xs: Sequence[int]) -> int:
        """|p0 n(x)|: the rate the error of eq. (10) decays at, at the sample ``xs``."""
        d = self.dag
        return d.call("fabs", [d.times(self.params[self.design.p0_symbol],
                                       self.instantiate("n", xs))])


def expression_table(design, method) -> dict:
    """The derivation's expressions the functions are built from, by key."""
    exprs = {"z_dot": design.z_dot, "w_hat": design.w_hat, "p": design.p, "n": design.n}
    if method.kind == discrete.LOWPASS:
        exprs["phi"] = design.output_derivative
        exprs["drift"] = design.drift_derivative
    if design.control is not None:
        exprs["control"] = design.control
    return exprs


@dataclass
class CFunction:
    """One generated function: its body (lines) and its operation count; for the int
    functions also the return-flag code before (``prologue``) and after (``epilogue``) the body,
    whose arithmetic is included in ``ops`` and whose comparisons are ``comparisons``."""
    body: list
    ops: int
    prologue: list = field(default_factory=list)
    epilogue: list = field(default_factory=list)
    comparisons: int = 0


def sampled(asm, init, step) -> dict[str, CFunction]:
    """``init(asm)``, then ``step(asm, False)`` as observer_update and, with a controller,
    ``step(asm, True)`` as dobc_step."""
    out = {"init": init(asm), "observer_update": step(asm, False)}
    if asm.design.control is not None:
        out["dobc_step"] = step(asm, True)
    return out


def at_fraction(b: Builder, previous: list[int], new: list[int], c: Fraction) -> list[int]:
    """x(t_prev + c·dt), x linear between the samples (the midpoint printed as 0.5*(a + b))."""
    d = b.dag
    if c == 0:
        return previous
    if c == 1:
        return new
    if c == Fraction(1, 2):
        return [d.scale(d.add(a, n), 0.5) for a, n in zip(previous, new)]
    return [d.lin([(a, float(1 - c)), (n, float(c))]) for a, n in zip(previous, new)]


def domain_box(design) -> list[tuple[int, sp.Symbol, float, float]]:
    """(index, state, lower, upper) for each state with [domain] bounds, in state order."""
    system = design.system
    dom = system.domain or {}
    return [(i, x, float(dom[x][0]), float(dom[x][1]))
            for i, x in enumerate(system.states) if x in dom]


class Assembly:
    """What the functions of one variant share: the design, the config, the C names, the
    expressions (after sympy.cse in variant 1) and the names the printer may not take."""

    def __init__(self, design, config: CConfig, names: CNames, use_cse: bool) -> None:
        self.design = design
        self.config = config
        self.method = config.method
        self.names = names
        exprs = expression_table(design, self.method)
        self.replacements: list = []
        if use_cse:
            keys = list(exprs)
            symbols = sp.numbered_symbols("_cse", real=True)
            self.replacements, reduced = sp.cse([exprs[k] for k in keys], symbols=symbols)
            exprs = dict(zip(keys, reduced))
        self.exprs = exprs
        self.taken = taken_names(design, names)

    def builder(self) -> Builder:
        """A fresh DAG for one function."""
        return Builder(self.design, self.names, self.exprs, self.replacements)

    def inputs(self, step: bool) -> list[str]:
        """The caller's values an int function checks first: x, and r (dobc_step) or u_prev."""
        xs = [f"x[{i}]" for i in range(len(self.design.system.states))]
        if not step:
            return [*xs, "u_prev"]
        return [*xs, *(f"r[{i}]" for i in range(len(self.design.system.references)))]

    def function(self, b: Builder, outputs: list[Output], named: Sequence[Named] = (),
                 flags: bool = False, inputs: Sequence[str] = ()) -> CFunction:
        """The printed function of ``b``'s outputs; with ``flags`` the return-flag code, which
        checks ``inputs`` first and the new values before they are stored."""
        cfg = self.config
        blk = emit(b.dag, outputs, list(named), self.taken, inline_limit=cfg.inline_limit,
                   expressions=EXPRESSIONS, width=cfg.comment_width, hold=flags)
        check_store_order(blk.lines)
        if not flags:
            return CFunction(blk.lines, blk.ops)
        name = self.design.system.name
        pro = comment("", f"{name}_EINPUT: a NaN or an infinity in {_listed(inputs)}; nothing "
                          "is computed or changed", cfg.flag_comment_width)
        pro += condition([f"!isfinite({v})" for v in inputs], f"return {name}_EINPUT;")
        check = comment("    ", f"{name}_ERANGE: a new value is not finite (a dt so large "
                               "that the update overflows, or an x where the formulas are "
                               "not finite); nothing is stored", cfg.comment_width)
        check += ["    " + line for line in condition([f"!isfinite({v})" for v in blk.held],
                                                      f"return {name}_ERANGE;", 88)]
        more, epi, ops, cmp = flag_code(self.design, self.method, blk.text,
                                        cfg.flag_comment_width)
        body = blk.lines[:blk.stores] + check + blk.lines[blk.stores:]
        return CFunction(body, blk.ops + ops, pro + more, epi,
                         cmp + len(inputs) + len(blk.held))

    def pieces(self) -> dict[str, CFunction]:
        """observer_rhs, disturbance_estimate and control: eqs. (3), (6) and (8) as they are."""
        out = {}
        b = self.builder()
        xs = b.states()
        zd = b.instantiate("z_dot", xs, z=b.leaf("z[0]"), u=b.leaf("u"))
        out["observer_rhs"] = self.function(b, [Output("z_dot[0] = {};", zd, ZDOT_COMMENT)])
        b = self.builder()
        xs = b.states()
        w = b.instantiate("w_hat", xs, z=b.leaf("z[0]"))
        out["disturbance_estimate"] = self.function(b, [
            Output("return {};", w, "eq. (3): w_hat = z + p(x), p(x) = p0 L_f^(rho-1) h(x) (6)")])
        if self.design.control is not None:
            b = self.builder()
            xs = b.states()
            uc = b.instantiate("control", xs, w_hat=b.leaf("w_hat"))
            out["control"] = self.function(b, [Output(
                "return {};", uc, f"eq. (8): u = alpha(x, r) + beta(x) w_hat; "
                                  f"{beta_text(self.design)}")])
        return out


def beta_text(design) -> str:
    """What beta is and where it comes from: ``beta (matched): g1·g0 = g2 (eq. 11): beta = -g0
    (Theorem 3)``, from the derivation's ``beta_kind`` and ``beta_reason``."""
    return f"beta ({design.beta_kind}): {design.beta_reason}"


def _listed(items: Sequence[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def condition(conds: Sequence[str], then: str, width: int = 92) -> list[str]:
    """``if (c1 || c2 || ...) { then }``, the conditions wrapped at ``width`` columns."""
    line = "if (" + conds[0]
    lines = []
    for cond in conds[1:]:
        if len(line) + len(cond) + 4 > width:
            lines.append(line + " ||")
            line = "    " + cond
        else:
            line += " || " + cond
    return [*lines, line + ") {", f"    {then}", "}"]


def flag_code(design, method, text: Mapping[str, str], width: int) -> tuple[list, list, int, int]:
    """The return flags of an int function: (prologue, epilogue, operations, comparisons).

    ``NAME_WSTEP`` for a method with a step limit when dt·|p0 n(x)| reaches it at the samples
    the step uses (the previous one, kept in ``s->lam``, and the new one if a stage is there);
    ``NAME_WDOMAIN`` when x is outside the [domain] box (x is finite here).  The prologue
    runs before the body, while ``s`` still holds the previous sample.  ``text`` holds the C
    text of the body's named values (``lam``, ``x[i]``).
    """
    name = design.system.name
    pro: list[str] = []
    epi: list[str] = []
    ops = comparisons = 0
    var = False
    if method.step_limit is not None:
        lim = c_number(method.step_limit)
        at_new = method.tableau is not None and method.tableau.uses_new_sample
        where = ("the previous one, its |p0 n| kept in s->lam, and the new one, checked below"
                 if at_new else "the previous one, its |p0 n| kept in s->lam")
        pro += comment("", f"{name}_WSTEP: {method.title} on eq. (3) is stable only for dt "
                           f"|p0 n(x)| < {lim} at the samples it uses ({where})", width)
        pro.append(f"int flags = dt*s->lam >= {lim} ? {name}_WSTEP : 0;")
        ops += 1
        comparisons += 1
        var = True
        if at_new:
            epi += comment("", f"{name}_WSTEP at the new sample, the last stage's", width)
            epi += [f"if (dt*{text['lam']} >= {lim}) {{", f"    flags |= {name}_WSTEP;", "}"]
            ops += 1
            comparisons += 1
    epi_domain, cmp_domain = domain_flag(design, text, width, var)
    return pro, epi + epi_domain, ops, comparisons + cmp_domain


def domain_flag(design, text: Mapping[str, str], width: int, var: bool,
                fabs_symmetric: bool = False) -> tuple[list[str], int]:
    """The end of an int function, for every shape: ``NAME_WDOMAIN`` when x is outside the
    [domain] box (``text`` maps ``x[i]`` to the local holding it), OR-ed into ``flags`` if
    ``var`` (a WSTEP test declared it) or returned, then the return; and its comparisons.
    With ``fabs_symmetric`` a box [-c, c] is tested as ``!(fabs(v) <= c)``, one comparison
    (the same test: fabs is exact)."""
    name = design.system.name
    epi: list[str] = []
    cmp = 0
    box = domain_box(design)
    if box:
        conds = []
        for i, _x, lo, hi in box:
            v = text.get(f"x[{i}]", f"x[{i}]")
            if fabs_symmetric and lo == -hi:
                conds.append(f"!(fabs({v}) <= {c_number(hi)})")
                cmp += 1
            else:
                conds.append(f"!({v} >= {c_number(lo)} && {v} <= {c_number(hi)})")
                cmp += 2
        where = ", ".join(f"{x.name} in [{c_number(lo)}, {c_number(hi)}]" for _, x, lo, hi in box)
        epi += comment("", f"{name}_WDOMAIN: x outside the model's [domain] box ({where}); the "
                           "results above are computed and stored all the same", width)
        epi += condition(conds, f"flags |= {name}_WDOMAIN;" if var
                         else f"return {name}_WDOMAIN;")
    epi.append("return flags;" if var else "return 0;")
    return epi, cmp


_STORE = re.compile(r"^\s*s->(\w+)(?:\[\d+\])? = (.*);$")


def check_store_order(lines: Sequence[str]) -> None:
    """No statement reads a field of s after an earlier statement of the block stored it (the
    previous sample's values must be read before they are overwritten)."""
    written: set[str] = set()
    for line in lines:
        code = re.sub(r"/\*.*?\*/", "", line)
        m = _STORE.match(code)
        rhs = m.group(2) if m else code
        for f in re.findall(r"s->(\w+)", rhs):
            if f in written:
                raise AssertionError(f"generated code reads s->{f} after storing it: {line}")
        if m:
            written.add(m.group(1))


def small(design, config: CConfig) -> bool:
    """Whether every expression is small enough for sympy.cse to be tried."""
    g = Graph()
    return all(g.tree_ops(e) <= config.cse_tree_limit
               for e in expression_table(design, config.method).values())
