"""A formula too wide for the page, over several lines: the .tex report's ``align*`` rows and the
HTML page's MathML ``<mtable>`` rows (pdflatex with texlive-latex-base has amsmath, not breqn).

A formula whose estimated width (:mod:`.width`) is within the line is printed as it always was,
on one line.  A wider one is cut into units at the places a reader expects:

* a sum between its terms (each line after the first begins with its ``+`` or ``−``);
* a product or a quotient with a wide sum in it as the rest times ``( … )``, the sum cut inside;
* a tuple (the parameters, the domain) between its entries;
* a vector or a matrix entry by entry, each entry labelled with its index (a matrix row that
  fits stays one row).

The units are then filled into lines greedily.  A unit that is still too wide (a power or a
function of a long sum) is left whole: it is the one case the page may not hold.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy.simplify.radsimp import fraction

from .math import one_line
from .width import tex_width

#: the .tex report's line, em: its text width is 44.7 em (11 pt, 2.2 cm margins); the estimate
#: can be 6 % short, so a formula up to 42 em fits
TEX_LINE = 42.0
#: the HTML page's line, em of the formulas' font (the page is at most 60 rem wide)
HTML_LINE = 42.0
#: how far the lines after a formula's first are indented, em
INDENT = 2.0
#: the width of an entry's label, "(1, 2)" and its space, em
LABEL = 4.0

# a token of a unit: ("expr", e) a formula; ("op", "+" or "-"); ("open",) and ("close",) the
# parentheses around a cut sum; ("sep",) the comma between the entries of a tuple; ("paren", e)
# a sum e in parentheses (the rest of a product)


@dataclass(frozen=True)
class Row:
    """One line of a broken formula: its label (a matrix index, or None) and its tokens."""

    label: tuple | None
    tokens: tuple
    first: bool               # the first line of its entry (not indented)


class Layout:
    """Cuts the formulas of one printer into lines of at most ``line`` em."""

    def __init__(self, printer, line: float):
        self.printer, self.line = printer, line
        self._widths: dict = {}

    def width(self, e) -> float:
        if isinstance(e, sp.MatrixBase):
            e = sp.ImmutableMatrix(e)
        if e not in self._widths:
            self._widths[e] = (self._matrix_width(e) if isinstance(e, sp.MatrixBase)
                               else tex_width(self.printer.latex(e)))
        return self._widths[e]

    def _matrix_width(self, m) -> float:
        """The columns' widths (the entries in text style) and the spaces between them."""
        def inline(e) -> float:
            return tex_width(self.printer.latex(e), inline=True)
        columns = [max((inline(m[j, k]) for j in range(m.rows)), default=0.0)
                   for k in range(m.cols)]
        return sum(columns) + 1.0 * max(m.cols - 1, 0) + 1.2

    def fits(self, e, line: float | None = None) -> bool:
        return self.width(e) <= (self.line if line is None else line)

    @property
    def room(self) -> float:
        """The width of a line after the first: indented, after its sign (and after the labels
        of a matrix's entries)."""
        return self.line - LABEL - INDENT - 1.5

    def fits_continued(self, e) -> bool:
        return self.width(e) <= self.room

    def rows(self, e) -> list[Row]:
        """The lines of ``e`` (one Row when it fits)."""
        if self.fits(e):
            return [Row(None, (("expr", e),), True)]
        if isinstance(e, sp.MatrixBase):
            return self._matrix_rows(e)
        return self._fill(None, self.units(e))

    def _matrix_rows(self, m) -> list[Row]:
        out, line = [], self.line - LABEL
        for j in range(m.rows):
            row = m[j, :]
            if m.cols > 1 and self.fits(row, line):
                out.append(Row((j + 1,), (("expr", row),), True))
                continue
            for k in range(m.cols):
                label = (j + 1,) if m.cols == 1 else (j + 1, k + 1)
                entry = m[j, k]
                units = [[("expr", entry)]] if self.fits(entry, line) else self.units(entry)
                out += self._fill(label, units, line)
        return out

    def units(self, e, split: bool = False) -> list[list]:
        """``e`` as unbreakable units: break a line only between two (one unit when it fits a
        line, unless ``split``)."""
        if (self.fits_continued(e) and not split) or isinstance(e, sp.MatrixBase):
            return [[("expr", e)]]
        if isinstance(e, sp.Add):
            return self._sum_units(e)
        if isinstance(e, sp.Mul):
            return self._product_units(e)
        if isinstance(e, sp.Tuple) and len(e.args) > 1:
            units = [[("expr", a), ("sep",)] for a in e.args]
            units[0].insert(0, ("open",))
            units[-1][-1] = ("close",)
            return units
        return [[("expr", e)]]

    def _sum_units(self, e: sp.Add) -> list[list]:
        """The terms in the printers' order, each after its sign (as sympy prints a sum)."""
        units = []
        for i, term in enumerate(e.as_ordered_terms()):
            sign = None
            if i > 0:
                sign = "-" if term.could_extract_minus_sign() else "+"
                term = -term if sign == "-" else term
            part = self.units(term)
            if sign is not None:
                part[0] = [("op", sign), *part[0]]
            units += part
        return units

    def _product_units(self, e: sp.Mul) -> list[list]:
        """``e`` as (the rest) · ( the wide sum, cut ): the sum is the numerator of a quotient,
        else the widest sum among the factors."""
        negative = e.could_extract_minus_sign()
        body = -e if negative else e
        numerator, denominator = fraction(body)
        if denominator != 1:
            inner, outer = numerator, 1 / denominator
        else:
            sums = [f for f in body.as_ordered_factors() if isinstance(f, sp.Add)]
            if not sums:
                return [[("expr", e)]]
            inner = max(sums, key=self.width)
            outer = body / inner
        if not isinstance(inner, (sp.Add, sp.Mul)) or inner == body:
            return [[("expr", e)]]
        head = [("op", "-")] if negative else []
        if outer != 1:
            head.append(("paren" if isinstance(outer, sp.Add) else "expr", outer))
        units = self.units(inner)
        if len(units) == 1 and self.width(outer) + self.width(inner) + 1.0 > self.room:
            units = self.units(inner, split=True)      # the rest and the sum: too wide
        if isinstance(inner, sp.Add):
            head.append(("open",))
            units[-1] = [*units[-1], ("close",)]
        # a line may break after the rest and its parenthesis
        return [head, *units] if head else units

    def unit_width(self, unit) -> float:
        sizes = {"op": 1.3, "open": 0.6, "close": 0.6, "sep": 0.6}
        return sum(self.width(t[1]) + (0.8 if t[0] == "paren" else 0.0)
                   if t[0] in ("expr", "paren") else sizes[t[0]] for t in unit)

    def _fill(self, label, units, line: float | None = None) -> list[Row]:
        """The units on lines of at most ``line`` em, greedily (the first line is not
        indented, the others by INDENT)."""
        line = self.line if line is None else line
        rows, current, used = [], [], 0.0
        for unit in units:
            w = self.unit_width(unit)
            room = line - (0.0 if not rows else INDENT)
            if current and used + w > room:
                rows.append(current)
                current, used = [], 0.0
            current += unit
            used += w
        rows.append(current)
        return [Row(label if i == 0 else None, tuple(r), i == 0) for i, r in enumerate(rows)]


