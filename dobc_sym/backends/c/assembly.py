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
from ...codegen.cprint import Named, Output, comment, emit
from ...codegen.ir import Dag, NotAffine
from ...design import discrete
from ...design.discrete import vector_step_limit
from ...errors import TranslationError
from ...model.controller import saturated
from ...symbolic.graph import Graph
from ...symbolic.internal import design_spellings
from .config import CConfig
from .flags import (all_finite, array_input_check, array_inputs, condition, erange_comment,
                    finite_arrays, flag_code, input_tests, limit_flags)
from .signatures import function_specs

#: the return values of the int functions: the negative ones are errors (nothing changed), the
#: others warning bits
RETURN_CODES = {"EDT": -1, "EINPUT": -2, "ERANGE": -3, "WDOMAIN": 1, "WSTEP": 2, "WSAT": 4}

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
#: expm1(b)/b that the lowpass step sets before (:data:`~.lowpass.POLE_BLOCK`): b is their
#: argument so that they are printed after it
EXPRESSIONS = {"cached_decay": "decay", "cached_ratio": "ratio"}

ZDOT_COMMENT = "eq. (3): z_dot = -l(x) g2(x) (z + p(x)) - l(x) (f(x) + g1(x) u)"
U_COMMENT = "eq. (8): u = alpha(x, r) + beta(x) w_hat"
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


#: an exosystem observer's own locals and parameters (#22, :mod:`.exo`) besides the vector ones
EXO_NAMES = frozenset("xi_hat xi xi_new gen".split())


def is_vector(design) -> bool:
    """The shape of ``design``'s C: arrays of NAME_NU inputs and NAME_NW estimates (a vector
    model, #14), or the scalar's single values."""
    return bool(design.system.is_vector)


def generated_names(name: str, vector: bool = False, exo: bool = False) -> frozenset[str]:
    """Every identifier the C target declares for the model ``name``: its macros (sizes, return
    codes, the include guard), its types and its functions (a ``vector`` model's also the sizes
    NU and NW, an ``exo`` design's also NU, NW, NS, NE and its NAME_expm)."""
    macros = ("NX", "NR", *(("NU", "NW") if vector or exo else ()),
              *(("NS", "NE", "expm") if exo else ()), *RETURN_CODES)
    specs = function_specs(name, 1, True, "", vector=vector)
    return frozenset({f"{name}_{m}" for m in macros} | {f"{name}_params", f"{name}_state"}
                     | {spec.c_name for spec in specs.values()} | {f"{name.upper()}_DOBC_H"})


def fixed_names(vector: bool, exo: bool = False) -> frozenset[str]:
    """The generated functions' own parameters and locals, for the shape ``vector`` (``exo``:
    also :data:`EXO_NAMES`)."""
    return FIXED_NAMES | (VECTOR_NAMES | EXO_NAMES if exo else VECTOR_NAMES if vector else set())


def taken_names(design, names: "CNames") -> frozenset[str]:
    """What the printer may not name a temporary: C's and the generated names, <math.h>, the
    functions' own names and the model's locals."""
    vector, exo = is_vector(design), design.exosystem is not None
    return (RESERVED | generated_names(design.system.name, vector, exo) | MATH_H
            | fixed_names(vector, exo) | frozenset(names.locals.values()))


def c_names(design) -> CNames:
    """The C names of the model's symbols (every shape), through
    :func:`~dobc_sym.cnames.c_identifiers`: the fields of the parameter vector
    (``design.param_symbols``: the model's parameters, then p0 or P0's entries) avoid C and C++
    keywords, object-like macros and the generated names; locals also <math.h>, the functions'
    own names and the temporaries ``tN``.  The FMU names its parameters' fields by this too."""
    vector, exo = is_vector(design), design.exosystem is not None
    return symbol_names(design, design.param_symbols,
                        generated_names(design.system.name, vector, exo), fixed_names(vector, exo))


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

    def matrix(self, key: str, size: int, xs) -> list[list[int]]:
        """The rows of a vector design's size×size matrix ``key`` (``key.i.j``) at ``xs``."""
        return [[self.instantiate(f"{key}.{i}.{j}", xs) for j in range(size)]
                for i in range(size)]

    def gain(self) -> list[list[int]]:
        """The rows of a vector design's observer gain P0, its entries' leaves."""
        p0 = self.design.p0_symbol
        return [[self.params[p0[i, j]] for j in range(p0.cols)] for i in range(p0.rows)]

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
    """The derivation's expressions the functions are built from, by key (a vector design's
    one per key, matrices row by row: ``z_dot.0``, ``n.0.1``, ...)."""
    if is_vector(design):
        return _vector_table(design)
    exprs = {"z_dot": design.z_dot, "w_hat": design.w_hat, "p": design.p, "n": design.n}
    if method.kind == discrete.LOWPASS:
        exprs["phi"] = design.output_derivative
        exprs["drift"] = design.drift_derivative
    if design.control is not None:     # the applied input: clamped to any actuator limits
        exprs["control"] = saturated(design.system, (design.control,))[0]
    return exprs


