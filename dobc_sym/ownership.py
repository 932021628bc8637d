"""Which files an output may replace: the files dobc-sym wrote into a generated folder (its
marker ``.dobc-sym.json`` records each one's SHA-256), a named file only when it is dobc-sym's
earlier output of its kind, and never a file a command reads.

:mod:`dobc_sym.output` asks these questions here before it writes anything:

* :func:`ownership` — which files of a folder are dobc-sym's: listed in the marker's ``sha256``
  with their content unchanged.  Anything else (a user's file, a generated file the user edited,
  a file a hand-made or older marker lists without a matching hash) is the user's.  Trusting the
  marker's list alone would let an edited or forged marker make dobc-sym delete or overwrite
  files it never wrote; checking the content makes the marker a claim that is verified.
* :func:`refuse_unowned` — may a file the user did not name (the figure beside a report) be
  replaced: only when missing, holding the very bytes to be written, or a PNG dobc-sym wrote
  (its ``Software`` text chunk is :data:`FIGURE_SOFTWARE`, which :func:`dobc_sym.plot.figure_png`
  writes into every figure).
* :func:`refuse_foreign` — may a file the user named (``--csv``, ``--json``, ``--plot``,
  ``--runs-csv``, ``report -o``, a saved design) be replaced: only when missing or an output of
  the same kind dobc-sym wrote, told by its content, never by its name (:data:`KINDS`: a CSV's
  header, a JSON's keys, a figure's mark, a report's line naming dobc-sym), so that a command
  re-run over its own output replaces it and never a user's file of that name.
* :func:`refuse_inputs` — is an output one of the command's inputs (:func:`inputs`): the same
  real path or the same file (device and inode, so a hard link is caught too).
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

from .errors import OutputError


def sha256_of(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _file_sha256(path: Path) -> str | None:
    """The SHA-256 of the regular file ``path`` (not followed if a symlink); None otherwise."""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
        digest = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
        return digest.hexdigest()
    except OSError:
        return None


@dataclass(frozen=True)
class Ownership:
    """What a folder holds, as dobc-sym judges it."""

    marker: dict | None = None                         # its marker, when it is dobc-sym's
    owned: dict = field(default_factory=dict)          # name -> SHA-256: dobc-sym's, unchanged
    foreign: dict = field(default_factory=dict)        # name -> why it is not dobc-sym's

    def describe(self, limit: int = 3) -> str:
        """``a.c (changed since dobc-sym wrote it), notes.txt, …`` for an error message."""
        names = sorted(self.foreign)
        shown = [n if self.foreign[n] == _NOT_WRITTEN else f"{n} ({self.foreign[n]})"
                 for n in names[:limit]]
        return ", ".join(shown) + (f" and {len(names) - limit} more" if len(names) > limit
                                   else "")


_NOT_WRITTEN = "dobc-sym did not write it"
_CHANGED = "changed since dobc-sym wrote it"
_NO_HASH = "its marker records no SHA-256 for it, as an older dobc-sym's did"


def read_marker(path: Path) -> dict | None:
    """The marker at ``path`` if it is one of dobc-sym's (``written_by`` and a list of
    ``files``, plain names), else None."""
    try:
        marker = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (isinstance(marker, dict) and marker.get("written_by") == "dobc-sym"
            and isinstance(marker.get("files"), list)
            and all(isinstance(n, str) and _plain(n) for n in marker["files"])):
        return None
    hashes = marker.get("sha256")
    if hashes is not None and not (isinstance(hashes, dict) and all(
            isinstance(k, str) and _plain(k) and isinstance(v, str) for k, v in hashes.items())):
        return None
    return marker


def _plain(name: str) -> bool:
    return bool(name) and name not in (".", "..") and "/" not in name and "\0" not in name


def ownership(real: Path, marker_name: str) -> Ownership:
    """Which entries of the folder ``real`` are dobc-sym's (:class:`Ownership`); the marker
    itself is foreign when it is not a marker of dobc-sym's."""
    try:
        present = sorted(os.listdir(real))
    except OSError:
        return Ownership()
    marker = read_marker(real / marker_name) if marker_name in present else None
    hashes = (marker or {}).get("sha256") or {}
    owned, foreign = {}, {}
    for name in present:
        if name == marker_name:
            if marker is None:
                foreign[name] = "it is not a marker of dobc-sym's"
            continue
        digest = _file_sha256(real / name) if name in hashes else None
        if digest is not None and digest == hashes[name]:
            owned[name] = digest
        elif name in hashes:
            foreign[name] = _CHANGED
        elif marker is not None and "sha256" not in marker and name in marker["files"]:
            foreign[name] = _NO_HASH
        else:
            foreign[name] = _NOT_WRITTEN
    return Ownership(marker, owned, foreign)


