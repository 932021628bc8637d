"""sympy expressions -> CasADi SX: the generic translator, which knows no designs.

:class:`Translator` maps sympy expressions over a fixed map of symbols to CasADi SX; the
design's Functions built with it (the observer, the composite law, the closed loop) are
:mod:`dobc_sym.casadi_design`'s, above design/ (#21 item 4).

The translation walks the expression *graph* (the derivation shares nodes; a
tree walk would be exponential) iteratively with an explicit stack, memoised by *structure*: each
node gets a number from its class and its arguments' numbers (hash-consing, linear in the
distinct objects), so equal subexpressions become CasADi operations once whether or not sympy's
cache made them one object, and the Functions' bytes depend on the expressions alone, not on
what the process derived before (#21 item 7).  Signs are carried beside each
node's magnitude, so that ``a + (-1)·b`` becomes ``a - b`` and a product of negated factors
needs no negation; ``x**k`` uses CasADi's ``constpow`` (which CasADi expands into ``sq`` and
products for integers), half-integer powers use ``sqrt``.
"""
from __future__ import annotations

import math
import operator
from functools import reduce
from typing import Any, Mapping

import casadi as ca
import sympy as sp

from .. import functions
from ..errors import TranslationError

#: what the translator accepts, for its errors
SUPPORTED = "Symbol, numbers, pi, E, Add, Mul, Pow, " + ", ".join(
    f.name for f in functions.FUNCTIONS.values() if f.casadi)

def _numeric_exponent(e: sp.Basic) -> bool:
    return e.is_Rational or e.is_Float


def _negative_power(a: sp.Basic) -> bool:
    """``a`` is base**e with a negative numeric e (a denominator of a product)."""
    return a.is_Pow and _numeric_exponent(a.args[1]) and a.args[1].is_negative


def _describe(node: sp.Basic) -> str:
    text = sp.sstr(node) if _small(node) else f"{type(node).__name__}(...)"
    return text if len(text) <= 80 else text[:77] + "..."


def _small(node: sp.Basic, limit: int = 50) -> bool:
    count, stack = 0, [node]
    while stack:
        count += 1
        if count > limit:
            return False
        stack.extend(stack.pop().args)
    return True


