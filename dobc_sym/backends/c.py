"""C code for the observer and the composite law: ``dobc-sym generate MODEL --target c``.

:func:`generate_files` renders ``templates/c/*.j2`` into ``NAME_dobc.h``, ``NAME_dobc.c`` and
``README.md`` (a dict, written atomically by the caller).  The generated C is C99, uses only
<math.h>, allocates nothing and has no globals.

Discretizations of ``NAME_observer_update``/``NAME_dobc_step`` (:mod:`dobc_sym.discrete`):

* ``lowpass`` (the default): ŵ = a·ŵ_prev + (1 − a)·w̃, the model-inverse estimate w̃ from
  φ = L_f^(ρ−1)h, n and D = L_(f+g1u)φ at both samples, a = exp(−p0·n̄·dt); stable for every
  dt > 0.  The state keeps ŵ, φ, n and D (split in the input) at the previous sample, so a
  sample evaluates them at the new x only; (1 − a)/(n̄·dt) uses expm1 (p0 at dt = 0, where z
  is unchanged).  It equals ``observer_update(design, "lowpass")`` to rounding.
* ``euler`` and ``rk4`` on eq. (3), with the fused rate below.

Return values of the int functions: ``NAME_EDT`` (−1) for dt < 0, infinite or NaN (nothing
changes); else 0 or the warning bits ``NAME_WDOMAIN`` (1: x outside the [domain] box, NaN counts
as outside) and ``NAME_WSTEP`` (2: euler/rk4 with dt·|p0·n(x)| at or past the stability limit,
:data:`STEP_LIMITS`, at the samples the step used); the results are computed all the same.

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
   p(x) (eq. 6), ŵ (eq. 3), u (eq. 8) and what the *next* interval needs, so sin/cos,
   divisions and L_f^(ρ−1)h are computed once per sample.  For euler and rk4 the state carries
   the observer's rate affine in z and u, ż = rate_z·z + rate_0 + rate_u·(u − s->u); ``dobc_step`` folds its own law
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import sympy as sp

from ..errors import DerivationError, ModelError
from ..symbolic.graph import Graph, distinct_ops

#: how the int functions advance the observer between samples; the first is the default
DISCRETIZATIONS = ("lowpass", "euler", "rk4")
DEFAULT_DISCRETIZATION = DISCRETIZATIONS[0]

#: stability limits of dt·|p0·n(x)| for the error dynamics e' = -p0 n e (the test ż = -λz):
#: |1 - h| < 1 for forward Euler, |1 - h + h²/2 - h³/6 + h⁴/24| < 1 for RK4 (h < 2.7853)
STEP_LIMITS = {"euler": 2.0, "rk4": 2.785}

#: the return values of the int functions (NAME_EDT is an error, the others are warning bits)
RETURN_CODES = {"EDT": -1, "WDOMAIN": 1, "WSTEP": 2}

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
stage1 stage2 stage3 stage4 flags lam phi_x n_x n_bar neg_q decay decay_m1 gain drift_sum
innovation drift_0 drift_u""".split())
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


def _order(roots: Sequence[int], kids) -> list[int]:
    """Post-order of the nodes under ``roots``, each once; ``kids(n)`` lists n's arguments."""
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
            stack.extend((c, False) for c in reversed(kids(n)) if c not in seen)
    return order


def _dag_kids(dag: _Dag, n: int) -> list[int]:
    k = dag.kind[n]
    if k == "lin":
        return [c for c, _ in dag.data[n][1]]
    if k == "mul":
        return [c for c, _ in dag.data[n]]
    if k == "call":
        return list(dag.data[n][1])
    return []


def _postorder(dag: _Dag, roots: Sequence[int]) -> list[int]:
    return _order(roots, lambda n: _dag_kids(dag, n))


def _low_kids(low: _Low, n: int) -> tuple:
    op = low.op[n]
    if op in ("leaf", "const"):
        return ()
    if op == "call":
        return low.args[n][1:]
    return low.args[n]


def _low_order(low: _Low, roots: Sequence[int]) -> list[int]:
    return _order(roots, lambda n: _low_kids(low, n))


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
    """Straight-line C for several outputs of one DAG.

    ``text`` maps each :class:`Named` quantity's name and each leaf's C lvalue (``x[0]``) to
    the C text that holds its value after the block (a local, or the lvalue itself), for code
    printed after it."""
    lines: list[str]
    ops: int
    text: dict


