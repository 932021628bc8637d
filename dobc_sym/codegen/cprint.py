"""The C printer: straight-line C99 from the DAG, through the three-address lowering.

It knows C, not what the code computes: the caller names the outputs (:class:`Output`), the
quantities to print as named locals (:class:`Named`), the names already taken, and any call that
prints as an expression rather than a libm call.
"""
from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass
from typing import Mapping, Sequence

from ..errors import TranslationError
from .ir import Dag
from .lower import low_kids, low_order, lower

_PREC = {"add": 1, "sub": 1, "mul": 2, "div": 2, "neg": 3}


def c_number(v: float) -> str:
    """A double literal that reads back as exactly ``v``."""
    if not math.isfinite(v):
        raise TranslationError(f"the C backend met a non-finite number ({v})")
    text = repr(float(v))
    if "e" not in text and "." not in text:
        text += ".0"
    return text


#: the non-ASCII characters the derivation's texts use, spelled in ASCII for C comments
_ASCII = {"\u00b7": "*", "\u2212": "-", "\u2013": "-", "\u2014": "-", "\u00d7": "*"}


def comment_text(text: str) -> str:
    """``text`` as it may stand inside a C comment: ASCII (:data:`_ASCII`, any other character
    as the %XX of its UTF-8 bytes), one line, and no ``*/`` or ``/*`` (split by a space)."""
    out = []
    for ch in str(text):
        if ch in _ASCII:
            ch = _ASCII[ch]
        elif ch in "\r\n\t\f\v":
            ch = " "
        elif not (" " <= ch <= "~"):
            ch = "".join(f"%{b:02X}" for b in ch.encode("utf-8", "surrogatepass"))
        out.append(ch)
    text = "".join(out)
    while "*/" in text or "/*" in text:
        text = text.replace("*/", "* /").replace("/*", "/ *")
    return text


def comment(indent: str, text: str, width: int = 100) -> list[str]:
    """A C comment, wrapped to ``width`` columns (its text through :func:`comment_text`)."""
    text = comment_text(text)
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
    held: list = None       # with ``hold``: the locals that hold the outputs' computed values
    finite: list = None     # with ``hold``: the fewest of ``held`` whose finiteness implies all
    covers: frozenset = frozenset()  # with ``hold``: the leaves whose NaN or inf a held one keeps
    weak: frozenset = frozenset()    # the leaves a denominator or a libm call's argument reads
    stores: int = 0         # with ``hold``: the index in ``lines`` where the stores begin


#: functions of the table whose C spelling is an expression, not a libm call: ``{i}`` is the
#: text of argument i.  Min, Max and Heaviside keep a NaN a NaN (C's fmin/fmax return the other
#: argument, and a comparison with NaN is false): an actuator limit must not turn a NaN law
#: into a limit, which would hide it from the ERANGE check
EXPRESSIONS = {"sign": "(double)(({0} > 0.0) - ({0} < 0.0))",
               "heaviside": "(isnan({0}) ? {0} : 0.5*(double)(({0} >= 0.0) + ({0} > 0.0)))",
               "fmin": "(isnan({0}) || isnan({1}) ? {0} + {1} : fmin({0}, {1}))",
               "fmax": "(isnan({0}) || isnan({1}) ? {0} + {1} : fmax({0}, {1}))"}


def _uses_of(template: str, nargs: int) -> tuple[int, ...]:
    """How often each argument appears in an expression template."""
    return tuple(template.count("{%d}" % i) for i in range(nargs))


