"""The sampled functions of a Runge-Kutta method (euler, rk4, any explicit tableau), one
strategy per shape (:data:`.steps.BUILDERS`).

The scalar design: the state carries the observer's rate from the previous sample, affine in z
and in the input: ż = rate_z·z + rate_0 + rate_u·(u − s->u), where s->u is the input the rate
assumes (the last u of dobc_step, 0 after init).  dobc_step folds its own law u = α + β(z + p)
into rate_z and rate_0 (eq. 8 into eq. 3), so its next update needs no input at all and z's
recurrence is one multiply-add (rate_z is 0 when the disturbance is matched).  A law clamped to
actuator limits is not affine in ŵ and cannot be folded: dobc_step then keeps the rate at the
applied u, as observer_update keeps it at s->u and as the vector design does (the input enters
when it is known).  ``s->lam`` = |p0 n(x)| at the previous sample, for the WSTEP flag.

The vector design: ż = −P0·(D(x)(z + p) + L_(f+g1 u) φ) with P0 kept outside; the state keeps
z and, at the last sample and that z, rate_0 = D ŵ + L_f φ and drift_u = L_g1 φ, so stage 1 is
−P0·(rate_0 + drift_u·u_applied) with the input applied over the interval; stages after the
first evaluate ż at x interpolated linearly (only then is x kept).  NAME_WSTEP: dt at or past
the certified limit r·2λ0/ν².
"""
from __future__ import annotations

import re
from fractions import Fraction
from types import SimpleNamespace

from ...codegen.cprint import Block, Named, Output
from ...codegen.ir import Dag
from ...codegen.lower import postorder
from ...model.controller import has_limits
from .assembly import (LAM_COMMENT, U_COMMENT, Assembly, Builder, CFunction, array_input_text,
                       at_fraction, check_store_order, entries, sampled)
from .flags import held_split

RATE_COMMENT = ("the observer's rate over the next interval, eq. (3) at this sample: "
                "z_dot = rate_z*z + rate_0 + rate_u*(u_applied - s->u)")

P_COMMENT = "eq. (6): p(x) = p0 L_f^(rho-1) h(x), once per sample"

W_COMMENT = "w_hat = z + p(x)"


# ============================================================================ the scalar design

def _rates(b: Builder, xs: list[int], z_new: int, step: bool):
    """(p(x), ŵ, u, rate_z, rate_0, rate_u) at the sample x, for the next interval (u None for
    observer_update).  dobc_step folds its law u = α + β(z + p) into rate_z and rate_0 (eq. 8
    into eq. 3); through a clamp to actuator limits the law is not affine in ŵ, and the rate is
    that of observer_update: ż split in z at the input it assumes (s->u, or this u)."""
    d = b.dag
    px = b.instantiate("p", xs)
    z_next = d.unknown("z")           # z at the start of the next interval
    u_next = d.unknown("u")           # the input over the next interval
    _, rate_u = b.split(b.instantiate("z_dot", xs, z=z_next, u=u_next), u_next)
    if step and not has_limits(b.design.system):
        w_hat = d.unknown("w_hat")
        alpha, beta = b.split(b.instantiate("control", xs, w_hat=w_hat), w_hat)
        law = d.add(alpha, d.times(beta, d.add(z_next, px)))
        _, rate_z = b.split(b.instantiate("z_dot", xs, z=z_next, u=law), z_next)
        # rate_0 = ż(z = −p, u = α) + rate_z·p: ż at ŵ = 0, where z + p cancels exactly;
        # with a matched disturbance rate_z is 0 (Theorem 3: l g2 = l g1 g0) and so is the
        # second term
        at_zero = b.instantiate("z_dot", xs, z=d.scale(px, -1.0), u=alpha)
        rate_0 = d.add(at_zero, d.times(rate_z, px))
        w_new = d.add(z_new, px)
        return px, w_new, d.add(alpha, d.times(beta, w_new)), rate_z, rate_0, rate_u
    w_new = d.add(z_new, px)
    u_new = b.instantiate("control", xs, w_hat=w_new) if step else None
    u_at = b.leaf("s->u") if u_new is None else u_new
    rate_0, rate_z = b.split(b.instantiate("z_dot", xs, z=z_next, u=u_at), z_next)
    return px, w_new, u_new, rate_z, rate_0, rate_u