#: call nodes printed as C expressions, not plain libm calls: ``sign(a)``; ``ratio(em, b)`` =
#: em/b, or 1 where b = 0 (em = expm1(b): the limit of expm1(b)/b); ``decay(em, b)`` = exp(b)
#: from em = expm1(b) as 1 + em where that is exact to an ulp or two (b > -ln 2, a >= 1/2),
#: else by exp(b) (so one libm call in the usual case, and a exact to an ulp for any b)
_SPECIAL_CALLS = {
    "sign": lambda a: f"(double)(({a[0]} > 0.0) - ({a[0]} < 0.0))",
    "ratio": lambda a: f"({a[1]} != 0.0 ? {a[0]}/{a[1]} : 1.0)",
    "decay": lambda a: f"({a[1]} > -0.6931471805599453 ? 1.0 + {a[0]} : exp({a[1]}))",
}
#: how often each argument of a special call appears in its text
_SPECIAL_USES = {"sign": (2,), "ratio": (1, 2), "decay": (1, 2)}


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
        mults = (_SPECIAL_USES.get(low.args[n][0], ()) if low.op[n] == "call" else ())
        for i, c in enumerate(kids):
            uses[c] = uses.get(c, 0) + (mults[i] if i < len(mults) else 1)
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
            if name in _SPECIAL_CALLS:
                s = _SPECIAL_CALLS[name]([text[x] for x in args])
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
    texts = {cexpr: local for _, local, cexpr in leaves_used}
    for nm, lr in zip(named, low_roots[len(outputs):]):
        if lr in text:
            texts[nm.name] = text[lr] if prec.get(lr, 0) >= 9 else f"({text[lr]})"
    return Block(lines=decl + lines, ops=ops, text=texts)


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


def _expressions(design, use_cse: bool, discretization: str) -> tuple[dict, list]:
    """The derivation's expressions by key; with ``use_cse`` after sympy.cse."""
    exprs = _expression_table(design, discretization)
    if not use_cse:
        return exprs, []
    keys = list(exprs)
    symbols = sp.numbered_symbols("_cse", real=True)
    replacements, reduced = sp.cse([exprs[k] for k in keys], symbols=symbols)
    return dict(zip(keys, reduced)), replacements


def _expression_table(design, discretization: str) -> dict:
    exprs = {"z_dot": design.z_dot, "w_hat": design.w_hat, "p": design.p, "n": design.n}
    if discretization == "lowpass":
        exprs["phi"] = design.output_derivative
        exprs["drift"] = design.drift_derivative
    if design.control is not None:
        exprs["control"] = design.control
    return exprs


def _small(design, discretization: str) -> bool:
    g = Graph()
    return all(g.tree_ops(e) <= CSE_TREE_LIMIT
               for e in _expression_table(design, discretization).values())


@dataclass
class CFunction:
    """One generated function: its body (lines) and its operation count; for the int
    functions also the return-flag code before (``prologue``) and after (``epilogue``) the body,
    whose arithmetic is included in ``ops`` and whose comparisons are ``comparisons``."""
    body: list
    ops: int
    prologue: list = field(default_factory=list)
    epilogue: list = field(default_factory=list)
    comparisons: int = 0


ZDOT_COMMENT = "eq. (3): z_dot = -l(x) g2(x) (z + p(x)) - l(x) (f(x) + g1(x) u)"
RATE_COMMENT = ("the observer's rate over the next interval, eq. (3) at this sample: "
                "z_dot = rate_z*z + rate_0 + rate_u*(u_applied - s->u)")
LAM_COMMENT = ("|p0 n(x)| at this sample: the error of eq. (10) decays at this rate; "
               "dt times it is checked against the step's stability limit")
DRIFT_COMMENT = ("D = L_(f+g1 u) L_f^(rho-1) h at this sample, affine in the input: "
                 "D = drift_0 + drift_u*u")
LOWPASS_COMMENT = ("w_hat = a w_hat_prev + (1 - a) w_tilde: the model-inverse estimate "
                   "w_tilde = (phi(x) - phi(x_prev))/(n_bar dt) - (D(x_prev) + D(x))/(2 n_bar) "
                   "low-passed with the exact pole a of dw_hat/dt = p0 n (w - w_hat) "
                   "(eqs. 3, 5, 10); stable for every dt > 0")


def domain_box(design) -> list[tuple[int, sp.Symbol, float, float]]:
    """(index, state, lower, upper) for each state with [domain] bounds, in state order."""
    sys_ = design.system
    dom = sys_.domain or {}
    return [(i, x, float(dom[x][0]), float(dom[x][1]))
            for i, x in enumerate(sys_.states) if x in dom]


