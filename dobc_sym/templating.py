"""The one Jinja2 environment of every generated text (the C target, the FMU, the report).

Templates live in ``templates/<folder>/`` of the source tree and in the installed package
``dobc_sym.templates``; the package's copy wins.  One environment per (folder, escaping) is
built once and cached: a second file of the same kind reuses its parsed templates.
``StrictUndefined``: a missing name is an error, never a blank; ``keep_trailing_newline`` and
the block trimming make a template's text the file's text.
"""
from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path
from typing import Callable
from xml.sax.saxutils import escape

import jinja2

#: the source tree's templates/ (used where dobc_sym.templates is not installed)
SOURCE = Path(__file__).resolve().parents[1] / "templates"


def _read(folder: str, name: str) -> str | None:
    """The text of ``templates/<folder>/<name>``: the installed package's, else the source
    tree's; None when neither has it."""
    try:
        node = resources.files("dobc_sym.templates").joinpath(folder).joinpath(name)
        if node.is_file():
            return node.read_text(encoding="utf-8")
    except (ImportError, OSError, TypeError, ValueError):
        pass
    path = SOURCE / folder / name
    return path.read_text(encoding="utf-8") if path.is_file() else None


def xml_attribute(text) -> str:
    """``text`` escaped for an XML attribute value in double quotes (the filter ``x``)."""
    return escape(str(text), {'"': "&quot;"})


@functools.lru_cache(maxsize=None)
def environment(folder: str, autoescape: bool = False,
                finalize: Callable | None = None) -> jinja2.Environment:
    """The cached environment of ``templates/<folder>`` (``autoescape``: HTML; ``finalize``:
    the escaping of every ``{{ … }}``, as the report's LaTeX and Markdown use)."""
    env = jinja2.Environment(loader=jinja2.FunctionLoader(functools.partial(_read, folder)),
                             trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                             autoescape=autoescape, finalize=finalize)
    env.filters["x"] = xml_attribute
    return env


__all__ = ["environment", "xml_attribute"]
