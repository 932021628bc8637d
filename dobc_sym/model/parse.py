"""Safe expression parser: text from a model file to a sympy expression, with no eval of any kind.

The text is parsed with :mod:`ast` and the tree is walked against a whitelist: numbers, declared
names, ``+ - * / **``, unary minus/plus, parentheses and the functions of
:mod:`dobc_sym.functions`.
Everything else is a :class:`~dobc_sym.errors.ModelError` naming the offending text.  No string
ever reaches ``eval``, ``exec``, ``sympify``, ``parse_expr`` or ``lambdify``.

Python's keywords are names like any other (a state ``lambda``, a parameter ``in``, an input
``if``): the language gives none of them a meaning (``and``, ``or``, ``not``, ``if ... else``,
``in``, ``is`` and ``lambda`` are all refused), so a keyword the model declares is that name
wherever it stands, read through a placeholder of its length (:func:`_keywords_as_names`); one
the model does not declare stays a keyword and is refused as before.
"""
from __future__ import annotations

import ast
import io
import keyword
import math
import numbers
import re
import sys
import tokenize
import warnings
from fractions import Fraction
from typing import Mapping

import sympy as sp

from ..errors import ModelError
from ..functions import CONSTANTS, FUNCTIONS


#: names a model may not declare: the functions, because a declared ``sin`` would be
#: ambiguous in the model's own expressions.  Nothing else is reserved (Python's keywords
#: neither: see the module's docstring): a model's names belong to the model.  dobc-sym's own
#: quantities (z, w_hat, p0, p0_jk, t, ...) are objects no model name can equal
#: (:mod:`dobc_sym.symbolic.internal`), renamed where they are printed;
#: a declared ``E`` or ``pi`` is the model's own and shadows the constant in its expressions
#: (:func:`shadowed_constants`); sympy's one-letter objects (I, S, N, O, Q) are never looked up.
#: the function names a model may not declare.  The step-like functions came later (#24 item 2):
#: a model written before them may name a parameter or state ``step``, ``sat``, ``Min``, ``Max``
#: or ``Heaviside``, and keeps it — the declared name is the bare name, the call stays the
#: function (``step*step(t - 1)``), and every printed form reads back the same way
LATER = frozenset({"Heaviside", "step", "Min", "Max", "sat"})
RESERVED = frozenset(FUNCTIONS) - LATER

_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}\Z")

MAX_TEXT = 20_000          # characters of one expression
MAX_NODES = 5_000          # ast nodes of one expression
MAX_DEPTH = 100            # nesting depth of one expression
MAX_EXPONENT = 1_000       # |integer exponent| of a power
MAX_DIGITS = 10_000        # digits of a number computed exactly from a numeric power


def check_name(name: object, *, what: str) -> str:
    """Return ``name`` if it may be declared in a model, else raise ModelError."""
    if not isinstance(name, str):
        raise ModelError(f"{what} must be a string, not {type(name).__name__}")
    if not _IDENT.match(name):
        shown = name if len(name) <= 70 else name[:64] + f"... ({len(name)} characters)"
        raise ModelError(
            f"{what} {shown!r} is not a valid name (ASCII letters, digits and _, starting "
            "with a letter, at most 64 characters)")
    if name in RESERVED:
        raise ModelError(f"{what} {name!r} is the name of a function ({name}(...)) in "
                         "expressions: a declared name would be ambiguous there")
    return name


def shadowed_constants(names) -> dict:
    """The constants a model's ``names`` shadow (a parameter ``E``, Young's modulus), each to
    the form text prints it in so that it cannot read as the model's name: e as ``exp(1)``,
    π as ``acos(-1)`` (both read back through the parser as the constant)."""
    forms = {"E": "exp(1)", "pi": "acos(-1)"}   # printed as written: symbols of that spelling
    return {CONSTANTS[k]: sp.Symbol(form) for k, form in forms.items() if k in names}


