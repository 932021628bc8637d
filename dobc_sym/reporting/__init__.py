"""The design as a document: Markdown, LaTeX or one offline HTML page (``dobc-sym report``), and
the notebook display of a Derivation and a ControlAffineSystem (:mod:`.display`).

* :mod:`.document` — what a report says (format-independent);
* :mod:`.math` — formulas: sympy's LaTeX and MathML (presentation) printers;
* :mod:`.escape` — every other string, escaped for the format;
* :mod:`.render` — the Jinja templates of templates/report/.

A report depends on the model's content, the options and the date only (never on the path the
model was read from: it names the file's base name and SHA-256).  ``SOURCE_DATE_EPOCH`` fixes the
date, as reproducible-build tools do.

The package is ``reporting``, not ``report``: a submodule dobc_sym.report, once imported, would
replace the public function ``dobc_sym.report`` by itself.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import OutputError
from ..output import MARKER, check_files, write_files
from ..ownership import inputs, read_marker
from ..provenance import provenance
from . import document, render
from .math import SIZE_LIMIT, printer_for
from .render import FORMATS


def format_of(path: str | os.PathLike) -> str:
    """The format a report path asks for, by its ending (.md, .tex, .html)."""
    suffix = Path(path).suffix.lower().lstrip(".")
    fmt = {"htm": "html", "markdown": "md"}.get(suffix, suffix)
    if fmt not in FORMATS:
        raise OutputError(f"cannot write the report {path}: the name must end in "
                          + ", ".join(f".{k}" for k in FORMATS))
    return fmt


def check_code(folder, system=None) -> None:
    """Raise OutputError unless ``folder`` (``--code``) is a folder whose files can be listed
    and, given the ``system`` the report is of, a folder dobc-sym generated from that model:
    its marker's ``model_sha256`` is the model file's SHA-256 (for a model built in Python,
    which has none, the marker's model name is the design's).  A report must not list another
    model's code as its design's."""
    if folder is None:
        return
    document.code_listing(folder)
    if system is None:
        return
    marker = read_marker(Path(folder) / MARKER)
    if marker is None:
        raise OutputError(f"--code {folder}: not a folder dobc-sym generated (it has no "
                          f"{MARKER} of dobc-sym's), so its code cannot be told to be this "
                          "design's")
    origin = provenance(system)
    have, want = marker.get("model_sha256"), origin.sha256
    name = origin.file or system.name
    if have is not None and want is not None:
        same = str(have).lower() == want
    else:
        same = have is None and want is None and marker.get("model") == name
    if not same:
        raise OutputError(f"--code {folder} was generated from the model "
                          f"{marker.get('model')!s} (SHA-256 {have}), not from {name} "
                          f"(SHA-256 {want}): generate it again from this model, or give "
                          "the folder generated from it")


def report_files(design, fmt: str, *, simulation: bool = True, code=None,
                 name: str | None = None, limit: int = SIZE_LIMIT) -> dict[str, bytes]:
    """{file name: bytes} of the report of ``design`` in ``fmt`` ("md", "tex", "html"): the
    report as ``name`` (default ``NAME-report.EXT``) and, beside a .md or .tex with a figure,
    the figure's PNG (the HTML page embeds it)."""
    if fmt not in FORMATS:
        raise OutputError(f"unknown report format {fmt!r} (known: {', '.join(FORMATS)})")
    check_code(code, design.system)
    from .. import __version__
    doc = document.build(design, version=__version__, simulation=simulation, code=code,
                         limit=limit)
    printer = printer_for(design, doc.subexpressions)
    return render.files(doc, fmt, printer, name or f"{design.name}-report.{fmt}")


def report(design, path_or_format: str | os.PathLike, *, simulation: bool = True, code=None,
           limit: int = SIZE_LIMIT) -> str | Path:
    """The report of ``design``: for a format name ("md", "tex", "html") its text is returned
    (a .md or .tex names its figure ``NAME-figure.png``, which :func:`report_files` returns);
    for a path ending in .md, .tex or .html it is written there (with the figure beside a
    .md or .tex), atomically, and the path of the report is returned.  No file written may be
    the model file or one of the files of ``code``.

    ``simulation=False`` skips the [simulation] table (no figure, no summary); ``code`` is a
    folder dobc-sym generated from this design's model (see :func:`check_code`), whose files
    are listed with their SHA-256.
    """
    if isinstance(path_or_format, str) and path_or_format in FORMATS:
        files = report_files(design, path_or_format, simulation=simulation, code=code,
                             limit=limit)
        return next(iter(files.values())).decode("utf-8")
    path = Path(path_or_format)
    fmt = format_of(path)
    read = inputs(design.system, code)
    named = check_files({"report": path}, inputs=read)
    files = report_files(design, fmt, simulation=simulation, code=code, name=path.name,
                         limit=limit)
    beside = tuple(path.with_name(n) for n in files if n != path.name)   # the figure
    write_files({path.with_name(n): data for n, data in files.items()}, inputs=read,
                unnamed=beside, kinds=named)
    return path


__all__ = ["FORMATS", "check_code", "format_of", "report", "report_files"]
