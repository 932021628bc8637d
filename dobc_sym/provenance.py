"""Where a design came from, as generated files and documents may print it.

Nothing from a file *path* reaches a generated file: a file names its model by the base name of
the model file, every character outside a small safe set escaped (:func:`safe_text`), and by the
SHA-256 of the bytes the model was parsed from (``ControlAffineSystem.source_sha256``, kept by
the loader; the file is not read again).  So the same model gives the same files whichever folder
or path it was given from, and no folder name (``*/``, a newline, quotes, ``{{``, ``<script>``)
can end a comment, a string or a code span.
"""
from __future__ import annotations

import os
import string
import time
from dataclasses import dataclass

from .errors import OutputError

#: characters printed as they are; every other one is escaped
SAFE = frozenset(string.ascii_letters + string.digits + "._-")


def source_date_epoch() -> int | None:
    """``SOURCE_DATE_EPOCH`` as an integer timestamp, or None when unset (reproducible builds).

    Checked once, by the command before anything imports scipy: numpy's f2py reads the variable
    when it is imported and fails with an OverflowError/ValueError on one it cannot use, so a
    bad value must be refused (one line, exit 2) before that, not only where a report prints it.
    """
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is None:
        return None
    try:
        t = int(epoch)
    except ValueError:
        raise OutputError(f"SOURCE_DATE_EPOCH must be an integer, not {epoch!r}") from None
    try:
        time.gmtime(t)
    except (OverflowError, OSError, ValueError):   # past what the C library's dates hold
        raise OutputError(f"SOURCE_DATE_EPOCH {epoch} is not a date this system can print "
                          "(seconds since 1970, within the year 9999)") from None
    return t


def safe_text(text: str) -> str:
    """``text`` with every character outside :data:`SAFE` percent-escaped: each byte of its
    UTF-8 encoding as ``%XX`` (``%`` itself is ``%25``, so the escape is unambiguous).

    The result holds only ASCII letters, digits, ``.``, ``_``, ``-`` and ``%``: it cannot end
    or open a C comment or string, a Markdown code span or table cell, a JSON string, HTML or a
    Jinja expression.  (TeX gives ``_`` and ``%`` meanings of their own: a TeX writer escapes
    them after this.)
    """
    out = []
    for ch in str(text):
        if ch in SAFE:
            out.append(ch)
        else:
            out.extend(f"%{b:02X}" for b in ch.encode("utf-8", "surrogatepass"))
    return "".join(out)


@dataclass(frozen=True)
class Provenance:
    """The model a design was made from, printable anywhere."""

    file: str | None        # the escaped base name of the model file; None: not from a file
    sha256: str | None      # SHA-256 (hex) of the bytes the model was parsed from

    @property
    def text(self) -> str:
        """``duffing.toml`` or ``the Python API`` (plain text; safe in C comments and docs)."""
        return self.file if self.file is not None else "the Python API"


def provenance(system) -> Provenance:
    """The :class:`Provenance` of a ``ControlAffineSystem``: its source's base name (escaped)
    and the SHA-256 it carries; the source path itself is never returned."""
    src = getattr(system, "source", None)
    digest = getattr(system, "source_sha256", None)
    if digest is not None and not (isinstance(digest, str) and len(digest) == 64
                                   and all(c in string.hexdigits for c in digest)):
        digest = None   # not a digest: print nothing rather than something unchecked
    name = safe_text(os.path.basename(os.fsdecode(src))) if src else None
    return Provenance(name or None, digest.lower() if digest else None)


__all__ = ["SAFE", "Provenance", "provenance", "safe_text"]
