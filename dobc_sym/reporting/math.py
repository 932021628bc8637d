"""Formulas of a report: sympy's LaTeX printer (Markdown, .tex, ``_repr_latex_``) and its MathML
printer, presentation form (HTML), with the design's own symbols shown as the paper writes them
(ŵ for ``w_hat``, σ_k for the common subexpressions of a large design).

Symbol names in a model are ASCII identifiers and numbers are numbers, so what sympy prints
holds no markup of the model's making; the MathML is still parsed before it is used, and a
formula that does not parse is shown as escaped text instead.
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import sympy as sp
from markupsafe import escape

from ..budget import limited
from ..design.printing import PRINT_LIMIT, shared
from ..symbolic.internal import design_spellings, renamed, shown as spelled
from . import names
from .mathml import operators, presentation

#: a report shows an expression in full up to this many operations (as a tree); beyond it the
#: quantities are shown over common subexpressions σ_1, σ_2, … (the JSON's limit)
SIZE_LIMIT = PRINT_LIMIT


@dataclass(frozen=True)
class Shown:
    """How one symbol is printed instead of its name: LaTeX and MathML."""

    latex: str
    mathml: str


class Printer:
    """Prints the formulas of one design: its display symbols, in each language.

    ``subs`` (:func:`~..symbolic.internal.renamed`) first gives each internal symbol whose
    spelling a model name took its printed spelling (``w_hat_1_``), the key it has in ``shown``:
    sympy orders terms by name, and an estimate and a model's parameter both named ``w_hat_1``
    would tie, their order then following the process's hash seed."""

    def __init__(self, shown: dict[sp.Symbol, Shown] | None = None, subs: dict | None = None):
        self.shown = dict(shown or {})
        self.subs = dict(subs or {})
        # MathML: each shown symbol is printed as a placeholder name, then replaced
        self._slots = {s: sp.Symbol(f"DobcSlot{i}X") for i, s in enumerate(self.shown)}
        self._markup = {f"<mi>{p.name}</mi>": self.shown[s].mathml for s, p in self._slots.items()}

    def latex(self, e: sp.Basic) -> str:
        """The LaTeX of ``e``: the model's names as :mod:`.names` shows them."""
        e = spelled(e, self.subs)
        shown = {s: names.latex(s.name) for s in e.free_symbols
                 if isinstance(s, sp.Symbol) and s not in self.shown}
        shown.update((s, v.latex) for s, v in self.shown.items())
        with limited("printing the report's formulas"):
            return sp.latex(e, symbol_names=shown)

    def mathml_body(self, e: sp.Basic) -> str:
        """The presentation MathML of ``e`` (minus as U+2212, products spaced:
        :func:`.mathml.operators`); escaped text in ``<mtext>`` if sympy's output is not
        well-formed XML."""
        e = spelled(e, self.subs)
        with limited("printing the report's formulas"):
            body = presentation(e.xreplace(self._slots) if self._slots else e)
        for slot, markup in self._markup.items():
            body = body.replace(slot, markup)
        if not _well_formed(body):
            return f"<mtext>{escape(sp.sstr(e))}</mtext>"
        return operators(body)

    def mathml(self, e: sp.Basic, display: bool = False) -> str:
        """A complete ``<math>`` element of ``e`` on one line."""
        block = ' display="block"' if display else ""
        return (f'<math xmlns="http://www.w3.org/1998/Math/MathML"{block}>'
                f"{self.mathml_body(e)}</math>")


def _well_formed(body: str) -> bool:
    # the one named entity sympy prints, as a character reference for the XML parser
    text = body.replace("&InvisibleTimes;", "&#x2062;")
    try:
        ET.fromstring(f"<math>{text}</math>")
    except ET.ParseError:
        return False
    return True


def _hat(w: sp.Symbol) -> Shown:
    wm = presentation(w)
    return Shown(rf"\hat{{{names.latex(w.name)}}}", f'<mover accent="true">{wm}<mo>^</mo></mover>')


