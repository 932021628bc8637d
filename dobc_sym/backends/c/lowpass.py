"""The sampled functions of the ``lowpass`` discretization, one strategy per shape
(:data:`.steps.BUILDERS`).

The scalar design, the exact pole: the state carries ŵ, φ = L_f^(ρ−1)h, n and D = L_(f+g1u)φ
(split in the input) at the previous sample, so a sample evaluates them at the new x only.

The vector design, the backward-Euler solve: each sample assembles the q×q system
(I + dt·P0·D̄) ŵ = ŵ_prev + P0·(φ(x) − φ(x_prev) − dt·(L(x_prev) + L(x))/2) into stack arrays
and solves it by Gaussian elimination with partial pivoting (:data:`SOLVE`); a zero or
non-finite pivot returns NAME_ERANGE with nothing stored.  The state keeps ŵ, φ, D and L (split
in the inputs) at the last sample.  The new values are computed into local arrays, checked
finite, and only then stored.
"""
from __future__ import annotations

import re
from typing import Sequence

from ...codegen.cprint import Named, Output, comment
from .assembly import (U_COMMENT, Assembly, Builder, CFunction, array_input_text,
                       check_store_order, entries, sampled)
from .flags import held_split
from .runge_kutta import calls_first

DRIFT_COMMENT = ("D = L_(f+g1 u) L_f^(rho-1) h at this sample, affine in the input: "
                 "D = drift_0 + drift_u*u")

LOWPASS_COMMENT = ("w_hat = a w_hat_prev + (1 - a) w_tilde: the model-inverse estimate "
                   "w_tilde = (phi(x) - phi(x_prev))/(n_bar dt) - (D(x_prev) + D(x))/(2 n_bar) "
                   "low-passed with the exact pole a of dw_hat/dt = p0 n (w - w_hat) "
                   "(eqs. 3, 5, 10); stable for every dt > 0")


# ============================================================================ the scalar design

def _drift_parts(b: Builder, xs: Sequence[int]) -> tuple[int, int]:
    """D = L_(f+g1 u) L_f^(rho-1) h at ``xs`` split in the input: (drift_0, drift_u)."""
    u = b.dag.unknown("u")
    return b.split(b.instantiate("drift", xs, u=u), u)


def _lowpass_init(asm: Assembly) -> CFunction:
    b = asm.builder()
    d = b.dag
    xs = b.states("x0")
    d0, du = _drift_parts(b, xs)
    return asm.function(b, [
        Output("s->w_hat = {};", d.const(0.0), "w_hat starts at 0"),
        Output("s->neg_q = {};", d.const(0.0), "the pole at -p0 n_bar dt = 0: a = 1, ratio = 1"),
        Output("s->decay = {};", d.const(1.0)),
        Output("s->ratio = {};", d.const(1.0)),
        Output("s->phi = {};", b.instantiate("phi", xs), "phi = L_f^(rho-1) h(x0)"),
        Output("s->n = {};", b.instantiate("n", xs), "n = L_g2 L_f^(rho-1) h(x0)"),
        Output("s->drift_0 = {};", d0, DRIFT_COMMENT),
        Output("s->drift_u = {};", du),
        Output("s->u = {};", d.const(0.0), "the input over the first interval"),
    ])


