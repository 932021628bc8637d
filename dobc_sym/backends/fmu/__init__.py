"""The observer and controller as an FMU: ``dobc-sym generate MODEL --target fmu``.

:func:`generate_files` returns ``{NAME.fmu: bytes}``: a zip (FMI 2.0, co-simulation) with

* ``modelDescription.xml`` (``templates/fmu/modelDescription.xml.j2``): the variables of
  :mod:`.variables`, named as in the model file: the measured states and the references as
  inputs, the control input and ``w_hat`` (also ``F_hat`` for a disturbance named ``F``) as
  outputs, every parameter and p0 as tunable
  parameters with the model's values, and ``status``, ``domain_warning``, ``step_warning``;
  without a [controller] the applied input is an input and the estimate the only signal
  output.  A vector model (#14) has the same with one variable per signal: each input by its
  name (``tau1``, ``tau2``), each estimate named after its disturbance (``d1_hat``,
  ``d2_hat``: the scalar's ``w_hat`` is the paper's one name, q of them need the model's,
  and a clash with a model name is an error, as for ``w_hat``), and P0's entries ``p0_11``,
  ``p0_12``, ... as parameters; the wrapper passes the C's arrays (:mod:`.variables`);
* ``sources/``: the C target's files (:func:`dobc_sym.backends.c.generate_files`, the same
  bytes as ``--target c``) and ``NAME_fmi2.c`` (``templates/fmu/NAME_fmi2.c.j2``), the FMI
  functions around ``NAME_dobc_step`` (``NAME_observer_update`` without a controller), listed
  in ``<SourceFiles>``;
* for an exosystem observer (#22, ``[disturbance_model]``) the same around the exosystem C
  (:mod:`dobc_sym.backends.c.exo`), with ξ̂ also output as ``xi_hat_1`` ... ``xi_hat_S``
  (:func:`.variables.xi_names`), read from the C's ``xi_hat`` argument;
* ``binaries/linux64/NAME.so`` (``darwin64``/``.dylib`` on a Mac): built here with the
  system C compiler against FMPy's FMI 2.0 headers, unless ``source_only``; where that is not
  possible (no compiler, no FMPy, a platform FMI 2.0 does not name) a
  :class:`~dobc_sym.errors.CodegenWarning` says why and the FMU has sources only.

The output is deterministic: the GUID is a UUID (version 5) of the SHA-256 of the sources and
the model description, the zip entries have a fixed order, time stamp and mode.  Nothing from a
path reaches the FMU (:mod:`dobc_sym.provenance`).
"""
from __future__ import annotations

import hashlib
import io
import math
import uuid
import warnings
import zipfile

from ... import __version__
from ...errors import CodegenWarning
from ...provenance import provenance
from ...templating import environment
from ..options import FmuConfig
from .. import c as c_target
from . import build
from .variables import HAT, SATURATION, W_HAT, structure, variables

#: the namespace of the GUIDs (a UUID of its own, so no other tool's names collide)
NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "urn:dobc-sym:fmu")

#: every zip entry's time stamp (the earliest a zip can hold) and Unix mode
ZIP_TIME = (1980, 1, 1, 0, 0, 0)
ZIP_MODE = 0o644


def template_env():
    """The Jinja2 environment of templates/fmu (:func:`dobc_sym.templating.environment`)."""
    return environment("fmu")


def _experiment(system) -> list[tuple[str, str]]:
    """DefaultExperiment from the model's [simulation] t_final and dt, where it gives them."""
    table = system.simulation or {}
    out = [("startTime", "0.0")]
    for key, attr in (("t_final", "stopTime"), ("dt", "stepSize")):
        value = table.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value) and value > 0:
            out.append((attr, repr(float(value))))
    return out if len(out) > 1 else []


#: the wrapper's macro prefix of each kind of Real (``VR_X_q1``, ``VR_P_a``, ...)
PREFIX = {"state": "X", "reference": "R", "input": "U", "estimate": "W", "parameter": "P",
          "exosystem": "XI"}


