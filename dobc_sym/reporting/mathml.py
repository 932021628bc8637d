"""The operators of sympy's presentation MathML as a reader expects them on the page.

sympy writes the minus as the ASCII hyphen (``<mo>-</mo>``, and a negative number as
``<mn>-1.5</mn>``), which a browser draws as a short hyphen; and it writes a product as its
factors between invisible times, which a browser draws with no space at all: ``lp·mp·om²``
shows as "lpmpom²" and ``uu·cos ψ`` as "uucos(ψ)".  :func:`operators` writes the minus as
U+2212 and puts a thin space after an invisible times beside a factor that is a word (a name of
more letters than one, or a function).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import sympy as sp
from sympy.printing.mathml import MathMLPresentationPrinter

from . import names

MINUS = "\u2212"
INVISIBLE_TIMES = "\u2062"
#: the space beside a factor that is a word, as LaTeX puts beside an operator name (\,)
THIN = "0.1667em"


def operators(body: str) -> str:
    """The MathML ``body`` (well-formed, sympy's) with U+2212 minus signs and spaced products;
    characters outside ASCII written as character references, as sympy writes them."""
    root = ET.fromstring(f"<math>{body.replace('&InvisibleTimes;', '&#x2062;')}</math>")
    _rewrite(root)
    text = ET.tostring(root, encoding="us-ascii").decode("ascii")
    return text[len("<math>"):-len("</math>")] if text != "<math />" else ""


def _rewrite(node: ET.Element) -> None:
    children = list(node)
    for i, child in enumerate(children):
        if child.tag == "mn" and (child.text or "").startswith("-"):
            _negative_number(node, i, child)
        elif child.tag == "mo" and child.text == "-":
            child.text = MINUS
        elif child.tag == "mo" and child.text == INVISIBLE_TIMES and node.tag in ("mrow", "math"):
            before = children[i - 1] if i > 0 else None
            after = children[i + 1] if i + 1 < len(children) else None
            if _word(before) or _word(after):
                child.set("lspace", THIN)
                child.set("rspace", "0em")
        _rewrite(child)


def _negative_number(parent: ET.Element, index: int, mn: ET.Element) -> None:
    """``<mn>-1.5</mn>`` as ``<mrow><mo>−</mo><mn>1.5</mn></mrow>`` (one child still, so that an
    msup or an mfrac keeps its number of arguments)."""
    row = ET.Element("mrow")
    ET.SubElement(row, "mo").text = MINUS
    number = ET.SubElement(row, "mn")
    number.text = mn.text[1:]
    row.tail = mn.tail
    parent.remove(mn)
    parent.insert(index, row)


def _word(node: ET.Element | None) -> bool:
    """Whether ``node`` is drawn as a word: an identifier of several letters (``uu``, ``sin``),
    a script on one, or a function applied (an mrow that starts with its name)."""
    if node is None:
        return False
    if node.tag == "mi":
        return len(node.text or "") > 1
    if node.tag in ("msub", "msup", "msubsup", "mrow") and len(node):
        return _word(node[0])
    return False


class _Presentation(MathMLPresentationPrinter):
    """sympy's presentation printer, with a model's names shown by :mod:`.names`' rules."""

    def _print_Symbol(self, sym, style="plain"):
        x = names.mathml(self.dom, sym.name)
        if style == "bold":
            x.setAttribute("mathvariant", "bold")
        return x

    def _print_Heaviside(self, e):
        """θ(x), as the LaTeX shows it: the value 1/2 at 0 is the function's, not an argument."""
        return self._print_Function(sp.Function("\u03b8")(e.args[0]))


def presentation(e) -> str:
    """sympy's presentation MathML of ``e``, the names as :mod:`.names` shows them."""
    return _Presentation().doprint(e)