def _lowpass_step(asm: Assembly, step: bool) -> CFunction:
    """observer_update or dobc_step of the "lowpass" discretization
    (:func:`dobc_sym.design.discrete.observer_update`, method "lowpass"):

        n̄ = (n(x_prev) + n(x))/2,  a = exp(−p0·n̄·dt),
        ŵ = a·ŵ_prev + (1 − a)/(n̄·dt) · [φ(x) − φ(x_prev) − dt·(D(x_prev) + D(x))/2]

    with (1 − a)/(n̄·dt) = p0·expm1(−q)/(−q), q = p0·n̄·dt, which is p0 in the limit dt → 0:
    at dt = 0 z is unchanged, so ŵ changes only by p0·(φ(x) − φ(x_prev)) (0 at the start-up
    call with x = x0).
    """
    b = asm.builder()
    d = b.dag
    xs = b.states()
    dt = b.leaf("dt")
    p0 = b.params[asm.design.p0_symbol]
    u_in = b.leaf("s->u") if step else b.leaf("u_prev")
    phi = b.instantiate("phi", xs)
    n = b.instantiate("n", xs)
    d0, du = _drift_parts(b, xs)
    n_bar = d.scale(d.add(b.leaf("s->n"), n), 0.5)
    neg_q = d.mul([(p0, 1), (n_bar, 1), (dt, 1)], -1.0)
    decay = d.call("cached_decay", [neg_q])       # set by POLE_BLOCK, after neg_q
    gain = d.times(p0, d.call("cached_ratio", [neg_q]))
    if d.is_const(du, 0.0):     # the input does not reach phi's rate (rho < r): no u term
        drift_sum = d.add(b.leaf("s->drift_0"), d0)
    else:
        drift_sum = d.add(b.leaf("s->drift_0"), d0,
                          d.times(d.add(b.leaf("s->drift_u"), du), u_in))
    innovation = d.lin([(phi, 1.0), (b.leaf("s->phi"), -1.0), (d.times(dt, drift_sum), -0.5)])
    w_new = d.add(d.times(decay, b.leaf("s->w_hat")), d.times(gain, innovation))
    named = [
        Named("phi_x", phi, "phi = L_f^(rho-1) h at the new sample (p = p0 phi, eq. 6)"),
        Named("n_x", n, "n = L_g2 L_f^(rho-1) h at the new sample"),
        Named("neg_q", neg_q, "-p0 n_bar dt, n_bar = (n(x_prev) + n(x))/2"),
        Named("gain", gain, "(1 - a)/(n_bar dt) = p0 expm1(-q)/(-q), q = p0 n_bar dt "
                            "(p0 at dt = 0)"),
        Named("drift_sum", drift_sum, "D(x_prev) + D(x), D = L_(f+g1 u) L_f^(rho-1) h, "
                                      "the input held over the interval"),
        Named("w_est", w_new, LOWPASS_COMMENT),
    ]
    outputs = [Output("s->w_hat = {};", w_new),
               Output("s->neg_q = {};", neg_q, "the pole's argument and values, for the next "
                                               "interval"),
               Output("s->decay = {};", decay),
               Output("s->ratio = {};", d.call("cached_ratio", [neg_q])),
               Output("s->phi = {};", phi, "the new sample, for the next interval"),
               Output("s->n = {};", n),
               Output("s->drift_0 = {};", d0, DRIFT_COMMENT),
               Output("s->drift_u = {};", du)]
    if step:
        u_new = b.instantiate("control", xs, w_hat=w_new)
        named.append(Named("u_new", u_new, U_COMMENT))
        outputs += [Output("s->u = {};", u_new), Output("*u = {};", u_new)]
    outputs.append(Output("*w_hat = {};", w_new))
    return with_pole_block(asm.function(b, outputs, named, flags=True,
                                        inputs=asm.inputs(step), step=step))


#: the low-pass pole and gain, after the line that defines neg_q: kept from the previous
#: sample while -p0 n_bar dt is the same (a constant n and a fixed period), else computed.
#: ``!=`` is exact here: it differs from a bitwise comparison only for -0.0 against 0.0, which
#: give the same a and ratio, and for NaN, which is never stored (NAME_ERANGE).
POLE_BLOCK = (
    "the pole a = exp(-q) and ratio = expm1(-q)/(-q), q = p0 n_bar dt (1 at dt = 0): kept "
    "from the previous sample while -q is the same (a constant n and a fixed period), else "
    "from expm1, accurate for tiny dt, and a from it while a >= 1/2 (one libm call), else "
    "by exp",
    "double decay = s->decay;",
    "double ratio = s->ratio;",
    "if (neg_q != s->neg_q) {",
    "    const double decay_m1 = expm1(neg_q);",
    "    decay = neg_q > -0.6931471805599453 ? 1.0 + decay_m1 : exp(neg_q);",
    "    ratio = neg_q != 0.0 ? decay_m1/neg_q : 1.0;",
    "}",
)


