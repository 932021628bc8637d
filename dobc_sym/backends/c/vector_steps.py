"""The functions of a vector design (:mod:`.vector`): the pieces (ż, ŵ, the law) and the
sampled functions of each kind of discretization (lowpass: the assembled q×q system and its
solve; Runge-Kutta: the rate kept from the previous sample and the tableau's stages)."""
from __future__ import annotations

import re
from types import SimpleNamespace

from ...codegen.cprint import Block, Output
from ...codegen.lower import postorder
from ...codegen.ir import Dag
from .assembly import Assembly, CFunction, at_fraction, check_store_order, sampled

P_COMMENT = "p(x) = P0 L_f^(rho-1) h(x) at the new sample"
W_COMMENT = "w_hat = z + p(x)"


#: the pieces: (function, the array it writes, its size, what it evaluates with which
#: arrays of the caller bound, the comment); control only with a controller
_PIECES = (
    ("observer_rhs", "z_dot", "q", "z_dot", {"z": "z", "u": "u"},
     "z_dot = -P0 D(x) (z + p(x)) - P0 L_(f+g1 u) L_f^(rho-1) h(x)"),
    ("disturbance_estimate", "w_hat", "q", "w_hat", {"z": "z"},
     "w_hat = z + p(x), p(x) = P0 L_f^(rho-1) h(x)"),
    ("control", "u", "m", "control", {"w_hat": "w_hat"}, "u = alpha(x, r) + beta(x) w_hat"),
)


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


def lowpass(asm: Assembly) -> dict[str, CFunction]:
    """The sampled functions of the vector low-pass (:data:`.steps.BUILDERS`)."""
    return sampled(asm, _lowpass_init, _lowpass_step)


def runge_kutta(asm: Assembly) -> dict[str, CFunction]:
    """The sampled functions of a Runge-Kutta method on the vector observer."""
    return sampled(asm, _rk_init, _rk_step)


#: observer_update's line for the vector low-pass (the registry's summary names the scalar pole)
LOWPASS_SUMMARY = ("the backward-Euler low-pass (I + dt P0 D_bar) w_hat = w_hat_prev + "
                   "dt P0 D_bar w_tilde, stable for every dt > 0")


def lowpass_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
    """NAME_state of the vector low-pass: the registry's state, as arrays."""
    nw, nu = f"{name}_NW", f"{name}_NU"
    return [("w_hat", f"double w_hat[{nw}];", "w_hat at the last sample"),
            ("phi", f"double phi[{nw}];", "phi = L_f^(rho-1) h at the last sample"),
            ("n", f"double n[{nw}][{nw}];", "D(x) at the last sample"),
            ("drift_0", f"double drift_0[{nw}];",
             "L_(f+g1 u) phi at the last sample = drift_0 + drift_u u"),
            ("drift_u", f"double drift_u[{nw}][{nu}];", ""),
            ("u", f"double u[{nu}];", _u_text(has_ctrl))]


def rk_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
    """NAME_state of a Runge-Kutta method on the vector observer (u with a controller, x only
    for a stage inside the interval)."""
    nw, nu, nx = f"{name}_NW", f"{name}_NU", f"{name}_NX"
    rows = [("z", f"double z[{nw}];", "observer state z at the last sample"),
            ("rate_0", f"double rate_0[{nw}];",
             "D(x) w_hat + L_f phi(x) at the last sample: dz/dt = -P0 (rate_0 + drift_u u)"),
            ("drift_u", f"double drift_u[{nw}][{nu}];", "L_g1 phi at the last sample")]
    if has_ctrl:
        rows.append(("u", f"double u[{nu}];", _u_text(has_ctrl)))
    if any(c != 1 for c in method.tableau.c[1:]):
        rows.append(("x", f"double x[{nx}];", "the last sample"))
    return rows


def _u_text(has_ctrl: bool) -> str:
    return ("the inputs over the next interval: the last u of dobc_step, 0 after init"
            if has_ctrl else "the inputs the stored values assume: 0 (no controller)")


def _split_inputs(asm, b, root: int, inputs: list[int]) -> tuple[int, list[int]]:
    """(part free of the inputs, coefficient of each): the observer is affine in u."""
    coefs = []
    for u in inputs:
        root, c = b.split(root, u)
        coefs.append(c)
    return root, coefs