def _flag_code(design, discretization: str, blk: Block) -> tuple[list, list, int, int]:
    """The return flags of an int function: (prologue, epilogue, operations, comparisons).

    ``NAME_WSTEP`` for euler and rk4 when dt·|p0 n(x)| reaches the method's stability limit at
    the samples the step uses (euler: the previous one, kept in ``s->lam``; rk4: the previous
    and the new one); ``NAME_WDOMAIN`` when x is outside the [domain] box (NaN counts as
    outside).  The prologue runs before the body, while ``s`` still holds the previous sample.
    """
    name = design.system.name
    pro: list[str] = []
    epi: list[str] = []
    ops = comparisons = 0
    var = False
    limit = STEP_LIMITS.get(discretization)
    if limit is not None:
        lim = c_number(limit)
        method = "forward Euler" if discretization == "euler" else "RK4"
        where = ("the previous one, its |p0 n| kept in s->lam" if discretization == "euler" else
                 "the previous one, its |p0 n| kept in s->lam, and the new one, checked below")
        text = (f"{name}_WSTEP: {method} on eq. (3) is stable only for dt |p0 n(x)| < {lim} "
                f"at the samples it uses ({where})")
        pro += _comment("", text, width=96)
        pro.append(f"int flags = dt*s->lam >= {lim} ? {name}_WSTEP : 0;")
        ops += 1
        comparisons += 1
        var = True
        if discretization == "rk4":
            lam = blk.text["lam"]
            epi += _comment("", f"{name}_WSTEP at the new sample, the last stage's", width=96)
            epi += [f"if (dt*{lam} >= {lim}) {{", f"    flags |= {name}_WSTEP;", "}"]
            ops += 1
            comparisons += 1
    box = domain_box(design)
    if box:
        conds = []
        for i, _x, lo, hi in box:
            v = blk.text.get(f"x[{i}]", f"x[{i}]")
            conds.append(f"!({v} >= {c_number(lo)} && {v} <= {c_number(hi)})")
        comparisons += 2 * len(box)
        where = ", ".join(f"{x.name} in [{c_number(lo)}, {c_number(hi)}]" for _, x, lo, hi in box)
        text = (f"{name}_WDOMAIN: x outside the model's [domain] box ({where}; NaN counts as "
                "outside); the results above are computed all the same")
        epi += _comment("", text, width=96)
        line = "if (" + conds[0]
        for cond in conds[1:]:
            if len(line) + len(cond) + 4 > 92:
                epi.append(line + " ||")
                line = "    " + cond
            else:
                line += " || " + cond
        epi.append(line + ") {")
        epi += [f"    flags |= {name}_WDOMAIN;" if var else f"    return {name}_WDOMAIN;", "}"]
    epi.append("return flags;" if var else "return 0;")
    return pro, epi, ops, comparisons


_STORE = re.compile(r"^\s*s->(\w+)(?:\[\d+\])? = (.*);$")


def _check_store_order(lines: Sequence[str]) -> None:
    """No statement reads a field of s after an earlier statement of the block stored it (the
    previous sample's values must be read before they are overwritten)."""
    written: set[str] = set()
    for line in lines:
        code = re.sub(r"/\*.*?\*/", "", line)
        m = _STORE.match(code)
        rhs = m.group(2) if m else code
        for f in re.findall(r"s->(\w+)", rhs):
            if f in written:
                raise AssertionError(f"generated code reads s->{f} after storing it: {line}")
        if m:
            written.add(m.group(1))


