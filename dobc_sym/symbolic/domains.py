"""The functions' own domains, certified over the [domain] box as denominators are (issue 20,
item 17): sqrt(a) and a**(1/3) need a ≥ 0 (C's sqrt and pow return NaN below), log(a) needs
a > 0, asin(a) and acos(a) need |a| ≤ 1.

Each condition is proved by interval branch and bound (:func:`holds`): a sub-box whose
enclosure satisfies it is done, a sub-box whose centre certifiably violates it is the witness.
:func:`domain_warnings` turns every condition that is not proved into a warning naming the
field, the function and — when one is found — a point of the domain where the expression is
not defined; without a point it says only that the condition could not be certified, which is
true.  A warning never stops the design: the observer is produced, and the generated code
reports a value that is not finite (its ERANGE code) if the state goes there.
"""
from __future__ import annotations

from typing import Mapping

import sympy as sp

from .. import functions
from .enclosure import enclosure, point_enclosure
from .interval import Undefined
from .zeros import exact, format_point

#: sub-boxes one condition may take before it is called undecided
MAX_BOXES = 2_000


def conditions(expr: sp.Expr) -> list[tuple[str, str, sp.Expr]]:
    """(function, condition, argument) for each function of ``expr`` with a domain of its own:
    the condition is ">= 0", "> 0" or "|a| <= 1"."""
    out = []
    for node in sp.preorder_traversal(expr):
        if node.is_Pow and not node.exp.is_Integer and node.exp.is_number:
            name = "sqrt" if abs(node.exp) == sp.Rational(1, 2) else f"**({node.exp})"
            out.append((name, ">= 0", node.base))
        elif (spec := functions.of(node)) is not None:
            if spec.name == "log":
                out.append(("log", "> 0", node.args[0]))
            elif spec.name in ("asin", "acos"):
                out.append((spec.name, "|a| <= 1", node.args[0]))
    return list(dict.fromkeys(out))


def _satisfied(condition: str, lo: float, hi: float) -> bool:
    return {">= 0": lo >= 0, "> 0": lo > 0, "|a| <= 1": -1 <= lo and hi <= 1}[condition]


def _violated(condition: str, lo: float, hi: float) -> bool:
    return {">= 0": hi < 0, "> 0": hi <= 0, "|a| <= 1": hi < -1 or lo > 1}[condition]


def holds(arg: sp.Expr, condition: str, box: Mapping, fixed: Mapping) -> tuple[bool, dict | None]:
    """(True, None) when ``condition`` is proved for ``arg`` over ``box``; (False, point) with a
    point where it certifiably fails; (False, None) when neither was found within MAX_BOXES."""
    stack = [{x: (float(lo), float(hi)) for x, (lo, hi) in box.items()}]
    count = 0
    while stack:
        b = stack.pop()
        count += 1
        if count > MAX_BOXES:
            return False, None
        try:
            e = enclosure(arg, {**fixed, **b}, precision=53)
            if _satisfied(condition, float(e.a), float(e.b)):
                continue
        except Undefined:
            pass
        centre = {x: exact((lo + hi) / 2) for x, (lo, hi) in b.items()}
        got = point_enclosure(arg, {**fixed, **centre})
        if got is not None and _violated(condition, float(got[0]), float(got[1])):
            return False, centre
        x = max(b, key=lambda v: b[v][1] - b[v][0])
        lo, hi = b[x]
        mid = (lo + hi) / 2
        stack += [{**b, x: (mid, hi)}, {**b, x: (lo, mid)}]
    return True, None


_WORDS = {">= 0": "negative", "> 0": "not positive", "|a| <= 1": "outside [-1, 1]"}


def domain_warnings(system, fields: Mapping[str, sp.Expr]) -> tuple[str, ...]:
    """A warning for each function of the model's ``fields`` whose domain condition is not
    proved over the [domain] box (module docstring); states without a domain are not checked."""
    values = dict(system.parameter_values)
    states = set(system.states)
    out = []
    for name, expr in fields.items():
        for fn, condition, arg in conditions(expr):
            over = [s for s in arg.free_symbols if s in states]
            if not over or any(s not in system.domain for s in over):
                continue
            box = {s: system.domain[s] for s in sorted(over, key=lambda s: s.name)}
            ok, point = holds(arg, condition, box, values)
            if ok:
                continue
            where = f"{name} = {sp.sstr(expr)}"
            if point is not None:
                out.append(f"{where} {_not_defined(fn, condition, arg, point)} (where the "
                           "generated code evaluates it, its result is not finite)")
            else:
                out.append(f"{where}: {fn} needs {_need(condition, arg)}, which could not "
                           "be certified over the domain")
    return tuple(out)


def _not_defined(fn: str, condition: str, arg: sp.Expr, point: Mapping) -> str:
    """The words for a function whose argument fails its condition at ``point``."""
    return (f"is not defined at {format_point(point)} in the domain: {fn} needs "
            f"{_need(condition, arg)}, and it is {_WORDS[condition]} there")


def _need(condition: str, arg: sp.Expr) -> str:
    """The condition on ``arg`` in words: x1 >= 0, |4*x1| <= 1."""
    shown = sp.sstr(arg)
    return f"|{shown}| <= 1" if condition == "|a| <= 1" else f"{shown} {condition}"


def outside_domain(expr: sp.Expr, box: Mapping, fixed: Mapping) -> str | None:
    """Why ``expr`` is not defined over ``box``: the first function of it whose argument
    certifiably fails its condition at a point of the box (sqrt of a negative number, ...), in
    words naming the function and the point; None when no such point is found."""
    known = set(box) | set(fixed)
    for fn, condition, arg in conditions(expr):
        over = sorted((s for s in arg.free_symbols if s in box), key=lambda s: s.name)
        if not over or not arg.free_symbols <= known:
            continue
        ok, point = holds(arg, condition, {s: box[s] for s in over}, fixed)
        if point is not None:
            return _not_defined(fn, condition, arg, point)
    return None