# ------------------------------------------------------------------------------ LaTeX

_TEX = {"open": r"\Bigl(", "close": r"\Bigr)", "sep": r",\ "}


def _tex_tokens(printer, tokens, first: bool) -> str:
    """The LaTeX of a line's tokens: a sign that begins a continued line is binary (``{} +``),
    one that begins an entry's first line unary."""
    out = []
    for i, t in enumerate(tokens):
        if t[0] == "expr":
            out.append(printer.latex(t[1]))
        elif t[0] == "paren":
            out.append(rf"\left({printer.latex(t[1])}\right)")
        elif t[0] == "op":
            out.append(("{} " if i == 0 and not first else "") + t[1] + " ")
        else:
            out.append(_TEX[t[0]] + " ")
    return " ".join(s.strip() for s in out)


def _label(label: tuple) -> str:
    return "(" + ", ".join(str(k) for k in label) + ")"


def tex_display(printer, e, lhs: str | None = None) -> str:
    """``e`` as a displayed formula of the .tex report: ``\\[ … \\]`` (with ``lhs``, an
    ``align*`` of ``lhs = e``) as always when it fits the line, else an ``align*`` of its
    lines (a page break may fall between them)."""
    rows = Layout(printer, TEX_LINE).rows(e)
    if len(rows) == 1 and rows[0].label is None:
        body = one_line(printer.latex(e))
        return (f"\\[ {body} \\]" if lhs is None
                else f"\\begin{{align*}}\n{lhs} &= {body}\n\\end{{align*}}")
    lines = []
    for i, r in enumerate(rows):
        body = one_line(_tex_tokens(printer, r.tokens, r.first))
        if i == 0 and lhs is not None:
            lines.append(f"{lhs} &= {body}")
        elif r.label is not None:
            lines.append(f"\\text{{{_label(r.label)}}}\\quad & {body}")
        else:
            lines.append(f"& {body}" if r.first else f"&\\qquad {body}")
    return "\\begin{align*}\n" + " \\\\\n".join(lines) + "\n\\end{align*}"


# ------------------------------------------------------------------------------ MathML

_MATHML = {"open": "<mo>(</mo>", "close": "<mo>)</mo>", "sep": "<mo>,</mo>",
           "+": "<mo>+</mo>", "-": "<mo>&#x2212;</mo>"}
_MATH = '<math xmlns="http://www.w3.org/1998/Math/MathML" display="block">'


def _mathml_tokens(printer, tokens) -> str:
    out = []
    for t in tokens:
        if t[0] == "expr":
            out.append(printer.mathml_body(t[1]))
        elif t[0] == "paren":
            out.append(f"<mrow><mo>(</mo>{printer.mathml_body(t[1])}<mo>)</mo></mrow>")
        else:
            out.append(_MATHML[t[1] if t[0] == "op" else t[0]])
    return "".join(out)


def mathml_display(printer, e) -> str:
    """``e`` as a displayed ``<math>`` of the HTML page: as always when it fits the line, else
    an ``<mtable>`` of its lines, left-aligned, each after its label (a matrix index)."""
    rows = Layout(printer, HTML_LINE).rows(e)
    if len(rows) == 1 and rows[0].label is None:
        return printer.mathml(e, display=True)
    out = []
    for r in rows:
        label = (f"<mtext>{_label(r.label)}</mtext>" if r.label is not None else "")
        indent = "" if r.first else f'<mspace width="{INDENT:g}em"/>'
        out.append(f'<mtr><mtd class="label">{label}</mtd><mtd class="line"><mrow>{indent}'
                   f"{_mathml_tokens(printer, r.tokens)}</mrow></mtd></mtr>")
    return (f'{_MATH}<mtable class="lines" columnalign="right left">{"".join(out)}'
            "</mtable></math>")
