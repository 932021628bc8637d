"""The sampled functions ``init``, ``observer_update`` and ``dobc_step``: one builder per
(kind of discretization, shape) in :data:`BUILDERS` (:mod:`dobc_sym.design.discrete`; the
vector builders are :mod:`.vector_steps`'s).  The scalar ones:

``runge_kutta`` (euler, rk4, any explicit tableau): the state carries the observer's rate from
the previous sample, affine in z and in the input: ż = rate_z·z + rate_0 + rate_u·(u − s->u),
where s->u is the input the rate assumes (the last u of dobc_step, 0 after init).  dobc_step
folds its own law u = α + β(z + p) into rate_z and rate_0 (eq. 8 into eq. 3), so its next
update needs no input at all and z's recurrence is one multiply-add (rate_z is 0 when the
disturbance is matched).  ``s->lam`` = |p0 n(x)| at the previous sample, for the WSTEP flag.

``lowpass``: the state carries ŵ, φ = L_f^(ρ−1)h, n and D = L_(f+g1u)φ (split in the input) at
the previous sample, so a sample evaluates them at the new x only.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from fractions import Fraction
from typing import Callable, Sequence

from ...codegen.cprint import Named, Output, comment
from ...design import discrete
from . import vector_steps
from .assembly import (LAM_COMMENT, Assembly, Builder, CFunction, at_fraction, is_vector,
                       sampled)

RATE_COMMENT = ("the observer's rate over the next interval, eq. (3) at this sample: "
                "z_dot = rate_z*z + rate_0 + rate_u*(u_applied - s->u)")
DRIFT_COMMENT = ("D = L_(f+g1 u) L_f^(rho-1) h at this sample, affine in the input: "
                 "D = drift_0 + drift_u*u")
LOWPASS_COMMENT = ("w_hat = a w_hat_prev + (1 - a) w_tilde: the model-inverse estimate "
                   "w_tilde = (phi(x) - phi(x_prev))/(n_bar dt) - (D(x_prev) + D(x))/(2 n_bar) "
                   "low-passed with the exact pole a of dw_hat/dt = p0 n (w - w_hat) "
                   "(eqs. 3, 5, 10); stable for every dt > 0")
P_COMMENT = "eq. (6): p(x) = p0 L_f^(rho-1) h(x), once per sample"
U_COMMENT = "eq. (8): u = alpha(x, r) + beta(x) w_hat"


def sampled_functions(asm) -> dict[str, CFunction]:
    """init, observer_update and (with a controller) dobc_step of ``asm``'s discretization,
    by the builder of its (kind, shape) in :data:`BUILDERS`."""
    return BUILDERS[(asm.method.kind, is_vector(asm.design))].functions(asm)


# ============================================================================ Runge-Kutta

def _rates(asm: Assembly, b: Builder, xs: list[int], with_control: bool):
    """(p(x), ŵ-free α, β, rate_z, rate_0, rate_u) at the sample x, for the next interval."""
    d = b.dag
    px = b.instantiate("p", xs)
    z_next = d.unknown("z")           # z at the start of the next interval
    u_next = d.unknown("u")           # the input over the next interval
    _, rate_u = b.split(b.instantiate("z_dot", xs, z=z_next, u=u_next), u_next)
    alpha = beta = None
    if with_control:
        w_hat = d.unknown("w_hat")
        alpha, beta = b.split(b.instantiate("control", xs, w_hat=w_hat), w_hat)
        law = d.add(alpha, d.times(beta, d.add(z_next, px)))
        _, rate_z = b.split(b.instantiate("z_dot", xs, z=z_next, u=law), z_next)
        # rate_0 = ż(z = −p, u = α) + rate_z·p: ż at ŵ = 0, where z + p cancels exactly;
        # with a matched disturbance rate_z is 0 (Theorem 3: l g2 = l g1 g0) and so is the
        # second term
        at_zero = b.instantiate("z_dot", xs, z=d.scale(px, -1.0), u=alpha)
        rate_0 = d.add(at_zero, d.times(rate_z, px))
    else:
        rate_0, rate_z = b.split(b.instantiate("z_dot", xs, z=z_next, u=b.leaf("s->u")), z_next)
    return px, alpha, beta, rate_z, rate_0, rate_u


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
    px, alpha, beta, rate_z, rate_0, rate_u = _rates(asm, b, xs, step)
    lam = b.lam(xs)
    w_new = d.add(z_new, px)
    named.insert(0, Named("p_x", px, P_COMMENT))
    named.append(Named("w_est", w_new, "eq. (3): w_hat = z + p(x)"))
    named.append(Named("lam", lam, LAM_COMMENT))
    outputs = [Output("s->z = {};", z_new)]
    if step:
        u_new = d.add(alpha, d.times(beta, w_new))
        named.append(Named("u_new", u_new, U_COMMENT))
        comment = RATE_COMMENT + ", with this u = alpha + beta (z + p) folded in (eq. 8)"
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
    return asm.function(b, outputs, named, flags=True, inputs=asm.inputs(step))


def _runge_kutta(asm: Assembly) -> dict[str, CFunction]:
    return sampled(asm, _rk_init, _rk_step)


# ============================================================================ low-pass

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
                                        inputs=asm.inputs(step)))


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


def _lowpass(asm: Assembly) -> dict[str, CFunction]:
    return sampled(asm, _lowpass_init, _lowpass_step)


def _rk_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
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


def _lowpass_state(name: str, method, has_ctrl: bool) -> list[tuple[str, str, str]]:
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


@dataclass(frozen=True)
class Strategy:
    """The C of one (kind, shape): its sampled functions, the rows of NAME_state, and whether
    those rows (less :data:`POLE_CACHE`) are the registry's state of the method."""

    functions: Callable
    state: Callable
    registry_state: bool = True
    summary: str | None = None      # observer_update's line, where not the registry's


#: (kind of discretization, vector shape) -> its strategy (sampled functions, state): the one
#: table of the C step strategies (the scalar exact pole and folded-u recurrence, the vector
#: solve and P0 kept outside); a new kind needs one entry per shape here
BUILDERS = {
    (discrete.RUNGE_KUTTA, False): Strategy(_runge_kutta, _rk_state),
    (discrete.LOWPASS, False): Strategy(_lowpass, _lowpass_state),
    # the vector Runge-Kutta state keeps P0 outside the rate (drift_u, not rate_u: the input
    # enters when it is applied), no |p0 n| (its WSTEP test is a constant), no rate_z (z is
    # known at the sample), x only for stages inside the interval: not the registry's state
    (discrete.RUNGE_KUTTA, True): Strategy(vector_steps.runge_kutta, vector_steps.rk_state,
                                           registry_state=False),
    (discrete.LOWPASS, True): Strategy(vector_steps.lowpass, vector_steps.lowpass_state,
                                       summary=vector_steps.LOWPASS_SUMMARY),
}