def _functions(design, discretization: str, names: _Names, variant: int) -> dict[str, CFunction]:
    """Every function body, from the graph alone (variant 0) or after sympy.cse (variant 1).

    euler and rk4: the state carries the observer's rate from the previous sample, affine in z
    and in the input: ż = rate_z·z + rate_0 + rate_u·(u − s->u), where s->u is the input the
    rate assumes (the last u of dobc_step, 0 after init).  dobc_step folds its own law
    u = α + β(z + p) into rate_z and rate_0 (eq. 8 into eq. 3), so its next update needs no
    input at all and z's recurrence is one multiply-add (rate_z is 0 when the disturbance is
    matched).  ``s->lam`` = |p0 n(x)| at the previous sample, for the WSTEP flag.

    lowpass (:mod:`dobc_sym.discrete`): the state carries ŵ, φ = L_f^(ρ−1)h, n and
    D = L_(f+g1u)φ (split in the input) at the previous sample, so a sample evaluates them at
    the new x only.
    """
    exprs, repl = _expressions(design, variant == 1, discretization)
    has_ctrl = design.control is not None
    taken = set(C_KEYWORDS) | set(MATH_H) | set(FIXED_NAMES) | set(names.locals.values())
    out: dict[str, CFunction] = {}

    def make() -> _Builder:
        return _Builder(design, names, exprs, repl)

    def finish(key: str, b: _Builder, outputs: list[Output], named: Sequence[Named] = (),
               flags: bool = False) -> None:
        blk = _emit(b.dag, outputs, list(named), taken)
        _check_store_order(blk.lines)
        if flags:
            pro, epi, ops, cmp = _flag_code(design, discretization, blk)
            out[key] = CFunction(blk.lines, blk.ops + ops, pro, epi, cmp)
        else:
            out[key] = CFunction(blk.lines, blk.ops)

    def lam_of(b: _Builder, xs: Sequence[int]) -> int:
        d = b.dag
        return d.call("fabs", [d.times(b.params[design.p0_symbol], b.instantiate("n", xs))])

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

    def drift_parts(b: _Builder, xs: Sequence[int]) -> tuple[int, int]:
        us = b.leaf("?u")
        return b.dag.split(b.instantiate("drift", xs, u=us), us)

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

    if discretization == "lowpass":
        _lowpass_functions(design, make, finish, drift_parts, has_ctrl)
        return out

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
        Output("s->lam = {};", lam_of(b, xs), LAM_COMMENT),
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
        lam = lam_of(b, xs)
        w_new = d.add(z_new, px)
        named.insert(0, Named("p_x", px, "eq. (6): p(x) = p0 L_f^(rho-1) h(x), once per sample"))
        named.append(Named("w_est", w_new, "eq. (3): w_hat = z + p(x)"))
        named.append(Named("lam", lam, LAM_COMMENT))
        outputs = [Output("s->z = {};", z_new)]
        if step:
            u_new = d.add(alpha, d.times(beta, w_new))
            named.append(Named("u_new", u_new, "eq. (8): u = alpha(x, r) + beta(x) w_hat"))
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
        finish(fn, b, outputs, named, flags=True)
    return out