def _rk_init(asm: Assembly) -> CFunction:
    """z = -p(x0) so that ŵ = 0; the rate at x0 assumes u = 0 over the first interval."""
    b = asm.builder()
    d = b.dag
    xs = b.states("x0")
    z_next, u_next = d.unknown("z"), d.unknown("u")
    px = b.instantiate("p", xs)
    free, rate_u = b.split(b.instantiate("z_dot", xs, z=z_next, u=u_next), u_next)
    rate_0, rate_z = b.split(free, z_next)
    return asm.function(b, [
        Output("s->z = {};", d.scale(px, -1.0), "w_hat = z + p(x0) = 0 (eq. 3): z = -p(x0)"),
        Output("s->rate_z = {};", rate_z, RATE_COMMENT + ", with s->u = 0"),
        Output("s->rate_0 = {};", rate_0),
        Output("s->rate_u = {};", rate_u),
        Output("s->lam = {};", b.lam(xs), LAM_COMMENT),
        Output("s->u = {};", d.const(0.0)),
        *(Output(f"s->x[{i}] = {{}};", xi) for i, xi in enumerate(xs)),
    ], [Named("p_x", px, "eq. (6): p(x0) = p0 L_f^(rho-1) h(x0)")])


def _where(c: Fraction) -> str:
    if c == 1:
        return "at the new sample"
    if c == Fraction(1, 2):
        return "mid-interval"
    return f"at t_prev + {c} dt"


def _rk_z_new(b: Builder, method, z: int, dt: int, rz: int, r0: int, du: int | None,
              u_in: int, xs: list[int]) -> tuple[int, list[Named]]:
    """z at the new sample and the named stages: stage 1 is the rate kept from the previous
    sample; a one-stage method (Euler) is printed as z*(1 + dt*rate_z) + dt*(...), one
    multiply-add on z's recurrence."""
    d = b.dag
    tab, title = method.tableau, method.title
    if len(tab.c) == 1:
        gain = d.lin([(d.times(dt, rz), 1.0)], 1.0)
        drive = r0 if du is None else d.add(r0, du)
        z_new = d.add(d.times(z, gain), d.times(dt, drive))
        return z_new, [Named("z_new", z_new, f"{title} on eq. (3) over the interval, with the "
                                             "rate of the previous sample (kept in s)")]
    k1 = d.add(d.times(rz, z), r0) if du is None else d.add(d.times(rz, z), r0, du)
    stages = [k1]
    named = [Named("stage1", k1, f"{title} on eq. (3), x linear between the samples, the "
                                 "input held: stage 1 from the previous sample's rate (kept in s)")]
    previous: list[int] = []
    for j, (c, row) in enumerate(zip(tab.c[1:], tab.a[1:]), start=2):
        if c != 1 and not previous:
            previous = b.states("s->x", local=False)
        x_c = at_fraction(b, previous, xs, c)
        terms = [(k, float(a)) for a, k in zip(row, stages) if a]
        if len(terms) == 1:
            z_arg = d.add(z, d.times(d.scale(dt, terms[0][1]), terms[0][0]))
        else:
            z_arg = d.add(z, d.times(dt, d.lin(terms)))
        stages.append(b.instantiate("z_dot", x_c, z=z_arg, u=u_in))
        named.append(Named(f"stage{j}", stages[-1], f"{title} stage {j}, {_where(c)}"))
    acc = d.lin([(k, float(w)) for k, w in zip(stages, tab.b)])
    z_new = d.add(z, d.mul([(dt, 1), (acc, 1)], 1.0 / tab.den))
    named.append(Named("z_new", z_new, f"{title}: z at the new sample"))
    return z_new, named


