"""The backend protocol and the registry that the command and the Python API dispatch through.

A backend turns a :class:`~dobc_sym.design.derivation.Derivation` and its options into files:
``{file name: bytes}``, nothing written (the caller writes them atomically, see
:mod:`dobc_sym.output`).  Each backend module has a function ``files(design, **options)``
returning that dict; its registry entry names the module, the options it takes and any options
fixed by the target (the casadi and casadi-c targets are one module with two forms).

Adding a backend is one new entry in :data:`BACKENDS` and its module.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import CodegenError
from ..output import write_directory
from ..ownership import inputs
from ..provenance import provenance


@dataclass(frozen=True)
class Backend:
    """One ``--target``: what it writes, where its code is, which options it takes."""

    name: str
    summary: str                                     # one line, for --help and the docs
    module: str                                      # imported on first use (see below)
    options: tuple[str, ...] = ()                    # names of the options it accepts
    fixed: Mapping[str, Any] = field(default_factory=dict)   # options set by the target
    vectors: bool = False                            # takes vector models (#14)

    def files(self, design, **options) -> dict[str, bytes]:
        """The files of this target for ``design``, as bytes."""
        for key in options:
            if key not in self.options:
                takes = ", ".join(self.options) or "no options"
                raise CodegenError(f"the {self.name} target takes {takes}, not {key!r}")
        # imported here on purpose: `dobc-sym derive` must not pay for CasADi and Jinja
        module = importlib.import_module(self.module)
        out = module.files(design, **self.fixed, **options)
        return {name: data.encode("utf-8") if isinstance(data, str) else data
                for name, data in out.items()}


#: every target, by its ``--target`` name
BACKENDS: Mapping[str, Backend] = {b.name: b for b in (
    Backend("c", "dobc-sym's own C", "dobc_sym.backends.c", options=("discretization",),
            vectors=True),
    Backend("casadi", "saved CasADi Functions", "dobc_sym.backends.casadi",
            fixed={"target": "casadi"}, vectors=True),
    Backend("casadi-c", "CasADi's generated C", "dobc_sym.backends.casadi",
            fixed={"target": "casadi-c"}, vectors=True),
    Backend("fmu", "an FMI 2.0 co-simulation FMU of the C (NAME.fmu, with a binary built here "
            "unless --source-only)", "dobc_sym.backends.fmu",
            options=("discretization", "source_only"), vectors=True),
)}


def generate(design, target: str, out=None, *, force: bool = False,
             **options) -> dict[str, bytes]:
    """The files of ``target`` ("c", "casadi", "casadi-c", "fmu") for ``design`` as {name: bytes};
    with ``out`` (a folder), also written there atomically, as ``dobc-sym generate --out`` does
    (an earlier dobc-sym output is replaced whole; a folder with other files needs ``force``,
    and no file dobc-sym did not write nor the model file is ever replaced).
    ``options`` are the target's (``discretization=`` for "c" and "fmu", ``source_only=`` for
    "fmu")."""
    files = backend(target).files(design, **options)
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


__all__ = ["BACKENDS", "Backend", "backend", "generate"]
