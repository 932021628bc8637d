"""The local robust certificate (#23 item 5): the closed loop linearised at an operating point,
Hurwitz for every parameter in the box — certified by interval Routh–Hurwitz conditions, or
refuted with a parameter point and its unstable eigenvalue.  Always *local (linearised)*: it
says nothing of a step load or a large error that leaves the linearisation's neighbourhood
(the sampled analysis of :mod:`.sampled` is the check of those).

The closed loop (states x and the observer's z) is built symbolically with the true plant's
uncertain parameters as symbols and the design (observer, law) at its nominal values.  The
operating point is the model's ``[controller] equilibrium`` (default the origin) with the
references and the disturbance 0 and the observer at ŵ = 0 (z = −p(x*)); it must be an
equilibrium for every parameter of the box, checked exactly, or the certificate is skipped.

For det(sI − J(θ)) = s^N + a1 s^(N−1) + … + aN the conditions are the Hurwitz determinants
Δ1 … Δ(N−1) and aN (Δ_N = aN·Δ_(N−1)): all positive over the box iff the polynomial is Hurwitz
there (Routh–Hurwitz).  Each is bounded by interval branch and bound on the enclosures of
:mod:`dobc_sym.symbolic.enclosure`: a box whose enclosure is positive is done; a point where a
condition is certified ≤ 0 is the witness of failure.
"""
from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from ..design.lumped import nominal_values
from ..design.signals import signals
from ..symbolic.enclosure import Undefined, enclosure, point_enclosure

LABEL = "local (linearised)"
S = sp.Dummy("s")
#: the boxes and seconds the branch and bound of one condition may use
MAX_BOXES, SECONDS = 20_000, 30.0


@dataclass(frozen=True)
class LocalCertificate:
    """The verdict: "certified", "refuted", "undecided" or "skipped" (``reason`` says why)."""

    status: str
    reason: str
    operating_point: dict = field(default_factory=dict)   # state -> value
    coefficients: tuple = ()         # a1 … aN of the characteristic polynomial (strings)
    conditions: tuple = ()           # the Routh–Hurwitz conditions (strings), each > 0
    witness: dict = field(default_factory=dict)            # parameter -> value
    eigenvalue: complex | None = None                     # at the witness, Re >= 0
    label: str = LABEL

    def to_dict(self) -> dict:
        eig = self.eigenvalue
        return {"label": self.label, "status": self.status, "reason": self.reason,
                "operating_point": self.operating_point,
                "characteristic_polynomial": list(self.coefficients),
                "conditions": list(self.conditions), "witness": self.witness,
                "unstable_eigenvalue": None if eig is None else [eig.real, eig.imag]}


def closed_loop(design, references: dict | None = None):
    """(the states X = x then z, the right-hand side F(X) with the uncertain parameters as
    symbols, the design nominal; the references at ``references`` (default 0), the
    disturbance 0)."""
    system = design.system
    sig = signals(design)
    nominal = nominal_values(design)
    known = {s: v for s, v in system.parameters.items() if s not in system.parameter_ranges}
    zero = {**{r: 0 for r in system.references}, **(references or {}),
            **{w: 0 for w in sig.disturbances}}
    w_hat = dict(zip(sig.w_hat_symbols, sig.w_hat))
    u = [c.xreplace(w_hat).xreplace(zero).xreplace(nominal) for c in sig.control]
    inputs = dict(zip(sig.inputs, u))
    x_dot = sp.Matrix(list(system.f)).xreplace(known)
    for col, uk in zip(sig.g1, u):
        x_dot += sp.Matrix(list(col)).xreplace(known) * uk
    z_dot = [e.xreplace(inputs).xreplace(zero).xreplace(nominal) for e in sig.z_dot]
    return (*system.states, *sig.z), [*x_dot, *z_dot]