def _rk_step(asm: Assembly, step: bool) -> CFunction:
    """observer_update (``step`` False) or dobc_step (True) of a Runge-Kutta method."""
    b = asm.builder()
    d = b.dag
    xs = b.states()
    dt = b.leaf("dt")
    z = b.leaf("s->z")
    rz, r0 = b.leaf("s->rate_z"), b.leaf("s->rate_0")
    if step:    # the input over the interval is s->u, the one the stored rate assumes
        u_in, du = b.leaf("s->u"), None
    else:
        u_in = b.leaf("u_prev")
        du = d.times(b.leaf("s->rate_u"), d.sub(u_in, b.leaf("s->u")))
    z_new, named = _rk_z_new(b, asm.method, z, dt, rz, r0, du, u_in, xs)
    px, w_new, u_new, rate_z, rate_0, rate_u = _rates(b, xs, z_new, step)
    lam = b.lam(xs)
    named.insert(0, Named("p_x", px, P_COMMENT))
    named.append(Named("w_est", w_new, "eq. (3): w_hat = z + p(x)"))
    named.append(Named("lam", lam, LAM_COMMENT))
    outputs = [Output("s->z = {};", z_new)]
    if step:
        named.append(Named("u_new", u_new, U_COMMENT))
        comment = RATE_COMMENT + (", at this u (clamped to the actuator limits)"
                                  if has_limits(b.design.system) else
                                  ", with this u = alpha + beta (z + p) folded in (eq. 8)")
    else:
        comment = RATE_COMMENT
    outputs += [Output("s->rate_z = {};", rate_z, comment),
                Output("s->rate_0 = {};", rate_0),
                Output("s->rate_u = {};", rate_u),
                Output("s->lam = {};", lam)]
    outputs += [Output(f"s->x[{i}] = {{}};", xi) for i, xi in enumerate(xs)]
    if step:
        outputs += [Output("s->u = {};", u_new), Output("*u = {};", u_new)]
    outputs.append(Output("*w_hat = {};", w_new))
    return asm.function(b, outputs, named, flags=True, inputs=asm.inputs(step), step=step)


def scalar_functions(asm: Assembly) -> dict[str, CFunction]:
    """init, observer_update and dobc_step of a Runge-Kutta method on the scalar observer."""
    return sampled(asm, _rk_init, _rk_step)


def scalar_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
    """NAME_state of a Runge-Kutta method: (field, declaration, comment) rows."""
    u_text = ("the input the rate assumes: the last u of dobc_step, 0 after init"
              if has_ctrl else "the input the rate assumes: 0 (no controller)")
    return [("z", "double z;", "observer state z of eq. (3) at the last sample"),
            ("rate_z", "double rate_z;", "dz/dt over the interval after the last sample:"),
            ("rate_0", "double rate_0;",
             "  rate_z*z + rate_0 + rate_u*(u_applied - u), eq. (3) there"),
            ("rate_u", "double rate_u;", ""),
            ("lam", "double lam;", f"|p0 n(x)| at the last sample (the {name}_WSTEP test)"),
            ("u", "double u;", u_text),
            ("x", f"double x[{name}_NX];", "the last sample")]


# ============================================================================ the vector design

def vector_functions(asm: Assembly) -> dict[str, CFunction]:
    """The sampled functions of a Runge-Kutta method on the vector observer."""
    return sampled(asm, _vector_init, _vector_step)