def emit(dag: Dag, outputs: Sequence[Output], named: Sequence[Named], taken: set[str],
         indent: str = "    ", inline_limit: int = 72,
         expressions: Mapping[str, str] | None = None, width: int = 100,
         hold: bool = False) -> Block:
    """Straight-line C for ``outputs`` (and the ``named`` quantities they use) of ``dag``.

    A node used once is printed inline, one used more often (or longer than ``inline_limit``)
    becomes a ``const double`` temporary ``tN`` (no name in ``taken``), in a deterministic
    order.  ``expressions`` maps further call names to C expression templates (``{i}`` for
    argument i; see :data:`EXPRESSIONS`); comments are wrapped to ``width`` columns.  With
    ``hold`` every computed output is held in a local before the stores, which come last
    (``Block.held`` names those locals, ``Block.stores`` says where the stores begin), so the
    caller can check the values before anything is stored (``Block.finite``: the held locals
    whose finiteness implies every held one's, :func:`_reached`).
    """
    templates = dict(EXPRESSIONS)
    templates.update(expressions or {})
    roots = [o.node for o in outputs] + [nm.node for nm in named]
    low, low_roots, ir_to_low = lower(dag, roots)
    out_roots = low_roots[:len(outputs)]
    named_roots = low_roots[len(outputs):]
    order = low_order(low, out_roots)
    printer = _Printer(low, templates, taken, indent, width)
    printer.body(order, _named_nodes(dag, low, named, named_roots, ir_to_low, set(order)),
                 _use_counts(low, order, templates, out_roots), out_roots, inline_limit, hold)
    text, prec, lines = printer.text, printer.prec, printer.lines
    stores = len(lines)
    for o, r in zip(outputs, out_roots):
        if o.comment:
            lines += comment(indent, o.comment, width)
        lines.append(indent + o.stmt.format(text[r]))
    leaves_used = printer.leaves_used
    decl = [f"{indent}const double {local} = {cexpr};" for _, local, cexpr in sorted(leaves_used)]
    texts = {cexpr: local for _, local, cexpr in leaves_used}
    for nm, lr in zip(named, named_roots):
        if lr in text:
            texts[nm.name] = text[lr] if prec.get(lr, 0) >= 9 else f"({text[lr]})"
    held: dict[int, str] = {}
    for r in out_roots if hold else ():
        if low.op[r] == "neg" and prec[low.args[r][0]] >= 9:   # -t is finite where t is
            r = low.args[r][0]
        if low.op[r] not in ("leaf", "const") and text[r] not in held.values():
            held[r] = text[r]
    ops = sum(1 for n in order if low.op[n] not in ("leaf", "const"))
    covered = _reached(low, list(held), _keeps_nonfinite)
    # a libm call's arguments (a call's args are its name, then them) and a denominator
    weak = {k for n in order if low.op[n] in ("call", "div") for k in low.args[n][1:]}
    return Block(lines=decl + lines, ops=ops, text=texts, held=list(held.values()),
                 finite=[held[r] for r in held if r not in covered],
                 covers=_leaves(low, covered),
                 weak=_leaves(low, weak | _reached(low, list(weak), low_kids)),
                 stores=len(decl) + stores)


#: the libm calls whose value is a NaN or an infinity whenever their argument is one (C99
#: Annex F: sin, cos and tan of an infinity, sqrt and log below 0, asin and acos outside
#: [-1, 1] are NaN; fabs, sinh, cosh, sqrt and log of +infinity are infinite)
_KEEP_NONFINITE = frozenset({"sin", "cos", "tan", "sqrt", "log", "fabs", "sinh", "cosh",
                             "asin", "acos"})


def _keeps_nonfinite(low, n: int) -> tuple:
    """The arguments of lowered node n whose NaN or infinity makes n's value one: both of
    + - * (an infinity times 0 or minus an infinity is NaN), the negated value, a quotient's
    numerator (not its denominator: 1/inf = 0), the argument of a :data:`_KEEP_NONFINITE`
    call; none of any other call (exp(-inf) = 0, atan, tanh, pow, the comparisons)."""
    op, args = low.op[n], low.args[n]
    if op in ("add", "sub", "mul", "neg"):
        return args
    if op == "div":
        return args[:1]
    if op == "call" and args[0] in _KEEP_NONFINITE:
        return args[1:]
    return ()


def _reached(low, nodes: Sequence[int], kids) -> set[int]:
    """The nodes reached from ``nodes`` through ``kids`` (``nodes`` themselves only where one
    reaches another).  Through :func:`_keeps_nonfinite` from the held nodes: the held nodes not
    reached are finite exactly when every held node is (a NaN or an infinity in a node reached
    so makes the node reaching it one), one finite test of those is the same test as one of all
    of them, with fewer operations."""
    reached: set[int] = set()
    stack = [k for n in nodes for k in kids(low, n)]
    while stack:
        n = stack.pop()
        if n not in reached:
            reached.add(n)
            stack.extend(kids(low, n))
    return reached


def _leaves(low, nodes) -> frozenset:
    """The C lvalues of the leaves among ``nodes``."""
    return frozenset(low.args[n][0] for n in nodes if low.op[n] == "leaf")


