"""Errors of dobc-sym.

``DobcError`` is the root; ``ModelError`` is bad input (a model file or the arguments of the
Python API), ``DerivationError`` is mathematics that fails for a valid model (the relative degree
is undefined, n(x) vanishes, the matching condition is needed but fails, ...), ``CodegenError``
a design that a backend cannot express (an unknown option, a quantity it cannot print or
translate: ``TranslationError``), and
``OutputError`` a place the outputs cannot be written to (a ModelError too: the path is input).
The command prints each as one line and exits with status 2.
"""
from __future__ import annotations


class DobcError(Exception):
    """Root of every error dobc-sym raises on purpose."""


class ModelError(DobcError, ValueError):
    """Bad input: carries the source (file), the field and what is wrong."""

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.source = source
        self.field = field
        self.message = message
        super().__init__(self._text())

    def _text(self) -> str:
        parts = [p for p in (self.source, self.field) if p]
        return ": ".join(parts + [self.message])

    def located(self, source: str | None = None, field: str | None = None) -> "ModelError":
        """The same error with the source and/or field filled in where missing."""
        return ModelError(self.message, source=self.source or source, field=self.field or field)


class DerivationError(DobcError):
    """The model is valid but the Chen-Guo design cannot be derived for it."""


class CodegenError(DobcError):
    """A backend cannot generate code for this design with these options."""


class TranslationError(CodegenError, DerivationError):
    """A backend cannot translate an expression of the design (a function it has no counterpart
    for, a complex or non-finite number, an observer not affine in the input).  A CodegenError;
    also a DerivationError for one release, as these failures were before (#21), so that an
    existing ``except DerivationError`` keeps catching them."""


class OutputError(ModelError):
    """An output cannot be written where it was asked for; nothing was half-written."""


class CodegenWarning(UserWarning):
    """A backend wrote its output but left something out (a binary it could not build); the
    command prints it as ``warning: FILE: …`` and exits 0."""


class ReportWarning(UserWarning):
    """A report was written but lists something that is not what dobc-sym wrote (a file of
    ``--code DIR`` edited since it was generated); the command prints it as
    ``warning: FILE: …`` and exits 0."""