def vector_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
    """NAME_state of a Runge-Kutta method on the vector observer (u with a controller, x only
    for a stage inside the interval)."""
    nw, nu, nx = f"{name}_NW", f"{name}_NU", f"{name}_NX"
    rows = [("z", f"double z[{nw}];", "observer state z at the last sample"),
            ("rate_0", f"double rate_0[{nw}];",
             "D(x) w_hat + L_f phi(x) at the last sample: dz/dt = -P0 (rate_0 + drift_u u)"),
            ("drift_u", f"double drift_u[{nw}][{nu}];", "L_g1 phi at the last sample")]
    if has_ctrl:
        rows.append(("u", f"double u[{nu}];", array_input_text(has_ctrl)))
    if any(c != 1 for c in method.tableau.c[1:]):
        rows.append(("x", f"double x[{nx}];", "the last sample"))
    return rows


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
    d0, du = asm.drift(b, xs)
    D = b.matrix("n", q, xs)
    free = [d.add(d0[i], *(d.times(D[i][j], w[j]) for j in range(q))) for i in range(q)]
    if u is None:
        return free, du
    return [d.add(free[i], *(d.times(du[i][k], u[k]) for k in range(m)
                             if not d.is_const(du[i][k], 0.0))) for i in range(q)]


def _minus_p0(asm, b, v) -> list[int]:
    """-P0 v."""
    q = asm.q
    d = b.dag
    P0 = b.gain()
    return [d.scale(d.add(*(d.times(P0[i][j], v[j]) for j in range(q))), -1.0)
            for i in range(q)]


def _stage(asm, b, xs, w, u) -> list[int]:
    """-(P0 D(xs)) w - P0 L_(f+g1 u) phi(xs): a stage after the first, with P0 D and P0 L
    formed apart from w, whose value comes from the stage before (more operations than
    -P0 (D w + L), about 1 % faster for the arm's rk4 at gcc -O2)."""
    q, m = asm.q, asm.m
    d = b.dag
    d0, du = asm.drift(b, xs)
    D = b.matrix("n", q, xs)
    P0 = b.gain()
    lie = [d.add(d0[i], *(d.times(du[i][k], u[k]) for k in range(m)
                          if not d.is_const(du[i][k], 0.0))) for i in range(q)]
    out = []
    for i in range(q):
        pd = [d.add(*(d.times(P0[i][k], D[k][j]) for k in range(q))) for j in range(q)]
        pl = d.add(*(d.times(P0[i][k], lie[k]) for k in range(q)))
        out.append(d.scale(d.add(pl, *(d.times(pd[j], w[j]) for j in range(q))), -1.0))
    return out


def _vector_init(asm: Assembly) -> CFunction:
    """z = -p(x0), so that w_hat = 0 and rate_0 = drift_0(x0) (D w_hat = 0)."""
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    xs = b.states("x0")
    z0 = [d.scale(p, -1.0) for p in b.vector("p", asm.q, xs)]
    r0, du = _inner(asm, b, xs, [d.const(0.0)] * q, None)
    outs = (entries("s->z", z0, "w_hat = z + p(x0) = 0: z = -p(x0)")
            + entries("s->rate_0", r0, "the rate at x0 and z: z_dot = -P0 (rate_0 + drift_u u), "
                                       "rate_0 = D(x0) w_hat + L_f phi(x0) = L_f phi(x0)")
            + entries("s->drift_u", du))
    if asm.design.control is not None:
        outs += entries("s->u", [d.const(0.0)] * m)
    if _keeps_x(asm):
        outs += entries("s->x", xs)
    blk = asm.emit(b, outs)
    return CFunction(blk.lines, blk.ops)


def _keeps_x(asm) -> bool:
    """Whether a stage after the first is not at the new sample (x interpolated, or the previous
    x): only then does the state keep x (Euler does not)."""
    return any(c != 1 for c in asm.method.tableau.c[1:])


def _vector_z_new(asm, b, xs, z, dt, u_in) -> list[int]:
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
        p_c = b.vector("p", q, x_c)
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