class Translator:
    """sympy expressions -> CasADi SX over a fixed map of symbols, one SX per distinct node.

    Each node is stored as ``(negative, magnitude)`` with value ``-magnitude`` when negative;
    the negation is only built where a value is used outside a sum or a product.  Nodes are
    memoised by their structural number (:meth:`_number`), so a translator can be used for
    several expressions that share subexpressions, as objects or only as equal structures.
    Symbols may be bound after construction (before they are met); a bound symbol is never
    rebound.
    """

    def __init__(self, symbols: Mapping[sp.Symbol, Any] | None = None):
        self._symbols: dict[sp.Symbol, ca.SX] = {}
        self._numbers: dict[int, tuple[int, sp.Basic]] = {}   # id -> (number, node kept alive)
        self._table: dict[tuple, int] = {}                   # structure -> number
        self._memo: dict[int, tuple[bool, ca.SX]] = {}        # number -> (negative, magnitude)
        self._negated: dict[int, ca.SX] = {}
        self._powers: dict[tuple, tuple[bool, ca.SX]] = {}
        for s, v in (symbols or {}).items():
            self.bind(s, v)

    def bind(self, symbol: sp.Symbol, value: Any) -> None:
        if symbol in self._symbols:
            raise ValueError(f"{symbol} is bound already")
        self._symbols[symbol] = ca.SX(value)

    # -- public
    def __call__(self, expr: Any, what: str = "expression") -> ca.SX:
        """The SX of ``expr`` (a sympy expression or a plain number)."""
        if isinstance(expr, (int, float)) and not isinstance(expr, bool):
            expr = sp.Float(expr) if isinstance(expr, float) else sp.Integer(expr)
        if not isinstance(expr, sp.Basic):
            raise TranslationError(f"{what}: cannot translate a {type(expr).__name__} to CasADi")
        try:
            self._walk(expr)
        except TranslationError as exc:
            raise TranslationError(f"{what}: {exc}") from None
        return self._value(expr)

    def vector(self, exprs, what: str = "expression") -> ca.SX:
        """A column of the SX of each expression."""
        return ca.vertcat(*[self(e, f"{what}[{i}]") for i, e in enumerate(exprs)])

    # -- structural numbers
    def _number(self, root: sp.Basic) -> int:
        """The number of ``root``'s structure: one number for equal expressions, computed once
        per distinct object (an atom by its class and value, an operation by its class and its
        arguments' numbers), so comparing large equal graphs never walks them as trees."""
        numbers = self._numbers
        stack: list[tuple[sp.Basic, bool]] = [(root, False)]
        while stack:
            node, ready = stack.pop()
            if id(node) in numbers:
                continue
            if node.args and not ready:
                stack.append((node, True))
                stack.extend((a, False) for a in node.args if id(a) not in numbers)
                continue
            key = ((type(node), node) if not node.args else
                   (node.func, *(numbers[id(a)][0] for a in node.args)))
            numbers[id(node)] = (self._table.setdefault(key, len(self._table)), node)
        return numbers[id(root)][0]

    # -- the walk
    def _walk(self, root: sp.Basic) -> None:
        memo, number = self._memo, self._number
        number(root)
        stack: list[tuple[sp.Basic, bool]] = [(root, False)]
        while stack:
            node, ready = stack.pop()
            k = number(node)
            if k in memo:
                continue
            if not node.args:
                memo[k] = self._atom(node)
            elif ready:
                memo[k] = self._build(node)
            else:
                _check_supported(node)  # before the children: name the outermost culprit
                stack.append((node, True))
                for a in self._children(node):
                    if number(a) not in memo:
                        stack.append((a, False))

    @staticmethod
    def _children(node: sp.Basic):
        if node.is_Mul:
            return [a.args[0] if _negative_power(a) else a for a in node.args]
        if node.is_Pow and _numeric_exponent(node.args[1]):
            return [node.args[0]]
        return node.args

    def _value(self, node: sp.Basic) -> ca.SX:
        k = self._number(node)
        neg, mag = self._memo[k]
        if not neg:
            return mag
        out = self._negated.get(k)
        if out is None:
            out = self._negated[k] = -mag
        return out

    def _signed(self, node: sp.Basic) -> tuple[bool, ca.SX]:
        return self._memo[self._number(node)]

    # -- leaves
    def _atom(self, node: sp.Basic) -> tuple[bool, ca.SX]:
        if node.is_Symbol:
            try:
                return False, self._symbols[node]
            except KeyError:
                raise TranslationError(
                    f"the symbol {node.name} is not an input of this CasADi Function") from None
        value = _constant(node)
        return value < 0, ca.SX(abs(value))

    # -- operations
    def _build(self, node: sp.Basic) -> tuple[bool, ca.SX]:
        if node.is_Add:
            return self._add(node)
        if node.is_Mul:
            return self._mul(node)
        if node.is_Pow:
            base, ex = node.args
            if _numeric_exponent(ex):
                return self._power(base, ex)
            if base is sp.E:
                return False, ca.exp(self._value(ex))
            return False, ca.power(self._value(base), self._value(ex))
        spec = functions.of(node)
        written = spec.operands(node) if spec is not None and spec.casadi else None
        if written is None:
            _check_supported(node)
            raise AssertionError(f"unhandled {type(node).__name__}")  # pragma: no cover
        op = getattr(ca, spec.casadi)
        if spec.parity == "odd":       # f(-a) = -f(a): the sign of the argument moves outside
            neg, mag = self._signed(node.args[0])
            return neg, op(mag)
        if spec.parity == "even":      # f(-a) = f(a): the sign of the argument is dropped
            return False, op(self._signed(node.args[0])[1])
        values = [self._value(a) for a in written]   # Heaviside's value at 0 is CasADi's (1/2)
        out = op(*values[:spec.arity])
        for v in values[spec.arity:]:                # Min/Max of more: fmin(fmin(a, b), c)
            out = op(out, v)
        return False, out

    def _add(self, node: sp.Basic) -> tuple[bool, ca.SX]:
        plus, minus = [], []
        for a in node.args:
            neg, mag = self._signed(a)
            (minus if neg else plus).append(mag)
        if plus:     # left to right: ((p1 + p2) + ...) - m1 - ...
            return False, reduce(operator.sub, minus, reduce(operator.add, plus))
        return True, reduce(operator.add, minus)

    def _mul(self, node: sp.Basic) -> tuple[bool, ca.SX]:
        coeff = 1.0
        neg = False
        num, den = [], []
        for a in node.args:
            if a.is_Number:
                coeff *= _constant(a)
            elif _negative_power(a):
                s, mag = self._power(a.args[0], -a.args[1])
                neg ^= s
                den.append(mag)
            else:
                s, mag = self._signed(a)
                neg ^= s
                num.append(mag)
        if coeff < 0:
            neg, coeff = not neg, -coeff
        if coeff == 0:
            return False, ca.SX(0)
        if num:      # left to right: (n1·n2·...), then the coefficient, over (d1·d2·...)
            acc = reduce(operator.mul, num)
            if coeff != 1:
                acc = coeff * acc
        else:
            acc = ca.SX(coeff)
        if den:
            acc = acc / reduce(operator.mul, den)
        return neg, acc

    def _power(self, base: sp.Basic, ex: sp.Basic) -> tuple[bool, ca.SX]:
        """base**ex for a numeric exponent, memoised by (base's number, exponent)."""
        if ex.is_Float:
            value = _constant(ex)
            if value.is_integer():
                ex = sp.Integer(int(value))
        b = self._number(base)
        key = (b, ex.p, ex.q) if ex.is_Rational else (b, "f", float(ex))
        hit = self._powers.get(key)
        if hit is not None:
            return hit
        if ex.is_Integer:
            k = int(ex)
            neg, mag = self._signed(base)
            out = (neg and k % 2 == 1, ca.SX(1) if k == 0 else
                   mag if k == 1 else ca.constpow(mag, k))
        elif ex.is_Rational and ex.q == 2:
            b = self._value(base)
            k = abs(int(ex.p))
            root = ca.sqrt(b)
            mag = root if k == 1 else ca.constpow(b, (k - 1) // 2) * root
            out = (False, mag if ex.p > 0 else 1 / mag)
        else:
            out = (False, ca.constpow(self._value(base), _constant(ex)))
        self._powers[key] = out
        return out


def _check_supported(node: sp.Basic) -> None:
    """Raise the error for an operation node the translator does not know."""
    spec = functions.of(node)
    if node.is_Add or node.is_Mul or node.is_Pow or (
            spec is not None and spec.casadi and spec.operands(node) is not None):
        return
    raise TranslationError(f"cannot translate {type(node).__name__} ({_describe(node)}) to "
                          f"CasADi (supported: {SUPPORTED})")


def _constant(node: sp.Basic) -> float:
    """The float of a real finite number node (Integer, Rational, Float, pi, E, ...)."""
    if not (node.is_Number or node.is_NumberSymbol):
        if node.is_number and node.is_real is False:
            raise TranslationError(f"the complex number {node} cannot be translated to CasADi")
        raise TranslationError(f"cannot translate {type(node).__name__} ({_describe(node)}) to "
                              f"CasADi (supported: {SUPPORTED})")
    try:
        value = float(node)
    except (TypeError, ValueError, OverflowError):
        value = math.nan
    if not math.isfinite(value):
        raise TranslationError(f"the number {_describe(node)} is not a finite double")
    return value


def bind_all(t: Translator, symbols: tuple, column: ca.SX) -> None:
    """Bind each symbol to its entry of ``column`` (a 1×1 SX binds the one symbol)."""
    for s, v in zip(symbols, ca.vertsplit(column) if column.numel() > 1 else [column]):
        t.bind(s, v)


__all__ = ["SUPPORTED", "Translator", "bind_all"]