#: the operations of POLE_BLOCK beyond the two calls on neg_q the DAG counts (decay, ratio):
#: expm1, as the discretization counted it before the cache
POLE_OPS = 1


def _code(line: str) -> str:
    """A C line without its comments: what declares or reads locals (``p->decay``, a model
    parameter named decay, is a struct field, never the local, and the lookbehind above skips
    it)."""
    return re.sub(r"/\*.*?\*/", "", line)


def with_pole_block(fn: CFunction) -> CFunction:
    """``fn`` with :data:`POLE_BLOCK` after the definition of neg_q (the DAG prints every use
    of ``decay`` and ``ratio`` after it: they are calls on neg_q)."""
    at = [i for i, line in enumerate(fn.body) if line.startswith("    const double neg_q = ")]
    if len(at) != 1 or any(re.search(r"(?<!->)\b(decay|ratio)\b", _code(line))
                           for line in fn.body[:at[0]]):
        raise AssertionError("the lowpass step does not define neg_q once before its pole")
    block = [line for text in POLE_BLOCK[:1] for line in comment("    ", text)]
    block += ["    " + line for line in POLE_BLOCK[1:]]
    body = fn.body[:at[0] + 1] + block + fn.body[at[0] + 1:]
    return CFunction(body, fn.ops + POLE_OPS, fn.prologue, fn.epilogue, fn.comparisons)


def scalar_functions(asm: Assembly) -> dict[str, CFunction]:
    """init, observer_update and dobc_step of the exact-pole low-pass on the scalar observer."""
    return sampled(asm, _lowpass_init, _lowpass_step)


def scalar_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
    """NAME_state of the low-pass: the registry's state and the pole's cache
    (:data:`POLE_CACHE`)."""
    u_text = ("the input over the next interval: the last u of dobc_step, 0 after init"
              if has_ctrl else "unused (no controller)")
    return [("w_hat", "double w_hat;", "w_hat at the last sample (eq. 3)"),
            ("neg_q", "double neg_q;", "-p0 n_bar dt of the last interval, and for it"),
            ("decay", "double decay;", "  the pole a = exp(-p0 n_bar dt) and"),
            ("ratio", "double ratio;", "  expm1(-p0 n_bar dt)/(-p0 n_bar dt) (a cache)"),
            ("phi", "double phi;",
             "phi = L_f^(rho-1) h at the last sample (p = p0 phi, eq. 6)"),
            ("n", "double n;", "n = L_g2 L_f^(rho-1) h at the last sample"),
            ("drift_0", "double drift_0;", "D = L_(f+g1 u) L_f^(rho-1) h at the last sample,"),
            ("drift_u", "double drift_u;", "  D = drift_0 + drift_u*u"),
            ("u", "double u;", u_text)]


#: what the scalar low-pass keeps beyond the registry's state: the pole's cache
POLE_CACHE = ("neg_q", "decay", "ratio")


# ============================================================================ the vector design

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


def copy(dst: str, src: str, size: str, cols: str | None = None) -> list[str]:
    """``dst`` = ``src`` entry by entry (a loop; a matrix with ``cols``)."""
    if cols is None:
        return [f"    for (int i = 0; i < {size}; ++i) {{", f"        {dst}[i] = {src}[i];",
                "    }"]
    return [f"    for (int i = 0; i < {size}; ++i) {{",
            f"        for (int j = 0; j < {cols}; ++j) {{",
            f"            {dst}[i][j] = {src}[i][j];", "        }", "    }"]


