"""The one table of the functions a model may use.

Each entry gives everything every stage needs to know of one function: the name a model file
writes and how many arguments it takes (the parser), the sympy function it builds, how it is
differentiated (the Lie derivatives), its rigorous interval rule (the certificates), its C
spelling (the C backend) and its CasADi operation (the CasADi backend and the simulation).
Adding a function is one new entry here; nothing else lists functions.

``sqrt`` builds a power (sympy writes sqrt(x) as x**(1/2)), so it has no class of its own: powers
are handled by every stage as an operation, not as a function.  Likewise ``step`` builds
``Heaviside`` (its alias) and ``sat(x, lo, hi)`` builds ``Min(Max(x, lo), hi)``.

The step-like functions (#24 item 2) have a stated value at their jumps and no derivative where
they jump or kink: ``sign(x)`` is -1, 0, 1 for x < 0, x = 0, x > 0; ``Heaviside(x)``
(= ``step(x)``) is 0 for x < 0, 1 for x > 0 and 1/2 at x = 0 (sympy's, NumPy's
``heaviside(x, 0.5)`` and CasADi's ``heaviside``); ``Min``/``Max`` take two or more arguments;
``sat(x, lo, hi)`` is ``min(max(x, lo), hi)`` (so ``hi`` when ``lo > hi``, which a model may not
write with numbers).  Their partial derivatives raise
:class:`NoDerivative`: a Lie derivative through them does not exist everywhere, and the design
says where it met one rather than differentiating a step into a Dirac impulse.  A zero partial
would be wrong for the steps: the design reads "every partial is zero" as "does not depend on
the state" (:func:`~dobc_sym.symbolic.lie.state_dependence`), and sign(x1) is not constant.
``Abs`` keeps its derivative: the design's own step :class:`AbsSlope`, printed and generated as
sign(x) by every backend but never the ``sign`` a model writes (sympy compares types).  A second
derivative through it is a Dirac impulse, which the Lie derivatives drop only where a factor
that vanishes where its argument does multiplies it (x·δ(x) = 0: x·|x|, quadratic drag, stays
twice differentiable, d²(x·|x|)/dx² = 2 sign(x)) and refuse, naming the model's ``Abs``,
anywhere else (:mod:`~dobc_sym.symbolic.impulse`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import sympy as sp
from mpmath import iv

from .errors import DerivationError, ModelError
from .symbolic import interval as I
from .symbolic.internal import spoken


class NoDerivative(DerivationError):
    """A Lie derivative would need the derivative of a step or a kink (``node``), which does
    not exist everywhere; ``why`` says so in words.  :meth:`within` names where it appears."""

    def __init__(self, node: sp.Basic, why: str, where: str = "the design") -> None:
        self.node, self.why, self.where = node, why, where
        super().__init__(f"{where} differentiates {_shown(node)}: {why}; use it in a "
                         "disturbance or reference only, or in a part that is not differentiated")

    def within(self, where: str, system=None) -> "NoDerivative":
        """The same error said of ``where``; with ``system``, its node printed as the model's
        messages print (:func:`~dobc_sym.symbolic.internal.spoken`)."""
        return NoDerivative(self.node if system is None else spoken(self.node, system),
                            self.why, where)


def _shown(node: sp.Basic) -> str:
    text = sp.sstr(node)
    return text if len(text) <= 80 else text[:77] + "..."


def _partial(e: sp.Function, i: int) -> sp.Expr:
    return e.fdiff(i + 1)


class AbsSlope(sp.sign):
    """d|a|/da: sign(a) as the design's own object, made only by Abs's partial derivative.  Its
    class is named ``sign`` so that every printer and backend writes it as sign (its table
    entry shares sign's interval, C and CasADi spellings); it is never equal to a ``sign`` a
    model writes, whose derivative is refused outright, while the Lie derivatives drop this
    one's impulse where a vanishing factor multiplies it (:mod:`~dobc_sym.symbolic.impulse`)."""


AbsSlope.__name__ = "sign"          # the printers' spelling; __qualname__ keeps it picklable


def _abs_partial(e: sp.Function, i: int) -> sp.Expr:
    return AbsSlope(e.args[0])


def _slope_partial(e: sp.Function, i: int) -> sp.Expr:
    """A Dirac impulse: refused, and said of the ``Abs`` the model wrote."""
    a = e.args[0]
    raise NoDerivative(sp.Abs(a), f"its derivative {_shown(e)} is a step, which has no "
                       f"derivative where {_shown(a)} = 0")


def _no_partial(why: str) -> Callable[[sp.Function, int], sp.Expr]:
    def partial(e: sp.Function, i: int) -> sp.Expr:
        raise NoDerivative(e, why)
    return partial


@dataclass(frozen=True)
class Function:
    """One supported function (see the module's text for what each stage reads)."""

    name: str                                    # as written in a model file
    build: Callable[..., sp.Expr]                # the sympy constructor the parser calls
    arity: int                                   # arguments a model writes (the least, if variadic)
    cls: type | None                             # the sympy class of what ``build`` makes
    interval: Callable | None                    # mpmath intervals of the arguments -> interval
    c: str | None                                # C spelling (a libm function or our helper)
    casadi: str | None                           # attribute of the casadi module
    parity: str | None = None                    # "odd": f(-a) = -f(a), "even": f(-a) = f(a)
    partial: Callable[[sp.Function, int], sp.Expr] = _partial   # ∂f/∂(argument i)
    #: what the function needs of its arguments to be defined: ("divides by", d) (d ≠ 0) or
    #: ("takes the logarithm of", a) (a > 0), for the certificates' witnesses
    requires: Callable[..., list] = lambda *args: []
    variadic: bool = False                       # any number of arguments from ``arity`` on
    #: sympy's trailing arguments a model does not write (Heaviside's value at 0, 1/2): every
    #: stage reads the written ones (:meth:`operands`) and this value as part of the function
    fixed: tuple = ()
    #: intervals of the arguments -> whether the function may jump over them (atan2's branch
    #: cut): a zero derivative there does not make it constant (None: continuous where defined)
    cut: Callable | None = None

    def takes(self, count: int) -> bool:
        """Whether a model may call the function with ``count`` arguments."""
        return count >= self.arity if self.variadic else count == self.arity

    def arguments(self) -> str:
        """How many arguments it takes, in words (for messages)."""
        return f"{self.arity} or more arguments" if self.variadic else f"{self.arity} argument(s)"

    def operands(self, node: sp.Basic) -> tuple | None:
        """The arguments of ``node`` that the backends' operation takes (sympy's without the
        fixed tail), or None when ``node`` is not of the table's form (a count it does not
        take, a different fixed value: no stage has a rule for it)."""
        args, k = node.args, len(node.args) - len(self.fixed)
        if k < 0 or tuple(args[k:]) != self.fixed or not self.takes(k):
            return None
        return args[:k]


def _tan(x):
    """Increasing on each branch, and [x] lies within one where cos does not vanish over it."""
    I.div(iv.mpf(1), iv.cos(x))                  # raises where [x] reaches a pole
    return I.monotone(lambda p: I.div(iv.sin(p), iv.cos(p)), x)


def _cosh(x):
    return I.even(lambda p: (iv.exp(p) + iv.exp(-p)) / 2, x)


def _asin(x):
    I.asin_acos_arg(x)                           # raises outside [-1, 1]
    return I.monotone(lambda p: iv.atan2(p, I.asin_acos_arg(p)), x)


def _acos(x):
    I.asin_acos_arg(x)
    return I.monotone(lambda p: iv.atan2(I.asin_acos_arg(p), p), x, increasing=False)


def _tanh(x):  # tanh(x) = 1 - 2/(exp(2x)+1): one occurrence of x, so a tight enclosure
    return iv.mpf(1) - iv.mpf(2) / (iv.exp(2 * x) + 1)


def _atan2(y, x):
    if I.contains_zero(x) and I.contains_zero(y):
        raise I.Undefined("atan2 at the origin")
    if _atan2_cut(y, x):
        raise I.Undefined("atan2 across its branch cut")
    return iv.atan2(y, x)


def _atan2_cut(y, x) -> bool:
    """Whether the box reaches atan2's branch cut (y = 0, x <= 0), where it jumps by 2π."""
    return x.a <= 0 and I.contains_zero(y)


def _heaviside(x, at_zero):
    """0 below 0, 1 above, ``at_zero`` at 0 (exact values: the bounds need no rounding)."""
    if x.a > 0:
        return iv.mpf(1)
    if x.b < 0:
        return iv.mpf(0)
    lo = iv.mpf(0) if x.a < 0 else at_zero
    hi = iv.mpf(1) if x.b > 0 else at_zero
    return iv.mpf([lo.a, hi.b])


def _min(*xs):
    """[min of the lower bounds, min of the upper bounds]: exact, no rounding needed."""
    return iv.mpf([min(x.a for x in xs), min(x.b for x in xs)])


def _max(*xs):
    return iv.mpf([max(x.a for x in xs), max(x.b for x in xs)])


def _sat(x, lo, hi):
    """sat(x, lo, hi) = min(max(x, lo), hi); numeric bounds must have lo <= hi."""
    if lo.is_number and hi.is_number and bool(lo > hi):
        raise ModelError(f"sat(x, lo, hi) needs lo <= hi, not lo = {lo}, hi = {hi}")
    return sp.Min(sp.Max(x, lo), hi)


_STEP = "a step has no derivative"
_KINK = ("{} has no derivative where its arguments are equal (a kink; sat(x, lo, hi) is "
         "Min(Max(x, lo), hi))")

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
    Function("cosh", sp.cosh, 1, sp.cosh, _cosh, "cosh", "cosh", "even"),
    Function("asin", sp.asin, 1, sp.asin, _asin, "asin", "asin", "odd"),
    Function("acos", sp.acos, 1, sp.acos, _acos, "acos", "acos"),
    Function("atan", sp.atan, 1, sp.atan, lambda x: iv.atan2(x, iv.mpf(1)), "atan", "atan", "odd"),
    Function("atan2", sp.atan2, 2, sp.atan2, _atan2, "atan2", "atan2", cut=_atan2_cut),
    Function("Abs", sp.Abs, 1, sp.Abs, abs, "fabs", "fabs", "even", _abs_partial),
    Function("sign", sp.sign, 1, sp.sign, I.sign, "sign", "sign", "odd",
             partial=_no_partial(_STEP)),
    Function("Heaviside", sp.Heaviside, 1, sp.Heaviside, _heaviside, "heaviside", "heaviside",
             partial=_no_partial(_STEP), fixed=(sp.S.Half,)),
    Function("step", sp.Heaviside, 1, None, None, None, None),
    Function("Min", sp.Min, 2, sp.Min, _min, "fmin", "fmin",
             partial=_no_partial(_KINK.format("Min")), variadic=True),
    Function("Max", sp.Max, 2, sp.Max, _max, "fmax", "fmax",
             partial=_no_partial(_KINK.format("Max")), variadic=True),
    Function("sat", _sat, 3, None, None, None, None),
)