def _vector_table(design) -> dict:
    """Every expression the functions of a vector design use, one per key."""
    q = len(design.z_symbol)
    exprs = {}
    for key, seq in (("z_dot", design.z_dot), ("w_hat", design.w_hat), ("p", design.p),
                     ("phi", design.output_derivative), ("lie", design.drift_derivative)):
        exprs.update({f"{key}.{i}": e for i, e in enumerate(seq)})
    exprs.update({f"n.{i}.{j}": design.n[i, j] for i in range(q) for j in range(q)})
    if design.control is not None:
        exprs.update({f"control.{k}": e
                      for k, e in enumerate(saturated(design.system, design.control))})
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


def entries(target: str, values: Sequence, comment: str | None = None) -> list[Output]:
    """``target[i] = value`` for each entry of ``values`` in order (``target[i][j]`` for a
    list of rows), with ``comment`` above the first: a vector design's array stores."""
    if values and isinstance(values[0], (list, tuple)):
        cells = [(f"[{i}][{j}]", e) for i, row in enumerate(values) for j, e in enumerate(row)]
    else:
        cells = [(f"[{i}]", e) for i, e in enumerate(values)]
    return [Output(f"{target}{index} = {{}};", e, None if k else comment)
            for k, (index, e) in enumerate(cells)]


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