def operating_points(design) -> list[tuple[dict, dict]]:
    """The candidate operating points, as (x* and z* = −p(x*), the observer at ŵ = 0; the
    references there): the model's equilibrium (default the origin) with the references 0,
    then the [simulation] scenario's x0 with its references at t = 0."""
    system = design.system
    zero = {r: sp.Integer(0) for r in system.references}
    candidates = [(system.equilibrium or [0] * len(system.states), zero)]
    if system.simulation is not None:
        from ..sim.scenario import T, scenario_for
        sc = scenario_for(design)
        refs = {r: e.xreplace({T: 0}) for r, e in zip(system.references, sc.references)}
        candidates.append((list(sc.x0), {**zero, **refs}))
    out = []
    for x, refs in candidates:
        at = {s: v if isinstance(v, sp.Basic) else sp.Rational(v)
              for s, v in zip(system.states, x)}
        if all((at, refs) != o for o in out):
            out.append((at, refs))
    return [(_observer_at(design, at), refs) for at, refs in out]


def _observer_at(design, at: dict) -> dict:
    """``at`` with each observer state z* = −p(x*): the estimate z + p is 0 there, so ŵ = 0.
    The observer has one state per entry of p — q of them, or the exosystem's dimension for
    an exosystem observer, whose ŵ = C_w ξ̂ reads ξ̂ = z + p through C_w (#22) — so z pairs
    with p, never with ŵ."""
    sig, nominal = signals(design), nominal_values(design)
    return {**at, **{z: -p.xreplace(at).xreplace(nominal) for z, p in zip(sig.z, sig.p)}}


def equilibrium(design) -> tuple:
    """(states, right-hand side, the operating point, its references) of the first candidate
    of :func:`operating_points` that is an equilibrium for every parameter of the box (the
    residual simplifies to 0 exactly), or (..., None, the words of why none is)."""
    why = []
    for at, refs in operating_points(design):
        states, rhs = closed_loop(design, refs)
        residual = [sp.simplify(e.xreplace(at)) for e in rhs]
        moving = [str(states[i]) for i, r in enumerate(residual) if r != 0]
        if not moving:
            return states, rhs, at, refs
        why.append(f"at {_point_text(design, at, refs)}: {', '.join(moving)} "
                   f"move{'s' if len(moving) == 1 else ''}")
    return None, None, None, "; ".join(why)


def _point_text(design, at: dict, refs: dict) -> str:
    """The operating point as the words name it: the states, then the references that are not
    0 (two candidates at the same state differ in their references)."""
    shown = lambda v: f"{float(v):g}" if v.is_number else sp.sstr(v)  # noqa: E731
    words = [f"{s} = {shown(at[s])}" for s in design.system.states]
    words += [f"{r} = {shown(v)}" for r, v in refs.items() if v != 0]
    return ", ".join(words)


def hurwitz_conditions(coefficients: list) -> list:
    """Δ1 … Δ(N−1) and aN of s^N + a1 s^(N−1) + … + aN (``coefficients`` [a1, …, aN])."""
    n = len(coefficients)
    a = [sp.Integer(1), *coefficients]
    entry = lambda i, j: a[2 * j - i + 1] if 0 <= 2 * j - i + 1 <= n else 0  # noqa: E731
    hurwitz = sp.Matrix(n, n, lambda i, j: entry(i, j))
    dets = [sp.cancel(hurwitz[:k, :k].det(method="berkowitz")) for k in range(1, n)]
    return [*dets, sp.cancel(a[n])]