#: the design's own functions, which no model writes: their names are the design cache's only
#: (its operation ``"Abs'"``), never the parser's
_INTERNAL = (
    Function("Abs'", AbsSlope, 1, AbsSlope, I.sign, "sign", "sign", "odd", _slope_partial,
             cut=lambda x: I.contains_zero(x)),
)

#: name in a model file -> entry
FUNCTIONS: Mapping[str, Function] = {f.name: f for f in _ENTRIES}
#: the design cache's operation names: the model's functions and the design's own
OPERATIONS: Mapping[str, Function] = {**FUNCTIONS, **{f.name: f for f in _INTERNAL}}
#: sympy class -> entry (the functions that are classes of their own: all but sqrt)
BY_CLASS: Mapping[type, Function] = {f.cls: f for f in (*_ENTRIES, *_INTERNAL)
                                     if f.cls is not None}
#: named constants a model may use
CONSTANTS: Mapping[str, sp.Expr] = {"pi": sp.pi, "E": sp.E}


def of(e: sp.Basic) -> Function | None:
    """The entry of a function node of a sympy expression, None for anything else."""
    return BY_CLASS.get(type(e))


def in_table(e: sp.Basic) -> bool:
    """Whether every node of ``e`` is a number, a symbol, a sum, a product, a power or a
    function of the table: what every stage (the Lie derivatives, the certificates, the
    backends) knows.  sympy's simplify may leave the table: sign(x)**2 + 1 becomes
    Piecewise((1, Eq(x, 0)), (2, True)), whose condition no stage differentiates or prints."""
    return all(node.is_Add or node.is_Mul or node.is_Pow or of(node) is not None
               or (node.is_Atom and isinstance(node, sp.Expr))
               for node in sp.preorder_traversal(e))