def _drift(asm, b, xs):
    """L_(f+g1 u) phi_j at ``xs`` split in the inputs: (drift_0[j], drift_u[j][k])."""
    d = b.dag
    unknown = [d.unknown(f"u{k}") for k in range(asm.m)]
    parts = [_split_inputs(asm, b, b.instantiate(f"lie.{j}", xs, u=unknown), unknown)
             for j in range(asm.q)]
    return [p[0] for p in parts], [p[1] for p in parts]


def _decl(asm, arrays) -> list[str]:
    name = asm.design.system.name
    out = []
    for arr, dims in arrays:
        out.append(f"    double {arr}" + "".join(f"[{name}_{dm}]" for dm in dims) + ";")
    return out


def _u_input(asm, b, step: bool) -> list[int]:
    return [b.leaf(f"s->u[{k}]" if step else f"u_prev[{k}]") for k in range(asm.m)]


def _control_block(asm, w_leaves: str, first):
    """The law u = alpha + beta w_hat at the new sample, after the solve: its leaves are read
    in place and its temporaries avoid the names of the ``first`` block."""
    b = asm.builder(locals_=False)
    xs = b.states(local=False)
    w = [b.leaf(f"{w_leaves}[{i}]") for i in range(asm.q)]
    uc = b.vector("control", asm.m, xs, w_hat=w)
    declared = set(re.findall(r"\bconst double (\w+) =", "\n".join(first.lines)))
    return asm.emit(b, [Output(f"u_new[{k}] = {{}};", e, None if k else
                               "u = alpha(x, r) + beta(x) w_hat at the new sample")
                        for k, e in enumerate(uc)], taken=frozenset(declared))


# ============================================================================ low-pass

def _lowpass_init(asm: Assembly) -> CFunction:
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    xs = b.states("x0")
    d0, du = _drift(asm, b, xs)
    outs = [Output(f"s->w_hat[{i}] = {{}};", d.const(0.0), None if i else "w_hat starts at 0")
            for i in range(q)]
    outs += [Output(f"s->phi[{i}] = {{}};", b.instantiate(f"phi.{i}", xs),
                    None if i else "phi = L_f^(rho-1) h(x0)") for i in range(q)]
    outs += [Output(f"s->n[{i}][{j}] = {{}};", b.instantiate(f"n.{i}.{j}", xs),
                    None if i or j else "D(x0), the decoupling matrix")
             for i in range(q) for j in range(q)]
    outs += [Output(f"s->drift_0[{i}] = {{}};", d0[i], None if i else
                    "L_(f+g1 u) phi at x0 = drift_0 + drift_u u") for i in range(q)]
    outs += [Output(f"s->drift_u[{i}][{k}] = {{}};", du[i][k]) for i in range(q)
             for k in range(m)]
    outs += [Output(f"s->u[{k}] = {{}};", d.const(0.0), None if k else
                    "the input over the first interval") for k in range(m)]
    blk = asm.emit(b, outs)
    return CFunction(blk.lines, blk.ops)