def changed(real: Path, marker_name: str) -> tuple[str, ...]:
    """The files of the folder ``real`` whose marker records a SHA-256 their content no longer
    has: generated by dobc-sym and edited since, by name."""
    return tuple(sorted(n for n, why in ownership(real, marker_name).foreign.items()
                        if why == _CHANGED))


# --------------------------------------------------------------------------- unnamed files

#: the ``Software`` text chunk of every PNG dobc-sym writes: how a later run recognises it
FIGURE_SOFTWARE = "dobc-sym"
_PNG = b"\x89PNG\r\n\x1a\n"
_TEXT = b"Software\0" + FIGURE_SOFTWARE.encode("ascii")


def _png_is_ours(data: bytes) -> bool:
    """True when ``data`` is a PNG whose chunks before the image data hold dobc-sym's
    ``tEXt`` chunk ``Software`` = :data:`FIGURE_SOFTWARE`."""
    if not data.startswith(_PNG):
        return False
    at = len(_PNG)
    while at + 8 <= len(data):
        size, kind = int.from_bytes(data[at:at + 4], "big"), data[at + 4:at + 8]
        if kind == b"tEXt" and data[at + 8:at + 8 + size] == _TEXT:
            return True
        if kind in (b"IDAT", b"IEND"):
            return False
        at += 12 + size
    return False


def replaceable(path, content: bytes) -> bool:
    """May ``path``, a file the user did not name, be replaced by ``content``: it is missing,
    holds ``content`` already, or is a figure dobc-sym wrote (:func:`_png_is_ours`)."""
    try:
        if not os.path.lexists(path):
            return True
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return False
        with open(path, "rb") as fh:
            data = fh.read(len(content) + 1)
    except OSError:
        return False
    return data == content or _png_is_ours(data)


def refuse_unowned(files: Mapping) -> None:
    """Raise OutputError when one of ``files`` ({path: content}, files the command writes
    beside the one the user named) holds something dobc-sym did not write."""
    for path, content in files.items():
        if not replaceable(path, content):
            raise OutputError(f"cannot write {path}: a file of that name is there and "
                              f"{_NOT_WRITTEN}; move it away or choose another folder")


# --------------------------------------------------------------------------- named files

_PART = 1 << 16       # a file's first and last bytes tell its kind (a header, a figure's metadata)
_WHOLE = 1 << 26      # a JSON output is parsed whole up to this size (64 MiB)


@dataclass(frozen=True)
class _Parts:
    """What a regular file's kind is told by: its first and last :data:`_PART` bytes and, for
    the JSON outputs, the whole text (None when larger than :data:`_WHOLE`)."""

    head: bytes
    tail: bytes
    whole: bytes | None


def _parts(path) -> _Parts | None:
    """The :class:`_Parts` of the file ``path`` (a symlink followed: outputs are written
    through it); None when it is not a regular file (opened without blocking: a FIFO named as
    an output must not hang the command) or cannot be read."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return None
    try:
        with os.fdopen(fd, "rb") as fh:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                return None
            size = st.st_size
            if size <= _WHOLE:
                whole = fh.read()
                return _Parts(whole[:_PART], whole[-_PART:], whole)
            head = fh.read(_PART)
            fh.seek(size - _PART)
            return _Parts(head, fh.read(), None)
    except OSError:
        return None


def _header(parts: _Parts) -> list[str]:
    """The cells of a CSV's first line (an empty list when there is no complete line)."""
    line, newline, _ = parts.head.partition(b"\n")
    try:
        return line.decode("utf-8").split(",") if newline else []
    except UnicodeDecodeError:
        return []


def _json(parts: _Parts) -> dict:
    """The JSON object the file holds, or {} when it holds none."""
    try:
        value = json.loads(parts.whole) if parts.whole is not None else None
    except (ValueError, UnicodeDecodeError):
        return {}
    return value if isinstance(value, dict) else {}


