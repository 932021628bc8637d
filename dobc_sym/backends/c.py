"""C code for the observer and the composite law: ``dobc-sym generate MODEL --target c``.

:func:`generate_files` renders ``templates/c/*.j2`` into ``NAME_dobc.h``, ``NAME_dobc.c`` and
``README.md`` (a dict, written atomically by the caller).  The generated C is C99, uses only
<math.h>, allocates nothing and has no globals.

How the straight-line code is made (each public function is one block, CSE'd over all of its
outputs):

1. **Expression DAG.**  The derivation's sympy expressions (for large systems shared graphs built
   with ``_from_args``) are translated per block, iteratively and memoised by node identity,
   into a hash-consed DAG (:class:`_Dag`): value numbering merges every equal subexpression,
   shared graph nodes stay shared, numeric coefficients are pulled out of products into linear
   combinations, and a sum and its negation are one node (``-c*x2 - f1*x1`` and
   ``c*x2 + f1*x1`` share).  Expressions affine in a symbol are split exactly
   (:meth:`_Dag.split`).
2. **Fusion.**  A sample's whole work is one block: the observer's step over the interval,
   p(x) (eq. 6), ŵ (eq. 3), u (eq. 8) and the observer's rate for the *next* interval, so
   sin/cos, divisions and L_f^(ρ−1)h are computed once per sample.  The state carries that rate
   affine in z and u, ż = rate_z·z + rate_0 + rate_u·(u − s->u); ``dobc_step`` folds its own law
   u = α + β(z + p) into it, so z's recurrence is a single multiply-add and, for a matched
   disturbance, rate_z is exactly 0 (Theorem 3: l·g2 = l·g1·g0).
3. **Lowering** to binary operations: integer powers become multiplications (x³ → x·x·x, shared
   squares), a denominator used by several products becomes one reciprocal, half-integer powers
   use sqrt.  ``sympy.cse`` is tried as an extra pass on small (canonical) expressions and kept
   for a function only when it gives fewer operations.
4. **Printing**: a node used once is printed inline, one used more often becomes a named
   ``const double`` temporary, in a deterministic order (byte-identical output on regeneration);
   the paper's quantities get their own names and a comment with the equation.
"""
from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import sympy as sp

from ..errors import DerivationError, ModelError

DISCRETIZATIONS = ("euler", "rk4")

#: sympy.cse is tried on expressions with at most this many operations counted as a tree
CSE_TREE_LIMIT = 3_000

