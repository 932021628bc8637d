"""The options of the C target."""
from __future__ import annotations

from dataclasses import dataclass

from ...design import discrete
from ...errors import CodegenError, ModelError


@dataclass(frozen=True)
class CConfig:
    """How the C target prints a design.

    ``discretization`` names an entry of :data:`dobc_sym.design.discrete.DISCRETIZATIONS`;
    ``comment_width`` wraps the comments in function bodies, ``flag_comment_width`` those of the
    return-flag code (which the template indents by four more columns); ``inline_limit`` is the
    longest expression printed inline; sympy.cse is tried on expressions of at most
    ``cse_tree_limit`` operations counted as a tree.
    """

    discretization: str = discrete.DEFAULT
    comment_width: int = 100
    flag_comment_width: int = 96
    inline_limit: int = 72
    cse_tree_limit: int = 3_000

    @property
    def method(self) -> discrete.Discretization:
        """The registry entry of the discretization: an unknown one is an option the C
        backends cannot take, a CodegenError (as every unknown option of ``generate`` is)."""
        try:
            return discrete.discretization(self.discretization)
        except ModelError as exc:
            raise CodegenError(exc.message) from None