class Assembly:
    """What the functions of one variant share, for every shape: the design, the config, the C
    names, the expressions (after sympy.cse in variant 1; a vector design has the graph variant
    only), the names the printer may not take, and the shape's data (q estimates, m inputs, nx
    states; a vector design's constant step limit, :func:`~dobc_sym.design.discrete.vector_step_limit`)."""

    def __init__(self, design, config: CConfig, names: CNames, use_cse: bool = False) -> None:
        self.design = design
        self.config = config
        self.method = config.method
        self.names = names
        self.vector = is_vector(design)
        self.q = len(design.z_symbol) if self.vector else 1
        self.m = len(design.system.inputs)
        self.nx = len(design.system.states)
        exprs = expression_table(design, self.method)
        self.replacements: list = []
        if use_cse:
            keys = list(exprs)
            symbols = sp.numbered_symbols("_cse", real=True)
            self.replacements, reduced = sp.cse([exprs[k] for k in keys], symbols=symbols)
            exprs = dict(zip(keys, reduced))
        self.exprs = exprs
        self.taken = taken_names(design, names)
        self.limit = vector_step_limit(design, self.method) if self.vector else None

    def builder(self, locals_: bool = True) -> Builder:
        """A fresh DAG for one function (without ``locals_`` its leaves are read in place)."""
        return Builder(self.design, self.names, self.exprs, self.replacements, locals_=locals_)

    def emit(self, b: Builder, outputs: list[Output], named=(), taken=frozenset(),
             hold: bool = False):
        """``b``'s outputs printed as one block, off the taken names and ``taken``."""
        cfg = self.config
        return emit(b.dag, outputs, list(named), self.taken | taken,
                    inline_limit=cfg.inline_limit, expressions=EXPRESSIONS,
                    width=cfg.comment_width, hold=hold)
    def inputs(self, step: bool) -> list[str]:
        """The caller's values an int function checks first: x, and r (dobc_step) or u_prev."""
        xs = [f"x[{i}]" for i in range(len(self.design.system.states))]
        if not step:
            return [*xs, "u_prev"]
        return [*xs, *(f"r[{i}]" for i in range(len(self.design.system.references)))]

    def function(self, b: Builder, outputs: list[Output], named: Sequence[Named] = (),
                 flags: bool = False, inputs: Sequence[str] = (), step: bool = False
                 ) -> CFunction:
        """The printed function of ``b``'s outputs; with ``flags`` the return-flag code, which
        checks ``inputs`` first and the new values before they are stored (and, for dobc_step
        (``step``), whether the stored input is at an actuator limit)."""
        cfg = self.config
        blk = self.emit(b, outputs, named, hold=flags)
        check_store_order(blk.lines)
        if not flags:
            return CFunction(blk.lines, blk.ops)
        tests = input_tests(self.design, blk, inputs, cfg.flag_comment_width, cfg.comment_width,
                            all_in_one=False)
        check = erange_comment(self) + ["    " + line for line in condition(
            [f"!isfinite({v})" for v in blk.finite], tests.then, 88)]
        more, epi, ops, cmp = flag_code(self.design, self.method, blk.text,
                                        cfg.flag_comment_width, self.applied(step),
                                        tests.box_first)
        body = blk.lines[:blk.stores] + check + blk.lines[blk.stores:]
        return CFunction(body, blk.ops + ops + tests.ops, tests.prologue + more, epi,
                         cmp + tests.comparisons + len(blk.finite))

    def applied(self, step: bool) -> list[str]:
        """The C lvalues dobc_step stores the applied inputs in (none for observer_update)."""
        if not step:
            return []
        return [f"u[{k}]" for k in range(self.m)] if self.vector else ["*u"]

    def sampled(self, block, step: bool, before: list[str], after: list[str],
                extra_ops: int = 0, arrays=()) -> CFunction:
        """An int function of a vector design: the input check, the block's lines, ``before``
        (the solve), the finite check of ``arrays``, ``after`` (the stores), the flags."""
        pro, in_ops = array_input_check(self, step)
        fpro, epi, cmp = limit_flags(self, block.text, self.applied(step))
        body = block.lines + before + finite_arrays(self, arrays) + after
        return CFunction(body, block.ops + extra_ops + in_ops, pro + fpro, epi, cmp + 1)

    def held(self, block, step: bool, label: str | None = None) -> CFunction:
        """An int function of a vector design's block printed with ``hold``: the input check,
        the block's values, one check that every held value is finite (of those that imply the
        rest, ``block.finite``; its body begins with ``label``, if given), the stores, the flags."""
        tests = input_tests(self.design, block, array_inputs(self, step),
                            self.config.flag_comment_width, self.config.comment_width,
                            all_in_one=True)
        fpro, epi, cmp = limit_flags(self, block.text, self.applied(step), tests.box_first)
        lines, ops = all_finite(block.finite, [f"{label}:;", *tests.then] if label else tests.then)
        check = erange_comment(self) + ["    " + line for line in lines]
        body = block.lines[:block.stores] + check + block.lines[block.stores:]
        return CFunction(body, block.ops + tests.ops + ops, tests.prologue + fpro, epi,
                         cmp + tests.comparisons + 1)

    def drift(self, b: Builder, xs) -> tuple[list[int], list[list[int]]]:
        """A vector design's L_(f+g1 u) phi_j at ``xs`` split in the inputs: (drift_0[j],
        drift_u[j][k]); the observer is affine in u."""
        unknown = [b.dag.unknown(f"u{k}") for k in range(self.m)]
        free, coefs = [], []
        for j in range(self.q):
            root = b.instantiate(f"lie.{j}", xs, u=unknown)
            row = []
            for u in unknown:
                root, c = b.split(root, u)
                row.append(c)
            free.append(root)
            coefs.append(row)
        return free, coefs

    def input_leaves(self, b: Builder, step: bool) -> list[int]:
        """A vector design's input over the interval: s->u (dobc_step) or u_prev."""
        return [b.leaf(f"s->u[{k}]" if step else f"u_prev[{k}]") for k in range(self.m)]

    def pieces(self) -> dict[str, CFunction]:
        """observer_rhs, disturbance_estimate and (with a controller) control, as they are:
        eqs. (3), (6) and (8), a vector design's as arrays."""
        return self._array_pieces() if self.vector else self._scalar_pieces()

    def _scalar_pieces(self) -> dict[str, CFunction]:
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

    def _array_pieces(self) -> dict[str, CFunction]:
        sizes = {"q": self.q, "m": self.m, "z": self.q, "u": self.m, "w_hat": self.q}
        out = {}
        for key, array, size, expr, bound, text in ARRAY_PIECES:
            if key == "control" and self.design.control is None:
                continue
            b = self.builder()
            xs = b.states()
            args = {arg: [b.leaf(f"{c}[{i}]") for i in range(sizes[c])]
                    for arg, c in bound.items()}
            blk = self.emit(b, entries(array, b.vector(expr, sizes[size], xs, **args), text))
            out[key] = CFunction(blk.lines, blk.ops)
        return out


#: a vector design's pieces: (function, the array it writes, its size, what it evaluates with
#: which arrays of the caller bound, the comment); control only with a controller
ARRAY_PIECES = (
    ("observer_rhs", "z_dot", "q", "z_dot", {"z": "z", "u": "u"},
     "z_dot = -P0 D(x) (z + p(x)) - P0 L_(f+g1 u) L_f^(rho-1) h(x)"),
    ("disturbance_estimate", "w_hat", "q", "w_hat", {"z": "z"},
     "w_hat = z + p(x), p(x) = P0 L_f^(rho-1) h(x)"),
    ("control", "u", "m", "control", {"w_hat": "w_hat"}, "u = alpha(x, r) + beta(x) w_hat"),
)


def beta_text(design) -> str:
    """What beta is and where it comes from: ``beta (matched): g1·g0 = g2 (eq. 11): beta = -g0
    (Theorem 3)``, from the derivation's ``beta_kind`` and ``beta_reason``."""
    return f"beta ({design.beta_kind}): {design.beta_reason}"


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


def array_input_text(has_ctrl: bool) -> str:
    """The comment of a vector design's NAME_state field u."""
    return ("the inputs over the next interval: the last u of dobc_step, 0 after init"
            if has_ctrl else "the inputs the stored values assume: 0 (no controller)")