def number(value: object, *, what: str) -> sp.Expr:
    """An exact sympy number from a number: a TOML int or float, or from Python any integer, real
    (numpy scalars included) or Fraction; not a bool."""
    if isinstance(value, Fraction):
        return sp.Rational(value.numerator, value.denominator)
    if isinstance(value, sp.Basic) and value.is_Number and value.is_finite:
        return value
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        value = int(value)                       # numpy integers too
    elif isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = float(value)                     # numpy floats: repr is then the plain decimal
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{what} must be a number, not {type(value).__name__}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ModelError(f"{what} must be finite, not {value!r}")
    if isinstance(value, int):
        if abs(value).bit_length() > 1023 or not math.isfinite(float(value)):
            raise ModelError(f"{what} is too large (it must be a finite double, below 1.8e308)")
        return sp.Integer(value)
    if value != 0 and abs(value) < sys.float_info.min:
        raise ModelError(f"{what} = {value!r} is below the range of a normal double "
                         f"({sys.float_info.min:.4g} in magnitude)")
    return exact_decimal(value)


def _shown(value: sp.Expr) -> str:
    """A number as an error message shows it: short, whatever its size."""
    text = str(value)
    return text if len(text) <= 24 else f"{float(value):.6g}" if value.is_finite else text[:24]


def finite_constant(value: sp.Expr, text: str) -> None:
    """One rule for every constant subexpression (of a model file's text, and of a sympy
    expression given from Python): it must be a finite double, as the generated code will
    compute it (exp(710) and sinh(1000) overflow to inf there), and not one that underflows
    below the normal range (1e-200*1e-200 would be 0 there); from Python also a real number
    (not I) and not nan."""
    try:
        as_float = float(value)
        ok = math.isfinite(as_float)
    except (OverflowError, TypeError, ValueError):
        ok = False
    if not ok:
        why = ("it is not a number" if value is sp.nan else "it is not real"
               if value.is_finite and value.is_real is False else "it overflows")
        raise ModelError(f"{text!r}: the constant is not a finite double ({why})")
    if as_float != 0 and abs(as_float) < sys.float_info.min or as_float == 0 and value != 0:
        raise ModelError(f"{text!r}: the constant {sp.sstr(sp.N(value, 4))} is below the range of a "
                         f"normal double ({sys.float_info.min:.4g} in magnitude): the "
                         "generated code would compute 0 or a subnormal that loses digits")


def _folded(out: sp.Expr, text: str) -> sp.Expr:
    """``out``, a sum or product sympy built, with its folded numeric coefficient checked by
    the constant rule (1e308*10*x1 folds to 1e309·x1, which no double holds)."""
    coeff = out.as_coeff_Add()[0] if out.is_Add else out.as_coeff_Mul()[0]
    if coeff.is_Number and not out.is_number:
        finite_constant(coeff, text)
    return out


def exact_decimal(value: float) -> sp.Rational:
    """The decimal a float was written as, exactly: 0.1 is 1/10, 5.0 is 5."""
    frac = Fraction(repr(value))
    return sp.Rational(frac.numerator, frac.denominator)


def _literal(value: object, text: str) -> sp.Expr:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{text!r}: only real numbers are allowed as constants")
    if isinstance(value, int):
        if value.bit_length() > 1023 or not math.isfinite(float(value)):
            raise ModelError(f"{text[:40]!r}: the integer is too large (it must be a finite "
                             "double, below 1.8e308)")
        return sp.Integer(value)
    if not math.isfinite(value):
        raise ModelError(f"{text!r}: the number is not finite")
    _normal_literal(value, text)
    return exact_decimal(value)  # decimal literals are kept exact: 0.1 is 1/10, not the nearest double


def _normal_literal(value: float, text: str) -> None:
    """A decimal literal must be a normal double: 1e-400 reads as 0.0 and 5e-324 as a
    subnormal, both silently different from what was written (as 1e309 is refused)."""
    try:
        written = Fraction(text)
    except (ValueError, ZeroDivisionError):
        written = Fraction(repr(value))
    if written != 0 and abs(value) < sys.float_info.min:
        raise ModelError(f"{text!r}: the number is below the range of a normal double "
                         f"({sys.float_info.min:.4g} in magnitude): it would be "
                         + ("lost as 0" if value == 0 else "a subnormal that loses digits"))