C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern
float for goto if inline int long register restrict return short signed sizeof static struct
switch typedef union unsigned void volatile while _Bool _Complex _Imaginary bool true false
NULL main""".split())

#: identifiers of C99 <math.h> (functions and macros): no generated local may take them
MATH_H = frozenset("""acos acosf acosh acoshf acoshl acosl asin asinf asinh asinhf asinhl asinl
atan atan2 atan2f atan2l atanf atanh atanhf atanhl atanl cbrt cbrtf cbrtl ceil ceilf ceill
copysign copysignf copysignl cos cosf cosh coshf coshl cosl erf erfc erfcf erfcl erff erfl exp
exp2 exp2f exp2l expf expl expm1 expm1f expm1l fabs fabsf fabsl fdim fdimf fdiml floor floorf
floorl fma fmaf fmal fmax fmaxf fmaxl fmin fminf fminl fmod fmodf fmodl frexp frexpf frexpl
hypot hypotf hypotl ilogb ilogbf ilogbl ldexp ldexpf ldexpl lgamma lgammaf lgammal llrint
llrintf llrintl llround llroundf llroundl log log10 log10f log10l log1p log1pf log1pl log2 log2f
log2l logb logbf logbl logf logl lrint lrintf lrintl lround lroundf lroundl modf modff modfl nan
nanf nanl nearbyint nearbyintf nearbyintl nextafter nextafterf nextafterl nexttoward
nexttowardf nexttowardl pow powf powl remainder remainderf remainderl remquo remquof remquol
rint rintf rintl round roundf roundl scalbln scalblnf scalblnl scalbn scalbnf scalbnl sin sinf
sinh sinhf sinhl sinl sqrt sqrtf sqrtl tan tanf tanh tanhf tanhl tanl tgamma tgammaf tgammal
trunc truncf truncl j0 j1 jn y0 y1 yn gamma float_t double_t fpclassify isfinite isgreater
isgreaterequal isinf isless islessequal islessgreater isnan isnormal isunordered signbit
HUGE_VAL HUGE_VALF HUGE_VALL INFINITY NAN FP_INFINITE FP_NAN FP_NORMAL FP_SUBNORMAL FP_ZERO
FP_FAST_FMA FP_FAST_FMAF FP_FAST_FMAL FP_ILOGB0 FP_ILOGBNAN MATH_ERRNO MATH_ERREXCEPT
math_errhandling errno""".split())

#: names the generated functions use for their own parameters and locals
FIXED_NAMES = frozenset("""s p x x0 r z z_dot u u_prev dt w_hat z_new u_new w_est p_x
stage1 stage2 stage3 stage4""".split())
FIXED_NAMES = FIXED_NAMES | frozenset("neg_" + n for n in FIXED_NAMES)

_UNARY_C = {
    sp.sin: "sin", sp.cos: "cos", sp.tan: "tan", sp.exp: "exp", sp.log: "log",
    sp.tanh: "tanh", sp.sinh: "sinh", sp.cosh: "cosh", sp.asin: "asin", sp.acos: "acos",
    sp.atan: "atan", sp.Abs: "fabs", sp.sign: "sign",
}


def c_field_name(name: str) -> str:
    """A model name as a C struct field: a C keyword gets a trailing underscore."""
    return name + "_" if name in C_KEYWORDS else name


# ============================================================================ expression DAG

class _Dag:
    """A hash-consed expression DAG (value numbering).

    Kinds: ``leaf`` (a C lvalue with a label), ``const`` (a float), ``lin`` (c0 + Σ coef·child,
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
        key = (kind, data)
        hit = self._table.get(key)
        if hit is None:
            hit = self._table[key] = len(self.kind)
            self.kind.append(kind)
            self.data.append(data)
            self.deps.append(deps)
        return hit

    def leaf(self, cexpr: str, local: str | None = None, order: int = 1 << 30) -> int:
        """An input: the C lvalue ``cexpr``, read into the local ``local`` (if given)."""
        key = ("leaf", cexpr)
        hit = self._table.get(key)
        if hit is not None:
            return hit
        bit = 1 << len(self.leaf_bits)
        i = self._intern("leaf", cexpr, bit)
        self.leaf_bits[i] = bit
        self.leaf_local[i] = (local, order)
        return i

    def const(self, value: float) -> int:
        v = float(value)
        if not math.isfinite(v):
            raise DerivationError(f"the C backend met a non-finite number ({value})")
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
        for n, c in terms:
            if c == 0.0:
                continue
            k = self.kind[n]
            if k == "const":
                c0 += c * self.data[n]
                continue
            sc = self.scale_of(n)
            if sc is not None:
                n, c = sc[0], c * sc[1]
            acc[n] = acc.get(n, 0.0) + c
        items = tuple(sorted((n, c) for n, c in acc.items() if c != 0.0))
        if not items:
            return self.const(c0)
        deps = 0
        for n, _ in items:
            deps |= self.deps[n]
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
        for n, e in factors:
            if e == 0:
                continue
            k = self.kind[n]
            if k == "const":
                v = self.data[n]
                if v == 0.0 and e < 0:
                    raise DerivationError("the C backend met a division by zero")
                coef *= v ** e
                continue
            sc = self.scale_of(n)
            if sc is not None:
                coef *= sc[1] ** e
                n = sc[0]
            elif k == "mul" and len(self.data[n]) == 1:  # a power or a reciprocal: merge
                n, e = self.data[n][0][0], self.data[n][0][1] * e
            acc[n] = acc.get(n, 0) + e
        if coef == 0.0:
            return self.const(0.0)
        if not math.isfinite(coef):
            raise DerivationError("the C backend met a non-finite coefficient")
        items = tuple(sorted((n, e) for n, e in acc.items() if e != 0))
        if not items:
            return self.const(coef)
        if len(items) == 1 and items[0][1] == 1:
            m = items[0][0]
        else:
            deps = 0
            for n, _ in items:
                deps |= self.deps[n]
            m = self._intern("mul", items, deps)
        return m if coef == 1.0 else self.lin([(m, coef)])

    def times(self, *nodes: int) -> int:
        return self.mul([(n, 1) for n in nodes])

    def call(self, name: str, args: Sequence[int]) -> int:
        deps = 0
        for a in args:
            deps |= self.deps[a]
        return self._intern("call", (name, tuple(args)), deps)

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
            if k == "lin":
                children = [c for c, _ in self.data[n][1]]
            elif k == "mul":
                children = [c for c, _ in self.data[n]]
            else:
                raise DerivationError("the observer is not affine in the input (a function of it "
                                      "appears): the C backend cannot split it")
            if not ready:
                stack.append((n, True))
                stack.extend((c, False) for c in children if c not in memo)
                continue
            if k == "lin":
                c0, terms = self.data[n]
                free = self.lin([(memo[c][0], coef) for c, coef in terms], c0)
                slope = self.lin([(memo[c][1], coef) for c, coef in terms])
            else:
                items = self.data[n]
                moving = [(c, e) for c, e in items if self.deps[c] & bit]
                if len(moving) != 1 or moving[0][1] != 1:
                    raise DerivationError("the observer is not affine in the input: the C "
                                          "backend cannot split it")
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
                raise DerivationError(f"the C backend met the unknown symbol {e}")
            return node
        if e.is_Number or e.is_NumberSymbol:
            if not (e.is_real and e.is_finite):
                raise DerivationError(f"the C backend cannot print the number {e}")
            return self.const(float(e))
        raise DerivationError(f"the C backend cannot print {type(e).__name__} ({e})")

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
        func = type(e)
        if func in _UNARY_C and len(args) == 1:
            return self.call(_UNARY_C[func], args)
        if func is sp.atan2 and len(args) == 2:
            return self.call("atan2", args)
        text = str(e)
        if len(text) > 60:
            text = text[:57] + "..."
        raise DerivationError(f"the C backend cannot print {func.__name__} ({text}); supported: "
                              "+ - * / powers, sqrt, sin cos tan exp log tanh sinh cosh asin acos "
                              "atan atan2 Abs sign, pi, E")


# ============================================================================ lowering

_PREC = {"add": 1, "sub": 1, "mul": 2, "div": 2, "neg": 3}


class _Low:
    """Binary operations (three-address code) with value numbering."""

    def __init__(self) -> None:
        self.op: list[str] = []
        self.args: list[tuple] = []
        self._table: dict = {}

    def node(self, op: str, args: tuple) -> int:
        key = (op, args)
        hit = self._table.get(key)
        if hit is None:
            hit = self._table[key] = len(self.op)
            self.op.append(op)
            self.args.append(args)
        return hit


def _lower(dag: _Dag, roots: Sequence[int]) -> tuple[_Low, list[int], dict[int, int]]:
    """Lower the DAG reachable from ``roots`` to binary operations."""
    order = _postorder(dag, roots)
    # a denominator used by two or more products becomes one reciprocal
    den_uses: dict[int, int] = {}
    for n in order:
        if dag.kind[n] == "mul":
            for c, e in dag.data[n]:
                if e < 0:
                    den_uses[c] = den_uses.get(c, 0) + 1
    shared_recip = {c for c, k in den_uses.items() if k >= 2}

    low = _Low()
    out: dict[int, int] = {}
    powers: dict[tuple[int, int], int] = {}
    one = low.node("const", (1.0,))

    def power(base_low: int, k: int) -> int:
        if k == 1:
            return base_low
        hit = powers.get((base_low, k))
        if hit is None:
            if k % 2 == 0:
                h = power(base_low, k // 2)
                hit = low.node("mul", (h, h))
            else:
                hit = low.node("mul", (power(base_low, k - 1), base_low))
            powers[(base_low, k)] = hit
        return hit

    def product(items: list[int]) -> int:
        acc = items[0]
        for it in items[1:]:
            acc = low.node("mul", (acc, it))
        return acc

    def const(v: float) -> int:
        return low.node("const", (v,))

    for n in order:
        k = dag.kind[n]
        if k == "leaf":
            out[n] = low.node("leaf", (dag.data[n], *dag.leaf_local[n]))
        elif k == "const":
            out[n] = const(dag.data[n])
        elif k == "call":
            name, args = dag.data[n]
            out[n] = low.node("call", (name, *(out[a] for a in args)))
        elif k == "mul":
            num, den = [], []
            for c, e in dag.data[n]:
                if e > 0:
                    num.append(power(out[c], e))
                elif c in shared_recip:
                    num.append(power(low.node("div", (one, out[c])), -e))
                else:
                    den.append(power(out[c], -e))
            if den:
                out[n] = low.node("div", (product(num) if num else one, product(den)))
            else:
                out[n] = product(num)
        else:  # lin
            c0, terms = dag.data[n]
            parts = []
            for c, coef in terms:
                a = abs(coef)
                t = out[c] if a == 1.0 else low.node("mul", (const(a), out[c]))
                parts.append((t, coef > 0))
            if c0 == 0.0 and len(parts) == 1:
                c, coef = terms[0]
                if coef == -1.0:
                    out[n] = low.node("neg", (out[c],))
                else:
                    out[n] = low.node("mul", (const(coef), out[c]))
                continue
            first = next((i for i, (_, pos) in enumerate(parts) if pos), None)
            if first is not None:
                acc = parts[first][0]
                rest = parts[:first] + parts[first + 1:]
            elif c0 > 0:
                acc = const(c0)
                rest = parts
                c0 = 0.0
            else:
                acc = low.node("neg", (parts[0][0],))
                rest = parts[1:]
            for t, pos in rest:
                acc = low.node("add" if pos else "sub", (acc, t))
            if c0 > 0:
                acc = low.node("add", (acc, const(c0)))
            elif c0 < 0:
                acc = low.node("sub", (acc, const(-c0)))
            out[n] = acc
    return low, [out[r] for r in roots], out


def _postorder(dag: _Dag, roots: Sequence[int]) -> list[int]:
    seen: set[int] = set()
    order: list[int] = []
    for root in roots:
        stack = [(root, False)]
        while stack:
            n, ready = stack.pop()
            if ready:
                order.append(n)
                continue
            if n in seen:
                continue
            seen.add(n)
            stack.append((n, True))
            k = dag.kind[n]
            if k == "lin":
                kids = [c for c, _ in dag.data[n][1]]
            elif k == "mul":
                kids = [c for c, _ in dag.data[n]]
            elif k == "call":
                kids = list(dag.data[n][1])
            else:
                kids = []
            stack.extend((c, False) for c in reversed(kids) if c not in seen)
    return order


def _low_kids(low: _Low, n: int) -> tuple:
    op = low.op[n]
    if op in ("leaf", "const"):
        return ()
    if op == "call":
        return low.args[n][1:]
    return low.args[n]


def _low_order(low: _Low, roots: Sequence[int]) -> list[int]:
    seen: set[int] = set()
    order: list[int] = []
    for root in roots:
        stack = [(root, False)]
        while stack:
            n, ready = stack.pop()
            if ready:
                order.append(n)
                continue
            if n in seen:
                continue
            seen.add(n)
            stack.append((n, True))
            stack.extend((c, False) for c in reversed(_low_kids(low, n)) if c not in seen)
    return order


def count_ops(low: _Low, roots: Sequence[int]) -> int:
    """Arithmetic operations and function calls reachable from ``roots`` (each node once)."""
    return sum(1 for n in _low_order(low, roots) if low.op[n] not in ("leaf", "const"))


# ============================================================================ printing

def c_number(v: float) -> str:
    """A double literal that reads back as exactly ``v``."""
    if not math.isfinite(v):
        raise DerivationError(f"the C backend met a non-finite number ({v})")
    text = repr(float(v))
    if "e" not in text and "." not in text:
        text += ".0"
    return text


def _comment(indent: str, text: str, width: int = 100) -> list[str]:
    """A C comment, wrapped to ``width`` columns."""
    import textwrap

    first = f"{indent}/* "
    if len(first) + len(text) + 3 <= width:
        return [f"{first}{text} */"]
    body = textwrap.wrap(text, width - len(first) - 3)
    lines = [first + body[0]] + [f"{indent}   {b}" for b in body[1:]]
    lines[-1] += " */"
    return lines


@dataclass
class Output:
    """One result of a block: ``stmt`` with ``{}`` for the expression (e.g. ``*z_dot = {};``)."""
    stmt: str
    node: int
    comment: str | None = None


@dataclass
class Named:
    """A quantity printed as its own named local, with a comment (which equation it is)."""
    name: str
    node: int
    comment: str


@dataclass
class Block:
    """Straight-line C for several outputs of one DAG."""
    lines: list[str]
    ops: int


def _emit(dag: _Dag, outputs: Sequence[Output], named: Sequence[Named], taken: set[str],
          indent: str = "    ", inline_limit: int = 72) -> Block:
    roots = [o.node for o in outputs] + [nm.node for nm in named]
    low, low_roots, ir_to_low = _lower(dag, roots)
    out_roots = low_roots[:len(outputs)]
    named_low: dict[int, Named] = {}
    for nm, lr in zip(named, low_roots[len(outputs):]):
        if low.op[lr] not in ("leaf", "const"):
            named_low.setdefault(lr, nm)
    order = _low_order(low, out_roots)
    reach = set(order)
    for nm, lr in zip(named, low_roots[len(outputs):]):
        # a named quantity whose sign the parents absorbed (a sum stored as the negation of
        # its sign-normalised form): name the value that is computed, -quantity
        sc = dag.scale_of(nm.node)
        if lr not in reach and sc is not None and sc[1] == -1.0:
            child = ir_to_low[sc[0]]
            if child in reach and low.op[child] not in ("leaf", "const"):
                named_low.setdefault(child, Named("neg_" + nm.name, sc[0],
                                                  f"{nm.comment} (neg_{nm.name} = -{nm.name})"))
    named_low = {k: v for k, v in named_low.items() if k in reach}
    ops = sum(1 for n in order if low.op[n] not in ("leaf", "const"))

    uses: dict[int, int] = {}
    for n in order:
        kids = _low_kids(low, n)
        mult = 2 if low.op[n] == "call" and low.args[n][0] == "sign" else 1
        for c in kids:
            uses[c] = uses.get(c, 0) + mult
    for r in out_roots:
        uses[r] = uses.get(r, 0) + 1

    text: dict[int, str] = {}
    prec: dict[int, int] = {}
    lines: list[str] = []
    counter = [0]
    used_names = set(taken)

    def fresh() -> str:
        while True:
            counter[0] += 1
            name = f"t{counter[0]}"
            if name not in used_names:
                used_names.add(name)
                return name

    def wrap(c: int, need: int, right: bool = False) -> str:
        p = prec[c]
        if p < need or (right and p == need):
            return f"({text[c]})"
        return text[c]

    leaves_used: list[tuple] = []
    for n in order:
        op = low.op[n]
        a = low.args[n]
        if op == "leaf":
            cexpr, local, rank = a
            if cexpr.startswith("?"):
                raise AssertionError(f"placeholder {cexpr} reached the generated code")
            text[n], prec[n] = (local or cexpr), 9
            if local:
                leaves_used.append((rank, local, cexpr))
            continue
        if op == "const":
            text[n] = c_number(a[0])
            prec[n] = 9 if a[0] >= 0 else 3
            continue
        if op == "call":
            name, *args = a
            if name == "sign":
                arg = text[args[0]]
                s = f"(double)(({arg} > 0.0) - ({arg} < 0.0))"
            else:
                s = f"{name}({', '.join(text[x] for x in args)})"
            p = 9
        elif op == "neg":
            s = "-" + wrap(a[0], 4)
            p = 3
        else:
            p = _PREC[op]
            sym = {"add": " + ", "sub": " - ", "mul": "*", "div": "/"}[op]
            s = wrap(a[0], p) + sym + wrap(a[1], p, right=True)
        nm = named_low.get(n)
        if nm is not None:
            lines += _comment(indent, nm.comment)
            lines.append(f"{indent}const double {nm.name} = {s};")
            text[n], prec[n] = nm.name, 9
        elif uses.get(n, 0) >= 2 or (len(s) > inline_limit and n not in out_roots):
            t = fresh()
            lines.append(f"{indent}const double {t} = {s};")
            text[n], prec[n] = t, 9
        else:
            text[n], prec[n] = s, p
    for o, r in zip(outputs, out_roots):
        if o.comment:
            lines += _comment(indent, o.comment)
        lines.append(indent + o.stmt.format(text[r]))
    decl = [f"{indent}const double {local} = {cexpr};" for _, local, cexpr in sorted(leaves_used)]
    return Block(lines=decl + lines, ops=ops)


# ============================================================================ the design

@dataclass
class _Names:
    """C names of the model's symbols: struct fields and function locals."""
    fields: dict          # parameter Symbol (and p0) -> struct field
    locals: dict          # Symbol -> local variable name in the generated functions
    renamed: list         # (model name, C field) for parameters that are C keywords


def _names(design) -> _Names:
    sys_ = design.system
    taken = set(C_KEYWORDS) | set(MATH_H) | set(FIXED_NAMES)
    fields, renamed = {}, []
    for sym in (*sys_.parameters, design.p0_symbol):
        f = c_field_name(sym.name)
        fields[sym] = f
        if f != sym.name:
            renamed.append((sym.name, f))
    local_names = {}
    for sym in (*sys_.states, *sys_.references, *sys_.parameters, design.p0_symbol):
        nm = sym.name
        while nm in taken or re.fullmatch(r"t[0-9]+", nm):
            nm += "_"
        taken.add(nm)
        local_names[sym] = nm
    return _Names(fields=fields, locals=local_names, renamed=renamed)


class _Builder:
    """The DAG of one function: the model's symbols as leaves, the derivation's expressions
    instantiated at given values of the state, z, u and ŵ.

    With ``replacements`` (from sympy.cse) the expressions contain the cse symbols, resolved in
    order at each instantiation.
    """

    def __init__(self, design, names: _Names, exprs: Mapping[str, sp.Expr],
                 replacements: Sequence = ()) -> None:
        self.design = design
        self.names = names
        self.exprs = exprs
        self.replacements = list(replacements)
        self.dag = _Dag()
        sys_ = design.system
        nx, nr = len(sys_.states), len(sys_.references)
        self.params = {sym: self.dag.leaf(f"p->{names.fields[sym]}", names.locals[sym],
                                          nx + nr + i)
                       for i, sym in enumerate((*sys_.parameters, design.p0_symbol))}
        self.refs = {sym: self.dag.leaf(f"r[{i}]", names.locals[sym], nx + i)
                     for i, sym in enumerate(sys_.references)}

    def states(self, array: str = "x", local: bool = True) -> list[int]:
        sys_ = self.design.system
        return [self.dag.leaf(f"{array}[{i}]", self.names.locals[x] if local else None, i)
                for i, x in enumerate(sys_.states)]

    def leaf(self, cexpr: str) -> int:
        return self.dag.leaf(cexpr)

    def instantiate(self, key: str, xs: Sequence[int], z: int | None = None,
                    u: int | None = None, w_hat: int | None = None) -> int:
        d = self.design
        sys_ = d.system
        names = dict(self.params)
        names.update(self.refs)
        names.update(zip(sys_.states, xs))
        if z is not None:
            names[d.z_symbol] = z
        if u is not None:
            names[sys_.input] = u
        if w_hat is not None:
            names[d.w_hat_symbol] = w_hat
        expr = self.exprs[key]
        if self.replacements:
            needed = expr.free_symbols
            for sym, e in reversed(self.replacements):  # only the replacements this one uses
                if sym in needed:
                    needed |= e.free_symbols
            for sym, e in self.replacements:
                if sym in needed:
                    names[sym] = self.dag.from_sympy(e, names)
        return self.dag.from_sympy(expr, names)


def _expressions(design, use_cse: bool) -> tuple[dict, list]:
    """The derivation's expressions by key; with ``use_cse`` after sympy.cse."""
    exprs = {"z_dot": design.z_dot, "w_hat": design.w_hat, "p": design.p}
    if design.control is not None:
        exprs["control"] = design.control
    if not use_cse:
        return exprs, []
    keys = list(exprs)
    symbols = sp.numbered_symbols("_cse", real=True)
    replacements, reduced = sp.cse([exprs[k] for k in keys], symbols=symbols)
    return dict(zip(keys, reduced)), replacements


def _small(design) -> bool:
    from ..lie import Graph

    g = Graph()
    exprs = [design.z_dot, design.w_hat] + ([design.control] if design.control is not None else [])
    return all(g.tree_ops(e) <= CSE_TREE_LIMIT for e in exprs)


@dataclass
class CFunction:
    """One generated function: its body (lines) and its operation count."""
    body: list
    ops: int


ZDOT_COMMENT = "eq. (3): z_dot = -l(x) g2(x) (z + p(x)) - l(x) (f(x) + g1(x) u)"
RATE_COMMENT = ("the observer's rate over the next interval, eq. (3) at this sample: "
                "z_dot = rate_z*z + rate_0 + rate_u*(u_applied - s->u)")


def _functions(design, discretization: str, names: _Names, variant: int) -> dict[str, CFunction]:
    """Every function body, from the graph alone (variant 0) or after sympy.cse (variant 1).

    The state carries the observer's rate from the previous sample, affine in z and in the
    input: ż = rate_z·z + rate_0 + rate_u·(u − s->u), where s->u is the input the rate assumes
    (the last u of dobc_step, 0 after init).  dobc_step folds its own law u = α + β(z + p)
    into rate_z and rate_0 (eq. 8 into eq. 3), so its next update needs no input at all and z's
    recurrence is one multiply-add (rate_z is 0 when the disturbance is matched).
    """
    exprs, repl = _expressions(design, variant == 1)
    has_ctrl = design.control is not None
    taken = set(C_KEYWORDS) | set(MATH_H) | set(FIXED_NAMES) | set(names.locals.values())
    out: dict[str, CFunction] = {}

    def make() -> _Builder:
        return _Builder(design, names, exprs, repl)

    def finish(key: str, b: _Builder, outputs: list[Output], named: Sequence[Named] = ()) -> None:
        blk = _emit(b.dag, outputs, list(named), taken)
        out[key] = CFunction(blk.lines, blk.ops)

    def rates(b: _Builder, xs: list[int], with_control: bool):
        """(p(x), ŵ-independent α, β, rate_z, rate_0, rate_u) at the sample x."""
        d = b.dag
        px = b.instantiate("p", xs)
        zs = b.leaf("?z")         # a placeholder: z at the start of the next interval
        us = b.leaf("?u")         # a placeholder: the input over the next interval
        zdot = b.instantiate("z_dot", xs, z=zs, u=us)
        _, rate_u = d.split(zdot, us)
        alpha = beta = None
        if with_control:
            ws = b.leaf("?w_hat")
            alpha, beta = d.split(b.instantiate("control", xs, w_hat=ws), ws)
            u_next = d.add(alpha, d.times(beta, d.add(zs, px)))
            _, rate_z = d.split(b.instantiate("z_dot", xs, z=zs, u=u_next), zs)
            # rate_0 = ż(z = −p, u = α) + rate_z·p: ż at ŵ = 0, where z + p cancels exactly;
            # with a matched disturbance rate_z is 0 (Theorem 3: l g2 = l g1 g0) and so is the
            # second term
            at_zero = b.instantiate("z_dot", xs, z=d.scale(px, -1.0), u=alpha)
            rate_0 = d.add(at_zero, d.times(rate_z, px))
        else:
            rate_0, rate_z = d.split(b.instantiate("z_dot", xs, z=zs, u=b.leaf("s->u")), zs)
        return px, alpha, beta, rate_z, rate_0, rate_u

    b = make()
    xs = b.states()
    zd = b.instantiate("z_dot", xs, z=b.leaf("z[0]"), u=b.leaf("u"))
    finish("observer_rhs", b, [Output("z_dot[0] = {};", zd, ZDOT_COMMENT)])

    b = make()
    xs = b.states()
    w = b.instantiate("w_hat", xs, z=b.leaf("z[0]"))
    finish("disturbance_estimate", b, [
        Output("return {};", w, "eq. (3): w_hat = z + p(x), p(x) = p0 L_f^(rho-1) h(x) (6)")])

    if has_ctrl:
        b = make()
        xs = b.states()
        uc = b.instantiate("control", xs, w_hat=b.leaf("w_hat"))
        finish("control", b, [Output("return {};", uc, "eq. (8): u = alpha(x, r) + beta(x) w_hat, "
                                                        "beta = -g0 (Theorem 3)")])

    # init: z = -p(x0) so that w_hat = 0; the rate at x0 assumes u = 0 over the first interval
    b = make()
    d = b.dag
    xs = b.states("x0")
    zs, us = b.leaf("?z"), b.leaf("?u")
    px = b.instantiate("p", xs)
    zdot = b.instantiate("z_dot", xs, z=zs, u=us)
    free, rate_u = d.split(zdot, us)
    rate_0, rate_z = d.split(free, zs)
    finish("init", b, [
        Output("s->z = {};", d.scale(px, -1.0), "w_hat = z + p(x0) = 0 (eq. 3): z = -p(x0)"),
        Output("s->rate_z = {};", rate_z, RATE_COMMENT + ", with s->u = 0"),
        Output("s->rate_0 = {};", rate_0),
        Output("s->rate_u = {};", rate_u),
        Output("s->u = {};", d.const(0.0)),
        *(Output(f"s->x[{i}] = {{}};", xi) for i, xi in enumerate(xs)),
    ], [Named("p_x", px, "eq. (6): p(x0) = p0 L_f^(rho-1) h(x0)")])

    for fn in ("observer_update", "dobc_step") if has_ctrl else ("observer_update",):
        step = fn == "dobc_step"
        b = make()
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
        named: list[Named] = []
        if discretization == "euler":
            # z + dt*(rate_z*z + rate_0 + ...) as z*(1 + dt*rate_z) + dt*(...): one multiply-add
            # on z's recurrence
            gain = d.lin([(d.times(dt, rz), 1.0)], 1.0)
            drive = r0 if du is None else d.add(r0, du)
            z_new = d.add(d.times(z, gain), d.times(dt, drive))
            named.append(Named("z_new", z_new, "forward Euler on eq. (3) over the interval, with "
                                               "the rate of the previous sample (kept in s)"))
        else:
            k1 = d.add(d.times(rz, z), r0) if du is None else d.add(d.times(rz, z), r0, du)
            xp = b.states("s->x", local=False)
            xm = [d.scale(d.add(a, c), 0.5) for a, c in zip(xp, xs)]
            half = d.scale(dt, 0.5)
            k2 = b.instantiate("z_dot", xm, z=d.add(z, d.times(half, k1)), u=u_in)
            k3 = b.instantiate("z_dot", xm, z=d.add(z, d.times(half, k2)), u=u_in)
            k4 = b.instantiate("z_dot", xs, z=d.add(z, d.times(dt, k3)), u=u_in)
            acc = d.lin([(k1, 1.0), (k2, 2.0), (k3, 2.0), (k4, 1.0)])
            z_new = d.add(z, d.mul([(dt, 1), (acc, 1)], 1.0 / 6.0))
            named += [
                Named("stage1", k1, "RK4 on eq. (3), x linear between the samples, the input "
                                    "held: stage 1 from the previous sample's rate (kept in s)"),
                Named("stage2", k2, "RK4 stage 2, mid-interval"),
                Named("stage3", k3, "RK4 stage 3, mid-interval"),
                Named("stage4", k4, "RK4 stage 4, at the new sample"),
                Named("z_new", z_new, "RK4: z at the new sample"),
            ]
        px, alpha, beta, rate_z, rate_0, rate_u = rates(b, xs, step)
        w_new = d.add(z_new, px)
        named.insert(0, Named("p_x", px, "eq. (6): p(x) = p0 L_f^(rho-1) h(x), once per sample"))
        named.append(Named("w_est", w_new, "eq. (3): w_hat = z + p(x)"))
        outputs = [Output("s->z = {};", z_new)]
        if step:
            u_new = d.add(alpha, d.times(beta, w_new))
            named.append(Named("u_new", u_new, "eq. (8): u = alpha(x, r) + beta(x) w_hat"))
            comment = RATE_COMMENT + ", with this u = alpha + beta (z + p) folded in (eq. 8)"
        else:
            comment = RATE_COMMENT
        outputs += [Output("s->rate_z = {};", rate_z, comment),
                    Output("s->rate_0 = {};", rate_0),
                    Output("s->rate_u = {};", rate_u)]
        outputs += [Output(f"s->x[{i}] = {{}};", xi) for i, xi in enumerate(xs)]
        if step:
            outputs += [Output("s->u = {};", u_new), Output("*u = {};", u_new)]
        outputs.append(Output("*w_hat = {};", w_new))
        finish(fn, b, outputs, named)
    return out


def _choose(design, discretization: str, names: _Names) -> tuple[dict[str, CFunction], dict]:
    """Per function, the fewer operations of the graph-only and the sympy.cse variants."""
    graph = _functions(design, discretization, names, 0)
    chosen = dict(graph)
    how = {k: "graph" for k in graph}
    if _small(design):
        cse = _functions(design, discretization, names, 1)
        for k, fn in cse.items():
            if fn.ops < graph[k].ops:
                chosen[k] = fn
                how[k] = "sympy.cse"
    return chosen, how


# ============================================================================ templates

def _template_env():
    """Jinja2 for templates/c: from the installed package first, else the source tree."""
    import jinja2

    def load(name: str):
        for get in (_package_template, _source_template):
            text = get(name)
            if text is not None:
                return text
        return None

    return jinja2.Environment(loader=jinja2.FunctionLoader(load), trim_blocks=True,
                              lstrip_blocks=True, undefined=jinja2.StrictUndefined,
                              keep_trailing_newline=True, autoescape=False)


def _package_template(name: str) -> str | None:
    try:
        from importlib import resources

        node = resources.files("dobc_sym.templates").joinpath("c").joinpath(name)
        if node.is_file():
            return node.read_text(encoding="utf-8")
    except (ImportError, OSError, TypeError, ValueError):
        return None
    return None


def _source_template(name: str) -> str | None:
    path = Path(__file__).resolve().parents[2] / "templates" / "c" / name
    if path.is_file():
        return path.read_text(encoding="utf-8")
    return None


# ============================================================================ the files

_UPDATE_TEXT = {
    "euler": "forward Euler with the previous sample's rate",
    "rk4": "classic RK4, x linear between the samples",
}


def _signatures(name: str, nr_count: int) -> dict[str, str]:
    nx, nr, prm, st = f"{name}_NX", f"{name}_NR", f"{name}_params", f"{name}_state"
    # a controller without references takes r as a pointer (never a zero-length array)
    r_decl = f"const double r[restrict {nr}]" if nr_count else "const double *r"
    return {
        "observer_rhs": (f"void {name}_observer_rhs(const double x[restrict {nx}],\n"
                         f"    const double *restrict z, double u, const {prm} *restrict p,\n"
                         f"    double *restrict z_dot)"),
        "disturbance_estimate": (f"double {name}_disturbance_estimate("
                                 f"const double x[restrict {nx}],\n"
                                 f"    const double *restrict z, const {prm} *restrict p)"),
        "control": (f"double {name}_control(const double x[restrict {nx}], double w_hat,\n"
                    f"    {r_decl}, const {prm} *restrict p)"),
        "init": (f"void {name}_init({st} *restrict s, const double x0[restrict {nx}],\n"
                 f"    const {prm} *restrict p)"),
        "observer_update": (f"int {name}_observer_update({st} *restrict s,\n"
                            f"    const double x[restrict {nx}], double u_prev, double dt,\n"
                            f"    const {prm} *restrict p, double *restrict w_hat)"),
        "dobc_step": (f"int {name}_dobc_step({st} *restrict s, const double x[restrict {nx}],\n"
                      f"    {r_decl}, double dt, const {prm} *restrict p,\n"
                      f"    double *restrict u, double *restrict w_hat)"),
    }


_PARAMS_OF = {
    "observer_rhs": ("x", "z", "u", "p"),
    "disturbance_estimate": ("x", "z", "p"),
    "control": ("x", "w_hat", "r", "p"),
    "init": ("s", "x0", "p"),
    "observer_update": ("s", "x", "u_prev", "dt", "p", "w_hat"),
    "dobc_step": ("s", "x", "r", "dt", "p", "u", "w_hat"),
}

_DOCS = {
    "observer_rhs": "dz/dt of the observer, eq. (3)",
    "disturbance_estimate": "the disturbance estimate w_hat = z + p(x), eqs. (3) and (6)",
    "control": "the composite law u = alpha(x, r) + beta(x) w_hat, eq. (8)",
    "init": "start at x0 with w_hat = 0",
    "observer_update": "one sample of the observer: from the previous sample to x under u_prev",
    "dobc_step": "one control period: the observer update with the last u, then eq. (8)",
}

_ORDER = ("params_default", "init", "observer_update", "dobc_step", "observer_rhs",
          "disturbance_estimate", "control")


def _uses(body: list[str], ident: str) -> bool:
    pat = re.compile(r"(?<![\w>.])" + re.escape(ident) + r"(?!\w)")
    for line in body:
        code = re.sub(r"/\*.*?\*/", "", line)
        if pat.search(code):
            return True
    return False


def _formula_rows(design) -> list[tuple[str, str]]:
    from ..lie import Graph, distinct_ops

    g = Graph()

    def show(e) -> str:
        if e is None:
            return "-"
        if g.tree_ops(e) <= 400:
            return sp.sstr(e)
        return f"(a shared graph of {distinct_ops([e])} operations)"

    rows = [("L_f^(rho-1) h", show(design.output_derivative)),
            ("n = L_g2 L_f^(rho-1) h", show(design.n)),
            ("p0", c_number(float(design.p0))),
            ("p = p0 L_f^(rho-1) h (6)", show(design.p))]
    rows += [(f"l[{i}] = dp/d{x} (5)", show(e)) for i, (x, e) in
             enumerate(zip(design.system.states, design.l))]
    rows += [("dz/dt (3)", show(design.z_dot)), ("w_hat (3)", show(design.w_hat))]
    if design.control is not None:
        rows += [("alpha", show(design.alpha)), ("beta = -g0 (Theorem 3)", show(design.beta)),
                 ("u = alpha + beta w_hat (8)", show(design.control))]
    return [(k, v.replace("|", "\\|")) for k, v in rows]


def _source_info(design) -> tuple[str, str | None]:
    src = design.system.source
    if not src:
        return "the Python API", None
    try:
        digest = hashlib.sha256(Path(src).read_bytes()).hexdigest()
    except OSError:
        digest = None
    return src, digest


def generate_files(design, discretization: str = "euler", *, version: str | None = None
                   ) -> dict[str, str]:
    """The C target: ``{NAME_dobc.h, NAME_dobc.c, README.md}`` as text, for ``design``.

    ``discretization`` is how :c:func:`NAME_observer_update` integrates eq. (3) between two
    samples: ``"euler"`` (the previous sample's rate) or ``"rk4"`` (x interpolated linearly
    between the samples, the input held).  Deterministic: the same design and options give
    byte-identical files.  Nothing is written here.
    """
    if discretization not in DISCRETIZATIONS:
        raise ModelError(f"unknown discretization {discretization!r} (known: "
                         f"{', '.join(DISCRETIZATIONS)})", field="--discretization")
    sys_ = design.system
    name = sys_.name
    if not (isinstance(name, str) and name.isidentifier() and name.isascii()) \
            or name in C_KEYWORDS:
        raise ModelError(f"the model name {name!r} is not a C identifier", field="name")
    if version is None:
        from .. import __version__ as version
    names = _names(design)
    fns, how = _choose(design, discretization, names)
    has_ctrl = design.control is not None
    n_refs = len(sys_.references) if has_ctrl else 0
    sigs = _signatures(name, n_refs)

    functions = []
    for key in _ORDER[1:]:
        if key not in fns:
            continue
        fn = fns[key]
        body = fn.body
        prologue = [f"(void){prm};" for prm in _PARAMS_OF[key] if not _uses(body, prm)]
        epilogue = None
        if key in ("observer_update", "dobc_step"):
            prologue += ["if (!(dt >= 0.0)) {", f"    return {name}_EDT;", "}"]
            epilogue = "return 0;"
        functions.append({"name": f"{name}_{key}", "key": key, "signature": sigs[key],
                          "doc": _DOCS[key], "ops": fn.ops, "prologue": prologue,
                          "body": body, "epilogue": epilogue, "cse": how[key]})

    params = []
    plist = [*sys_.parameters.items(), (design.p0_symbol, design.p0)]
    width = max(len(names.fields[s]) for s, _ in plist)
    for sym, value in plist:
        field_ = names.fields[sym]
        value_c = c_number(float(value))
        if sym is design.p0_symbol:
            comment = f"observer gain of eq. (6), default {value_c} ({design.p0_source})"
        elif field_ != sym.name:
            comment = f"the model's \"{sym.name}\" (a C keyword), default {value_c}"
        else:
            comment = f"default {value_c}"
        params.append({"field": field_, "name": sym.name, "value": value_c, "comment": comment,
                       "pad": " " * (width - len(field_) + 2)})

    n0 = float(design.n0) if design.n0 is not None else None
    dt_bound = None
    if n0:
        limit = 2.0 if discretization == "euler" else 2.785
        dt_bound = f"{limit / (abs(float(design.p0)) * n0):.6g}"
    source, digest = _source_info(design)
    states = [x.name for x in sys_.states]
    refs = [r.name for r in sys_.references]
    ctx = {
        "name": name, "guard": f"{name.upper()}_DOBC_H", "version": version, "source": source,
        "source_sha256": digest, "discretization": discretization,
        "discretization_text": _UPDATE_TEXT[discretization],
        "nx": len(states), "nr": n_refs,
        "r_decl": f"const double r[{name}_NR]" if n_refs else "const double *r",
        "state_list": ", ".join(f"x[{i}] = {s}" for i, s in enumerate(states)),
        "ref_list": ", ".join(f"r[{i}] = {r}" for i, r in enumerate(refs)),
        "state_names": ", ".join(states), "input_name": sys_.input.name,
        "disturbance_name": sys_.disturbance.name, "rho": design.relative_degree,
        "has_control": has_ctrl, "params": params, "renamed": names.renamed,
        "functions": functions, "formulas": _formula_rows(design), "dt_bound": dt_bound,
        "update_indent": " " * len(f"int {name}_observer_update("),
        "step_indent": " " * len(f"int {name}_dobc_step("),
        "rhs_indent": " " * len(f"void {name}_observer_rhs("),
        "control_indent": " " * len(f"double {name}_control("),
        "estimate_indent": " " * len(f"double {name}_disturbance_estimate("),
        "init_indent": " " * len(f"void {name}_init("),
    }
    env = _template_env()
    return {
        f"{name}_dobc.h": env.get_template("NAME_dobc.h.j2").render(**ctx),
        f"{name}_dobc.c": env.get_template("NAME_dobc.c.j2").render(**ctx),
        "README.md": env.get_template("README.md.j2").render(**ctx),
    }


__all__ = ["DISCRETIZATIONS", "c_field_name", "c_number", "count_ops", "generate_files"]
