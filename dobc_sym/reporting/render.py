"""A :class:`~.document.Document` as Markdown, LaTeX or one offline HTML page, from the Jinja
templates in templates/report/.

Every ``{{ … }}`` of a template is escaped for its format — HTML by Jinja's autoescape, LaTeX and
Markdown by the environment's ``finalize`` — except the formulas this module printed, which are
:class:`~.escape.Raw` (``Markup`` in HTML).  ``StrictUndefined``: a missing name is an error,
not a blank.
"""
from __future__ import annotations

import base64
import re

import jinja2
from markupsafe import Markup

from .. import templating

from .escape import ESCAPES, Raw
from .layout import mathml_display, tex_display
from .math import Printer, one_line

#: format name -> (template, what it is)
FORMATS = {"md": ("report.md.j2", "Markdown with $…$ formulas"),
           "tex": ("report.tex.j2", "a LaTeX article (pdflatex)"),
           "html": ("report.html.j2", "one HTML page, MathML formulas, works offline")}


def environment(fmt: str) -> jinja2.Environment:
    """The (cached) environment of templates/report for ``fmt``."""
    html = fmt == "html"
    return templating.environment("report", autoescape=html,
                                  finalize=None if html else ESCAPES[fmt])


class _Formulas:
    """The formula of a sympy object in one format, ready for a template: a displayed one of
    the .tex and the HTML page on as many lines as the page needs (:mod:`.layout`), the
    Markdown's on one line."""

    def __init__(self, fmt: str, printer: Printer):
        self.fmt, self.printer = fmt, printer

    def __call__(self, e, display: bool = True, lhs=None):
        if e is None:
            return None
        if self.fmt == "html":
            return Markup(mathml_display(self.printer, e) if display
                          else self.printer.mathml(e, display))
        if self.fmt == "tex" and display:
            return Raw(tex_display(self.printer, e, None if lhs is None
                                   else one_line(self.printer.latex(lhs))))
        return Raw(one_line(self.printer.latex(e)))


def context(doc, fmt: str, printer: Printer) -> dict:
    """The template's variables: text as it is (the template escapes it), formulas printed."""
    math = _Formulas(fmt, printer)
    sections = [{"title": s.title, "intro": s.intro, "figure": s.figure,
                 "items": [{"key": i.key, "label": i.label, "ref": i.ref, "text": i.text,
                            "math": math(i.expr)} for i in s.items]}
                for s in doc.sections]
    figure = None
    if doc.figure is not None:
        src = (Markup("data:image/png;base64," + base64.b64encode(doc.figure.png).decode())
               if fmt == "html" else Raw(_safe_name(doc.figure.name)))
        figure = {"src": src, "caption": doc.figure.caption}
    return {"title": doc.title, "provenance": doc.provenance, "sections": sections,
            "subexpressions": [{"symbol": math(s, False), "math": math(e, lhs=s)}
                               for s, e in doc.subexpressions],
            "notes": doc.notes, "figure": figure}


def _safe_name(name: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9-]+\.png", name):
        raise ValueError(f"unsafe figure name {name!r}")  # document.py builds it from the name
    return name


def render(doc, fmt: str, printer: Printer) -> str:
    """The report's text."""
    template = environment(fmt).get_template(FORMATS[fmt][0])
    return template.render(**context(doc, fmt, printer))


def files(doc, fmt: str, printer: Printer, name: str) -> dict[str, bytes]:
    """{file name: bytes}: the report as ``name``, and beside a .md or .tex its figure."""
    out = {name: render(doc, fmt, printer).encode("utf-8")}
    if doc.figure is not None and fmt != "html":
        out[doc.figure.name] = doc.figure.png
    return out