def _check_power(base: sp.Expr, exp: sp.Expr, text: str) -> None:
    if exp.is_number and exp.is_real and not exp.free_symbols and abs(exp) > MAX_EXPONENT:
        raise ModelError(f"{text[:60]!r}: exponent {_shown(exp)} is larger than {MAX_EXPONENT} "
                         "in size")
    if exp.is_Rational and base.is_Rational and base != 0:
        # sympy computes numeric powers exactly: bound the size of the result
        size = max(abs(sp.Integer(base.p)), abs(sp.Integer(base.q)))
        digits = abs(float(exp)) * math.log10(float(size)) if size > 1 else 0.0
        if digits > MAX_DIGITS:
            raise ModelError(f"{text!r}: the number {base}**{exp} is too large")


def _enclosed(text: str) -> str:
    """The text as Python reads an expression inside parentheses: a multi-line TOML string may
    span lines, and a ``#`` comment ends at the end of its line, never at the end of the text.
    The closing parenthesis stands on a line of its own so that no comment can swallow it."""
    return "(" + text + "\n)"


def _check_enclosure(source: str) -> None:
    """Raise SyntaxError when the text closes the added outer parenthesis itself (``a)+(b``):
    it then parsed only because of the parentheses around it."""
    depth = 0
    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    ops = [t for t in tokens if t.type == tokenize.OP and t.string in "()[]{}"]
    for i, tok in enumerate(ops):
        depth += 1 if tok.string in "([{" else -1
        if depth == 0 and i != len(ops) - 1:
            raise SyntaxError("unbalanced parentheses")


#: the second character of a keyword's placeholder (:func:`_keywords_as_names`): letters that
#: are no digit of any number literal, so that no placeholder continues a number before it
#: (``0x1_a`` would be a hex literal, ``0x1_g`` is an error as ``0x1if`` is)
_MARKS = "ghijklmnopqrstuvwxyzGHIJKLMNOPQRSTUVWXYZ"
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _is_keyword(word: str) -> bool:
    return keyword.iskeyword(word) or keyword.issoftkeyword(word)


def _keywords_as_names(source: str, names: Mapping) -> tuple[str, dict[str, str]]:
    """``source`` with each Python keyword the model declares as a name (a state ``lambda``, a
    parameter ``in``) replaced by a placeholder, and the placeholders {placeholder: keyword}.

    The expression language gives no keyword a meaning (``and``, ``or``, ``not``, ``if``,
    ``in``, ``is``, ``lambda`` are all refused), so a declared keyword loses nothing: it is the
    model's name wherever it stands.  A keyword the model does not declare stays a keyword (and
    is refused as such).  "Declared" is ``names`` or, for a field's scope, every name the model
    declares (``names.roles``), so that a reference ``in`` used in f is named as the model's
    reference.  A placeholder is ``_`` + a letter of :data:`_MARKS` + ``_`` padding, exactly as
    long as its keyword: positions in the rewritten text are positions in the user's, and no
    model name starts with ``_``, so none can equal one."""
    roles = getattr(names, "roles", {})
    declared = {w for w in _WORD.findall(source)
                if _is_keyword(w) and (w in names or w in roles)}
    if not declared:                        # the common case: no tokenizing
        return source, {}
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    except (tokenize.TokenError, SyntaxError):
        return source, {}                   # not tokenizable: ast.parse says why
    marks = _placeholders(sorted(declared), set(_WORD.findall(source)))
    lines = io.StringIO(source).readlines()     # the tokenizer's lines (a lone \r is none)
    for tok in reversed(tokens):
        if tok.type == tokenize.NAME and tok.string in marks:
            (row, col), word = tok.start, tok.string
            lines[row - 1] = lines[row - 1][:col] + marks[word] + lines[row - 1][col + len(word):]
    return "".join(lines), {mark: word for word, mark in marks.items()}


def names_in(text: str) -> frozenset[str]:
    """The names ``text`` spells (its NAME tokens; nothing is parsed or evaluated): which of a
    model's names a [simulation] string uses, before its scenario is read.  A text that does
    not tokenize spells none here; reading it says why."""
    try:
        return frozenset(t.string for t in tokenize.generate_tokens(io.StringIO(text).readline)
                         if t.type == tokenize.NAME)
    except (tokenize.TokenError, SyntaxError):
        return frozenset()