#: the functions that jump where their (first) argument is 0
STEPS = (sp.Heaviside, sp.sign)
#: the table's functions without a derivative where they jump or kink (their partials raise
#: NoDerivative): the certificates that bound them treat a box across the jump as such
NO_DERIVATIVE = (*STEPS, sp.Min, sp.Max)


def step_arguments(exprs) -> list[sp.Expr]:
    """The arguments of the steps (Heaviside, sign) in ``exprs``, each once: where one is 0 its
    step takes its own value at the jump, which no box centre of a search samples."""
    return list(dict.fromkeys(node.args[0] for e in exprs for node in sp.preorder_traversal(e)
                              if isinstance(node, STEPS)))


def kink_at(exprs, point: Mapping[sp.Symbol, sp.Expr], states) -> sp.Basic | None:
    """The first step or kink of ``exprs`` that depends on ``states`` and sits exactly at
    ``point`` (a Heaviside or sign whose argument is 0 there, a Min/Max with two arguments tied
    at the extreme), or None: where the Jacobian of ``exprs`` does not exist at ``point``, which a
    linearisation there must say rather than take sympy's DiracDelta or average slope."""
    moved = set(states)
    for e in exprs:
        for node in sp.preorder_traversal(e) if isinstance(e, sp.Basic) else ():
            if not isinstance(node, (*STEPS, sp.Min, sp.Max)) or not (
                    node.free_symbols & moved):
                continue
            values = [a.xreplace(point) for a in
                      (node.args[:1] if isinstance(node, STEPS) else node.args)]
            if not all(v.is_number for v in values):
                continue
            if isinstance(node, STEPS):
                if values[0] == 0:
                    return node
            else:
                extreme = min(values) if isinstance(node, sp.Min) else max(values)
                if sum(1 for v in values if v == extreme) >= 2:
                    return node
    return None


def supported() -> str:
    """The list of supported functions, for error messages."""
    return ", ".join(FUNCTIONS)