def _named_nodes(dag: Dag, low, named: Sequence[Named], named_roots: Sequence[int],
                 ir_to_low: Mapping[int, int], reach: set[int]) -> dict[int, Named]:
    """The lowered node each :class:`Named` quantity prints as (the first name of a node wins),
    among the nodes the outputs reach."""
    named_low: dict[int, Named] = {}
    for nm, lr in zip(named, named_roots):
        if low.op[lr] not in ("leaf", "const"):
            named_low.setdefault(lr, nm)
    for nm, lr in zip(named, named_roots):
        # a named quantity whose sign the parents absorbed (a sum stored as the negation of
        # its sign-normalised form): name the value that is computed, -quantity
        sc = dag.scale_of(nm.node)
        if lr not in reach and sc is not None and sc[1] == -1.0:
            child = ir_to_low[sc[0]]
            if child in reach and low.op[child] not in ("leaf", "const"):
                named_low.setdefault(child, Named("neg_" + nm.name, sc[0],
                                                  f"{nm.comment} (neg_{nm.name} = -{nm.name})"))
    return {k: v for k, v in named_low.items() if k in reach}


def _use_counts(low, order: Sequence[int], templates: Mapping[str, str],
                out_roots: Sequence[int]) -> dict[int, int]:
    """How often each lowered node's text is used: by its parents (an expression template may
    use an argument several times) and once by each output that stores it."""
    uses: dict[int, int] = {}
    for n in order:
        kids = low_kids(low, n)
        template = templates.get(low.args[n][0]) if low.op[n] == "call" else None
        mults = _uses_of(template, len(kids)) if template else ()
        for i, c in enumerate(kids):
            uses[c] = uses.get(c, 0) + (mults[i] if i < len(mults) else 1)
    for r in out_roots:
        uses[r] = uses.get(r, 0) + 1
    return uses


_OPERATORS = {"add": " + ", "sub": " - ", "mul": "*", "div": "/"}


class _Printer:
    """One pass over the lowered code in order: the C text and precedence of every node printed
    so far (``text``, ``prec``), the lines of the temporaries and named locals, the leaves read."""

    def __init__(self, low, templates: Mapping[str, str], taken: set[str], indent: str,
                 width: int) -> None:
        self.low = low
        self.templates = templates
        self.indent = indent
        self.width = width
        self.text: dict[int, str] = {}
        self.prec: dict[int, int] = {}
        self.lines: list[str] = []
        self.leaves_used: list[tuple] = []
        self.counter = 0
        self.used_names = set(taken)

    def fresh(self) -> str:
        """A temporary's name ``tN`` that no taken name spells."""
        while True:
            self.counter += 1
            name = f"t{self.counter}"
            if name not in self.used_names:
                self.used_names.add(name)
                return name

    def wrap(self, c: int, need: int, right: bool = False) -> str:
        """The text of node c, in parentheses where its precedence is below ``need``."""
        p = self.prec[c]
        if p < need or (right and p == need):
            return f"({self.text[c]})"
        return self.text[c]

    def expression(self, op: str, a: tuple) -> tuple[str, int]:
        """(C text, precedence) of an operation or call over the texts printed so far."""
        if op == "call":
            name, *args = a
            if name in self.templates:
                return self.templates[name].format(*(self.text[x] for x in args)), 9
            return f"{name}({', '.join(self.text[x] for x in args)})", 9
        if op == "neg":
            return "-" + self.wrap(a[0], 4), 3
        p = _PREC[op]
        return self.wrap(a[0], p) + _OPERATORS[op] + self.wrap(a[1], p, right=True), p

    def body(self, order: Sequence[int], named_low: Mapping[int, Named],
             uses: Mapping[int, int], out_roots: Sequence[int], inline_limit: int,
             hold: bool) -> None:
        """Print every node of ``order``: a leaf as its local or lvalue, a constant as a
        literal, a named quantity as its local, a node used twice or long (or an output held)
        as a temporary, any other inline."""
        low, text, prec, lines, indent = self.low, self.text, self.prec, self.lines, self.indent
        held_roots = set(out_roots) if hold else set()
        for n in order:
            op = low.op[n]
            a = low.args[n]
            if op == "leaf":
                cexpr, local, rank = a
                text[n], prec[n] = (local or cexpr), 9
                if local:
                    self.leaves_used.append((rank, local, cexpr))
                continue
            if op == "const":
                text[n] = c_number(a[0])
                prec[n] = 9 if a[0] >= 0 else 3
                continue
            s, p = self.expression(op, a)
            nm = named_low.get(n)
            if nm is not None:
                lines += comment(indent, nm.comment, self.width)
                lines.append(f"{indent}const double {nm.name} = {s};")
                text[n], prec[n] = nm.name, 9
            elif not s.isidentifier() and (    # (a call printed as a name is one already)
                    uses.get(n, 0) >= 2 or (len(s) > inline_limit and n not in out_roots)
                    or (hold and n in held_roots and not (op == "neg" and prec[a[0]] >= 9))):
                t = self.fresh()
                lines.append(f"{indent}const double {t} = {s};")
                text[n], prec[n] = t, 9
            else:
                text[n], prec[n] = s, p