def _placeholders(words: list[str], spelled: set[str]) -> dict[str, str]:
    """A placeholder for each keyword of ``words``: ``_``, a letter of :data:`_MARKS`, ``_``
    padding to its length, and none the source spells itself (an undeclared ``_g`` in the text
    stays the unknown name it is; it is never read as the keyword ``if``)."""
    marks, taken = {}, set(spelled)
    for word in words:
        mark = next((m for m in ("_" + c + "_" * (len(word) - 2) for c in _MARKS)
                     if m not in taken), None)
        if mark is None:      # the text spells all 40 placeholders of a two-letter keyword
            name = sorted(w for w in spelled if w.startswith("_") and len(w) == len(word))[0]
            raise ModelError(f"unknown name {name!r}")
        marks[word] = mark
        taken.add(mark)
    return marks


def _restored(text: str, aliases: Mapping[str, str]) -> str:
    """``text`` (a message of Python's parser) with each placeholder back as its keyword."""
    for mark, word in aliases.items():
        text = text.replace(mark, word)
    return text


#: the chains of one precedence (:meth:`_Builder._chain`): their operators, how terms combine
_CHAINS = (((ast.Add, ast.Sub), sp.Add), ((ast.Mult, ast.Div), sp.Mul))


class _Builder:
    def __init__(self, names: Mapping[str, sp.Symbol], source: str, text: str,
                 aliases: Mapping[str, str]):
        self.names = names
        self.aliases = aliases  # placeholder -> the keyword the model declares as a name
        self.source = source    # what was parsed: positions of the ast refer to it
        self.text = text        # how the expression is quoted in messages
        self.depth = 0

    def segment(self, node: ast.AST) -> str:
        seg = ast.get_source_segment(self.source, node)
        return " ".join(seg.split()) if seg else self.text

    def fail(self, node: ast.AST, why: str) -> ModelError:
        seg = self.segment(node)
        return ModelError(f"{why}: {seg!r}" if seg != self.text else f"{why} in {self.text!r}")

    def build(self, node: ast.AST) -> sp.Expr:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ModelError(f"{self.text[:60]!r}...: nested more than {MAX_DEPTH} levels deep")
        try:
            out = self._build(node)
        finally:
            self.depth -= 1
        if out.is_number and not isinstance(node, ast.Constant):
            finite_constant(out, self.segment(node))
        return out

    def _chain(self, node: ast.BinOp, ops: tuple, combine) -> sp.Expr:
        """A sum (or product) of one precedence: a long one is a left-nested chain, walked
        iteratively (it is not nesting depth); a − b adds −b, a / b multiplies by 1/b."""
        terms, whole = [], node
        while isinstance(node, ast.BinOp) and isinstance(node.op, ops):
            right = self.build(node.right)
            if isinstance(node.op, ast.Div) and right == 0:
                raise self.fail(node, "division by zero")
            terms.append(-right if isinstance(node.op, ast.Sub) else
                         1 / right if isinstance(node.op, ast.Div) else right)
            node = node.left
        terms.append(self.build(node))
        return _folded(combine(*reversed(terms)), self.segment(whole))

    def _build(self, node: ast.AST) -> sp.Expr:
        if isinstance(node, ast.Constant):
            return _literal(node.value, self.segment(node))
        if isinstance(node, ast.Name):
            ident = self.aliases.get(node.id, node.id)
            if ident in self.names:
                return self.names[ident]
            if ident in CONSTANTS:
                return CONSTANTS[ident]
            if ident in FUNCTIONS:
                raise self.fail(node, f"function {ident!r} used without arguments")
            raise self.fail(node, f"unknown name {ident!r}")
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return -self.build(node.operand)
            if isinstance(node.op, ast.UAdd):
                return self.build(node.operand)
            raise self.fail(node, "operator not allowed")
        for ops, combine in _CHAINS:
            if isinstance(node, ast.BinOp) and isinstance(node.op, ops):
                return self._chain(node, ops, combine)
        if isinstance(node, ast.BinOp):
            if not isinstance(node.op, ast.Pow):
                hint = " (a power is written **, not ^)" if isinstance(node.op, ast.BitXor) else ""
                raise self.fail(node, "operator not allowed (only + - * / **)" + hint)
            a = self.build(node.left)
            b = self.build(node.right)
            _check_power(a, b, self.segment(node))
            if a == 0 and (b.is_negative or b == 0):
                raise self.fail(node, "0 to a non-positive power")
            out = a ** b
            if out.is_number and out.is_extended_real is False:
                raise self.fail(node, "not a real number")
            return out
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                raise self.fail(node, "call of a function that is not allowed (allowed: "
                                + ", ".join(sorted(FUNCTIONS)) + ")")
            if node.keywords:
                raise self.fail(node, "keyword arguments are not allowed")
            spec = FUNCTIONS[node.func.id]
            if not spec.takes(len(node.args)):
                raise self.fail(node, f"{node.func.id} takes {spec.arguments()}")
            if any(isinstance(a, ast.Starred) for a in node.args):
                raise self.fail(node, "starred arguments are not allowed")
            args = [self.build(a) for a in node.args]
            try:
                out = spec.build(*args)
            except ModelError as exc:           # what the function needs of its arguments
                raise self.fail(node, exc.message) from None
            if out.has(sp.nan, sp.zoo, sp.oo, -sp.oo):
                raise self.fail(node, "not defined (not a finite number)")
            if out.is_number and out.is_extended_real is False:
                raise self.fail(node, "not a real number")
            return out
        hint = (" (a step is step(x) or Heaviside(x); a limit Min, Max or sat(x, lo, hi))"
                if isinstance(node, (ast.Compare, ast.IfExp, ast.BoolOp)) else "")
        raise self.fail(node, f"{type(node).__name__} is not allowed in an expression{hint}")


