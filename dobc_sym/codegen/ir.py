"""The expression DAG the C code is printed from: hash-consed, built from sympy.

Value numbering merges every equal subexpression, shared sympy graph nodes stay shared, numeric
coefficients are pulled out of products into linear combinations, and a sum and its negation are
one node (``-c*x2 - f1*x1`` and ``c*x2 + f1*x1`` share).  Expressions affine in a leaf are split
exactly (:meth:`Dag.split`).  The C spelling of each function comes from :mod:`dobc_sym.functions`.
"""
from __future__ import annotations

import math
from typing import Iterable, Mapping, Sequence

import sympy as sp

from .. import functions
from ..errors import TranslationError


class NotAffine(TranslationError):
    """:meth:`Dag.split` met an expression that is not affine in the leaf; ``reason`` says how."""

    def __init__(self, reason: str | None = None) -> None:
        self.reason = reason
        super().__init__("the expression is not affine in the variable"
                         + (f" ({reason})" if reason else ""))


def intern(table: dict, key, columns: Sequence[list], row: tuple) -> int:
    """Value numbering: the index of ``key`` in ``table``, a new index (``row`` appended to the
    parallel ``columns``) the first time ``key`` is seen.  The DAG and its lowering share it."""
    hit = table.get(key)
    if hit is None:
        hit = table[key] = len(columns[0])
        for column, value in zip(columns, row):
            column.append(value)
    return hit


