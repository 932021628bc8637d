"""The C functions of a vector design (#14): q disturbances, m inputs, the observer
ż = −P0 D(x) (z + p) − P0 L_(f+g1 u) φ, ŵ = z + p (:mod:`dobc_sym.design.vector`).

The expressions are the scalar target's machinery (:class:`~.assembly.Builder`, the DAG, the
printer) over a table flattened to one expression per key (``z_dot.0``, ``n.0.1``, ...); the
sampled functions follow the registry's vector updates (:mod:`dobc_sym.design.discrete`):

* ``lowpass``: each sample assembles the q×q system (I + dt·P0·D̄) ŵ = ŵ_prev + P0·(φ(x) −
  φ(x_prev) − dt·(L(x_prev) + L(x))/2) into stack arrays and solves it by Gaussian elimination
  with partial pivoting (:data:`SOLVE`); a zero or non-finite pivot returns NAME_ERANGE with
  nothing stored.  The state keeps ŵ, φ, D and L (split in the inputs) at the last sample.
* Runge-Kutta (euler, rk4): ż = −P0·(D(x)(z + p) + L_(f+g1 u) φ) with P0 kept outside; the
  state keeps z and, at the last sample and that z, rate_0 = D ŵ + L_f φ and drift_u = L_g1 φ,
  so stage 1 is −P0·(rate_0 + drift_u·u_applied) with the input applied over the interval;
  stages after the first evaluate ż at x interpolated linearly (only then is x kept).  NAME_WSTEP: dt at or past the certified limit r·2λ0/ν².

The new values are computed into locals and local arrays, checked finite, and only then stored.
"""
from __future__ import annotations

from typing import Sequence

from ...codegen.cprint import Output, c_number, comment, emit
from ...design.discrete import vector_step_limit
from .assembly import (EXPRESSIONS, CFunction, CNames, Builder, condition, domain_flag,
                       taken_names)

#: the q×q solve of the lowpass step, on ``sys`` and ``w_new`` (NW is replaced by the size
#: macro, ERANGE by the return code)
SOLVE = (
    "for (int k = 0; k < NW; ++k) {",
    "    int piv = k;",
    "    for (int row = k + 1; row < NW; ++row) {",
    "        if (fabs(sys[row][k]) > fabs(sys[piv][k])) {",
    "            piv = row;",
    "        }",
    "    }",
    "    if (!(fabs(sys[piv][k]) > 0.0 && isfinite(sys[piv][k]))) {",
    "        return ERANGE;",
    "    }",
    "    if (piv != k) {",
    "        for (int col = k; col < NW; ++col) {",
    "            const double swap = sys[k][col];",
    "            sys[k][col] = sys[piv][col];",
    "            sys[piv][col] = swap;",
    "        }",
    "        const double swap = w_new[k];",
    "        w_new[k] = w_new[piv];",
    "        w_new[piv] = swap;",
    "    }",
    "    for (int row = k + 1; row < NW; ++row) {",
    "        const double f = sys[row][k]/sys[k][k];",
    "        for (int col = k + 1; col < NW; ++col) {",
    "            sys[row][col] -= f*sys[k][col];",
    "        }",
    "        w_new[row] -= f*w_new[k];",
    "    }",
    "}",
    "for (int k = NW - 1; k >= 0; --k) {",
    "    double acc = w_new[k];",
    "    for (int col = k + 1; col < NW; ++col) {",
    "        acc -= sys[k][col]*w_new[col];",
    "    }",
    "    w_new[k] = acc/sys[k][k];",
    "}",
)


def solve_ops(q: int) -> int:
    """The arithmetic of :data:`SOLVE` for q unknowns (a division and 2 per multiply-subtract
    in the elimination, 2 per term and a division in the back substitution; fabs and the pivot
    comparisons not counted)."""
    elim = sum((q - k - 1) * (1 + 2 * (q - k - 1) + 2) for k in range(q))
    back = sum(2 * (q - k - 1) + 1 for k in range(q))
    return elim + back