def _lowpass_functions(design, make, finish, drift_parts, has_ctrl: bool) -> None:
    """init, observer_update and dobc_step of the "lowpass" discretization
    (:func:`dobc_sym.discrete.observer_update`, method "lowpass"):

        n̄ = (n(x_prev) + n(x))/2,  a = exp(−p0·n̄·dt),
        ŵ = a·ŵ_prev + (1 − a)/(n̄·dt) · [φ(x) − φ(x_prev) − dt·(D(x_prev) + D(x))/2]

    with (1 − a)/(n̄·dt) = p0·expm1(−q)/(−q), q = p0·n̄·dt, which is p0 in the limit dt → 0:
    at dt = 0 z is unchanged, so ŵ changes only by p0·(φ(x) − φ(x_prev)) (0 at the start-up
    call with x = x0).
    """
    p0_sym = design.p0_symbol

    b = make()
    d = b.dag
    xs = b.states("x0")
    d0, du = drift_parts(b, xs)
    finish("init", b, [
        Output("s->w_hat = {};", d.const(0.0), "w_hat starts at 0"),
        Output("s->phi = {};", b.instantiate("phi", xs), "phi = L_f^(rho-1) h(x0)"),
        Output("s->n = {};", b.instantiate("n", xs), "n = L_g2 L_f^(rho-1) h(x0)"),
        Output("s->drift_0 = {};", d0, DRIFT_COMMENT),
        Output("s->drift_u = {};", du),
        Output("s->u = {};", d.const(0.0), "the input over the first interval"),
    ])

    for fn in ("observer_update", "dobc_step") if has_ctrl else ("observer_update",):
        step = fn == "dobc_step"
        b = make()
        d = b.dag
        xs = b.states()
        dt = b.leaf("dt")
        p0 = b.params[p0_sym]
        u_in = b.leaf("s->u") if step else b.leaf("u_prev")
        phi = b.instantiate("phi", xs)
        n = b.instantiate("n", xs)
        d0, du = drift_parts(b, xs)
        n_bar = d.scale(d.add(b.leaf("s->n"), n), 0.5)
        neg_q = d.mul([(p0, 1), (n_bar, 1), (dt, 1)], -1.0)
        em = d.call("expm1", [neg_q])
        decay = d.call("decay", [em, neg_q])
        gain = d.times(p0, d.call("ratio", [em, neg_q]))
        if d.is_const(du, 0.0):     # the input does not reach phi's rate (rho < r): no u term
            drift_sum = d.add(b.leaf("s->drift_0"), d0)
        else:
            drift_sum = d.add(b.leaf("s->drift_0"), d0,
                              d.times(d.add(b.leaf("s->drift_u"), du), u_in))
        innovation = d.lin([(phi, 1.0), (b.leaf("s->phi"), -1.0),
                            (d.times(dt, drift_sum), -0.5)])
        w_new = d.add(d.times(decay, b.leaf("s->w_hat")), d.times(gain, innovation))
        named = [
            Named("phi_x", phi, "phi = L_f^(rho-1) h at the new sample (p = p0 phi, eq. 6)"),
            Named("n_x", n, "n = L_g2 L_f^(rho-1) h at the new sample"),
            Named("neg_q", neg_q, "-p0 n_bar dt, n_bar = (n(x_prev) + n(x))/2"),
            Named("decay_m1", em, "a - 1 = expm1(-p0 n_bar dt), accurate for tiny dt"),
            Named("decay", decay, "the low-pass pole a = exp(-p0 n_bar dt), from expm1 "
                                  "while a >= 1/2 (one libm call), else by exp"),
            Named("gain", gain, "(1 - a)/(n_bar dt) = p0 expm1(-q)/(-q), q = p0 n_bar dt "
                                "(p0 at dt = 0)"),
            Named("drift_sum", drift_sum, "D(x_prev) + D(x), D = L_(f+g1 u) L_f^(rho-1) h, "
                                          "the input held over the interval"),
            Named("w_est", w_new, LOWPASS_COMMENT),
        ]
        outputs = [Output("s->w_hat = {};", w_new),
                   Output("s->phi = {};", phi, "the new sample, for the next interval"),
                   Output("s->n = {};", n),
                   Output("s->drift_0 = {};", d0, DRIFT_COMMENT),
                   Output("s->drift_u = {};", du)]
        if step:
            u_new = b.instantiate("control", xs, w_hat=w_new)
            named.append(Named("u_new", u_new, "eq. (8): u = alpha(x, r) + beta(x) w_hat"))
            outputs += [Output("s->u = {};", u_new), Output("*u = {};", u_new)]
        outputs.append(Output("*w_hat = {};", w_new))
        finish(fn, b, outputs, named, flags=True)


def _choose(design, discretization: str, names: _Names) -> tuple[dict[str, CFunction], dict]:
    """Per function, the fewer operations of the graph-only and the sympy.cse variants."""
    graph = _functions(design, discretization, names, 0)
    chosen = dict(graph)
    how = {k: "graph" for k in graph}
    if _small(design, discretization):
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
    "lowpass": ("the model-inverse estimate of w low-passed with the exact pole "
                "exp(-p0 n dt), stable for every dt > 0"),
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


def _finite(value) -> float | None:
    """A derivation quantity as a finite float, or None (absent, symbolic or infinite)."""
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _state_fields(name: str, discretization: str, has_ctrl: bool) -> list[dict]:
    """The fields of NAME_state (opaque to users) for the discretization."""
    if discretization == "lowpass":
        u_text = ("the input over the next interval: the last u of dobc_step, 0 after init"
                  if has_ctrl else "unused (no controller)")
        rows = [("double w_hat;", "w_hat at the last sample (eq. 3)"),
                ("double phi;", "phi = L_f^(rho-1) h at the last sample (p = p0 phi, eq. 6)"),
                ("double n;", "n = L_g2 L_f^(rho-1) h at the last sample"),
                ("double drift_0;", "D = L_(f+g1 u) L_f^(rho-1) h at the last sample,"),
                ("double drift_u;", "  D = drift_0 + drift_u*u"),
                ("double u;", u_text)]
    else:
        u_text = ("the input the rate assumes: the last u of dobc_step, 0 after init"
                  if has_ctrl else "the input the rate assumes: 0 (no controller)")
        rows = [("double z;", "observer state z of eq. (3) at the last sample"),
                ("double rate_z;", "dz/dt over the interval after the last sample:"),
                ("double rate_0;", "  rate_z*z + rate_0 + rate_u*(u_applied - u), eq. (3) there"),
                ("double rate_u;", ""),
                ("double lam;", f"|p0 n(x)| at the last sample (the {name}_WSTEP test)"),
                ("double u;", u_text),
                (f"double x[{name}_NX];", "the last sample")]
    width = max(len(d) for d, _ in rows) + 2
    return [{"decl": d, "pad": " " * (width - len(d)), "comment": c} for d, c in rows]


