"""What every design does, whatever its shape: print itself (:mod:`.printing`), save itself
(:mod:`.cache_format`), show itself in a notebook (:mod:`dobc_sym.reporting.display`), name
its symbols and its Euler step limit.  :class:`~.derivation.Derivation` and
:class:`~.vector.VectorDerivation` hold the shape's data; this holds the one behaviour."""
from __future__ import annotations

import json
from typing import Any

import sympy as sp

from ..symbolic import internal
from . import cache_format, printing
from .discrete import discretization


class Design:
    """The behaviour shared by the designs of every shape (the data is the subclass's)."""

    #: every name printed in the formulas -> its sympy object (the model's names, and p0, z,
    #: w_hat under their printed spellings): ``d.z_dot.subs(d.symbols["p0"], 3)``
    symbols = property(internal.symbols)

    @property
    def name(self) -> str:
        return self.system.name

    @property
    def max_euler_step(self) -> sp.Expr:
        """The euler entry's step limit (:meth:`~.discrete.Discretization.dt_limit`): forward
        Euler on (3) is stable only for dt below c/(|p0|·n_max), c = 2, or for a vector design
        contracts only for dt below 2·λ0/ν² (the scalar limit when q = 1)."""
        return discretization("euler").dt_limit(self)

    def to_dict(self) -> dict[str, Any]:
        """What ``dobc-sym derive --json`` prints."""
        return printing.to_dict(self)

    def to_json(self, indent: int | None = 2) -> str:
        """The JSON text of :meth:`to_dict`: always valid JSON (no NaN or Infinity)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def to_text(self) -> str:
        """A readable derivation, one quantity a line (what ``dobc-sym derive`` prints)."""
        return printing.to_text(self)

    def to_cache(self) -> str:
        """The design as a cache text (:mod:`dobc_sym.design.cache`), for ``load_design``."""
        return cache_format.to_cache(self)

    def save(self, path) -> None:
        """Write the design's cache to ``path``; ``dobc_sym.load_design(model, path)`` reads it
        back without deriving again (:mod:`dobc_sym.design.cache`)."""
        cache_format.save_design(self, path)

    # notebook display (as sympy objects have): thin calls into dobc_sym.reporting.display,
    # imported here, not at the top (reporting reads the design package)
    def _repr_html_(self) -> str:
        from ..reporting import display
        return display.derivation_html(self)

    def _repr_latex_(self) -> str:
        from ..reporting import display
        return display.derivation_latex(self)
