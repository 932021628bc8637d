"""The functions of a vector design (:mod:`.vector`): the pieces (ż, ŵ, the law) and the
sampled functions of each kind of discretization (lowpass: the assembled q×q system and its
solve; Runge-Kutta: the rate kept from the previous sample and the tableau's stages)."""
from __future__ import annotations

import re

from ...codegen.cprint import Output
from ...design import discrete
from .assembly import CFunction
from .steps import _at  # x(t_prev + c dt), x linear: the scalar target's
from .vector import SOLVE, VectorAssembly, copy, solve_ops

P_COMMENT = "p(x) = P0 L_f^(rho-1) h(x) at the new sample"
W_COMMENT = "w_hat = z + p(x)"


def pieces(asm: VectorAssembly) -> dict[str, CFunction]:
    """observer_rhs, disturbance_estimate and (with a controller) control, as they are."""
    q, m = asm.q, asm.m
    out = {}
    b = asm.builder()
    xs = b.states()
    z = [b.leaf(f"z[{i}]") for i in range(q)]
    u = [b.leaf(f"u[{k}]") for k in range(m)]
    zd = b.vector("z_dot", q, xs, z=z, u=u)
    blk = asm.emit(b, [Output(f"z_dot[{i}] = {{}};", e, None if i else
                              "z_dot = -P0 D(x) (z + p(x)) - P0 L_(f+g1 u) L_f^(rho-1) h(x)")
                       for i, e in enumerate(zd)])
    out["observer_rhs"] = CFunction(blk.lines, blk.ops)
    b = asm.builder()
    xs = b.states()
    w = b.vector("w_hat", q, xs, z=[b.leaf(f"z[{i}]") for i in range(q)])
    blk = asm.emit(b, [Output(f"w_hat[{i}] = {{}};", e, None if i else
                              "w_hat = z + p(x), p(x) = P0 L_f^(rho-1) h(x)")
                       for i, e in enumerate(w)])
    out["disturbance_estimate"] = CFunction(blk.lines, blk.ops)
    if asm.design.control is not None:
        b = asm.builder()
        xs = b.states()
        uc = b.vector("control", m, xs, w_hat=[b.leaf(f"w_hat[{i}]") for i in range(q)])
        blk = asm.emit(b, [Output(f"u[{k}] = {{}};", e, None if k else
                                  "u = alpha(x, r) + beta(x) w_hat")
                           for k, e in enumerate(uc)])
        out["control"] = CFunction(blk.lines, blk.ops)
    return out


def sampled_functions(asm: VectorAssembly) -> dict[str, CFunction]:
    init, step = ((_lowpass_init, _lowpass_step) if asm.method.kind == discrete.LOWPASS
                  else (_rk_init, _rk_step))
    out = {"init": init(asm), "observer_update": step(asm, False)}
    if asm.design.control is not None:
        out["dobc_step"] = step(asm, True)
    return out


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

def _lowpass_init(asm: VectorAssembly) -> CFunction:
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


def _lowpass_step(asm: VectorAssembly, step: bool) -> CFunction:
    """(I + dt P0 D_bar) w_hat = w_hat_prev + P0 (phi(x) - phi(x_prev) - dt (L(x_prev) + L(x))/2),
    D_bar = (D(x_prev) + D(x))/2 (:func:`dobc_sym.design.discrete_vector.vector_lowpass`)."""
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

def _rates(asm, b, xs, z):
    """(rate_0[i], rate_u[i][k]): z_dot at ``xs`` and the new z, split in the inputs (z is
    known at the sample; only the input over the next interval is not)."""
    d = b.dag
    U = [d.unknown(f"u{k}") for k in range(asm.m)]
    parts = [_split_inputs(asm, b, b.instantiate(f"z_dot.{i}", xs, z=z, u=U), U)
             for i in range(asm.q)]
    return [p[0] for p in parts], [p[1] for p in parts]


def _rk_init(asm: VectorAssembly) -> CFunction:
    """z = -p(x0), so that w_hat = 0; the rate at x0 and that z, with u = 0 over the first
    interval."""
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    xs = b.states("x0")
    z0 = [d.scale(b.instantiate(f"p.{i}", xs), -1.0) for i in range(q)]
    r0, ru = _rates(asm, b, xs, z0)
    outs = [Output(f"s->z[{i}] = {{}};", z0[i], None if i else "w_hat = z + p(x0) = 0: "
                   "z = -p(x0)") for i in range(q)]
    outs += [Output(f"s->rate_0[{i}] = {{}};", r0[i], None if i else
                    "the rate at x0 and z: z_dot = rate_0 + rate_u (u - s->u), s->u = 0")
             for i in range(q)]
    outs += [Output(f"s->rate_u[{i}][{k}] = {{}};", ru[i][k]) for i in range(q)
             for k in range(m)]
    outs += [Output(f"s->u[{k}] = {{}};", d.const(0.0)) for k in range(m)]
    outs += [Output(f"s->x[{i}] = {{}};", x) for i, x in enumerate(xs)]
    blk = asm.emit(b, outs)
    return CFunction(blk.lines, blk.ops)