def _vector_step(asm: Assembly, step: bool) -> CFunction:
    """observer_update (``step`` False) or dobc_step of a Runge-Kutta method on the vector ż:
    every new value held in a local, checked finite (z[0] as soon as it is computed,
    :func:`~dobc_sym.backends.c.flags.held_split`), then the stores."""
    q, m = asm.q, asm.m
    b = asm.builder()
    d = b.dag
    xs = b.states()
    dt = b.leaf("dt")
    u_in = asm.input_leaves(b, step)
    z = [b.leaf(f"s->z[{i}]") for i in range(q)]
    z_new = _vector_z_new(asm, b, xs, z, dt, u_in)
    w_new = [d.add(zn, p) for zn, p in zip(z_new, b.vector("p", asm.q, xs))]
    r0, du = _inner(asm, b, xs, w_new, None)
    outs = (entries("s->z", z_new, f"{asm.method.title} on z_dot = -P0 (D(x) (z + p(x)) + "
                                   "L_(f+g1 u) phi(x)), x linear between the samples, the input "
                                   "held; stage 1 from the previous sample's rate (kept in s)")
            + entries("s->rate_0", r0, "the rate at this sample and z for the next interval: "
                                       "z_dot = -P0 (rate_0 + drift_u u_applied), rate_0 = D(x) "
                                       "w_hat + L_f phi(x), drift_u = L_g1 phi(x)")
            + entries("s->drift_u", du))
    if _keeps_x(asm):
        outs += entries("s->x", xs)
    if step:
        u_next = b.vector("control", m, xs, w_hat=w_new)
        outs += entries("s->u", u_next, "u = alpha(x, r) + beta(x) w_hat") + entries("u", u_next)
    outs += entries("w_hat", w_new, W_COMMENT)
    blk = calls_first(asm, b, outs)
    check_store_order(blk.lines)
    return held_split(asm, blk, step)


#: the function table's comparisons (Min, Max, sign, Heaviside): cheap, not libm calls that
#: spill registers, and a clamp of u reads the new estimate, so they stay where they are used
_IN_PLACE = frozenset({"fmin", "fmax", "sign", "heaviside"})


def _hoisted(dag: Dag, order) -> list[int]:
    """The calls :func:`calls_first` prints first: every libm call but those of ``_IN_PLACE``
    and those whose arguments read one (hoisting them would compute the values they read in
    the first block and again in the second)."""
    stays: set[int] = set()
    out = []
    for n in order:
        reads = any(k in stays for k in dag.kids(n))
        if dag.kind[n] == "call":
            if reads or dag.data[n][0] in _IN_PLACE:
                stays.add(n)
            else:
                out.append(n)
        elif reads:
            stays.add(n)
    return out


def calls_first(asm, b, outs) -> Block:
    """``outs`` printed with ``hold``, their libm calls first, one after the other, before any
    other value: every xmm register is the caller's to save (SysV), so a value computed before
    a call is spilled to the stack and reloaded; with the calls first only their results are.
    Two blocks: the calls (``const double tN = cos(q2);``), then the rest over a copy of the
    DAG in which each call is a leaf read from its local."""
    dag = b.dag
    order = postorder(dag, [o.node for o in outs])
    calls = _hoisted(dag, order)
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
        elif k == "call":                # one that stays where it is used (:func:`_hoisted`)
            name, args = dag.data[n]
            memo[n] = new.call(name, [memo[a] for a in args])
        else:
            raise AssertionError(f"a {k} node in a sampled function")
    rest = asm.emit(SimpleNamespace(dag=new),
                    [Output(o.stmt, memo[o.node], o.comment) for o in outs],
                    taken=frozenset(declared), hold=True)
    text = {**rest.text, **first.text}
    return Block(lines=lines + rest.lines, ops=first.ops + rest.ops, text=text,
                 held=rest.held, finite=rest.finite, covers=rest.covers,
                 weak=first.weak | rest.weak, stores=len(lines) + rest.stores)