def generate_files(design, discretization: str = DEFAULT_DISCRETIZATION, *,
                   version: str | None = None) -> dict[str, str]:
    """The C target: ``{NAME_dobc.h, NAME_dobc.c, README.md}`` as text, for ``design``.

    ``discretization`` is how :c:func:`NAME_observer_update` advances the observer between two
    samples (:mod:`dobc_sym.discrete`): ``"lowpass"`` (the default: the model-inverse estimate
    low-passed with the exact pole exp(−p0·n̄·dt), stable for every dt > 0), ``"euler"`` (the
    previous sample's rate; stable for dt·|p0·n| < 2) or ``"rk4"`` (x interpolated linearly
    between the samples, the input held; dt·|p0·n| < 2.785).  The int functions return 0,
    ``NAME_EDT`` for a bad dt, or the warning bits ``NAME_WDOMAIN`` (x outside [domain]) and
    ``NAME_WSTEP`` (euler/rk4 past the stability limit).  Deterministic: the same design and
    options give byte-identical files.  Nothing is written here.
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
        prologue, epilogue = [], []
        if key in ("observer_update", "dobc_step"):
            prologue = ["if (!(dt >= 0.0 && dt < HUGE_VAL)) {", f"    return {name}_EDT;", "}",
                        *fn.prologue]
            epilogue = list(fn.epilogue)
        code = body + prologue + epilogue
        prologue = [f"(void){prm};" for prm in _PARAMS_OF[key] if not _uses(code, prm)] + prologue
        functions.append({"name": f"{name}_{key}", "key": key, "signature": sigs[key],
                          "doc": _DOCS[key], "ops": fn.ops, "comparisons": fn.comparisons,
                          "prologue": prologue, "body": body, "epilogue": epilogue,
                          "cse": how[key]})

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

    p0 = abs(float(design.p0))
    n0, n_max = _finite(design.n0), _finite(design.n_max)
    max_euler = _finite(design.max_euler_step) if n_max else None
    limit = STEP_LIMITS.get(discretization)
    dt_bound = None
    if limit is not None and n_max and p0:
        dt_bound = f"{limit / (p0 * n_max):.6g}"
    box = domain_box(design)
    if box:
        where = ", ".join(f"{x.name} in [{c_number(lo)}, {c_number(hi)}]" for _, x, lo, hi in box)
        free = [x.name for x in sys_.states if x not in (sys_.domain or {})]
        wdomain = (f"warning bit: x lies outside the model's [domain] box, over which n0 and "
                   f"n_max are certified: {where}" + (f" ({', '.join(free)} unbounded)"
                                                       if free else "")
                   + "; a NaN counts as outside")
    else:
        wdomain = "warning bit: x outside the [domain] box; never set: the model has no [domain]"
    if limit is not None:
        used = ("at the previous or the new sample" if discretization == "rk4"
                else "at the previous sample, whose rate the step takes")
        wstep = (f"warning bit: dt |p0 n(x)| >= {c_number(limit)}, the stability limit of "
                 f"{discretization} on the error dynamics (eq. 10), {used}: the estimate may "
                 f"diverge")
    else:
        wstep = (f"warning bit: dt past the discretization's stability limit; never set by "
                 f"{discretization}, which is stable for every dt > 0")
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
        "state_fields": _state_fields(name, discretization, has_ctrl),
        "codes": RETURN_CODES, "wdomain_doc": _comment("", wdomain),
        "wstep_doc": _comment("", wstep),
        "step_limit": c_number(limit) if limit is not None else None,
        "domain": [{"state": x.name, "index": i, "lo": c_number(lo), "hi": c_number(hi)}
                   for i, x, lo, hi in box],
        "unbounded": [x.name for x in sys_.states if x not in (sys_.domain or {})],
        "n0": f"{n0:.6g}" if n0 is not None else None,
        "n_max": f"{n_max:.6g}" if n_max is not None else None,
        "p0_value": c_number(float(design.p0)),
        "max_euler_step": f"{max_euler:.6g}" if max_euler is not None else None,
        "n0_method": design.n0_method,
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


__all__ = ["DEFAULT_DISCRETIZATION", "DISCRETIZATIONS", "RETURN_CODES", "STEP_LIMITS",
           "c_field_name", "c_number", "count_ops", "domain_box", "generate_files"]
files = generate_files  # the backend protocol entry point (dobc_sym.backends.base)
