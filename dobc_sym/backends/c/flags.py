"""The return flags of the int functions, for every shape: NAME_EINPUT on the caller's
values, NAME_ERANGE on the new values before they are stored, NAME_WSTEP past the step's
stability limit (dt·|p0 n(x)| at the samples for a scalar design, a constant certified limit
r·2λ0/ν² for a vector one), NAME_WDOMAIN outside the model's [domain] box and, with actuator
limits, NAME_WSAT when dobc_step's applied input is at one."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import sympy as sp

from ...codegen.cprint import c_number, comment
from ...model.controller import bounds


def domain_box(design) -> list[tuple[int, sp.Symbol, float, float]]:
    """(index, state, lower, upper) for each state with [domain] bounds, in state order."""
    system = design.system
    dom = system.domain or {}
    return [(i, x, float(dom[x][0]), float(dom[x][1]))
            for i, x in enumerate(system.states) if x in dom]


def listed(items: Sequence[str]) -> str:
    """``a``, ``a or b``, ``a, b or c``: the values an EINPUT comment names."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def condition(conds: Sequence[str], then, width: int = 92) -> list[str]:
    """``if (c1 || c2 || ...) { then }``, the conditions wrapped at ``width`` columns; ``then``
    is a line or a list of lines."""
    line = "if (" + conds[0]
    lines = []
    for cond in conds[1:]:
        if len(line) + len(cond) + 4 > width:
            lines.append(line + " ||")
            line = "    " + cond
        else:
            line += " || " + cond
    return [*lines, line + ") {", *_body(then), "}"]


def _body(then) -> list[str]:
    """The lines of an if's body: ``then`` (a line or a list of lines), indented."""
    return [f"    {line}" for line in ([then] if isinstance(then, str) else then)]


def flag_code(design, method, text: Mapping[str, str], width: int,
              applied: Sequence[str] = (), box_first: bool = False) -> tuple[list, list, int, int]:
    """The return flags of an int function: (prologue, epilogue, operations, comparisons).

    ``NAME_WSTEP`` for a method with a step limit when dt·|p0 n(x)| reaches it at the samples
    the step uses (the previous one, kept in ``s->lam``, and the new one if a stage is there);
    ``NAME_WDOMAIN`` when x is outside the [domain] box (x is finite here).  The prologue
    runs before the body, while ``s`` still holds the previous sample.  ``text`` holds the C
    text of the body's named values (``lam``, ``x[i]``).  With ``box_first`` the box was tested
    before (:func:`box_first`), which declared ``flags``.
    """
    name = design.system.name
    pro: list[str] = []
    epi: list[str] = []
    ops = comparisons = 0
    var = box_first
    if method.step_limit is not None:
        lim = c_number(method.step_limit)
        at_new = method.tableau is not None and method.tableau.uses_new_sample
        where = ("the previous one, its |p0 n| kept in s->lam, and the new one, checked below"
                 if at_new else "the previous one, its |p0 n| kept in s->lam")
        pro += comment("", f"{name}_WSTEP: {method.title} on eq. (3) is stable only for dt "
                           f"|p0 n(x)| < {lim} at the samples it uses ({where})", width)
        pro.append(f"{'flags |=' if var else 'int flags ='} dt*s->lam >= {lim} ? "
                   f"{name}_WSTEP : 0;")
        ops += 1
        comparisons += 1
        var = True
        if at_new:
            epi += comment("", f"{name}_WSTEP at the new sample, the last stage's", width)
            epi += [f"if (dt*{text['lam']} >= {lim}) {{", f"    flags |= {name}_WSTEP;", "}"]
            ops += 1
            comparisons += 1
    epi_domain, cmp_domain = domain_flag(design, text, width, var, fabs_symmetric=True,
                                         applied=applied, box=not box_first)
    return pro, epi + epi_domain, ops, comparisons + cmp_domain


def domain_flag(design, text: Mapping[str, str], width: int, var: bool,
                fabs_symmetric: bool = False, applied: Sequence[str] = (),
                box: bool = True) -> tuple[list[str], int]:
    """The end of an int function, for every shape: ``NAME_WSAT`` when an input just stored in
    ``applied`` (dobc_step's ``*u`` or ``u[k]``) is at an actuator limit, then ``NAME_WDOMAIN``
    when x is outside the [domain] box (``text`` maps ``x[i]`` to the local holding it), OR-ed
    into ``flags`` if ``var`` (a WSTEP test declared it) or returned, then the return; and its
    comparisons.  With ``fabs_symmetric`` a box [-c, c] is tested as ``!(fabs(v) <= c)``, one
    comparison (the same test: fabs is exact).  Without ``box`` the box was tested first
    (:func:`box_first`)."""
    name = design.system.name
    epi, cmp = saturation_flag(design, applied, width, var)
    var = var or bool(epi)
    conds, where, box_cmp = box_conditions(design, text, fabs_symmetric)
    if conds and box:
        epi += comment("", f"{name}_WDOMAIN: x outside the model's [domain] box ({where}); the "
                           "results above are computed and stored all the same", width)
        epi += condition(conds, f"flags |= {name}_WDOMAIN;" if var
                         else f"return {name}_WDOMAIN;")
        cmp += box_cmp
    epi.append("return flags;" if var else "return 0;")
    return epi, cmp


