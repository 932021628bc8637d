"""Lowering of the DAG to three-address code (binary operations), and operation counts.

Integer powers become multiplications (x³ → x·x·x, shared squares), a denominator used by
several products becomes one reciprocal, half-integer powers use sqrt (already in the DAG).
"""
from __future__ import annotations

import math
from typing import Sequence

from ..errors import TranslationError
from .ir import Dag, intern


#: integer powers up to this exponent become multiplications (x³ → x·x·x, at most 2·log2(64)
#: of them); higher ones a call of pow (whose binary expansion would be long and deep)
MAX_MULTIPLIED_POWER = 64


class Low:
    """Binary operations (three-address code) with value numbering."""

    def __init__(self) -> None:
        self.op: list[str] = []
        self.args: list[tuple] = []
        self._table: dict = {}

    def node(self, op: str, args: tuple) -> int:
        return intern(self._table, (op, args), (self.op, self.args), (op, args))


def lower(dag: Dag, roots: Sequence[int]) -> tuple[Low, list[int], dict[int, int]]:
    """Lower the DAG reachable from ``roots`` to binary operations: (the code, the lowered
    roots, DAG node -> lowered node).

    A single post-order pass applies each kind's rule (:class:`_Lowering`); the rules share the
    power cache and the shared reciprocals.
    """
    order = postorder(dag, roots)
    lowering = _Lowering(dag, _shared_denominators(dag, order))
    rules = {"leaf": lowering.leaf, "unknown": lowering.unknown, "const": lowering.constant,
             "call": lowering.call, "mul": lowering.mul, "lin": lowering.lin}
    out = lowering.out
    for n in order:
        out[n] = rules[dag.kind[n]](n)
    return lowering.low, [out[r] for r in roots], out


def _shared_denominators(dag: Dag, order: Sequence[int]) -> set[int]:
    """The denominators used by two or more products: each becomes one reciprocal."""
    den_uses: dict[int, int] = {}
    for n in order:
        if dag.kind[n] == "mul":
            for c, e in dag.data[n]:
                if e < 0:
                    den_uses[c] = den_uses.get(c, 0) + 1
    return {c for c, k in den_uses.items() if k >= 2}