def _lowpass_step(asm: Assembly, step: bool) -> CFunction:
    """(I + dt P0 D_bar) w_hat = w_hat_prev + P0 (phi(x) - phi(x_prev) - dt (L(x_prev) + L(x))/2),
    D_bar = (D(x_prev) + D(x))/2 (:mod:`dobc_sym.design.discrete`)."""
    q, m = asm.q, asm.m
    design = asm.design
    b = asm.builder()
    d = b.dag
    xs = b.states()
    dt = b.leaf("dt")
    u_in = _u_input(asm, b, step)
    phi = [b.instantiate(f"phi.{i}", xs) for i in range(q)]
    D = [[b.instantiate(f"n.{i}.{j}", xs) for j in range(q)] for i in range(q)]
    d0, du = _drift(asm, b, xs)
    innovation = []
    for j in range(q):
        terms = [b.leaf(f"s->drift_0[{j}]"), d0[j]]
        terms += [d.times(d.add(b.leaf(f"s->drift_u[{j}][{k}]"), du[j][k]), u_in[k])
                  for k in range(m) if not d.is_const(du[j][k], 0.0)]
        innovation.append(d.lin([(phi[j], 1.0), (b.leaf(f"s->phi[{j}]"), -1.0),
                                 (d.times(dt, d.add(*terms)), -0.5)]))
    P0 = [[b.params[design.p0_symbol[i, j]] for j in range(q)] for i in range(q)]
    d_bar = [[d.scale(d.add(b.leaf(f"s->n[{i}][{j}]"), D[i][j]), 0.5) for j in range(q)]
             for i in range(q)]
    outs = []
    for i in range(q):
        for j in range(q):
            pd = d.add(*(d.times(P0[i][k], d_bar[k][j]) for k in range(q)))
            outs.append(Output(f"sys[{i}][{j}] = {{}};", d.lin([(d.times(dt, pd), 1.0)],
                                                                 1.0 if i == j else 0.0),
                               None if i or j else "the system (I + dt P0 D_bar) w_hat = rhs, "
                               "D_bar = (D(x_prev) + D(x))/2"))
    for i in range(q):
        rhs = d.add(b.leaf(f"s->w_hat[{i}]"),
                    *(d.times(P0[i][j], innovation[j]) for j in range(q)))
        outs.append(Output(f"w_new[{i}] = {{}};", rhs, None if i else
                           "rhs = w_hat_prev + P0 (phi(x) - phi(x_prev) - dt (L(x_prev) + "
                           "L(x))/2), L = L_(f+g1 u) phi, the input held"))
    outs += [Output(f"phi_new[{i}] = {{}};", phi[i], None if i else
                    "phi, D and L at the new sample, for the next interval") for i in range(q)]
    outs += [Output(f"n_new[{i}][{j}] = {{}};", D[i][j]) for i in range(q) for j in range(q)]
    outs += [Output(f"drift_0_new[{i}] = {{}};", d0[i]) for i in range(q)]
    outs += [Output(f"drift_u_new[{i}][{k}] = {{}};", du[i][k]) for i in range(q)
             for k in range(m)]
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


# ============================================================================ Runge-Kutta
#
# z_dot = -P0 (D(x) (z + p(x)) + L_(f+g1 u) phi(x)) (docs/vector.md), evaluated with P0 kept
# outside (the sympy z_dot distributes it).  The state keeps, at the last sample and its z,
# rate_0 = D (z + p) + L_f phi = D w_hat + drift_0 and drift_u = L_g1 phi, so that stage 1
# with the input u applied over the interval is -P0 (rate_0 + drift_u u): the input enters
# when it is known, nothing is folded in for an input guessed at the sample.


def _inner(asm, b, xs, w, u) -> list[int]:
    """D(xs) w + L_(f+g1 u) phi(xs), the rate before -P0 (``w`` = z + p(xs)); ``u`` None:
    (part free of the input, coefficient of each input), as the state keeps them."""
    q, m = asm.q, asm.m
    d = b.dag
    d0, du = _drift(asm, b, xs)
    D = [[b.instantiate(f"n.{i}.{j}", xs) for j in range(q)] for i in range(q)]
    free = [d.add(d0[i], *(d.times(D[i][j], w[j]) for j in range(q))) for i in range(q)]
    if u is None:
        return free, du
    return [d.add(free[i], *(d.times(du[i][k], u[k]) for k in range(m)
                             if not d.is_const(du[i][k], 0.0))) for i in range(q)]


def _minus_p0(asm, b, v) -> list[int]:
    """-P0 v."""
    q = asm.q
    d = b.dag
    P0 = [[b.params[asm.design.p0_symbol[i, j]] for j in range(q)] for i in range(q)]
    return [d.scale(d.add(*(d.times(P0[i][j], v[j]) for j in range(q))), -1.0)
            for i in range(q)]


def _stage(asm, b, xs, w, u) -> list[int]:
    """-(P0 D(xs)) w - P0 L_(f+g1 u) phi(xs): a stage after the first, with P0 D and P0 L
    formed apart from w, whose value comes from the stage before (more operations than
    -P0 (D w + L), about 1 % faster for the arm's rk4 at gcc -O2)."""
    q, m = asm.q, asm.m
    d = b.dag
    d0, du = _drift(asm, b, xs)
    D = [[b.instantiate(f"n.{i}.{j}", xs) for j in range(q)] for i in range(q)]
    P0 = [[b.params[asm.design.p0_symbol[i, j]] for j in range(q)] for i in range(q)]
    lie = [d.add(d0[i], *(d.times(du[i][k], u[k]) for k in range(m)
                          if not d.is_const(du[i][k], 0.0))) for i in range(q)]
    out = []
    for i in range(q):
        pd = [d.add(*(d.times(P0[i][k], D[k][j]) for k in range(q))) for j in range(q)]
        pl = d.add(*(d.times(P0[i][k], lie[k]) for k in range(q)))
        out.append(d.scale(d.add(pl, *(d.times(pd[j], w[j]) for j in range(q))), -1.0))
    return out


