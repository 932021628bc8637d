"""The one table of the functions a model may use.

Each entry gives everything every stage needs to know of one function: the name a model file
writes and how many arguments it takes (the parser), the sympy function it builds, how it is
differentiated (the Lie derivatives), its rigorous interval rule (the certificates), its C
spelling (the C backend) and its CasADi operation (the CasADi backend and the simulation).
Adding a function is one new entry here; nothing else lists functions.

``sqrt`` builds a power (sympy writes sqrt(x) as x**(1/2)), so it has no class of its own: powers
are handled by every stage as an operation, not as a function.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import sympy as sp
from mpmath import iv

from .symbolic import interval as I


def _partial(e: sp.Function, i: int) -> sp.Expr:
    return e.fdiff(i + 1)


def _zero_partial(e: sp.Function, i: int) -> sp.Expr:
    return sp.S.Zero  # piecewise constant: the derivative is zero wherever it is defined


@dataclass(frozen=True)
class Function:
    """One supported function (see the module's text for what each stage reads)."""

    name: str                                    # as written in a model file
    build: Callable[..., sp.Expr]                # the sympy constructor the parser calls
    arity: int
    cls: type | None                             # the sympy class of what ``build`` makes
    interval: Callable | None                    # mpmath intervals of the arguments -> interval
    c: str | None                                # C spelling (a libm function or our helper)
    casadi: str | None                           # attribute of the casadi module
    parity: str | None = None                    # "odd": f(-a) = -f(a), "even": f(-a) = f(a)
    partial: Callable[[sp.Function, int], sp.Expr] = _partial   # ∂f/∂(argument i)
    #: what the function needs of its arguments to be defined: ("divides by", d) (d ≠ 0) or
    #: ("takes the logarithm of", a) (a > 0), for the certificates' witnesses
    requires: Callable[..., list] = lambda *args: []


def _tan(x):
    return I.div(iv.sin(x), iv.cos(x))


def _tanh(x):  # tanh(x) = 1 - 2/(exp(2x)+1): one occurrence of x, so a tight enclosure
    return iv.mpf(1) - iv.mpf(2) / (iv.exp(2 * x) + 1)


def _atan2(y, x):
    if I.contains_zero(x) and I.contains_zero(y):
        raise I.Undefined("atan2 at the origin")
    if x.a <= 0 and I.contains_zero(y):
        raise I.Undefined("atan2 across its branch cut")
    return iv.atan2(y, x)


_ENTRIES = (
    Function("sin", sp.sin, 1, sp.sin, iv.sin, "sin", "sin", "odd"),
    Function("cos", sp.cos, 1, sp.cos, iv.cos, "cos", "cos", "even"),
    Function("tan", sp.tan, 1, sp.tan, _tan, "tan", "tan", "odd",
             requires=lambda a: [("divides by", sp.cos(a))]),
    Function("exp", sp.exp, 1, sp.exp, iv.exp, "exp", "exp"),
    Function("log", sp.log, 1, sp.log, I.log, "log", "log",
             requires=lambda a: [("takes the logarithm of", a)]),
    Function("sqrt", sp.sqrt, 1, None, None, None, None),
    Function("tanh", sp.tanh, 1, sp.tanh, _tanh, "tanh", "tanh", "odd"),
    Function("sinh", sp.sinh, 1, sp.sinh, lambda x: (iv.exp(x) - iv.exp(-x)) / 2, "sinh", "sinh",
             "odd"),
    Function("cosh", sp.cosh, 1, sp.cosh, lambda x: (iv.exp(x) + iv.exp(-x)) / 2, "cosh", "cosh",
             "even"),
    Function("asin", sp.asin, 1, sp.asin, lambda x: iv.atan2(x, I.asin_acos_arg(x)), "asin",
             "asin", "odd"),
    Function("acos", sp.acos, 1, sp.acos, lambda x: iv.atan2(I.asin_acos_arg(x), x), "acos",
             "acos"),
    Function("atan", sp.atan, 1, sp.atan, lambda x: iv.atan2(x, iv.mpf(1)), "atan", "atan", "odd"),
    Function("atan2", sp.atan2, 2, sp.atan2, _atan2, "atan2", "atan2"),
    Function("Abs", sp.Abs, 1, sp.Abs, abs, "fabs", "fabs", "even"),
    Function("sign", sp.sign, 1, sp.sign, I.sign, "sign", "sign", "odd", _zero_partial),
)

#: name in a model file -> entry
FUNCTIONS: Mapping[str, Function] = {f.name: f for f in _ENTRIES}
#: sympy class -> entry (the functions that are classes of their own: all but sqrt)
BY_CLASS: Mapping[type, Function] = {f.cls: f for f in _ENTRIES if f.cls is not None}
#: named constants a model may use
CONSTANTS: Mapping[str, sp.Expr] = {"pi": sp.pi, "E": sp.E}


def of(e: sp.Basic) -> Function | None:
    """The entry of a function node of a sympy expression, None for anything else."""
    return BY_CLASS.get(type(e))


def supported() -> str:
    """The list of supported functions, for error messages."""
    return ", ".join(FUNCTIONS)