def vector_functions(asm: Assembly) -> dict[str, CFunction]:
    """The sampled functions of the vector low-pass (:data:`.steps.BUILDERS`)."""
    return sampled(asm, _vector_init, _vector_step)


#: observer_update's line for the vector low-pass (the registry's summary names the scalar pole)
VECTOR_SUMMARY = ("the backward-Euler low-pass (I + dt P0 D_bar) w_hat = w_hat_prev + "
                  "dt P0 D_bar w_tilde, stable for every dt > 0")


def vector_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
    """NAME_state of the vector low-pass: the registry's state, as arrays."""
    nw, nu = f"{name}_NW", f"{name}_NU"
    return [("w_hat", f"double w_hat[{nw}];", "w_hat at the last sample"),
            ("phi", f"double phi[{nw}];", "phi = L_f^(rho-1) h at the last sample"),
            ("n", f"double n[{nw}][{nw}];", "D(x) at the last sample"),
            ("drift_0", f"double drift_0[{nw}];",
             "L_(f+g1 u) phi at the last sample = drift_0 + drift_u u"),
            ("drift_u", f"double drift_u[{nw}][{nu}];", ""),
            ("u", f"double u[{nu}];", array_input_text(has_ctrl))]


def _decl(asm, arrays) -> list[str]:
    """The declarations of the local ``arrays`` ((name, size macros))."""
    name = asm.design.system.name
    out = []
    for arr, dims in arrays:
        out.append(f"    double {arr}" + "".join(f"[{name}_{dm}]" for dm in dims) + ";")
    return out


def _control_block(asm, w_leaves: str, first):
    """The law u = alpha + beta w_hat at the new sample, after the solve: its leaves are read
    in place and its temporaries avoid the names of the ``first`` block."""
    b = asm.builder(locals_=False)
    xs = b.states(local=False)
    w = [b.leaf(f"{w_leaves}[{i}]") for i in range(asm.q)]
    uc = b.vector("control", asm.m, xs, w_hat=w)
    declared = set(re.findall(r"\bconst double (\w+) =", "\n".join(first.lines)))
    return asm.emit(b, entries("u_new", uc, "u = alpha(x, r) + beta(x) w_hat at the new sample"),
                    taken=frozenset(declared))


def _vector_init(asm: Assembly) -> CFunction:
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    xs = b.states("x0")
    d0, du = asm.drift(b, xs)
    zero = d.const(0.0)
    outs = (entries("s->w_hat", [zero] * q, "w_hat starts at 0")
            + entries("s->phi", b.vector("phi", q, xs), "phi = L_f^(rho-1) h(x0)")
            + entries("s->n", b.matrix("n", q, xs), "D(x0), the decoupling matrix")
            + entries("s->drift_0", d0, "L_(f+g1 u) phi at x0 = drift_0 + drift_u u")
            + entries("s->drift_u", du)
            + entries("s->u", [zero] * m, "the input over the first interval"))
    blk = asm.emit(b, outs)
    return CFunction(blk.lines, blk.ops)