def _samples(parts: _Parts) -> bool:
    """simulate --csv: the time (``t``, or ``t_`` ... beside a disturbance named t), the
    disturbances, then each signal of the run with the observer (``x1_dobc``, ...) followed by
    the same signals of the baseline run (``x1_baseline``, ...) in the same order."""
    cells = _header(parts)
    first = next((i for i, c in enumerate(cells) if c.endswith("_dobc")), 0)
    end = next((i for i in range(first, len(cells)) if not cells[i].endswith("_dobc")),
               len(cells))
    stems = [c[:-len("_dobc")] for c in cells[first:end]]
    return (bool(cells) and re.fullmatch(r"t_*", cells[0]) is not None and first >= 2
            and bool(stems) and cells[end:end + len(stems)] == [f"{s}_baseline" for s in stems])


#: keys every summary of ``simulate`` has had, scalar or vector model, since its first release
#: (so that an older dobc-sym's summary is recognised too)
SUMMARY_KEYS = frozenset({
    "model", "t_final", "samples", "peak_error_with_observer", "peak_error_without_observer",
    "final_error_with_observer", "final_error_without_observer", "peak_estimation_error",
    "estimation_error_bound", "disturbance_rate", "estimation_settle_time"})


def _runs(parts: _Parts) -> bool:
    """simulate --runs-csv: ``run``, the plant's (``plant.NAME``) and the design's
    (``design.NAME``) parameters, then the measures of each configuration."""
    cells = _header(parts)
    return (cells[:1] == ["run"] and {"diverged_with_observer", "diverged_without_observer"}
            <= set(cells) and all(re.fullmatch(r"(plant|design)\..+|.+_with(out)?_observer", c)
                                  for c in cells[1:]))


def _robust_runs(parts: _Parts) -> bool:
    """robust --csv: ``run``, ``kind``, the uncertain parameters, then the run's measures."""
    cells = _header(parts)
    return cells[:2] == ["run", "kind"] and cells[-5:] == [
        "peak_error", "steady_error", "peak_estimation_error", "diverged", "left_domain"]


def _robust_summary(parts: _Parts) -> bool:
    """robust --json FILE: the model, the box, the local certificate and the sampled runs."""
    value = _json(parts)
    return {"model", "box", "local", "sampled"} <= set(value) and isinstance(
        value["sampled"], dict) and "runs" in value["sampled"]


_SVG_CREATOR = re.compile(rb"<dc:creator>\s*<cc:Agent>\s*<dc:title>"
                          + re.escape(FIGURE_SOFTWARE.encode()) + rb"</dc:title>")
_PDF_INFO = rb"<< /Creator \(%s\) /Producer \(%s\) >>" % (
    (re.escape(FIGURE_SOFTWARE.encode()),) * 2)
#: how a saved design begins (:func:`dobc_sym.design.cache_format.to_cache`: its ``format``)
_DESIGN = b'{"format":"dobc-sym design cache",'


def _figure(parts: _Parts) -> bool:
    """--plot: a PNG, SVG or PDF carrying dobc-sym's mark (:func:`dobc_sym.plot.to_bytes`
    writes it): a PNG's ``Software`` chunk, an SVG's creator, a PDF's Creator and Producer
    (its info dictionary, which the trailer names, at the end of the file)."""
    head = parts.head
    if head.startswith(b"<?xml"):
        meta = head[:head.find(b"</metadata>")]
        return head.find(b"</metadata>") > 0 and _SVG_CREATOR.search(meta) is not None
    if head.startswith(b"%PDF-"):
        info = re.search(rb"trailer\s*<<[^>]*/Info (\d+) 0 R", parts.tail)
        return info is not None and re.search(
            rb"\n" + info.group(1) + rb" 0 obj\s*" + _PDF_INFO, parts.tail) is not None
    return _png_is_ours(head)


def _report(parts: _Parts) -> bool:
    """report -o: the line each format carries: a .md's provenance ``- **dobc-sym:** VERSION``
    below its title, a .tex's first line ``% TITLE: written by dobc-sym; ...``, an .html's
    ``<meta name="generator" content="dobc-sym">`` in its head."""
    text = parts.head.decode("utf-8", errors="replace")
    first = text.partition("\n")[0]
    if text.startswith("<!DOCTYPE html>"):
        return '<meta name="generator" content="dobc-sym">' in text.partition("</head>")[0]
    if first.startswith("% "):
        return first.endswith(": written by dobc-sym; compile with pdflatex")
    return first.startswith("# ") and re.search(r"^- \*\*dobc-sym:\*\* \S+$",
                                                 text.partition("\n## ")[0], re.M) is not None