def expression_table(design) -> dict:
    """Every expression the vector functions use, one per key (matrices row by row)."""
    q = len(design.z_symbol)
    exprs = {}
    for key, seq in (("z_dot", design.z_dot), ("w_hat", design.w_hat), ("p", design.p),
                     ("phi", design.output_derivative), ("lie", design.drift_derivative)):
        exprs.update({f"{key}.{i}": e for i, e in enumerate(seq)})
    exprs.update({f"n.{i}.{j}": design.n[i, j] for i in range(q) for j in range(q)})
    if design.control is not None:
        exprs.update({f"control.{k}": e for k, e in enumerate(design.control)})
    return exprs


class VectorAssembly:
    """What the functions of a vector design share (the graph variant only)."""

    def __init__(self, design, config, names: CNames) -> None:
        self.design = design
        self.config = config
        self.method = config.method
        self.names = names
        self.q = len(design.z_symbol)
        self.m = len(design.system.inputs)
        self.nx = len(design.system.states)
        self.exprs = expression_table(design)
        self.taken = taken_names(design, names)
        self.limit = vector_step_limit(design, self.method)

    def builder(self, locals_: bool = True) -> Builder:
        return Builder(self.design, self.names, self.exprs, locals_=locals_)

    def emit(self, b: Builder, outputs: list[Output], named=(), taken=frozenset(),
             hold: bool = False):
        cfg = self.config
        return emit(b.dag, outputs, list(named), self.taken | taken,
                    inline_limit=cfg.inline_limit, expressions=EXPRESSIONS,
                    width=cfg.comment_width, hold=hold)

    def macro(self, what: str) -> str:
        return f"{self.design.system.name}_{what}"

    def input_check(self, step: bool) -> list[str]:
        """NAME_EINPUT on x and u_prev (observer_update) or r (dobc_step)."""
        system = self.design.system
        cfg = self.config
        name = system.name
        pro = comment("", f"{name}_EINPUT: a NaN or an infinity in x or "
                          f"{'r' if step else 'u_prev'}; nothing is computed or changed",
                      cfg.flag_comment_width)
        values = [f"x[{i}]" for i in range(self.nx)]
        if step:
            values += [f"r[{i}]" for i in range(len(system.references))]
        else:
            values += [f"u_prev[{k}]" for k in range(self.m)]
        lines, ops = all_finite(values, f"return {name}_EINPUT;")
        return pro + lines, ops

    def finite_check(self, arrays: Sequence[tuple[str, str]]) -> list[str]:
        """NAME_ERANGE unless every entry of the local ``arrays`` ((name, size macro or
        ``A*B`` for a matrix)) is finite."""
        name = self.design.system.name
        lines = comment("    ", f"{name}_ERANGE: a new value is not finite (a dt so large that "
                               "the update overflows, or an x where the formulas are not "
                               "finite); nothing is stored", self.config.comment_width)
        for arr, size in arrays:
            if "*" in size:
                rows, cols = size.split("*")
                lines += [f"    for (int i = 0; i < {rows}; ++i) {{",
                          f"        for (int j = 0; j < {cols}; ++j) {{",
                          f"            if (!isfinite({arr}[i][j])) {{",
                          f"                return {name}_ERANGE;", "            }",
                          "        }", "    }"]
            else:
                lines += [f"    for (int i = 0; i < {size}; ++i) {{",
                          f"        if (!isfinite({arr}[i])) {{",
                          f"            return {name}_ERANGE;", "        }", "    }"]
        return lines

    def flags(self, text) -> tuple[list[str], list[str], int]:
        """(prologue, epilogue, comparisons) of NAME_WSTEP (a constant certified limit) and
        NAME_WDOMAIN; ``text`` maps ``x[i]`` to the local that holds it."""
        name = self.design.system.name
        width = self.config.flag_comment_width
        pro = []
        cmp = 0
        var = self.limit is not None
        if var:
            lim = c_number(self.limit)
            r = c_number(self.method.disc_radius)
            pro += comment("", f"{name}_WSTEP: {self.method.title} on the vector observer "
                               f"contracts for dt < {r}*2*lambda0/nu^2 = {lim} s (lambda0, nu: "
                               "the certified bounds of P0 D(x) over the domain, for the model "
                               "file's P0)", width)
            pro.append(f"int flags = dt >= {lim} ? {name}_WSTEP : 0;")
            cmp += 1
        epi, box_cmp = domain_flag(self.design, text, width, var, fabs_symmetric=True)
        return pro, epi, cmp + box_cmp

    def sampled(self, block, step: bool, before: list[str], after: list[str],
                extra_ops: int = 0, arrays=()) -> CFunction:
        """An int function: the input check, the block's lines, ``before`` (the solve), the
        finite check of ``arrays``, ``after`` (the stores), the flags."""
        pro, in_ops = self.input_check(step)
        fpro, epi, cmp = self.flags(block.text)
        body = block.lines + before + self.finite_check(arrays) + after
        return CFunction(body, block.ops + extra_ops + in_ops, pro + fpro, epi, cmp + 1)

    def held(self, block, step: bool) -> CFunction:
        """An int function of a block printed with ``hold``: the input check, the block's
        values, one check that every held value is finite, the stores, the flags."""
        name = self.design.system.name
        pro, in_ops = self.input_check(step)
        fpro, epi, cmp = self.flags(block.text)
        check = comment("    ", f"{name}_ERANGE: a new value is not finite (a dt so large that "
                               "the update overflows, or an x where the formulas are not "
                               "finite); nothing is stored", self.config.comment_width)
        lines, ops = all_finite(block.held, f"return {name}_ERANGE;")
        check += ["    " + line for line in lines]
        body = block.lines[:block.stores] + check + block.lines[block.stores:]
        return CFunction(body, block.ops + in_ops + ops, pro + fpro, epi, cmp + 2)