def _system(asm: Assembly, b: Builder, step: bool, scale: int | None = None):
    """(xs, φ(x), D(x), drift_0(x), drift_u(x), the rows of the system, its right-hand side) of
    (I + dt P0 D_bar) w_hat = w_hat_prev + P0 (phi(x) - phi(x_prev) - dt (L(x_prev) + L(x))/2),
    D_bar = (D(x_prev) + D(x))/2 (:mod:`dobc_sym.design.discrete`); with ``scale`` (a node s)
    the system multiplied by s: the entries s·δ_ij + (dt·s/2)·(P0 (D(x_prev) + D(x)))_ij (the
    right-hand side is not: :func:`_solve_small` divides by s)."""
    q, m = asm.q, asm.m
    d = b.dag
    xs = b.states()
    dt = b.leaf("dt")
    u_in = asm.input_leaves(b, step)
    phi = b.vector("phi", q, xs)
    D = b.matrix("n", q, xs)
    d0, du = asm.drift(b, xs)
    innovation = []
    for j in range(q):
        terms = [b.leaf(f"s->drift_0[{j}]"), d0[j]]
        terms += [d.times(d.add(b.leaf(f"s->drift_u[{j}][{k}]"), du[j][k]), u_in[k])
                  for k in range(m) if not d.is_const(du[j][k], 0.0)]
        innovation.append(d.lin([(phi[j], 1.0), (b.leaf(f"s->phi[{j}]"), -1.0),
                                 (d.times(dt, d.add(*terms)), -0.5)]))
    P0 = b.gain()
    half = 0.5 if scale is None else 1.0     # scaled: the 1/2 of D_bar goes into dt·s/2
    d_bar = [[d.scale(d.add(b.leaf(f"s->n[{i}][{j}]"), D[i][j]), half) for j in range(q)]
             for i in range(q)]
    pd = [[d.add(*(d.times(P0[i][k], d_bar[k][j]) for k in range(q))) for j in range(q)]
          for i in range(q)]
    if scale is None:
        system = [[d.lin([(d.times(dt, e), 1.0)], 1.0 if i == j else 0.0)
                   for j, e in enumerate(row)] for i, row in enumerate(pd)]
    else:
        rate = d.scale(d.times(dt, scale), 0.5)
        system = [[d.add(d.times(rate, e), scale) if i == j else d.times(rate, e)
                   for j, e in enumerate(row)] for i, row in enumerate(pd)]
    rhs = [d.add(b.leaf(f"s->w_hat[{i}]"), *(d.times(P0[i][j], innovation[j]) for j in range(q)))
           for i in range(q)]
    return xs, phi, D, d0, du, system, rhs


def _solve_small(d, system, rhs, scale: int | None = None) -> list[int]:
    """The solution of a 1×1 system, r/a, or of the 2×2 system s·A w = r·s given as s·A
    (``system``), r (``rhs``) and s (``scale``) by Cramer's rule: w_i = (s/det(s·A))·adj(s·A)_i r,
    s/det one division (the products of entries of s·A cannot overflow for any dt)."""
    if len(rhs) == 1:
        return [d.mul([(rhs[0], 1), (system[0][0], -1)])]
    (a00, a01), (a10, a11) = system
    r0, r1 = rhs
    factor = d.mul([(scale, 1), (d.sub(d.times(a00, a11), d.times(a01, a10)), -1)])
    return [d.times(d.sub(d.times(r0, a11), d.times(a01, r1)), factor),
            d.times(d.sub(d.times(a00, r1), d.times(a10, r0)), factor)]


#: the comment of the new w_hat of the vector low-pass (q ≤ 2)
W_SOLVED = ("w_hat of the backward-Euler low-pass, (I + dt P0 D_bar) w_hat = w_hat_prev + P0 "
            "(phi(x) - phi(x_prev) - dt (L(x_prev) + L(x))/2), D_bar = (D(x_prev) + D(x))/2, "
            "L = L_(f+g1 u) phi, the input held")