#: what each kind of named output holds, how dobc-sym recognises one it wrote, and what an
#: error calls it
KINDS = {
    "samples": (_samples, "a CSV of samples"),
    "summary": (lambda parts: SUMMARY_KEYS <= set(_json(parts)), "a simulation summary"),
    "figure": (_figure, "a figure"),
    "runs": (_runs, "a CSV of Monte-Carlo runs"),
    "robust-runs": (_robust_runs, "a CSV of robust-analysis runs"),
    "robust-summary": (_robust_summary, "a robust-analysis JSON"),
    "report": (_report, "a report"),
    "design": (lambda parts: parts.head.startswith(_DESIGN), "a saved design"),
}

#: what the options of ``robust`` write, where they differ from ``simulate``'s
ROBUST = {"csv": "robust-runs", "json": "robust-summary"}


def holds(path, kind: str) -> bool:
    """True when the file ``path`` is missing, empty (nothing to lose: the file ``mktemp``
    makes) or holds an output of ``kind`` (:data:`KINDS`) that dobc-sym wrote: recognised by its
    content, never by its name."""
    if not os.path.exists(path):      # missing, or a symlink to a missing file: written through
        return True
    parts = _parts(path)
    return parts is not None and (parts.whole == b"" or KINDS[kind][0](parts))


def refuse_foreign(named: Mapping | None, among: Iterable | None = None) -> None:
    """Raise OutputError when one of ``named`` ({path: kind}, files the user named; with
    ``among``, those of them spelled as one of these paths) exists and is not an output of its
    kind that dobc-sym wrote (:func:`holds`): nothing a user wrote is ever overwritten."""
    spelled = None if among is None else {os.fspath(p) for p in among}
    for path, kind in (named or {}).items():
        if spelled is not None and os.fspath(path) not in spelled:
            continue
        if not holds(path, kind):
            raise OutputError(f"exists and is not {KINDS[kind][1]} that dobc-sym wrote"
                              f"{UNMARKED.get(kind, '')}; remove it or name another file",
                              source=os.fspath(path))


#: what an error adds for a kind whose older outputs carry no mark to know them by
UNMARKED = {"figure": " (figures carry dobc-sym's mark since 2026-12-19: an older one has "
                      "none, and is not replaced)"}


# --------------------------------------------------------------------------- inputs

def inputs(model=None, code=None) -> dict[str, str]:
    """The files a command reads, {path: what it is}, for the writers' ``inputs``: the model
    file ``model`` (a path, or a ControlAffineSystem: its ``source``, if it has one) and the
    files of the generated folder ``code`` (``report --code DIR``)."""
    out: dict[str, str] = {}
    source = getattr(model, "source", model)
    if source:
        out[os.fspath(source)] = "the model file"
    if code is not None and os.path.isdir(code):
        for entry in sorted(os.listdir(code)):
            if os.path.isfile(os.path.join(code, entry)):
                out[os.path.join(os.fspath(code), entry)] = f"a file of --code {code}"
    return out


def _identities(path) -> set:
    """How a path is recognised as a file: its real path, and its (device, inode) if it
    exists (a hard link has another path but the same inode)."""
    ids: set = {os.path.realpath(path)}
    try:
        st = os.stat(path)
    except OSError:
        return ids
    if stat.S_ISREG(st.st_mode):
        ids.add((st.st_dev, st.st_ino))
    return ids


def refuse_inputs(outputs: Iterable, given: Mapping[str, str] | None) -> None:
    """Raise OutputError when one of ``outputs`` (paths about to be written or replaced) is
    one of the inputs ``given`` ({path: what it is}, see :func:`inputs`), by real path or by
    same file."""
    if not given:
        return
    known = {}
    for path, what in given.items():
        for ident in _identities(path):
            known.setdefault(ident, (path, what))
    for out in outputs:
        for ident in _identities(out):
            if ident in known:
                path, what = known[ident]
                same = os.fspath(out) == os.fspath(path)     # else a link or another spelling
                raise OutputError(f"cannot write {out}: it is {what}"
                                  + ("" if same else f" ({path})")
                                  + ", which this command reads; name another output")


__all__ = ["FIGURE_SOFTWARE", "KINDS", "ROBUST", "SUMMARY_KEYS", "Ownership", "changed", "holds",
           "inputs", "ownership", "read_marker", "refuse_foreign", "refuse_inputs",
           "refuse_unowned", "replaceable", "sha256_of"]
