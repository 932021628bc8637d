"""dobc-sym: nonlinear disturbance observers and DOBC laws derived from a symbolic plant.

The method is Chen & Guo (2004): for ẋ = f(x) + g1(x)u + g2(x)w, y = h(x), derive the relative
degree ρ from w to h, the observer ż = −l g2 (z + p) − l (f + g1 u), ŵ = z + p with
p = p0 L_f^(ρ−1)h and l = ∂p/∂x, and the composite law u = α(x) + β(x)ŵ.

    >>> import dobc_sym
    >>> design = dobc_sym.derive(dobc_sym.load_model("examples/duffing.toml"))
    >>> design.relative_degree
    2
"""
from __future__ import annotations

from .derivation import Derivation, derive
from .errors import DerivationError, DobcError, ModelError
from .model import ControlAffineSystem, load_model

__version__ = "0.1.0"



def default_params(design: Derivation) -> list[float]:
    """The parameter vector of ``design``: [parameters] values in file order, then p0."""
    return design.default_params()


__all__ = [
    "ControlAffineSystem", "Derivation", "DerivationError", "DobcError", "ModelError",
    "default_params", "derive", "load_model", "__version__",
]