def box_conditions(design, text: Mapping[str, str],
                   fabs_symmetric: bool) -> tuple[list[str], str, int]:
    """The conditions that x is outside the [domain] box, one per state with bounds (``text``
    maps ``x[i]`` to its local), the box as the comments say it, and the comparisons."""
    conds, cmp = [], 0
    box = domain_box(design)
    for i, _x, lo, hi in box:
        v = text.get(f"x[{i}]", f"x[{i}]")
        if fabs_symmetric and lo == -hi:
            conds.append(f"!(fabs({v}) <= {c_number(hi)})")
            cmp += 1
        else:
            conds.append(f"!({v} >= {c_number(lo)} && {v} <= {c_number(hi)})")
            cmp += 2
    where = ", ".join(f"{x.name} in [{c_number(lo)}, {c_number(hi)}]" for _, x, lo, hi in box)
    return conds, where, cmp


def box_first(design, early: Sequence[str], width: int) -> tuple[list[str], list[str], int, int]:
    """NAME_WDOMAIN tested before any work, when some of the inputs tested there (``early``)
    are states with [domain] bounds: inside the box they are finite, so only outside it are
    they tested for NAME_EINPUT (one test less on the common path).  (lines, the inputs it
    tests, operations, comparisons); it declares ``flags``.  Nothing without such inputs."""
    boxed = {f"x[{i}]" for i, *_ in domain_box(design)}
    tested = [v for v in early if v in boxed]
    if not tested:
        return [], [], 0, 0
    name = design.system.name
    conds, where, cmp = box_conditions(design, {}, True)
    lines = comment("", f"{name}_WDOMAIN: x outside the model's [domain] box ({where}), tested "
                        "first (the results are computed and stored all the same); "
                        f"{name}_EINPUT outside it if {listed(tested)} holds a NaN or an "
                        "infinity (inside it they are finite; nothing is computed or changed)",
                    width)
    test, ops = all_finite(tested, f"return {name}_EINPUT;")
    return [*lines, "int flags = 0;", *condition(conds, [*test, f"flags = {name}_WDOMAIN;"])], \
        tested, ops, cmp + 1