def _p(asm, b, xs) -> list[int]:
    return [b.instantiate(f"p.{i}", xs) for i in range(asm.q)]


def _rk_init(asm: Assembly) -> CFunction:
    """z = -p(x0), so that w_hat = 0 and rate_0 = drift_0(x0) (D w_hat = 0)."""
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    xs = b.states("x0")
    z0 = [d.scale(p, -1.0) for p in _p(asm, b, xs)]
    r0, du = _inner(asm, b, xs, [d.const(0.0)] * q, None)
    outs = [Output(f"s->z[{i}] = {{}};", z0[i], None if i else "w_hat = z + p(x0) = 0: "
                   "z = -p(x0)") for i in range(q)]
    outs += [Output(f"s->rate_0[{i}] = {{}};", r0[i], None if i else
                    "the rate at x0 and z: z_dot = -P0 (rate_0 + drift_u u), rate_0 = "
                    "D(x0) w_hat + L_f phi(x0) = L_f phi(x0)") for i in range(q)]
    outs += [Output(f"s->drift_u[{i}][{k}] = {{}};", du[i][k]) for i in range(q)
             for k in range(m)]
    if asm.design.control is not None:
        outs += [Output(f"s->u[{k}] = {{}};", d.const(0.0)) for k in range(m)]
    if _keeps_x(asm):
        outs += [Output(f"s->x[{i}] = {{}};", x) for i, x in enumerate(xs)]
    blk = asm.emit(b, outs)
    return CFunction(blk.lines, blk.ops)


def _keeps_x(asm) -> bool:
    """Whether a stage after the first is not at the new sample (x interpolated, or the previous
    x): only then does the state keep x (Euler does not)."""
    return any(c != 1 for c in asm.method.tableau.c[1:])


def _rk_z_new(asm, b, xs, z, dt, u_in) -> list[int]:
    """z at the new sample: stage 1 from the rate kept in s, the others at x interpolated."""
    q, m = asm.q, asm.m
    d = b.dag
    tab = asm.method.tableau
    k1 = _minus_p0(asm, b, [d.add(b.leaf(f"s->rate_0[{i}]"),
                                  *(d.times(b.leaf(f"s->drift_u[{i}][{k}]"), u_in[k])
                                    for k in range(m))) for i in range(q)])
    stages = [k1]
    previous = b.states("s->x", local=False) if _keeps_x(asm) else []
    for c, row in zip(tab.c[1:], tab.a[1:]):
        x_c = at_fraction(b, previous, xs, c)
        p_c = _p(asm, b, x_c)
        w_arg = []
        for i in range(q):
            terms = [(k[i], float(a)) for a, k in zip(row, stages) if a]
            w_arg.append(d.add(z[i], p_c[i], d.times(dt, d.lin(terms))))
        stages.append(_stage(asm, b, x_c, w_arg, u_in))
    if len(stages) == 1:
        return [d.add(z[i], d.times(dt, k1[i])) for i in range(q)]
    return [d.add(z[i], d.mul([(dt, 1), (d.lin([(k[i], float(w)) for k, w in
                                                 zip(stages, tab.b)]), 1)], 1.0 / tab.den))
            for i in range(q)]


