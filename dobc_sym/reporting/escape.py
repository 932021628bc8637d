"""Text into a document, safely: every string that is not a formula dobc-sym printed itself goes
through one of these (the templates apply them to every ``{{ … }}`` that is not a :class:`Raw`).

HTML is markupsafe's escape (Jinja's autoescape); LaTeX and Markdown are below.  The strings
come from the model file (its base name), from free text (warnings, reasons) and from numbers;
none of them may start markup, a command, a link or a formula.
"""
from __future__ import annotations

import re

from markupsafe import Markup, escape as html


class Raw(str):
    """Text that is already in the document's language (a formula dobc-sym printed, or markup
    of its own): the one thing the templates do not escape."""


#: characters that LaTeX gives a meaning to, and how each is written as text (OT1 encoding:
#: < > | are math symbols there)
_TEX_SPECIAL = {
    "\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "$": r"\$", "&": r"\&", "#": r"\#",
    "^": r"\textasciicircum{}", "_": r"\_", "%": r"\%", "~": r"\textasciitilde{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}",
}
#: the non-ASCII characters dobc-sym's own texts use, for pdflatex without Unicode fonts
_TEX_UNICODE = {
    "ρ": r"$\rho$", "ŵ": r"$\hat{w}$", "ż": r"$\dot{z}$", "ẋ": r"$\dot{x}$", "ė": r"$\dot{e}$", "ẇ": r"$\dot{w}$", "·": r"$\cdot$",
    "−": "-", "–": "--", "—": "---", "≤": r"$\le$", "≥": r"$\ge$", "≡": r"$\equiv$",
    "≢": r"$\not\equiv$", "≠": r"$\ne$", "→": r"$\to$", "∂": r"$\partial$", "λ": r"$\lambda$",
    "ε": r"$\varepsilon$", "α": r"$\alpha$", "β": r"$\beta$", "×": r"$\times$", "∈": r"$\in$",
    "±": r"$\pm$", "…": r"\dots{}", "’": "'", "‘": "`", "“": "``", "”": "''", "²": r"$^2$",
    "³": r"$^3$", "√": r"$\surd$", "∞": r"$\infty$", "Σ": r"$\Sigma$", "σ": r"$\sigma$", "φ": r"$\varphi$",
    "⁴": r"$^4$", "≈": r"$\approx$", "‖": r"$\|$", "₂": r"$_2$", "ᵀ": r"$^{\top}$",
    "½": r"$\frac{1}{2}$", "ν": r"$\nu$", "⁻": r"$^{-}$", "¹": r"$^{1}$",
}
#: a letter with a combining macron (x̄, the nominal point), as pdflatex writes it
_MACRON = "\u0304"
_TEX_RE = re.compile("[A-Za-z]" + _MACRON + "|[" + re.escape("".join(_TEX_SPECIAL))
                     + r"]|[^\x20-\x7e]")


def _tex_char(m: re.Match) -> str:
    ch = m.group(0)
    if len(ch) == 2:                   # a letter and its macron
        return rf"$\bar{{{ch[0]}}}$"
    if ch in _TEX_SPECIAL:
        return _TEX_SPECIAL[ch]
    if ch in _TEX_UNICODE:
        return _TEX_UNICODE[ch]
    if ch in "\n\t\r":
        return " "
    return f"[U+{ord(ch):04X}]"   # pdflatex has no glyph for it: name it, harmlessly


def tex(text: object) -> str:
    """``text`` as LaTeX text: every special character written out, newlines as spaces."""
    if isinstance(text, Raw):
        return text
    return _TEX_RE.sub(_tex_char, str(text))


#: CommonMark lets a backslash escape any ASCII punctuation: escape each character that can
#: start inline markup (emphasis, code, links, HTML, entities, tables, GitHub's $ formulas)
_MD_INLINE = re.compile(r"([\\`*_\[\]<>&$|~{}!])")
#: and what starts a block at the beginning of a line (a heading, a list, a quote, a rule)
_MD_BLOCK = re.compile(r"^(\s*)([#+\-=>])|^(\s*\d{1,9})([.)])(?=\s|$)")


def md(text: object) -> str:
    """``text`` as Markdown text: markup characters backslash-escaped, one line."""
    if isinstance(text, Raw):
        return text
    line = _MD_INLINE.sub(r"\\\1", " ".join(str(text).split()))
    return _MD_BLOCK.sub(_md_block, line)


def _md_block(m: re.Match) -> str:
    lead, mark = (m.group(1), m.group(2)) if m.group(2) is not None else (m.group(3), m.group(4))
    return f"{lead}\\{mark}"


def markup(text: object) -> Markup:
    """``text`` as HTML: a :class:`Raw` as it is, anything else escaped."""
    return Markup(text) if isinstance(text, Raw) else html(str(text))


#: the escape of each format
ESCAPES = {"md": md, "tex": tex, "html": markup}
