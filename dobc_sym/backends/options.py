"""The typed options of each backend: one frozen dataclass per target, built by
:func:`dobc_sym.backends.base.generate` from its keywords.

A field whose metadata has an ``"option"`` entry is a public option: a keyword of ``generate``
and a flag of ``dobc-sym generate`` (``--source-only`` for ``source_only``), whose argparse
settings and help (a function of the targets that take it) the entry holds.  The other fields
(the C printer's widths and limits) are set through a whole config, ``generate(...,
config=CConfig(...))``.  An unknown or ill-typed option is a CodegenError naming it.
Importing this module costs no Jinja and no CasADi (``dobc-sym derive`` imports it).
"""
from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field

from ..design import discrete
from ..errors import CodegenError, ModelError


def _discretization_help(targets: str) -> str:
    """The help of --discretization: the registry's choices and what each does."""
    return (f"observer update of the generated C (--target {targets}; default "
            f"{discrete.DEFAULT}): " + "; ".join(
                f"{d.name}: {d.summary}" for d in
                (discrete.DISCRETIZATIONS[m] for m in discrete.CHOICES)))


def _source_only_help(targets: str) -> str:
    return (f"--target {targets}: leave the binary out (an importing tool builds the "
            f"sources); without it a binary is built with the system C compiler, and a "
            f"missing compiler is a warning")


@dataclass(frozen=True)
class CConfig:
    """How the C target prints a design.

    ``discretization`` names an entry of :data:`dobc_sym.design.discrete.DISCRETIZATIONS`;
    ``comment_width`` wraps the comments in function bodies, ``flag_comment_width`` those of the
    return-flag code (which the template indents by four more columns); ``inline_limit`` is the
    longest expression printed inline; sympy.cse is tried on expressions of at most
    ``cse_tree_limit`` operations counted as a tree.
    """

    # the choices are shown, and checked by the command against the registry (its error
    # text, and main() returns 2 rather than argparse exiting)
    discretization: str = field(default=discrete.DEFAULT, metadata={"option": {
        "metavar": "{" + ",".join(discrete.CHOICES) + "}", "help": _discretization_help}})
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


@dataclass(frozen=True)
class FmuConfig(CConfig):
    """The FMU's options: the C target's (its sources are that C) and ``source_only``, which
    leaves the binary out."""

    source_only: bool = field(default=False, metadata={"option": {
        "action": "store_true", "help": _source_only_help}})


@dataclass(frozen=True)
class CasadiConfig:
    """The CasADi targets take no options."""


def option_names(cls) -> tuple[str, ...]:
    """The public options of the config class ``cls``, in field order."""
    return tuple(f.name for f in dataclasses.fields(cls) if "option" in f.metadata)


def option_fields(classes) -> dict[str, dict]:
    """Every public option of ``classes`` once, in order of first appearance: name -> its
    ``"option"`` metadata (the CLI's flags are built from these)."""
    out: dict[str, dict] = {}
    for cls in classes:
        for f in dataclasses.fields(cls):
            if "option" in f.metadata:
                out.setdefault(f.name, dict(f.metadata["option"]))
    return out


def _well_typed(value, hint) -> bool:
    """Whether ``value`` is of the field type ``hint`` (a bool is not an int here)."""
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


def build_config(cls, target: str, given=None, **options):
    """The config of ``target`` (an instance of ``cls``): ``given`` (a config of ``cls`` or of
    a base of it, e.g. a CConfig for the FMU) with ``options`` set; an option ``cls`` does not
    have, or a field of the wrong type, is a CodegenError naming it."""
    names = option_names(cls)
    for key in options:
        if key not in names:
            takes = ", ".join(names) or "no options"
            raise CodegenError(f"the {target} target takes {takes}, not {key!r}")
    if given is None:
        given = cls()
    elif not isinstance(given, cls):
        if not (dataclasses.is_dataclass(given) and issubclass(cls, type(given))):
            raise CodegenError(f"the {target} target takes a {cls.__name__}, not "
                               f"{type(given).__name__}")
        given = cls(**{f.name: getattr(given, f.name) for f in dataclasses.fields(given)})
    config = dataclasses.replace(given, **options)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        value = getattr(config, f.name)
        if not _well_typed(value, hints[f.name]):
            raise CodegenError(f"the {target} target's option {f.name} is a "
                               f"{hints[f.name].__name__}, not {value!r}")
    return config


__all__ = ["CConfig", "CasadiConfig", "FmuConfig", "build_config", "option_fields",
           "option_names"]