def limits_text(system) -> str | None:
    """The actuator limits as the C's comments say them (``u in [-30, 30]``), None without."""
    def shown(v: float) -> str:
        return c_number(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    return ", ".join(f"{u.name} in [{shown(lo)}, {shown(hi)}]" for u, (lo, hi) in
                     zip(system.inputs, bounds(system))) or None


def saturation_flag(design, applied: Sequence[str], width: int,
                    var: bool) -> tuple[list[str], int]:
    """``NAME_WSAT`` when an applied input (the C lvalues ``applied``, one per input) is at its
    actuator limit u_min or u_max (the law asked for more: dobc_step clamped it, and the
    observer is fed the clamped value), OR-ed into ``flags`` (declared here unless ``var``);
    and its comparisons.  Nothing without limits."""
    system = design.system
    conds = []
    for v, (lo, hi) in zip(applied, bounds(system)):
        sides = [f"{v} > {c_number(lo)}"] if math.isfinite(lo) else []
        sides += [f"{v} < {c_number(hi)}"] if math.isfinite(hi) else []
        if sides:
            conds.append(f"!({' && '.join(sides)})")
    if not conds:
        return [], 0
    name = system.name
    lines = comment("", f"{name}_WSAT: the input applied is at an actuator limit ("
                        f"{limits_text(system)}): the law was clamped, and the observer is fed "
                        "the applied value", width)
    if not var:
        lines.append("int flags = 0;")
    lines += condition(conds, f"flags |= {name}_WSAT;")
    return lines, sum(c.count("&&") + 1 for c in conds)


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
    return [*lines, line + ") {", *_body(then), "}"], 2 * len(values) - 1


def folded(block, inputs: Sequence[str]) -> list[str]:
    """The caller's values among ``inputs`` that the finite test of ``block``'s held values
    (NAME_ERANGE) tests as well, so that they need no test before the work: a NaN or an
    infinity in one makes a held value one (``block.covers``), and only + - * and numerators
    read it (not ``block.weak``: no libm call sees it, which could set errno, and no
    denominator, which 1/inf would make 0).  They are tested where that test fails, to return
    NAME_EINPUT rather than NAME_ERANGE: the same return values, and still nothing stored."""
    return [v for v in inputs if v in block.covers and v not in block.weak]


def input_check(name: str, inputs: Sequence[str], skip: Sequence[str], width: int,
                all_in_one: bool) -> tuple[list[str], int, int]:
    """NAME_EINPUT on the caller's ``inputs`` but those tested elsewhere (``skip``: late,
    :func:`folded`, or with the box, :func:`box_first`), before any work: (lines, operations,
    comparisons); one test of all (:func:`all_finite`) with ``all_in_one``, else one isfinite
    each."""
    first = [v for v in inputs if v not in skip]
    if not first:
        return [], 0, 0
    pro = comment("", f"{name}_EINPUT: a NaN or an infinity in {listed(first)}; nothing is "
                      "computed or changed", width)
    if all_in_one:
        lines, ops = all_finite(first, f"return {name}_EINPUT;")
        return pro + lines, ops, 1
    return pro + condition([f"!isfinite({v})" for v in first], f"return {name}_EINPUT;"), 0, \
        len(first)


def erange_then(name: str, late: Sequence[str], width: int,
                all_in_one: bool) -> tuple[list[str], int, int]:
    """The body of the NAME_ERANGE test of the new values, its operations and comparisons:
    NAME_EINPUT if one of the inputs tested ``late`` (:func:`folded`) is not finite (one test of
    all with ``all_in_one``, as :func:`input_check`), else NAME_ERANGE."""
    if not late:
        return [f"return {name}_ERANGE;"], 0, 0
    lines = comment("", f"{name}_EINPUT if the cause is a NaN or an infinity in {listed(late)} "
                        "(tested here, not first: only sums, differences and products read "
                        "them, so a new value is not finite then either)", width - 8)
    if all_in_one:
        test, ops = all_finite(late, f"return {name}_EINPUT;")
        return [*lines, *test, f"return {name}_ERANGE;"], ops, 1
    test = condition([f"!isfinite({v})" for v in late], f"return {name}_EINPUT;", width - 12)
    return [*lines, *test, f"return {name}_ERANGE;"], 0, len(late)


@dataclass
class InputTests:
    """How an int function tests the caller's values (:func:`input_tests`)."""
    prologue: list      # before any work: the box first (if it tests some), NAME_EINPUT on the rest
    then: list          # the body of the NAME_ERANGE test of the new values
    ops: int
    comparisons: int
    box_first: bool     # the prologue tested the box and declared ``flags``


def input_tests(design, block, inputs: Sequence[str], width: int, comment_width: int,
                all_in_one: bool) -> InputTests:
    """The tests of the caller's ``inputs`` of an int function whose new values are ``block``'s
    held ones: those the NAME_ERANGE test tests as well (:func:`folded`) there, the states the
    [domain] box bounds with the box, first (:func:`box_first`), the rest before any work
    (:func:`input_check`)."""
    name = design.system.name
    late = folded(block, inputs)
    box, boxed, box_ops, box_cmp = box_first(design, [v for v in inputs if v not in late], width)
    pro, in_ops, in_cmp = input_check(name, inputs, late + boxed, width, all_in_one)
    then, late_ops, late_cmp = erange_then(name, late, comment_width, all_in_one)
    return InputTests(box + pro, then, box_ops + in_ops + late_ops, box_cmp + in_cmp + late_cmp,
                      bool(box))


#: the calls of the function table's C expressions and of libm that never set errno
_NO_ERRNO = frozenset({"isnan", "isfinite", "fmin", "fmax", "fabs"})


def _defined(lines: Sequence[str], local: str) -> int | None:
    """The index of the line that ends the statement declaring ``local``, if any."""
    start = next((i for i, line in enumerate(lines)
                  if line.lstrip().startswith(f"const double {local} = ")), None)
    if start is None:
        return None
    return next(i for i in range(start, len(lines)) if lines[i].endswith(";"))


def _early_point(block) -> int | None:
    """Where :func:`first_tested_early` tests the first held value: after the statement that
    computes it, when the second is computed after that, some of ``block.finite`` is left for
    the test where the stores begin, and no call between there and the stores could set errno
    (the early return skips it, where the test below returned after it)."""
    held, finite = block.held or [], block.finite or []
    if len(held) < 2 or not [v for v in finite if v != held[0]]:
        return None
    end, second = _defined(block.lines, held[0]), _defined(block.lines, held[1])
    if end is None or second is None or not end < second < block.stores:
        return None
    later = "\n".join(block.lines[end + 1:block.stores])
    if set(re.findall(r"\b([A-Za-z_]\w*)\(", later)) - _NO_ERRNO:
        return None
    return end + 1


#: the label of the body of the NAME_ERANGE test that :func:`held_split`'s first test jumps to
#: (labels are a name space of their own in C: no model name can clash with it)
NONFINITE = "nonfinite"


def held_split(asm, block, step: bool):
    """``asm.held`` (:class:`~dobc_sym.backends.c.assembly.Assembly`) of ``block``, with its
    NAME_ERANGE test split in two: one of the first held value (the first entry of the first
    array stored: s->w_hat[0], s->z[0]) as soon as it is computed, before the second, which
    jumps to the body of the other, of the rest of ``block.finite`` where the stores begin
    (:func:`_early_point`; else the one test).  The same return values: the first value is one
    of ``block.finite`` (then tested once, there) or a NaN or an infinity in it makes one of
    those one, and both run the same body (which reads only the caller's values).
    Why: the entries of a vector update (row i of P0 times the same vectors) are the same
    operations on other data, which a straight-line vectorizer (gcc's at -O2 since gcc 12)
    packs into 2-wide registers whose shuffles cost more than they save here
    (bench/vector_c.py); it packs the values of one basic block only, and the test puts the
    first entry and the second in two."""
    at = _early_point(block)
    if at is None:
        return asm.held(block, step)
    first = block.held[0]
    # isnan(v - v), not !isfinite(v) (the same test): gcc moved the latter above the libm
    # calls, where every value it reads is spilled across them (measured slower)
    lines = comment("    ", f"{asm.design.system.name}_ERANGE as below, tested as soon as "
                           f"{first} is computed (a NaN or an infinity in it makes a value "
                           "tested below one too)", asm.config.comment_width)
    lines += ["    " + line for line in condition([f"isnan({first} - {first})"],
                                                  f"goto {NONFINITE};")]
    split = replace(block, lines=block.lines[:at] + lines + block.lines[at:],
                    stores=block.stores + len(lines),
                    finite=[v for v in block.finite if v != first])
    fn = asm.held(split, step, label=NONFINITE)
    fn.ops += 1
    fn.comparisons += 1
    return fn


def array_inputs(asm, step: bool) -> list[str]:
    """The caller's values an int function of a vector design tests: x, and u_prev
    (observer_update) or r (dobc_step)."""
    values = [f"x[{i}]" for i in range(asm.nx)]
    if step:
        return values + [f"r[{i}]" for i in range(len(asm.design.system.references))]
    return values + [f"u_prev[{k}]" for k in range(asm.m)]


def array_input_check(asm, step: bool) -> tuple[list[str], int]:
    """NAME_EINPUT on x and u_prev (observer_update) or r (dobc_step) of a vector design, one
    test for all (:func:`all_finite`)."""
    system = asm.design.system
    name = system.name
    pro = comment("", f"{name}_EINPUT: a NaN or an infinity in x or "
                      f"{'r' if step else 'u_prev'}; nothing is computed or changed",
                  asm.config.flag_comment_width)
    lines, ops = all_finite(array_inputs(asm, step), f"return {name}_EINPUT;")
    return pro + lines, ops


def erange_comment(asm) -> list[str]:
    """The comment of the NAME_ERANGE test of the new values."""
    return comment("    ", f"{asm.design.system.name}_ERANGE: a new value is not finite (a dt so "
                           "large that the update overflows, or an x where the formulas are "
                           "not finite); nothing is stored", asm.config.comment_width)


def finite_arrays(asm, arrays: Sequence[tuple[str, str]]) -> list[str]:
    """NAME_ERANGE unless every entry of the local ``arrays`` ((name, size macro or ``A*B``
    for a matrix)) is finite."""
    name = asm.design.system.name
    lines = erange_comment(asm)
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


def limit_flags(asm, text, applied: Sequence[str] = (),
                box_first: bool = False) -> tuple[list[str], list[str], int]:
    """(prologue, epilogue, comparisons) of NAME_WSTEP against the vector observer's constant
    certified limit (``asm.limit``) and NAME_WDOMAIN; ``text`` maps ``x[i]`` to the local that
    holds it; with ``box_first`` the box was tested before (:func:`box_first`)."""
    name = asm.design.system.name
    width = asm.config.flag_comment_width
    method = asm.method
    pro = []
    cmp = 0
    var = box_first
    if asm.limit is not None:
        lim = c_number(asm.limit)
        r = c_number(method.disc_radius)
        pro += comment("", f"{name}_WSTEP: {method.title} on the vector observer "
                           f"contracts for dt < {r}*2*lambda0/nu^2 = {lim} s (lambda0, nu: "
                           "the certified bounds of P0 D(x) over the domain, for the model "
                           "file's P0)", width)
        pro.append(f"{'flags |=' if var else 'int flags ='} dt >= {lim} ? {name}_WSTEP : 0;")
        cmp += 1
        var = True
    epi, box_cmp = domain_flag(asm.design, text, width, var, fabs_symmetric=True,
                               applied=applied, box=not box_first)
    return pro, epi, cmp + box_cmp

