"""CasADi backend: the files of ``--target casadi`` and ``--target casadi-c``.

:func:`generate_files` returns the files of ``--target casadi`` (``NAME_<function>.casadi`` from
``Function.save`` and ``NAME_params.json``) or ``--target casadi-c`` (CasADi's own generated C,
one ``NAME_casadi.c``/``.h`` pair, and ``NAME_params.json``) as a dict name -> bytes; the caller
writes them.
"""
from __future__ import annotations

import json
import os
import tempfile
from typing import Any, Mapping

import casadi as ca

from ..casadi_design import closed_loop_mismatch, has_controller, require_design, to_casadi
from ..errors import ModelError
from ..symbolic.internal import design_spellings

#: the targets of :func:`generate_files`
TARGETS = ("casadi", "casadi-c")


# --------------------------------------------------------------------------- files

def params_json(design, functions: Mapping[str, ca.Function] | None = None) -> dict:
    """What NAME_params.json holds: the parameter vector's names, order and default values,
    and the signature of each Function.  The observer gain's entries are named as every
    target prints them (:func:`~dobc_sym.symbolic.internal.design_spellings`: ``p0__`` in a
    model whose parameters are ``p0`` and ``p0_``), so no two names are the same."""
    require_design(design)
    sys_ = design.system
    printed = design_spellings(design)
    names = [printed.get(s, s.name) for s in design.param_symbols]
    values = design.default_params()
    doc: dict[str, Any] = {
        "model": design.name,
        "params": names,
        "default_params": values,
        "states": [s.name for s in sys_.states],
    }
    if sys_.is_vector:     # the sizes of u, w, z and w_hat; a scalar model's file is as before
        doc["inputs"] = [s.name for s in sys_.inputs]
        doc["disturbances"] = [s.name for s in sys_.disturbances]
    else:
        doc["input"] = sys_.input.name
        doc["disturbance"] = sys_.disturbance.name
    doc["references"] = [s.name for s in sys_.references]
    if functions is not None:
        doc["functions"] = {
            key: {"name": fn.name(),
                  "inputs": [{"name": fn.name_in(i), "size": fn.size1_in(i)}
                             for i in range(fn.n_in())],
                  "outputs": [{"name": fn.name_out(i), "size": fn.size1_out(i)}
                              for i in range(fn.n_out())]}
            for key, fn in functions.items()}
    return doc


def generate_files(design, target: str = "casadi", *, config=None) -> dict[str, bytes]:
    """The files of ``--target casadi`` or ``--target casadi-c`` as {file name: content}.

    "casadi": NAME_<function>.casadi (``casadi.Function.save``; ``casadi.Function.load`` reads
    it without dobc-sym) for each Function, and NAME_params.json; a model with parameter
    ranges also gets ``closed_loop_mismatch`` (the true plant's ``plant_params`` apart, #23).
    "casadi-c": NAME_casadi.c and NAME_casadi.h from ``casadi.CodeGenerator`` (with_header)
    holding every Function (C names NAME_<function>), and NAME_params.json.
    Nothing is written to the user's folders: the caller writes the dict.  ``config`` (a
    :class:`~dobc_sym.backends.options.CasadiConfig`) has no fields: these targets take no
    options.
    """
    if target not in TARGETS:
        raise ModelError(f"unknown target {target!r} (known: {', '.join(TARGETS)})")
    require_design(design)
    functions = to_casadi(design)
    if design.system.parameter_ranges and has_controller(design):    # an uncertain plant (#23)
        functions["closed_loop_mismatch"] = closed_loop_mismatch(design)
    name = design.name
    files: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(prefix="dobc-sym-casadi-") as tmp:
        if target == "casadi":
            for key, fn in functions.items():
                path = os.path.join(tmp, f"{name}_{key}.casadi")
                fn.save(path)
                with open(path, "rb") as fh:
                    files[f"{name}_{key}.casadi"] = fh.read()
        else:
            stem = f"{name}_casadi"
            cg = ca.CodeGenerator(f"{stem}.c", {"with_header": True})
            for fn in functions.values():
                cg.add(fn)
            cg.generate(tmp + os.sep)
            for ext in (".c", ".h"):
                with open(os.path.join(tmp, stem + ext), "rb") as fh:
                    files[stem + ext] = fh.read()
    doc = params_json(design, functions)
    files[f"{name}_params.json"] = (json.dumps(doc, indent=2) + "\n").encode("utf-8")
    return files


#: the backend protocol's entry point (:mod:`dobc_sym.backends.base`)
files = generate_files

__all__ = ["TARGETS", "files", "generate_files", "params_json"]
