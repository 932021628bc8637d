"""How a report writes a model's names: as written, except for two documented forms.

* digits that end the first part of a name are a subscript: ``x1`` is x₁, ``i11`` is i₁₁;
* parts after single underscores are subscripts: ``yd_1`` is yd₁, ``tau_u`` is τ_u, ``x1_a``
  is x_{1 a};
* a part that is the name of a Greek letter is that letter: ``psi`` is ψ, ``tau1`` is τ₁.

Nothing else is read into a name (sympy's printers would also make ``k__2`` k², ``xdot`` ẋ,
``c_hat`` ĉ, ``vnorm`` ‖v‖ …): ``xdot`` is written xdot, and a name with a double, leading or
trailing underscore (``k__2``) is written exactly as it is.  The documented forms print as
sympy prints them, so the reports of the examples are unchanged.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from xml.dom.minidom import Document, Element

from sympy.printing.latex import greek_letters_set, tex_greek_dictionary
from sympy.printing.pretty.pretty_symbology import greek_unicode

_TRAILING_DIGITS = re.compile(r"([A-Za-z]+)([0-9]+)")


@dataclass(frozen=True)
class Name:
    """A name as shown: its base and its subscripts (each a part of the name), or ``literal``
    when it is written as it is."""

    base: str
    subscripts: tuple = ()
    literal: bool = False


def parse(name: str) -> Name:
    """The shown form of ``name`` (see the module's rules)."""
    parts = name.split("_")
    if any(p == "" for p in parts):
        return Name(name, literal=True)
    base, subs = parts[0], parts[1:]
    m = _TRAILING_DIGITS.fullmatch(base)
    if m:
        base, subs = m.group(1), [m.group(2), *subs]
    return Name(base, tuple(subs))


def _greek_tex(part: str) -> str:
    tex = tex_greek_dictionary.get(part)
    if tex:
        return tex
    return "\\" + part.lower() if part.lower() in greek_letters_set else part


def latex(name: str) -> str:
    """The LaTeX of the model name ``name`` (math mode)."""
    n = parse(name)
    if n.literal:
        return n.base.replace("_", r"\_")
    base = _greek_tex(n.base)
    if not n.subscripts:
        return base
    return f"{base}_{{{' '.join(_greek_tex(s) for s in n.subscripts)}}}"


def mathml(dom: Document, name: str) -> Element:
    """The presentation MathML of ``name``, as an element of ``dom`` (sympy's printer's)."""
    n = parse(name)

    def mi(text: str) -> Element:
        el = dom.createElement("mi")
        el.appendChild(dom.createTextNode(text if n.literal else greek_unicode.get(text, text)))
        return el

    if n.literal or not n.subscripts:
        return mi(n.base)
    if len(n.subscripts) == 1:
        sub = mi(n.subscripts[0])
    else:
        sub = dom.createElement("mrow")
        for i, s in enumerate(n.subscripts):
            if i:
                space = dom.createElement("mo")
                space.appendChild(dom.createTextNode(" "))
                sub.appendChild(space)
            sub.appendChild(mi(s))
    x = dom.createElement("msub")
    x.appendChild(mi(n.base))
    x.appendChild(sub)
    return x
