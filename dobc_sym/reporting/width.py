"""How wide a LaTeX formula is, estimated from its text in em (the font's size): enough to tell
a formula that fits a line of the page from one that does not, without running TeX.

The widths are those of Computer Modern at text size, rounded up a little: a letter 0.55 em, a
binary operator with its spaces 1.3 em, a fraction the wider of its two parts, a sub- or
superscript 0.7 of its text.  The estimate errs on the wide side, so that a formula it passes
fits the line.
"""
from __future__ import annotations

import re

_TOKENS = re.compile(r"\\[A-Za-z]+|\\.|[{}^_&]|[^\\{}^_&]")

#: commands drawn as a word in roman type (``\sin``): the word's letters
_ROMAN = 0.5
#: commands and characters of a fixed width, em
_FIXED = {r"\cdot": 0.8, r"\times": 1.3, r"\quad": 1.0, r"\qquad": 2.0, r"\ ": 0.35,
          r"\,": 0.17, r"\;": 0.28, r"\:": 0.22, r"\!": -0.17, r"\in": 1.2, r"\le": 1.3,
          r"\ge": 1.3, r"\colon": 0.5, r"\infty": 1.0, r"\left": 0.0, r"\right": 0.0,
          r"\Bigl": 0.0, r"\Bigr": 0.0, r"\{": 0.5, r"\}": 0.5, r"\|": 0.5, "\\\\": 0.0}
_CHARS = {"+": 1.3, "-": 1.3, "=": 1.4, "<": 1.4, ">": 1.4, "(": 0.4, ")": 0.4, "[": 0.3,
          "]": 0.3, ",": 0.3, ".": 0.3, " ": 0.0, "|": 0.3, "&": 1.0, "/": 0.5}
#: commands whose argument (one group) is drawn with an accent or a style: the argument's width
_ARGUMENT = {r"\hat", r"\dot", r"\ddot", r"\bar", r"\tilde", r"\vec", r"\mathrm", r"\mathit",
             r"\mathbf", r"\boldsymbol", r"\operatorname", r"\overline"}
_ROMAN_WORDS = {r"\sin", r"\cos", r"\tan", r"\cot", r"\sec", r"\csc", r"\log", r"\ln",
                r"\exp", r"\sinh", r"\cosh", r"\tanh", r"\arcsin", r"\arccos", r"\arctan",
                r"\operatorname", r"\min", r"\max", r"\det", r"\sign"}


def tex_width(tex: str, inline: bool = False) -> float:
    """The estimated width of the math-mode LaTeX ``tex``, in em: displayed, or ``inline`` (text
    style, as the entries of a matrix are set: a fraction's parts in the smaller script size)."""
    tokens = _TOKENS.findall(tex)
    width, _ = _group(tokens, 0, frac=_INLINE_FRACTION if inline else 1.0)
    return width


#: how much narrower the parts of a fraction in text style are than displayed
_INLINE_FRACTION = 0.72


def _group(tokens: list[str], i: int, until: str | None = None,
           frac: float = 1.0) -> tuple[float, int]:
    """The width of tokens[i:] up to the closing ``until`` (or the end), and where it ended;
    ``frac`` scales the parts of each fraction."""
    width = 0.0
    while i < len(tokens):
        t = tokens[i]
        if t == until:
            return width, i + 1
        w, i = _item(tokens, i, frac)
        width += w
    return width, i


def _argument(tokens: list[str], i: int, frac: float = 1.0) -> tuple[float, int]:
    """The width of one argument: a ``{…}`` group or a single token."""
    if i < len(tokens) and tokens[i] == "{":
        return _group(tokens, i + 1, "}", frac)
    if i < len(tokens):
        return _item(tokens, i, frac)
    return 0.0, i


def _item(tokens: list[str], i: int, frac: float = 1.0) -> tuple[float, int]:
    t = tokens[i]
    if t == "{":
        return _group(tokens, i + 1, "}", frac)
    if t in ("^", "_"):
        w, j = _argument(tokens, i + 1, frac)
        return 0.7 * w, j
    if t == r"\frac":
        top, j = _argument(tokens, i + 1, frac)
        bottom, j = _argument(tokens, j, frac)
        return frac * max(top, bottom) + 0.3, j
    if t in (r"\sqrt", r"\text"):
        w, j = _argument(tokens, i + 1, frac)
        return w + (1.0 if t == r"\sqrt" else 0.0), j
    if t in (r"\left", r"\right", r"\Bigl", r"\Bigr", r"\bigl", r"\bigr"):
        if i + 1 < len(tokens) and tokens[i + 1] == ".":
            return 0.0, i + 2
        return 0.1, i + 1                       # the delimiter after it counts itself
    if t in ("\\begin", "\\end"):
        _, j = _argument(tokens, i + 1)        # the environment's name
        return 0.0, j
    if t in _ROMAN_WORDS and t != r"\operatorname":
        return _ROMAN * (len(t) - 1) + 0.2, i + 1
    if t in _ARGUMENT:
        w, j = _argument(tokens, i + 1, frac)
        return (w * 0.9 if t == r"\operatorname" else w), j
    if t in _FIXED:
        return _FIXED[t], i + 1
    if t.startswith("\\"):
        return 0.65, i + 1                     # a Greek letter or another symbol
    if t in _CHARS:
        return _CHARS[t], i + 1
    return 0.55, i + 1                         # a letter or a digit