def _macro(v, vector: bool) -> str:
    """``VR_`` + this of a Real: the scalar FMU's ``U`` and ``W_HAT`` for its one input and
    estimate, else the kind's prefix and the model's name (a vector model's ``U_tau1``,
    ``W_d1`` for d1_hat, a scalar's ``W_F`` for F_hat: no two alike, as the names within a
    kind are distinct)."""
    if not vector and (v.role == "input" or v.role == "estimate" and v.name == W_HAT):
        return "U" if v.role == "input" else "W_HAT"
    name = v.name[:-len(HAT)] if v.role == "estimate" and v.name.endswith(HAT) else v.name
    return f"{PREFIX[v.role]}_{name}"


def _sample_code(reals: list[dict], vector: bool, has_ctrl: bool) -> dict:
    """What sample() in NAME_fmi2.c.j2 differs in: the C arguments of u and w_hat (a scalar's
    address, a vector's array), the outputs it stores and the inputs it holds for the next
    interval (no controller: the applied input)."""
    def ref(kind, k):
        return kind if not vector else f"{kind}[{k}]"

    inputs = [v for v in reals if v["role"] == "input"]
    estimates = [v for v in reals if v["role"] == "estimate"]
    stores = [(v["macro"], ref("u", k)) for k, v in enumerate(inputs) if has_ctrl]
    stores += [(v["macro"], ref("w_hat", k)) for k, v in enumerate(estimates)]
    stores += [(v["macro"], f"xi_hat[{i}]")
               for i, v in enumerate(v for v in reals if v["role"] == "exosystem")]
    holds = [] if has_ctrl else [(ref("u_held", k), v["macro"]) for k, v in enumerate(inputs)]
    return {
        "vector": vector, "stores": stores, "holds": holds,
        "u_arg": "u" if vector else "&u", "w_arg": "w_hat" if vector else "&w_hat",
        "exosystem": any(v["role"] == "exosystem" for v in reals),
    }


def _method(design) -> str:
    """The observer's one-line name in the FMU's description."""
    if design.exosystem is None:
        return "Nonlinear disturbance observer (Chen and Guo 2004)"
    return (f"Exosystem disturbance observer (Chen 2004; "
            f"{', '.join(m.kind for m in design.exosystem.exo.models)})")


def _context(design, discretization: str) -> dict:
    system = design.system
    name = system.name
    vector = system.is_vector
    rows = variables(design)
    origin = provenance(system)
    has_ctrl = design.control is not None
    reals = [{**v.__dict__, "macro": _macro(v, vector)} for v in rows if v.type == "Real"]
    refs = [v for v in reals if v["role"] == "reference"]
    by_name = {v.name: v for v in rows}
    sha = f", model file SHA-256 {origin.sha256}" if origin.sha256 else ""
    return {
        "name": name, "version": __version__, "source": origin.text,
        "source_sha256": origin.sha256, "discretization": discretization,
        "has_control": has_ctrl, "variables": rows, "reals": reals,
        "params": [v for v in reals if v["causality"] == "parameter"],
        "outputs": [v for v in rows if v.causality == "output"],
        "refs_arg": f"&d->real[VR_{refs[0]['macro']}]" if refs else "NULL",
        "status_vr": by_name["status"].vr,
        "domain_vr": by_name["domain_warning"].vr, "step_vr": by_name["step_warning"].vr,
        "sat_vr": by_name[SATURATION].vr if SATURATION in by_name else None,
        "structure": structure(rows), "experiment": _experiment(system),
        "sources": [f"{name}_dobc.c", f"{name}_fmi2.c"],
        "step_function": f"{name}_dobc_step" if has_ctrl else f"{name}_observer_update",
        "description": (f"{_method(design)}"
                        f"{' and DOBC law' if has_ctrl else ''} of the model {name}, from "
                        f"{origin.text}{sha}; discretization {discretization}; one "
                        f"communication point is one sample"),
        **_sample_code(reals, vector, has_ctrl),
    }


