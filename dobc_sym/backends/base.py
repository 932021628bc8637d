"""The backend protocol and the registry that the command and the Python API dispatch through.

A backend turns a :class:`~dobc_sym.design.derivation.Derivation` and its options into files:
``{file name: bytes}``, nothing written (the caller writes them atomically, see
:mod:`dobc_sym.output`).  Each backend module has a function ``files(design, *, config, **fixed)``
returning that dict; its registry entry names the module, the frozen dataclass of its options
(:mod:`.options`, from which ``generate``'s keywords and the CLI's flags come) and any
arguments fixed by the target (the casadi and casadi-c targets are one module with two forms).

Adding a backend is one new entry in :data:`BACKENDS` and its module.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import CodegenError
from .options import (CasadiConfig, CConfig, FmuConfig, build_config, option_fields,
                      option_names)
from ..output import write_directory
from ..ownership import inputs
from ..provenance import provenance


@dataclass(frozen=True)
class Backend:
    """One ``--target``: what it writes, where its code is, the dataclass of its options."""

    name: str
    summary: str                                     # one line, for --help and the docs
    module: str                                      # imported on first use (see below)
    config: type = CasadiConfig                      # its options (:mod:`.options`)
    fixed: Mapping[str, Any] = field(default_factory=dict)   # arguments set by the target

    @property
    def options(self) -> tuple[str, ...]:
        """The names of its public options (keywords of ``generate``, flags of the CLI)."""
        return option_names(self.config)

    def make_config(self, config=None, **options):
        """Its config: ``config`` (or the defaults) with ``options`` set, type-checked."""
        return build_config(self.config, self.name, config, **options)

    def files(self, design, config=None, **options) -> dict[str, bytes]:
        """The files of this target for ``design``, as bytes."""
        cfg = self.make_config(config, **options)
        # imported here on purpose: `dobc-sym derive` must not pay for CasADi and Jinja
        module = importlib.import_module(self.module)
        out = module.files(design, config=cfg, **self.fixed)
        return {name: data.encode("utf-8") if isinstance(data, str) else data
                for name, data in out.items()}


#: every target, by its ``--target`` name
BACKENDS: Mapping[str, Backend] = {b.name: b for b in (
    Backend("c", "dobc-sym's own C", "dobc_sym.backends.c", CConfig),
    Backend("casadi", "saved CasADi Functions", "dobc_sym.backends.casadi",
            fixed={"target": "casadi"}),
    Backend("casadi-c", "CasADi's generated C", "dobc_sym.backends.casadi",
            fixed={"target": "casadi-c"}),
    Backend("fmu", "an FMI 2.0 co-simulation FMU of the C (NAME.fmu, with a binary built here "
            "unless --source-only)", "dobc_sym.backends.fmu", FmuConfig),
)}


def options() -> dict[str, dict]:
    """Every target's public option once, name -> its argparse settings and help (a function
    of the targets taking it): what ``dobc-sym generate``'s flags are built from."""
    return option_fields(b.config for b in BACKENDS.values())


def generate(design, target: str, out=None, *, force: bool = False, config=None,
             **options) -> dict[str, bytes]:
    """The files of ``target`` ("c", "casadi", "casadi-c", "fmu") for ``design`` as {name: bytes};
    with ``out`` (a folder), also written there atomically, as ``dobc-sym generate --out`` does
    (an earlier dobc-sym output is replaced whole; a folder with other files needs ``force``,
    and no file dobc-sym did not write nor the model file is ever replaced).
    ``options`` are the target's (``discretization=`` for "c" and "fmu", ``source_only=`` for
    "fmu"); ``config`` gives them all at once (a :class:`~.options.CConfig` for "c", an
    :class:`~.options.FmuConfig` or a CConfig for "fmu"), ``options`` then set some of its
    fields.  An unknown or ill-typed option is a CodegenError naming it."""
    files = backend(target).files(design, config, **options)
    if out is not None:
        from ..version import __version__

        origin = provenance(design.system)
        meta = {"model": origin.file or design.name, "model_sha256": origin.sha256,
                "target": target, "version": __version__}
        write_directory(out, files, force=force, meta=meta, inputs=inputs(design.system))
    return files


def backend(name: str) -> Backend:
    """The registry entry of target ``name``; a CodegenError naming the known ones otherwise."""
    try:
        return BACKENDS[name]
    except (KeyError, TypeError):
        raise CodegenError(f"unknown target {name!r} (known: {', '.join(BACKENDS)})") from None


__all__ = ["BACKENDS", "Backend", "backend", "generate", "options"]