class Dag:
    """A hash-consed expression DAG (value numbering).

    Kinds: ``leaf`` (a C lvalue with a label), ``unknown`` (a variable with no C value, made
    only to be split off by :meth:`split`; it must not reach printed code), ``const`` (a float),
    ``lin`` (c0 + Σ coef·child,
    terms sorted by child; a single term without constant is a *scale*), ``mul`` (Π child^e for
    integer e ≠ 0, coefficient-free), ``call`` (a libm function; ``sign`` prints as a C
    expression).  Sign normalisation: a ``lin`` whose first term is negative is stored as the
    scale −1 of its negation, so a sum and its negation share one node.
    """

    def __init__(self) -> None:
        self.kind: list[str] = []
        self.data: list = []
        self.deps: list[int] = []
        self._table: dict = {}
        self.leaf_bits: dict[int, int] = {}
        self.leaf_local: dict[int, tuple] = {}

    # -- construction
    def _intern(self, kind: str, data, deps: int) -> int:
        return intern(self._table, (kind, data), (self.kind, self.data, self.deps),
                      (kind, data, deps))

    def _deps_of(self, nodes: Iterable[int]) -> int:
        """The leaf bits any of ``nodes`` depends on."""
        deps = 0
        for n in nodes:
            deps |= self.deps[n]
        return deps

    def _weighted(self, pairs: Iterable[tuple[int, float]]):
        """The (node, weight, constant value or None) of a sum's terms or a product's factors
        in order, zero weights dropped: the constants folded by :meth:`lin` and :meth:`mul`."""
        for n, w in pairs:
            if w != 0:
                yield n, w, (self.data[n] if self.kind[n] == "const" else None)

    def _variable(self, kind: str, data) -> tuple[int, bool]:
        """(node, new?) of a leaf or an unknown, each with a bit of its own in ``deps``."""
        hit = self._table.get((kind, data))
        if hit is not None:
            return hit, False
        bit = 1 << len(self.leaf_bits)
        i = self._intern(kind, data, bit)
        self.leaf_bits[i] = bit
        return i, True

    def leaf(self, cexpr: str, local: str | None = None, order: int = 1 << 30) -> int:
        """An input: the C lvalue ``cexpr``, read into the local ``local`` (if given)."""
        i, new = self._variable("leaf", cexpr)
        if new:
            self.leaf_local[i] = (local, order)
        return i

    def unknown(self, label: str) -> int:
        """A variable with no C value: an expression is split in it (:meth:`split`), and the
        lowering refuses it if it is left over."""
        return self._variable("unknown", label)[0]

    def const(self, value: float) -> int:
        v = float(value)
        if not math.isfinite(v):
            raise TranslationError(f"the C backend met a non-finite number ({value})")
        if v == 0.0:
            v = 0.0
        return self._intern("const", v, 0)

    def is_const(self, i: int, value: float | None = None) -> bool:
        return self.kind[i] == "const" and (value is None or self.data[i] == value)

    def scale_of(self, i: int):
        """(child, coef) if node i is a scale, else None."""
        if self.kind[i] == "lin":
            c0, terms = self.data[i]
            if c0 == 0.0 and len(terms) == 1:
                return terms[0]
        return None

    def lin(self, terms: Iterable[tuple[int, float]], c0: float = 0.0) -> int:
        acc: dict[int, float] = {}
        for n, c, value in self._weighted(terms):
            if value is not None:
                c0 += c * value
                continue
            sc = self.scale_of(n)
            if sc is not None:
                n, c = sc[0], c * sc[1]
            acc[n] = acc.get(n, 0.0) + c
        items = tuple(sorted((n, c) for n, c in acc.items() if c != 0.0))
        if not items:
            return self.const(c0)
        deps = self._deps_of(n for n, _ in items)
        if c0 == 0.0 and len(items) == 1:
            n, c = items[0]
            if c == 1.0:
                return n
            return self._intern("lin", (0.0, items), deps)
        if items[0][1] < 0:
            inner = self.lin([(n, -c) for n, c in items], -c0)
            return self._intern("lin", (0.0, ((inner, -1.0),)), deps)
        return self._intern("lin", (float(c0), items), deps)

    def add(self, *nodes: int) -> int:
        return self.lin([(n, 1.0) for n in nodes])

    def sub(self, a: int, b: int) -> int:
        return self.lin([(a, 1.0), (b, -1.0)])

    def scale(self, n: int, c: float) -> int:
        return self.lin([(n, c)])

    def mul(self, factors: Iterable[tuple[int, int]], coef: float = 1.0) -> int:
        acc: dict[int, int] = {}
        for n, e, value in self._weighted(factors):
            if value is not None:
                if value == 0.0 and e < 0:
                    raise TranslationError("the C backend met a division by zero")
                coef *= value ** e
                continue
            sc = self.scale_of(n)
            if sc is not None:
                coef *= sc[1] ** e
                n = sc[0]
            elif self.kind[n] == "mul" and len(self.data[n]) == 1:  # a power or a reciprocal: merge
                n, e = self.data[n][0][0], self.data[n][0][1] * e
            acc[n] = acc.get(n, 0) + e
        if coef == 0.0:
            return self.const(0.0)
        if not math.isfinite(coef):
            raise TranslationError("the C backend met a non-finite coefficient")
        items = tuple(sorted((n, e) for n, e in acc.items() if e != 0))
        if not items:
            return self.const(coef)
        if len(items) == 1 and items[0][1] == 1:
            m = items[0][0]
        else:
            m = self._intern("mul", items, self._deps_of(n for n, _ in items))
        return m if coef == 1.0 else self.lin([(m, coef)])

    def times(self, *nodes: int) -> int:
        return self.mul([(n, 1) for n in nodes])

    def call(self, name: str, args: Sequence[int]) -> int:
        return self._intern("call", (name, tuple(args)), self._deps_of(args))

    def kids(self, n: int) -> list[int]:
        """The children of node n."""
        k = self.kind[n]
        if k == "lin":
            return [c for c, _ in self.data[n][1]]
        if k == "mul":
            return [c for c, _ in self.data[n]]
        if k == "call":
            return list(self.data[n][1])
        return []

    # -- affine split
    def split(self, root: int, leaf: int) -> tuple[int, int]:
        """(part without ``leaf``, coefficient of ``leaf``) of an expression affine in it."""
        bit = self.leaf_bits[leaf]
        memo: dict[int, tuple[int, int]] = {}
        zero = self.const(0.0)
        stack = [(root, False)]
        while stack:
            n, ready = stack.pop()
            if n in memo:
                continue
            if not (self.deps[n] & bit):
                memo[n] = (n, zero)
                continue
            k = self.kind[n]
            if n == leaf:
                memo[n] = (zero, self.const(1.0))
                continue
            if k not in ("lin", "mul"):
                raise NotAffine("a function of it appears")
            if not ready:
                stack.append((n, True))
                stack.extend((c, False) for c in self.kids(n) if c not in memo)
                continue
            if k == "lin":
                c0, terms = self.data[n]
                free = self.lin([(memo[c][0], coef) for c, coef in terms], c0)
                slope = self.lin([(memo[c][1], coef) for c, coef in terms])
            else:
                items = self.data[n]
                moving = [(c, e) for c, e in items if self.deps[c] & bit]
                if len(moving) != 1 or moving[0][1] != 1:
                    raise NotAffine()
                rest = [(c, e) for c, e in items if not (self.deps[c] & bit)]
                mc = moving[0][0]
                free = self.mul(rest + [(memo[mc][0], 1)])
                slope = self.mul(rest + [(memo[mc][1], 1)])
            memo[n] = (free, slope)
        return memo[root]

    # -- from sympy
    def from_sympy(self, expr: sp.Basic, names: Mapping[sp.Symbol, int],
                   memo: dict | None = None) -> int:
        """The DAG node of a sympy expression (a tree or a shared graph), symbols from ``names``.

        Iterative and memoised by node identity: each distinct sympy node is visited once.
        ``memo`` may be shared between calls with the same ``names``.
        """
        memo = {} if memo is None else memo
        stack = [(expr, False)]
        while stack:
            e, ready = stack.pop()
            key = id(e)
            if key in memo:
                continue
            if not e.args or e.is_Number or e.is_NumberSymbol:
                memo[key] = (self._atom(e, names), e)
                continue
            if not ready:
                stack.append((e, True))
                stack.extend((a, False) for a in e.args if id(a) not in memo)
                continue
            args = [memo[id(a)][0] for a in e.args]
            memo[key] = (self._compound(e, args), e)
        return memo[id(expr)][0]

    def _atom(self, e: sp.Basic, names: Mapping[sp.Symbol, int]) -> int:
        if e.is_Symbol:
            node = names.get(e)
            if node is None:
                raise TranslationError(f"the C backend met the unknown symbol {e}")
            return node
        if e.is_Number or e.is_NumberSymbol:
            if not (e.is_real and e.is_finite):
                raise TranslationError(f"the C backend cannot print the number {e}")
            return self.const(float(e))
        raise TranslationError(f"the C backend cannot print {type(e).__name__} ({e})")

    def _compound(self, e: sp.Basic, args: list[int]) -> int:
        if e.is_Add:
            return self.lin([(a, 1.0) for a in args])
        if e.is_Mul:
            return self.mul([(a, 1) for a in args])
        if e.is_Pow:
            base, ex = e.args
            if ex.is_Integer:
                return self.mul([(args[0], int(ex))])
            if ex.is_Rational and ex.q == 2:
                return self.mul([(self.call("sqrt", [args[0]]), int(ex.p))])
            return self.call("pow", [args[0], args[1]])
        entry = functions.of(e)
        written = entry.operands(e) if entry is not None and entry.c is not None else None
        if written is not None:
            args = args[:len(written)]          # Heaviside's value at 0 is its C spelling's
            out = self.call(entry.c, args[:entry.arity])
            for a in args[entry.arity:]:        # Min/Max of more: fmin(fmin(a, b), c)
                out = self.call(entry.c, [out, a])
            return out
        text = str(e)
        if len(text) > 60:
            text = text[:57] + "..."
        raise TranslationError(f"the C backend cannot print {type(e).__name__} ({text}); "
                              f"supported: + - * / powers, {functions.supported()}, "
                              f"{', '.join(functions.CONSTANTS)}")