def _rk_step(asm: Assembly, step: bool) -> CFunction:
    """observer_update (``step`` False) or dobc_step of a Runge-Kutta method on the vector ż:
    every new value held in a local, one finite check of them all, then the stores."""
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    xs = b.states()
    dt = b.leaf("dt")
    u_in = _u_input(asm, b, step)
    z = [b.leaf(f"s->z[{i}]") for i in range(q)]
    z_new = _rk_z_new(asm, b, xs, z, dt, u_in)
    w_new = [d.add(zn, p) for zn, p in zip(z_new, _p(asm, b, xs))]
    r0, du = _inner(asm, b, xs, w_new, None)
    outs = [Output(f"s->z[{i}] = {{}};", z_new[i], None if i else
                   f"{asm.method.title} on z_dot = -P0 (D(x) (z + p(x)) + L_(f+g1 u) phi(x)), "
                   "x linear between the samples, the input held; stage 1 from the previous "
                   "sample's rate (kept in s)") for i in range(q)]
    outs += [Output(f"s->rate_0[{i}] = {{}};", r0[i], None if i else
                    "the rate at this sample and z for the next interval: z_dot = -P0 (rate_0 "
                    "+ drift_u u_applied), rate_0 = D(x) w_hat + L_f phi(x), drift_u = L_g1 "
                    "phi(x)") for i in range(q)]
    outs += [Output(f"s->drift_u[{i}][{k}] = {{}};", du[i][k]) for i in range(q)
             for k in range(m)]
    if _keeps_x(asm):
        outs += [Output(f"s->x[{i}] = {{}};", x) for i, x in enumerate(xs)]
    if step:
        u_next = [b.instantiate(f"control.{k}", xs, w_hat=w_new) for k in range(m)]
        outs += [Output(f"s->u[{k}] = {{}};", u_next[k], None if k else
                        "u = alpha(x, r) + beta(x) w_hat") for k in range(m)]
        outs += [Output(f"u[{k}] = {{}};", u_next[k]) for k in range(m)]
    outs += [Output(f"w_hat[{i}] = {{}};", w_new[i], None if i else W_COMMENT)
             for i in range(q)]
    blk = _calls_first(asm, b, outs)
    check_store_order(blk.lines)
    return asm.held(blk, step)


def _calls_first(asm, b, outs) -> Block:
    """``outs`` printed with ``hold``, their libm calls first, one after the other, before any
    other value: every xmm register is the caller's to save (SysV), so a value computed before
    a call is spilled to the stack and reloaded; with the calls first only their results are.
    Two blocks: the calls (``const double tN = cos(q2);``), then the rest over a copy of the
    DAG in which each call is a leaf read from its local."""
    dag = b.dag
    order = postorder(dag, [o.node for o in outs])
    calls = [n for n in order if dag.kind[n] == "call"]
    if not calls:
        return asm.emit(b, outs, hold=True)
    # placeholders no C name of the model can be (a double underscore is reserved), renamed
    # below to temporaries the first block does not use
    first = asm.emit(b, [Output(f"const double __call{i} = {{}};", c)
                         for i, c in enumerate(calls)])
    declared = set(re.findall(r"\bconst double (\w+) =", "\n".join(first.lines)))
    fresh = iter(f"t{k}" for k in range(1, 10 ** 6) if f"t{k}" not in declared
                 and f"t{k}" not in asm.taken)
    renamed = {f"__call{i}": next(fresh) for i in range(len(calls))}
    lines = [re.sub(r"\b__call\d+\b", lambda m: renamed[m.group(0)], line)
             for line in first.lines]
    declared = (declared - set(renamed)) | set(renamed.values())
    new = Dag()
    memo: dict[int, int] = {}
    call_at = dict(zip(calls, renamed.values()))
    for n in order:
        k = dag.kind[n]
        if n in call_at:
            memo[n] = new.leaf(call_at[n])
        elif k == "leaf":
            cexpr = dag.data[n]
            local, rank = dag.leaf_local[n]
            if local is not None and local in declared:   # read from the first block's local
                memo[n] = new.leaf(local)
            else:
                memo[n] = new.leaf(cexpr, local, rank)
        elif k == "const":
            memo[n] = new.const(dag.data[n])
        elif k == "lin":
            c0, terms = dag.data[n]
            memo[n] = new.lin([(memo[c], coef) for c, coef in terms], c0)
        elif k == "mul":
            memo[n] = new.mul([(memo[c], e) for c, e in dag.data[n]])
        else:
            raise AssertionError(f"a {k} node in a sampled function")
    rest = asm.emit(SimpleNamespace(dag=new),
                    [Output(o.stmt, memo[o.node], o.comment) for o in outs],
                    taken=frozenset(declared), hold=True)
    text = {**rest.text, **first.text}
    return Block(lines=lines + rest.lines, ops=first.ops + rest.ops, text=text,
                 held=rest.held, stores=len(lines) + rest.stores)
