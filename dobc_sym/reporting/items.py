"""The pieces every report is made of, whatever the model's shape: the document's types
(:class:`Item`, :class:`Section`, :class:`Figure`, :class:`Document`), where it comes from
(the provenance, the listing of generated code), the model's data, the zero dynamics and the
warnings, and :func:`assemble`, which puts the sections together.

Items hold sympy objects (formulas) and plain text; :mod:`.render` prints the formulas and
escapes the text for each format.
"""
from __future__ import annotations

import hashlib
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path, PurePath

import sympy as sp

from ..errors import OutputError, ReportWarning
from ..model.controller import bounds as limits
from ..output import MARKER
from ..ownership import changed
from ..provenance import source_date_epoch


@dataclass(frozen=True)
class Item:
    """One quantity: what it is, the paper's reference, its value as a formula and/or text."""

    key: str                  # stable name (the JSON key where there is one)
    label: str                # plain text
    ref: str = ""             # "eq. 6", "Theorem 3", "Assumption 1"
    expr: object = None       # a sympy object, shown as a formula
    text: str = ""            # plain text: how it was found, why


@dataclass(frozen=True)
class Section:
    title: str
    items: tuple
    intro: str = ""
    figure: bool = False      # the figure goes at the end of this section


@dataclass(frozen=True)
class Figure:
    png: bytes
    name: str                 # the file name beside a .md or .tex report
    caption: str


@dataclass(frozen=True)
class Document:
    title: str
    provenance: tuple         # (label, text) pairs
    sections: tuple
    subexpressions: tuple = ()     # (symbol, expression): the large design's shared parts
    figure: Figure | None = None
    notes: tuple = field(default_factory=tuple)


def _date() -> str:
    """Today (UTC), or the day of ``SOURCE_DATE_EPOCH`` when set (reproducible builds)."""
    epoch = source_date_epoch()
    return time.strftime("%Y-%m-%d", time.gmtime(time.time() if epoch is None else epoch))


def code_listing(folder) -> tuple:
    """(name, SHA-256, size) of each file of a generated folder, by name."""
    path = Path(folder)
    if not path.is_dir():
        raise OutputError(f"--code {folder}: not a folder")
    out = []
    for p in sorted(path.iterdir(), key=lambda p: p.name):
        if p.is_file():
            data = p.read_bytes()
            out.append((p.name, hashlib.sha256(data).hexdigest(), len(data)))
    return tuple(out)


def provenance(design, version: str) -> tuple:
    s = design.system
    source = PurePath(s.source).name if s.source else "(built in Python, no model file)"
    return (("model", s.name), ("model file", source),
            ("SHA-256 of the model file", s.source_sha256 or "(none: no model file)"),
            ("dobc-sym", version),
            ("date", _date() + " (UTC; SOURCE_DATE_EPOCH fixes it for reproducible reports)"))


def model_data(s, certified: str) -> list:
    """The parameters, the domain (``certified`` says what is certified over it) and the
    definitions of the system ``s``."""
    items = []
    if s.parameters:
        items.append(Item("parameters", "parameters", "", sp.Tuple(
            *(sp.Eq(sym, value, evaluate=False) for sym, value in s.parameters.items()))))
    if s.domain:
        items.append(Item("domain", "domain", "", sp.Tuple(
            *(sp.Contains(x, sp.Interval(sp.Float(lo, 15), sp.Float(hi, 15)), evaluate=False)
              for x, (lo, hi) in s.domain.items())), certified))
    for name, value in dict(getattr(s, "definitions", None) or {}).items():
        items.append(Item(f"definition.{name}", f"definition {name}", "", value))
    return items


