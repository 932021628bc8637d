"""The quantities dobc-sym introduces itself (the observer's z, ŵ, p0, scenario time t) as
symbols no model name can ever equal, and the one rule that spells them when printed.

A model's names belong to the model: a state, parameter or reference may be called ``z``,
``w_hat_1`` or ``p0``.  So the internal quantities are not protected by a list of reserved
spellings; they are objects of their own class, :class:`Internal`.  sympy compares the *type*
before the name (``Basic.__eq__``), so ``Internal("w_hat_1")`` never equals, never cancels and
is never substituted for a model's ``Symbol("w_hat_1")``, whatever the spelling.

Printing is where two objects may look alike: :func:`spellings` gives each internal symbol the
name it is printed under — its own, or with ``_`` appended until it is no model name — and
:func:`shown` rewrites an expression with those spellings.  Every edge that prints or looks up
by name (derive text and JSON, the C names, the cache, reports) goes through these two.
"""
from __future__ import annotations

from typing import Iterable, Mapping

import sympy as sp


class Internal(sp.Symbol):
    """A symbol of dobc-sym's own: equal only to an Internal of the same name and assumptions.

    Its class *name* is ``Symbol`` on purpose: sympy orders arguments and prints by the class
    name (``Basic.compare``, ``sort_key``, ``_print_Symbol``, ``ccode``), so every expression
    reads, orders and hashes exactly as it did with plain Symbols and the output of every
    model is byte for byte what it was; only equality (which compares the type) tells the two
    apart.  ``isinstance(s, Internal)`` is the test.
    """

    __slots__ = ()


Internal.__name__ = "Symbol"


def spelling(name: str, taken: set) -> str:
    """``name``, or with underscores appended until it is not in ``taken``."""
    while name in taken:
        name += "_"
    return name


def spellings(internals: Iterable[sp.Symbol], model_names: Iterable[str]) -> dict:
    """Each internal symbol -> the name it is printed under: its own, or with ``_`` appended
    until it is none of ``model_names`` and no spelling given before it (``w_hat_1`` becomes
    ``w_hat_1_`` in a model with a state ``w_hat_1``)."""
    taken = set(model_names)
    out = {}
    for s in internals:
        out[s] = spelling(s.name, taken)
        taken.add(out[s])
    return out


def renamed(names: Mapping) -> dict:
    """The substitution that prints under ``names`` (from :func:`spellings`): only the internal
    symbols whose spelling differs, each to an Internal of the new spelling."""
    return {s: Internal(n, **s.assumptions0) for s, n in names.items() if n != s.name}


def shown(e, subs: Mapping):
    """``e`` (an expression, a matrix or None) with the internal symbols renamed by ``subs``
    (from :func:`renamed`): what is printed.  Unchanged (the same object) when nothing is
    renamed."""
    if not subs or e is None or not isinstance(e, sp.Basic):
        return e
    return e.xreplace(subs)


def model_names(system) -> list[str]:
    """Every name the model declares that may appear in a formula: states, inputs,
    disturbances, parameters and references."""
    return [s.name for s in (*system.states, *system.inputs, *system.disturbances,
                             *system.parameters, *system.references)]


def design_spellings(design) -> dict:
    """The design's internal symbols (p0 or P0's entries, z, ŵ) -> their printed names."""
    return spellings(internal_symbols(design), model_names(design.system))


def printed_subs(design) -> dict:
    """What text prints in place of an object whose spelling a model name took: the internal
    symbols renamed (:func:`spellings`), and e and π as ``exp(1)`` and ``acos(-1)`` in a model
    that declares ``E`` or ``pi``."""
    # imported here: model/ imports this module (its fields are Internal-aware), so a
    # module-level import of model/ would be a cycle whenever this module is imported first
    from ..model.parse import shadowed_constants
    return {**renamed(design_spellings(design)),
            **shadowed_constants(set(model_names(design.system)))}


def spoken(e, system):
    """``e`` as a message prints it: e and π as ``exp(1)`` and ``acos(-1)`` in a model that
    declares ``E`` or ``pi`` (the spellings of :func:`printed_subs`), so that "E + E*x1" cannot
    read as the model's own E twice; ``e`` itself (the same object) in any other model."""
    from ..model.parse import shadowed_constants      # a cycle at module level (printed_subs)
    subs = shadowed_constants(set(model_names(system)))
    return shown(e, subs) if subs else e


def internal_symbols(design) -> tuple:
    """The internal symbols of a design, in a fixed order: p0 (P0's entries row by row), z,
    ŵ (one per disturbance in a vector design)."""
    return tuple(s for group in (design.p0_symbol, design.z_symbol, design.w_hat_symbol)
                 for s in (group if isinstance(group, sp.MatrixBase) else (group,)))


def symbols(design) -> dict:
    """``d.symbols``: every name printed in the design's formulas -> its sympy object: the
    model's names and the internal quantities under their printed spelling, so that
    ``d.z_dot.subs(d.symbols["p0"], 3)`` reaches p0 (a plain ``Symbol("p0")`` never does)."""
    sys_ = design.system
    out = {s.name: s for s in (*sys_.states, *sys_.inputs, *sys_.disturbances,
                               *sys_.parameters, *sys_.references)}
    out.update({n: s for s, n in design_spellings(design).items()})
    return out