#: the FMU's own (template, output) pairs, the output a format of the model's name (the
#: sources are the C target's files and the wrapper)
OUTPUTS = (("modelDescription.xml.j2", "modelDescription.xml"),
           ("NAME_fmi2.c.j2", "{name}_fmi2.c"))


def _render(ctx: dict, guid: str) -> dict[str, str]:
    """The files of :data:`OUTPUTS` with the GUID ``guid``, by output name."""
    env = template_env()
    ctx = {**ctx, "guid": guid}
    return {out.format(name=ctx["name"]): env.get_template(template).render(**ctx)
            for template, out in OUTPUTS}


def guid_of(texts: dict[str, str]) -> str:
    """``{UUID}``: version 5 in :data:`NAMESPACE` of the SHA-256 of ``texts`` (names and
    contents, in name order)."""
    digest = hashlib.sha256()
    for key in sorted(texts):
        for part in (key, texts[key]):
            data = part.encode("utf-8")
            digest.update(len(data).to_bytes(8, "big") + data)
    return "{" + str(uuid.uuid5(NAMESPACE, digest.hexdigest())) + "}"


def archive(entries: dict[str, bytes]) -> bytes:
    """The zip of ``entries`` in their order, each with :data:`ZIP_TIME` and :data:`ZIP_MODE`:
    the same entries give the same bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in entries.items():
            info = zipfile.ZipInfo(name, date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = ZIP_MODE << 16
            zf.writestr(info, data, compresslevel=9)
    return buf.getvalue()


def generate_files(design, discretization: str = c_target.DEFAULT_DISCRETIZATION, *,
                   source_only: bool = False, config: FmuConfig | None = None
                   ) -> dict[str, bytes]:
    """The FMU target: ``{NAME.fmu: bytes}`` for ``design`` (see the module's text).

    ``discretization`` is the C target's (how the observer advances between samples);
    ``source_only`` leaves the binary out; ``config`` gives both and the C target's printing
    options at once (it then wins).  Without ``source_only``, a binary that cannot be built
    here (:func:`.build.missing`) is a CodegenWarning and the FMU has sources only; a compiler
    that fails is a CodegenError.  Nothing is written here.
    """
    if config is None:
        config = FmuConfig(discretization=discretization, source_only=source_only)
    discretization, source_only = config.discretization, config.source_only
    csources = c_target.generate_files(design, config=config)
    name = design.system.name
    ctx = _context(design, discretization)
    guid = guid_of({**csources, **_render(ctx, "")})
    own = _render(ctx, guid)
    xml, wrapper = own["modelDescription.xml"], own[f"{name}_fmi2.c"]
    sources = {f"{name}_dobc.h": csources[f"{name}_dobc.h"],
               f"{name}_dobc.c": csources[f"{name}_dobc.c"], f"{name}_fmi2.c": wrapper}
    entries = {"modelDescription.xml": xml.encode("utf-8"),
               **{f"sources/{k}": v.encode("utf-8") for k, v in sources.items()},
               "sources/README.md": csources["README.md"].encode("utf-8")}
    if not source_only:
        why = build.missing()
        if why is None:
            folder, suffix = build.fmi_platform()
            entries[f"binaries/{folder}/{name}{suffix}"] = build.build(sources, name)
        else:
            warnings.warn(f"{why}: {name}.fmu has sources only (an importing tool can build "
                          f"them; --source-only says so without this warning)", CodegenWarning,
                          stacklevel=2)
    return {f"{name}.fmu": archive(entries)}


#: the backend protocol's entry point (:mod:`dobc_sym.backends.base`)
files = generate_files

__all__ = ["NAMESPACE", "archive", "files", "generate_files", "guid_of", "template_env"]