def zero_dynamics_item(design, none: str = "none: r = n") -> Item:
    """The linearised zero dynamics' eigenvalues and verdict; ``none`` says why there are none
    (the relative degree is n: ``Σ r_j = n`` for a vector model)."""
    zd = design.zero_dynamics
    if zd is None:
        why = (none if design.input_relative_degree is not None
               else "not computed: no input relative degree")
        return Item("zero_dynamics", "zero dynamics", "", None, why)
    if not zd["computed"]:
        return Item("zero_dynamics", "zero dynamics", "", None, zd["reason"])
    values = ", ".join(f"{complex(a, b):.4g}" for a, b in zd["eigenvalues"]) or "none"
    return Item("zero_dynamics", "zero dynamics (linearised)", "", None,
                f"at x = {zd['equilibrium']}: eigenvalues {values} "
                f"({_stability_words(zd)})")


def limits_items(design) -> list:
    """The actuator limits ``[controller] u_min/u_max`` (#24 item 4) as one item, none for a
    model without: each input's interval (an open side left out), and what they bound."""
    s = design.system
    bounds = limits(s)
    if not bounds:
        return []
    sides = []
    for name, (lo, hi) in zip((u.name for u in s.inputs), bounds):
        low = f"{lo:g} ≤ " if math.isfinite(lo) else ""
        high = f" ≤ {hi:g}" if math.isfinite(hi) else ""
        sides.append(f"{low}{name}{high}")
    return [Item("actuator_limits", "actuator limits", "", None,
                 "; ".join(sides) + ": the plant receives the saturated input, and the "
                 "observer is fed that applied input")]


def _stability_words(zd: dict) -> str:
    """How the report names the exact verdict (design.zero_stability)."""
    if zd.get("stability") == "marginal":
        return f"marginally stable: {zd['reason']}"
    if zd.get("stability") in ("undecided", "inconclusive"):
        return zd["reason"]
    return "asymptotically stable" if zd["stable"] else "not asymptotically stable"


def warning_section(design, extra) -> Section:
    texts = (*design.warnings, *extra)
    items = tuple(Item(f"warning[{i}]", "warning", "", None, w) for i, w in enumerate(texts))
    return Section("Warnings", items or (Item("warnings", "warnings", "", None, "none"),))


def assemble(design, sections: list, simulated, *, version: str, code, subs,
             limit: int) -> Document:
    """The document: the design's ``sections``, the simulation's (``simulated``: None, or its
    section, figure and warnings), the warnings, the listing of ``code`` and the provenance."""
    figure, notes = None, ()
    if simulated is not None:
        section, figure, notes = simulated
        sections = [*sections, section]
    sections = [*sections, warning_section(design, notes)]
    if code is not None:
        sections.append(code_section(code))
    return Document(f"DOBC design: {design.name}", provenance(design, version),
                    tuple(sections), tuple(subs), figure, large_note(subs, limit))


#: what the code section says of a generated file edited since dobc-sym wrote it
EDITED = ("edited since dobc-sym generated it (its marker records another SHA-256): this is "
          "not the generated code")


def code_section(code) -> Section:
    """The files of the generated folder ``code``, each with its SHA-256 and size; a file
    edited since it was generated (its content no longer has the SHA-256 the folder's marker
    records) is marked so, and a :class:`~dobc_sym.errors.ReportWarning` names it."""
    files = code_listing(code)
    edited = changed(Path(code), MARKER)
    for name in edited:
        warnings.warn(f"--code {code}: {name} {EDITED}", ReportWarning, stacklevel=2)
    return Section("Generated code", tuple(
        Item(f"code.{name}", name, "", None, f"SHA-256 {digest}, {size} bytes"
             + (f"; {EDITED}" if name in edited else ""))
        for name, digest, size in files) or (Item("code", "files", "", None, "none"),))


def large_note(subs, limit: int) -> tuple:
    """The note of a design shown over common subexpressions (none otherwise)."""
    return ((f"The design's expressions exceed {limit} operations: they are shown over the "
             f"{len(subs)} common subexpressions σ_k listed first (as the JSON does).",)
            if subs else ())