def _vector_step(asm: Assembly, step: bool) -> CFunction:
    """observer_update (``step`` False) or dobc_step of the vector low-pass (:func:`_system`):
    for q ≤ 2 solved in the DAG (:func:`_solve_small`), every new value held in a local and
    tested finite (a singular system gives a non-finite w_hat; w_hat[0] as soon as it is
    computed, :func:`~dobc_sym.backends.c.flags.held_split`), then stored; for q ≥ 3 by
    :func:`_vector_step_pivoting`."""
    q, m = asm.q, asm.m
    if q > 2:
        return _vector_step_pivoting(asm, step)
    b = asm.builder()
    d = b.dag
    # a 2×2 system scaled by s = 1/(1 + dt): its entries s + (dt·s)·(P0 D_bar)_ij stay of the
    # size of P0 D_bar for every dt, so that Cramer's products cannot overflow (w_hat is the same)
    scale = d.mul([(d.lin([(b.leaf("dt"), 1.0)], 1.0), -1)]) if q == 2 else None
    xs, phi, D, d0, du, system, rhs = _system(asm, b, step, scale)
    w_new = _solve_small(d, system, rhs, scale)
    solved = ", scaled by 1/(1 + dt) and solved by Cramer's rule" if q == 2 else ""
    outs = (entries("s->w_hat", w_new, W_SOLVED + solved)
            + entries("s->phi", phi, "phi, D and L at the new sample, for the next interval")
            + entries("s->n", D) + entries("s->drift_0", d0) + entries("s->drift_u", du))
    if step:
        u_new = b.vector("control", m, xs, w_hat=w_new)
        outs += entries("s->u", u_new, U_COMMENT) + entries("u", u_new)
    outs += entries("w_hat", w_new)
    blk = calls_first(asm, b, outs)
    check_store_order(blk.lines)
    return held_split(asm, blk, step)


def _vector_step_pivoting(asm: Assembly, step: bool) -> CFunction:
    """The vector low-pass for q ≥ 3: the system in stack arrays, solved by :data:`SOLVE`, the
    local arrays checked finite, then copied into the state."""
    q = asm.q
    design = asm.design
    b = asm.builder()
    xs, phi, D, d0, du, system, rhs = _system(asm, b, step)
    outs = (entries("sys", system, "the system (I + dt P0 D_bar) w_hat = rhs, "
                                   "D_bar = (D(x_prev) + D(x))/2")
            + entries("w_new", rhs, "rhs = w_hat_prev + P0 (phi(x) - phi(x_prev) - dt "
                                    "(L(x_prev) + L(x))/2), L = L_(f+g1 u) phi, the input held")
            + entries("phi_new", phi, "phi, D and L at the new sample, for the next interval")
            + entries("n_new", D) + entries("drift_0_new", d0) + entries("drift_u_new", du))
    arrays = [("sys", ("NW", "NW")), ("w_new", ("NW",)), ("phi_new", ("NW",)),
              ("n_new", ("NW", "NW")), ("drift_0_new", ("NW",)), ("drift_u_new", ("NW", "NU"))]
    blk = asm.emit(b, outs)
    name = design.system.name
    solve = [f"    {line}".replace("NW", f"{name}_NW").replace("ERANGE", f"{name}_ERANGE")
             for line in SOLVE]
    solve = ["    /* solve by Gaussian elimination with partial pivoting, in place; a zero or "
             f"non-finite pivot is {name}_ERANGE */", *solve]
    ops = solve_ops(q)
    checked = [("w_new", f"{name}_NW"), ("phi_new", f"{name}_NW"),
               ("n_new", f"{name}_NW*{name}_NW"), ("drift_0_new", f"{name}_NW"),
               ("drift_u_new", f"{name}_NW*{name}_NU")]
    stores = []
    if step:
        ctl = _control_block(asm, "w_new", blk)
        arrays.append(("u_new", ("NU",)))
        solve += ctl.lines
        ops += ctl.ops
        checked.append(("u_new", f"{name}_NU"))
        stores += copy("s->u", "u_new", f"{name}_NU") + copy("u", "u_new", f"{name}_NU")
    stores = (copy("s->w_hat", "w_new", f"{name}_NW") + copy("s->phi", "phi_new", f"{name}_NW")
              + copy("s->n", "n_new", f"{name}_NW", f"{name}_NW")
              + copy("s->drift_0", "drift_0_new", f"{name}_NW")
              + copy("s->drift_u", "drift_u_new", f"{name}_NW", f"{name}_NU")
              + stores + copy("w_hat", "w_new", f"{name}_NW"))
    blk.lines = _decl(asm, arrays) + blk.lines
    return asm.sampled(blk, step, solve, stores, ops, checked)