def certify(design) -> LocalCertificate:
    """The local certificate of ``design`` over its parameter box (module docstring)."""
    system = design.system
    if design.control is None:
        return LocalCertificate("skipped", "the model has no controller (no closed loop)")
    box = {s: (float(lo), float(hi)) for s, (lo, hi) in system.parameter_ranges.items()}
    states, rhs, at, refs = equilibrium(design)
    if states is None:
        return LocalCertificate("skipped", "no operating point tried is an equilibrium of the "
                                f"closed loop for every parameter in the box ({refs})")
    shown = {s.name: float(at[s]) for s in system.states}
    jac = sp.Matrix([[sp.diff(e, x).xreplace(at) for x in states] for e in rhs])
    jac = jac.applyfunc(sp.cancel)
    coeffs = [sp.cancel(c) for c in jac.charpoly(S).all_coeffs()[1:]]
    conditions = hurwitz_conditions(coeffs)
    words = tuple(sp.sstr(c) for c in coeffs), tuple(sp.sstr(c) for c in conditions)
    for cond in conditions:
        verdict, point = positive_over(cond, box)
        if verdict == "refuted":
            return LocalCertificate(
                "refuted", f"the Routh–Hurwitz condition {sp.sstr(cond)} > 0 fails at "
                f"{_text(point)}: the linearised closed loop is not Hurwitz there", shown,
                *words, {s.name: v for s, v in point.items()}, _unstable(jac, point))
        if verdict == "undecided":
            return LocalCertificate(
                "undecided", f"the Routh–Hurwitz condition {sp.sstr(cond)} > 0 could not be "
                f"certified within the budget (smallest value found near {_text(point)})",
                shown, *words)
    return LocalCertificate("certified", "the linearised closed loop at the operating point is "
                            "Hurwitz for every parameter in the box (Routh–Hurwitz conditions "
                            "bounded by interval branch and bound)", shown, *words)


def _text(point: dict) -> str:
    return ", ".join(f"{s} = {v:.6g}" for s, v in point.items())


def _unstable(jac: sp.Matrix, point: dict) -> complex:
    """The eigenvalue of largest real part of J at ``point`` (computed in doubles)."""
    values = {s: sp.Float(v, 30) for s, v in point.items()}
    numeric = np.array(jac.xreplace(values).evalf(), dtype=float)
    eig = np.linalg.eigvals(numeric)
    return complex(eig[np.argmax(eig.real)])


def positive_over(expr: sp.Expr, box: dict, *, max_boxes: int = MAX_BOXES,
                  seconds: float = SECONDS) -> tuple[str, dict]:
    """("certified", {}) when ``expr`` > 0 over ``box`` is proved; ("refuted", point) at a
    point where it is certified ≤ 0; ("undecided", the point of the smallest
    value seen) when the budget runs out first.  Corners and the centre are tried first."""
    names = list(box)
    widths = {s: box[s][1] - box[s][0] for s in names}
    deadline = time.monotonic() + seconds
    best = (math.inf, {})

    def value(point: dict):
        nonlocal best
        got = point_enclosure(expr, point, precision=53)
        if got is None:           # not defined there: no verdict from this point
            return None
        if got[1] <= 0:
            return "refuted"
        if got[0] < best[0]:
            best = (got[0], dict(point))
        return None

    corners = [dict(zip(names, c)) for c in
               itertools.islice(itertools.product(*(box[s] for s in names)), 1024)]
    for point in [*corners, {s: 0.5 * (lo + hi) for s, (lo, hi) in box.items()}]:
        if value(point):
            return "refuted", point
    heap, tick, count = [(-math.inf, 0, dict(box))], itertools.count(1), 0
    while heap:
        _, _, b = heapq.heappop(heap)
        count += 1
        try:
            enc = enclosure(expr, b, precision=53)
            lower = float(enc.a)
        except (Undefined, ZeroDivisionError, ValueError, OverflowError):
            lower = -math.inf
        if lower > 0:
            continue
        if count > max_boxes or time.monotonic() > deadline:
            return "undecided", best[1]
        s = max(names, key=lambda v: (b[v][1] - b[v][0]) / widths[v])
        lo, hi = b[s]
        mid = 0.5 * (lo + hi)
        for half in ({**b, s: (lo, mid)}, {**b, s: (mid, hi)}):
            centre = {v: 0.5 * (a + c) for v, (a, c) in half.items()}
            if value(centre):
                return "refuted", centre
            heapq.heappush(heap, (lower, next(tick), half))
    return "certified", {}


__all__ = ["LABEL", "LocalCertificate", "certify", "closed_loop", "equilibrium",
           "hurwitz_conditions", "operating_points", "positive_over"]