def all_finite(values: Sequence[str], then: str) -> tuple[list[str], int]:
    """``if (!isfinite((v1 - v1) + (v2 - v2) + ...)) { then }`` and its operations: one test
    for all of ``values``, exactly ``!isfinite(v1) || !isfinite(v2) || ...``: v - v is a zero
    for a finite v (in every rounding mode) and NaN for an infinity or a NaN, a sum of zeros is
    a zero and a NaN term makes the sum NaN (no term can overflow).  The sum is a balanced tree
    (its depth log2 of the count: measured faster than a chain, or than 0.0*v terms)."""
    if len(values) == 1:
        return condition([f"!isfinite({values[0]})"], then), 0
    terms = [f"({v} - {v})" for v in values]
    while len(terms) > 2:
        terms = [f"({terms[i]} + {terms[i + 1]})" if i + 1 < len(terms) else terms[i]
                 for i in range(0, len(terms), 2)]
    pieces = f"!isfinite({terms[0]} + {terms[1]})".split(" + ")
    lines, line = [], "if (" + pieces[0]
    for piece in pieces[1:]:
        if len(line) + len(piece) + 5 > 92:
            lines.append(line + " +")
            line = "        " + piece
        else:
            line += " + " + piece
    return [*lines, line + ") {", f"    {then}", "}"], 2 * len(values) - 1


def copy(dst: str, src: str, size: str, cols: str | None = None) -> list[str]:
    """``dst`` = ``src`` entry by entry (a loop; a matrix with ``cols``)."""
    if cols is None:
        return [f"    for (int i = 0; i < {size}; ++i) {{", f"        {dst}[i] = {src}[i];",
                "    }"]
    return [f"    for (int i = 0; i < {size}; ++i) {{",
            f"        for (int j = 0; j < {cols}; ++j) {{",
            f"            {dst}[i][j] = {src}[i][j];", "        }", "    }"]