def _rk_z_new(asm, b, xs, z, dt, u_in, step: bool) -> list[int]:
    """z at the new sample: stage 1 from the rate kept in s, the others at x interpolated."""
    q, m = asm.q, asm.m
    d = b.dag
    tab = asm.method.tableau
    k1 = []
    for i in range(q):
        terms = [b.leaf(f"s->rate_0[{i}]")]
        if not step:
            terms += [d.times(b.leaf(f"s->rate_u[{i}][{k}]"),
                              d.sub(u_in[k], b.leaf(f"s->u[{k}]"))) for k in range(m)]
        k1.append(d.add(*terms))
    stages = [k1]
    previous = b.states("s->x", local=False) if len(tab.c) > 1 else []
    for c, row in zip(tab.c[1:], tab.a[1:]):
        x_c = _at(b, previous, xs, c)
        z_arg = []
        for i in range(q):
            terms = [(k[i], float(a)) for a, k in zip(row, stages) if a]
            z_arg.append(d.add(z[i], d.times(dt, d.lin(terms))))
        stages.append(b.vector("z_dot", q, x_c, z=z_arg, u=u_in))
    return [d.add(z[i], d.mul([(dt, 1), (d.lin([(k[i], float(w)) for k, w in
                                                 zip(stages, tab.b)]), 1)], 1.0 / tab.den))
            for i in range(q)]


def _rk_step(asm: VectorAssembly, step: bool) -> CFunction:
    """observer_update (``step`` False) or dobc_step of a Runge-Kutta method on the vector ż."""
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    name = asm.design.system.name
    xs = b.states()
    dt = b.leaf("dt")
    u_in = _u_input(asm, b, step)
    z = [b.leaf(f"s->z[{i}]") for i in range(q)]
    z_new = _rk_z_new(asm, b, xs, z, dt, u_in, step)
    w_new = [d.add(zn, b.instantiate(f"p.{i}", xs)) for i, zn in enumerate(z_new)]
    u_next = ([b.instantiate(f"control.{k}", xs, w_hat=w_new) for k in range(m)] if step
              else [b.leaf(f"s->u[{k}]") for k in range(m)])
    r0, ru = _rates(asm, b, xs, z_new)
    r0 = [d.add(r0[i], *(d.times(ru[i][k], u_next[k]) for k in range(m))) for i in range(q)]
    outs = [Output(f"z_new[{i}] = {{}};", z_new[i], None if i else
                   f"{asm.method.title} on z_dot, x linear between the samples, the input held; "
                   "stage 1 from the previous sample's rate (kept in s)") for i in range(q)]
    outs += [Output(f"w_new[{i}] = {{}};", w_new[i], None if i else W_COMMENT)
             for i in range(q)]
    outs += [Output(f"rate_0_new[{i}] = {{}};", r0[i], None if i else
                    "the rate at this sample and z for the next interval: z_dot = rate_0 + "
                    "rate_u (u_applied - s->u)") for i in range(q)]
    outs += [Output(f"rate_u_new[{i}][{k}] = {{}};", ru[i][k]) for i in range(q)
             for k in range(m)]
    arrays = [("z_new", ("NW",)), ("w_new", ("NW",)), ("rate_0_new", ("NW",)),
              ("rate_u_new", ("NW", "NU"))]
    checked = [("z_new", f"{name}_NW"), ("w_new", f"{name}_NW"), ("rate_0_new", f"{name}_NW"),
               ("rate_u_new", f"{name}_NW*{name}_NU")]
    extra = []
    if step:
        outs += [Output(f"u_new[{k}] = {{}};", u_next[k], None if k else
                        "u = alpha(x, r) + beta(x) w_hat") for k in range(m)]
        arrays.append(("u_new", ("NU",)))
        checked.append(("u_new", f"{name}_NU"))
        extra = copy("s->u", "u_new", f"{name}_NU") + copy("u", "u_new", f"{name}_NU")
    blk = asm.emit(b, outs)
    nw, nu = f"{name}_NW", f"{name}_NU"
    stores = (copy("s->z", "z_new", nw) + copy("s->rate_0", "rate_0_new", nw) + copy("s->rate_u", "rate_u_new", nw, nu)
              + copy("s->x", "x", f"{name}_NX") + extra + copy("w_hat", "w_new", nw))
    blk.lines = _decl(asm, arrays) + blk.lines
    return asm.sampled(blk, step, [], stores, 0, checked)