def parse_expression(text: object, names: Mapping[str, sp.Symbol]) -> sp.Expr:
    """Parse ``text`` into a sympy expression over the declared ``names``.

    ``text`` may also be a TOML number, which is taken exactly.  Raises ModelError (without
    source or field: the caller adds them) for anything outside the whitelist.
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return number(text, what="constant")
    if not isinstance(text, str):
        raise ModelError(f"expected an expression string, not {type(text).__name__}")
    if not text.strip():
        raise ModelError("empty expression")
    if len(text) > MAX_TEXT:
        raise ModelError(f"expression longer than {MAX_TEXT} characters")
    if not text.isascii() or any(ord(ch) < 32 and ch not in "\t\n\r" for ch in text):
        raise ModelError(f"{text[:60]!r}: only printable ASCII is allowed in expressions")
    source = _enclosed(text)
    renamed, aliases = _keywords_as_names(source, names)
    text = " ".join(text.split())  # how the expression is quoted in messages
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SyntaxWarning for text like "1x": an error below
            tree = ast.parse(renamed, mode="eval")
        _check_enclosure(renamed)
    except (SyntaxError, ValueError, MemoryError, RecursionError) as exc:
        msg = _restored(getattr(exc, "msg", None) or "too long or nested too deeply to parse",
                        aliases)
        if "Exceeds the limit" in str(exc):
            msg = "a number with more than 4300 digits"
        raise ModelError(f"{text[:80]!r} is not a valid expression ({msg})") from None
    if isinstance(tree.body, ast.Tuple) and not tree.body.elts:
        raise ModelError(f"{text[:80]!r} is not a valid expression (nothing but comments)")
    count = 0
    for _ in ast.walk(tree):
        count += 1
        if count > MAX_NODES:
            raise ModelError(f"{text[:60]!r}...: more than {MAX_NODES} terms")
    builder = _Builder(names, source, text, aliases)
    try:
        expr = builder.build(tree.body)
    except RecursionError:
        raise ModelError(f"{text[:60]!r}...: nested too deeply") from None
    except ModelError:
        raise
    except (TypeError, ValueError, ArithmeticError) as exc:  # sympy refusing a value
        raise ModelError(f"{text[:60]!r} cannot be evaluated ({exc})") from None
    if expr.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        raise ModelError(f"{text[:60]!r} is not finite (it divides by zero or takes log(0))")
    if expr.has(sp.I):
        raise ModelError(f"{text[:60]!r} is not real (a square root or power of a negative "
                         "number)")
    return expr