class _Lowering:
    """The rule of each DAG kind, applied in post-order (``out`` holds the lowered children)."""

    def __init__(self, dag: Dag, shared_recip: set[int]) -> None:
        self.dag = dag
        self.shared_recip = shared_recip
        self.low = Low()
        self.out: dict[int, int] = {}
        self.powers: dict[tuple[int, int], int] = {}
        self.one = self.low.node("const", (1.0,))

    def const(self, v: float) -> int:
        return self.low.node("const", (v,))

    def power(self, base_low: int, k: int) -> int:
        """x^k as multiplications (shared squares), cached per (x, k)."""
        if k == 1:
            return base_low
        hit = self.powers.get((base_low, k))
        if hit is None:
            if k > MAX_MULTIPLIED_POWER:
                hit = self.large_power(base_low, k)
            elif k % 2 == 0:
                h = self.power(base_low, k // 2)
                hit = self.low.node("mul", (h, h))
            else:
                hit = self.low.node("mul", (self.power(base_low, k - 1), base_low))
            self.powers[(base_low, k)] = hit
        return hit

    def large_power(self, base_low: int, k: int) -> int:
        """x^k for k above MAX_MULTIPLIED_POWER: pow(x, k) for even k, x·pow(x, k − 1) for odd
        k, so that the sign is right even where the double nearest k is even (k > 2^53)."""
        if k % 2:
            return self.low.node("mul", (self.large_power(base_low, k - 1), base_low))
        try:
            exponent = float(k)
        except OverflowError:
            exponent = math.inf
        if not math.isfinite(exponent):
            raise TranslationError(f"the C backend met a power x^k with k of {len(str(k))} "
                                   "digits, beyond the range of a double")
        return self.low.node("call", ("pow", base_low, self.const(exponent)))

    def product(self, items: list[int]) -> int:
        acc = items[0]
        for it in items[1:]:
            acc = self.low.node("mul", (acc, it))
        return acc

    def leaf(self, n: int) -> int:
        return self.low.node("leaf", (self.dag.data[n], *self.dag.leaf_local[n]))

    def unknown(self, n: int) -> int:
        raise TranslationError(f"the variable {self.dag.data[n]!r} was to be split off, but it "
                               "is left in the code to print")

    def constant(self, n: int) -> int:
        return self.const(self.dag.data[n])

    def call(self, n: int) -> int:
        name, args = self.dag.data[n]
        return self.low.node("call", (name, *(self.out[a] for a in args)))

    def mul(self, n: int) -> int:
        """Π child^e: the positive powers over the negative ones (a shared denominator as its
        reciprocal's power)."""
        out, low = self.out, self.low
        num, den = [], []
        for c, e in self.dag.data[n]:
            if e > 0:
                num.append(self.power(out[c], e))
            elif c in self.shared_recip:
                num.append(self.power(low.node("div", (self.one, out[c])), -e))
            else:
                den.append(self.power(out[c], -e))
        if den:
            return low.node("div", (self.product(num) if num else self.one, self.product(den)))
        return self.product(num)

    def lin(self, n: int) -> int:
        """c0 + Σ coef·child as additions and subtractions of |coef|·child, starting from a
        positive term (a scale is one multiplication or a negation)."""
        out, low = self.out, self.low
        c0, terms = self.dag.data[n]
        parts = []
        for c, coef in terms:
            a = abs(coef)
            t = out[c] if a == 1.0 else low.node("mul", (self.const(a), out[c]))
            parts.append((t, coef > 0))
        if c0 == 0.0 and len(parts) == 1:
            c, coef = terms[0]
            if coef == -1.0:
                return low.node("neg", (out[c],))
            return low.node("mul", (self.const(coef), out[c]))
        first = next((i for i, (_, pos) in enumerate(parts) if pos), None)
        if first is not None:
            acc = parts[first][0]
            rest = parts[:first] + parts[first + 1:]
        elif c0 > 0:
            acc = self.const(c0)
            rest = parts
            c0 = 0.0
        else:
            acc = low.node("neg", (parts[0][0],))
            rest = parts[1:]
        for t, pos in rest:
            acc = low.node("add" if pos else "sub", (acc, t))
        if c0 > 0:
            acc = low.node("add", (acc, self.const(c0)))
        elif c0 < 0:
            acc = low.node("sub", (acc, self.const(-c0)))
        return acc


def post_order(roots: Sequence[int], kids) -> list[int]:
    """Post-order of the nodes under ``roots``, each once; ``kids(n)`` lists n's arguments."""
    seen: set[int] = set()
    result: list[int] = []
    for root in roots:
        stack = [(root, False)]
        while stack:
            n, ready = stack.pop()
            if ready:
                result.append(n)
                continue
            if n in seen:
                continue
            seen.add(n)
            stack.append((n, True))
            stack.extend((c, False) for c in reversed(kids(n)) if c not in seen)
    return result


def postorder(dag: Dag, roots: Sequence[int]) -> list[int]:
    """Post-order of the DAG nodes under ``roots``."""
    return post_order(roots, dag.kids)


def low_kids(low: Low, n: int) -> tuple:
    """The arguments of the lowered node n."""
    op = low.op[n]
    if op in ("leaf", "const"):
        return ()
    if op == "call":
        return low.args[n][1:]
    return low.args[n]


def low_order(low: Low, roots: Sequence[int]) -> list[int]:
    """Post-order of the lowered nodes under ``roots``."""
    return post_order(roots, lambda n: low_kids(low, n))


def count_ops(low: Low, roots: Sequence[int]) -> int:
    """Arithmetic operations and function calls reachable from ``roots`` (each node once)."""
    return sum(1 for n in low_order(low, roots) if low.op[n] not in ("leaf", "const"))