def _gain_symbols(design) -> dict[sp.Symbol, Shown]:
    """A vector design's P0 entries p0_jk as p_{0,jk} (sympy would print "p_{0 11}"), and
    from 11 disturbances on p0_j_k as p_{0,j,k}."""
    shown = {}
    for s in design.p0_symbol:
        jk = s.name[len("p0_"):].replace("_", ",")
        shown[s] = Shown(rf"p_{{0,{jk}}}",
                         f"<msub><mi>p</mi><mrow><mn>0</mn><mo>,</mo><mn>{jk}</mn></mrow></msub>")
    return shown


def renamed_internals(design) -> list:
    """The design's internal symbols whose spelling a model name took (printed renamed)."""
    return [s for s, n in design_spellings(design).items() if n != s.name]


def printer_for(design, subexpressions=()) -> Printer:
    """The printer of ``design``: ŵ for its w_hat symbol (each disturbance with a hat for a
    vector design, and P0's entries as p_{0,jk}), σ_k for each subexpression symbol."""
    shown = {e: _hat(w) for e, w in zip(design.internals[2], design.system.disturbances)}
    if design.system.is_vector:
        shown.update(_gain_symbols(design))
    for s in renamed_internals(design):   # a model name took its spelling: primed, z′
        base = shown.get(s) or Shown(sp.latex(s), sp.mathml(s, printer="presentation"))
        shown[s] = Shown(f"{{{base.latex}}}'", f"<msup><mrow>{base.mathml}</mrow><mo>&#8242;</mo>"
                                              "</msup>")
    for k, (s, _) in enumerate(subexpressions, start=1):
        shown[s] = Shown(rf"\sigma_{{{k}}}", f"<msub><mi>&#963;</mi><mn>{k}</mn></msub>")
    subs = renamed(design_spellings(design))
    return Printer({subs.get(s, s): v for s, v in shown.items()}, subs)


def over_subexpressions(exprs: dict, limit: int = SIZE_LIMIT) -> tuple[dict, list]:
    """``exprs`` (key -> expression or None) unchanged when every one is within ``limit``
    operations; else over common subexpressions: (the reduced expressions, [(symbol, value)])."""
    keys = [k for k, e in exprs.items() if e is not None]
    with limited("finding the common subexpressions of the report"):
        reduced, subs = shared([exprs[k] for k in keys], limit)
    out = dict(exprs)
    out.update(zip(keys, reduced))
    return out, subs


def flattened(values: dict) -> dict:
    """Each quantity of ``values`` (key -> value) entry by entry, as :func:`over_subexpressions`
    takes them: an expression as itself, a vector or matrix as its entries ``KEY.i`` (row by
    row), None left out."""
    out = {}
    for key, value in values.items():
        if isinstance(value, (tuple, list, sp.MatrixBase)):
            out.update({f"{key}.{i}": e for i, e in enumerate(value)})
        elif value is not None:
            out[key] = value
    return out


def reshaped(flat: dict, values: dict) -> dict:
    """The entries ``KEY.i`` of ``flat`` back in the shape of ``values[KEY]`` (the inverse of
    :func:`flattened`): a matrix as a matrix, a vector as a column; a key without entries in
    ``flat`` is left out."""
    out = {}
    for key, value in values.items():
        if isinstance(value, (tuple, list, sp.MatrixBase)) and f"{key}.0" in flat:
            entries = [flat[f"{key}.{i}"] for i in range(len(value))]
            shape = value.shape if isinstance(value, sp.MatrixBase) else (len(entries), 1)
            out[key] = sp.ImmutableMatrix(*shape, entries)
    return out


_SPACES = re.compile(r"\s+")


def one_line(latex: str) -> str:
    """LaTeX on one line (Markdown's ``$…$`` must not span a blank line)."""
    return _SPACES.sub(" ", latex).strip()
