"""Atomic, recoverable outputs: everything is written to a temporary place beside the target and
renamed into place only when complete, so an error leaves the target as it was, and a process
killed at any instant leaves either the old or the new output, or a journal from which the next
run finishes the replacement.

* :func:`write_directory` — a generated folder (``generate --out DIR``; missing parent folders
  are created).  A folder that holds an earlier dobc-sym output of the same target and nothing
  else is replaced whole; a folder that holds other files (another target's output counts as
  other files) is written into only with ``force=True``, file by file, and never over a file
  dobc-sym did not write.  A symlink is written through: the folder it points to is replaced and
  the link kept.
* :func:`write_files` — several single files (``simulate --csv/--json/--plot``): all are written
  to temporary files first, then each is renamed into place.
* :func:`check_directory`, :func:`check_files` — the rules of those two, run by the command before
  any derivation or simulation, so a bad output path is refused before the work, not after it.

**What dobc-sym owns.**  In a generated folder, the files its marker ``.dobc-sym.json`` lists
with a SHA-256 their content still has; a file the user wrote, edited since, or that a hand-made
or older marker lists with a wrong or no hash is the user's, never replaced or deleted (a
one-line OutputError names it).  A file the user named (``--csv``, ``-o``, ...) is replaced only
when it is an earlier output of the same kind, told by its content
(:data:`dobc_sym.ownership.KINDS`: a CSV's header, a JSON's keys, a figure's or report's mark).

**Inputs are never outputs.**  Every writer takes ``inputs`` ({path: what it is}, made by
:func:`dobc_sym.ownership.inputs`: the model file, the files of ``report --code DIR``, ...) and
refuses, before anything is written, an output that is one of them: the same real path
(symlinks resolved) or the same file (device and inode: a hard link), and for a folder replaced
whole, any input inside it.  (:mod:`dobc_sym.ownership` holds both checks.)

Replacing the folder DIR (its real path) is a journalled swap in DIR's parent folder:

1. the new folder is written whole as ``.DIR.tmp-XXXX/`` (its marker file last);
2. the journal ``.DIR.dobc-swap`` (JSON naming that folder and an ``.DIR.old-XXXX/``) is renamed
   into place: from here on the new output is committed;
3. DIR is renamed to ``.DIR.old-XXXX/d``; 4. ``.DIR.tmp-XXXX`` to DIR;
5. the journal is removed; 6. ``.DIR.old-XXXX`` is deleted.

With ``force`` into a folder with other files, steps 3 and 4 are one rename per file into DIR
(the marker last) and there is no old folder.  Every run for DIR first finishes a journal it
finds (whichever of steps 3 to 6 are left; the steps are idempotent) and deletes the leftovers no
journal names (an unfinished step 1, an old folder of step 6).  Two runs writing the same DIR at
the same time are not supported.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Mapping, TextIO

from .errors import OutputError
from .ownership import (Ownership, ownership, refuse_foreign, refuse_inputs, refuse_unowned,
                        sha256_of)

MARKER = ".dobc-sym.json"
_STAGED_JOURNAL = ".dobc-sym.swap"    # the journal's name inside the new folder until step 2
_CRASH_AT = "_DOBC_SYM_CRASH_AT"      # tests only: SIGKILL the process at this named step

#: what each kind of output file of ``simulate`` (and ``report``) holds, the endings its name
#: must have (none: any name, as --csv and --json have always taken) and the kind of output
#: (:data:`~dobc_sym.ownership.KINDS`) an existing file must be to be replaced
FILE_KINDS: Mapping[str, tuple[str, tuple[str, ...], str]] = {
    "csv": ("every sample", (), "samples"), "json": ("the summary", (), "summary"),
    "plot": ("a PNG, SVG or PDF file", (".png", ".svg", ".pdf"), "figure"),
    "report": ("a report", (".md", ".markdown", ".tex", ".html", ".htm"), "report"),
    "runs-csv": ("one line per run", (), "runs")}


def _step(name: str) -> None:
    """A named instant of a replacement; tests/test_output.py kills the process at each."""
    if os.environ.get(_CRASH_AT) == name:
        os.kill(os.getpid(), signal.SIGKILL)


def _real(path: Path) -> Path:
    """The real path of ``path`` (symlinks resolved: outputs are written through them)."""
    real = Path(os.path.realpath(path))
    if not real.name:
        raise OutputError(f"cannot write {path}: it is the root folder")
    return real


def _check_parent(path: Path, real: Path, *, create: bool = False) -> None:
    """The folder ``real`` is written in exists and is writable; with ``create`` it may be
    missing (and its missing ancestors) when the nearest existing one is a writable folder:
    :func:`_make_parents` makes them when the output is written."""
    parent = real.parent
    shown = path.parent if os.path.realpath(path.parent) == str(parent) else parent
    if create:
        while not os.path.lexists(parent) and parent != parent.parent:
            parent = parent.parent
        if parent != real.parent:
            shown = parent
    if not parent.is_dir():
        what = "is not a folder" if os.path.lexists(parent) else "does not exist"
        raise OutputError(f"cannot write {path}: the folder {shown} {what}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {path}: the folder {shown} is not writable")


def _make_parents(target: Path, real: Path) -> None:
    try:
        os.makedirs(real.parent, exist_ok=True)
    except OSError as exc:
        raise _failed(target, exc) from None


def _named(target) -> Path:
    """``target`` as a Path; an empty name is refused (``Path("")`` would be the current
    folder)."""
    if os.fspath(target) in ("", b""):
        raise OutputError("an output needs a name: an empty path is not the current folder")
    return Path(target)


def _data(content: str | bytes) -> bytes:
    return content.encode("utf-8") if isinstance(content, str) else content


def _failed(path, exc: OSError) -> OutputError:
    return OutputError(f"cannot write {path}: {exc.strerror or exc}")


def check_directory(target: str | os.PathLike, *, force: bool = False,
                    backend: str | None = None, inputs: Mapping[str, str] | None = None) -> None:
    """Raise OutputError unless the folder ``target`` can take the output of ``backend``
    (``generate --out``): its nearest existing ancestor is a writable folder, and it is new,
    empty or an earlier output of the same backend, or ``force`` is given; and nothing it would
    replace is one of ``inputs`` (:func:`~dobc_sym.ownership.inputs`).  A replacement an earlier
    run left half-done there is finished first (see the module's notes), so what is judged is
    complete."""
    _prepare(_named(target), force, backend, inputs)


def write_directory(target: str | os.PathLike, files: Mapping[str, str | bytes], *,
                    force: bool = False, meta: Mapping | None = None,
                    inputs: Mapping[str, str] | None = None) -> Path:
    """Write ``files`` (relative name -> content) as the folder ``target``, atomically; with
    ``force``, into a folder of other files, never over one that is not dobc-sym's (see the
    module's notes) nor over one of ``inputs``."""
    target = _named(target)
    for name in files:
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts or len(rel.parts) != 1:
            raise OutputError(f"refusing to write {name!r} outside {target}")
        if name in (MARKER, _STAGED_JOURNAL):
            raise OutputError(f"refusing to write {name!r}: the name is dobc-sym's own")
    plan = _prepare(target, force, (meta or {}).get("target"), inputs)
    real = plan.real
    if plan.mode == "into":  # every destination, before anything is replaced
        for name in (*files, MARKER):
            if (real / name).is_dir() and not (real / name).is_symlink():
                raise OutputError(f"cannot write {target / name}: it is a folder")
        for name in files:
            if name in plan.own.foreign:
                raise OutputError(f"cannot write {target / name}: a file of that name is there "
                                  f"and {plan.own.foreign[name]}; move it away or choose "
                                  "another folder")
    refuse_inputs([real / name for name in files], inputs)
    hashes = {**(plan.own.owned if plan.mode == "into" else {}),
              **{name: sha256_of(_data(content)) for name, content in files.items()}}
    if plan.mode == "new":
        _make_parents(target, real)
    tmp = _stage(real, target, files, {**(meta or {}), "sha256": hashes})
    try:
        if plan.mode == "new":
            try:
                os.rename(tmp, real)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        else:  # cleans up after itself, or leaves a journal for the next run
            _swap(real, tmp, whole=plan.mode == "replace", names=[*files, MARKER])
    except OSError as exc:
        raise _failed(target, exc) from None
    return target


@dataclass(frozen=True)
class _Plan:
    real: Path                 # the folder's real path
    mode: str                  # "new", "replace" (whole) or "into" (file by file)
    own: Ownership = Ownership()


def _prepare(target: Path, force: bool, backend: str | None,
             given: Mapping[str, str] | None) -> _Plan:
    """How to write the folder ``target``; OutputError if it may not be."""
    real = _real(target)
    _check_parent(target, real, create=True)
    if not real.parent.is_dir():
        return _Plan(real, "new")       # its parents are made when it is written
    _recover(real, target)
    if not os.path.lexists(real):
        return _Plan(real, "new")
    if not real.is_dir():
        raise OutputError(f"cannot write {target}: it exists and is not a folder")
    if real.stat().st_dev != real.parent.stat().st_dev:
        raise OutputError(f"cannot write {target}: it is a mount point (outputs are written "
                          "beside the folder and renamed into it); give a folder inside it")
    own = ownership(real, MARKER)
    mode = _mode(target, real, own, force, backend)
    if mode == "into" and MARKER in own.foreign:
        raise OutputError(f"cannot write {target / MARKER}: a file of that name is there and "
                          f"{own.foreign[MARKER]}; move it away or choose another folder")
    # a whole replacement deletes every entry; file by file, only dobc-sym's own can be replaced
    touched = os.listdir(real) if mode == "replace" else [*own.owned, MARKER]
    refuse_inputs([real / name for name in touched], given)
    return _Plan(real, mode, own)


def _mode(target: Path, real: Path, own: Ownership, force: bool, backend: str | None) -> str:
    """"replace" when the folder holds exactly one earlier output of ``backend`` (every file
    dobc-sym's, unchanged), "into" with ``force`` when it holds anything else."""
    earlier = own.marker
    listed = set(earlier["files"]) if earlier is not None else set()
    others = set(own.owned) - listed
    if own.foreign or others or (earlier is not None and backend is not None
                                 and earlier.get("target") != backend):
        if force:
            return "into"
        if own.foreign:
            raise OutputError(f"{target} holds files that dobc-sym did not write "
                              f"({own.describe()}); use --force to write into it")
        if earlier.get("target") != backend and backend is not None:
            raise OutputError(f"{target} holds the output of --target {earlier.get('target')}, "
                              f"not {backend}; use --force to write beside it")
        raise OutputError(f"{target} holds other dobc-sym outputs beside the last one "
                          f"({', '.join(sorted(others))}); use --force to write into it")
    if _holds_cwd(real):
        # Refused rather than replaced: renaming the folder the command runs in would leave the
        # user's shell in a deleted folder.  With --force the files are written into it one by
        # one (each atomically, recoverable as any --force), and the folder itself stays.
        if not force:
            raise OutputError(f"cannot replace {target}: it is the current folder or holds it; "
                              "run from another folder, or use --force to write the files into "
                              "it one by one")
        return "into"
    return "replace"


def _holds_cwd(real: Path) -> bool:
    try:
        cwd = Path(os.path.realpath(os.getcwd()))
    except OSError:  # the current folder was deleted: it is not inside anything
        return False
    return cwd == real or real in cwd.parents


def _stage(real: Path, target: Path, files: Mapping[str, str | bytes], meta) -> Path:
    """Step 1: the complete new folder beside ``real``, marker last."""
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{real.name}.tmp-", dir=real.parent))
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private; a folder is not
    except OSError as exc:
        raise _failed(target, exc) from None
    try:
        for name, content in files.items():
            (tmp / name).write_bytes(_data(content))
        marker = {"written_by": "dobc-sym", "files": sorted(files), **(meta or {})}
        (tmp / MARKER).write_text(json.dumps(marker, indent=2, sort_keys=True) + "\n")
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OSError):
            raise _failed(target, exc) from None
        raise
    return tmp


def _journal(real: Path) -> Path:
    return real.parent / f".{real.name}.dobc-swap"


def _swap(real: Path, tmp: Path, *, whole: bool, names: list[str]) -> None:
    """Steps 2 to 6; a failure before the swap is done puts the old folder back."""
    info = {"new": tmp.name, "old": None, "files": names}
    try:
        if whole:
            info["old"] = tempfile.mkdtemp(prefix=f".{real.name}.old-", dir=real.parent)
            info["old"] = Path(info["old"]).name
        (tmp / _STAGED_JOURNAL).write_text(json.dumps(info) + "\n")
        _step("staged")
        os.rename(tmp / _STAGED_JOURNAL, _journal(real))
        _step("journal")
        _finish(real, info)
    except BaseException:
        _undo(real, info)
        raise


def _finish(real: Path, info: dict) -> None:
    """Steps 3 to 6 of the swap ``info`` names, whichever are left."""
    new = real.parent / info["new"]
    old = real.parent / info["old"] if info["old"] else None
    if old is None:  # into a folder with other files: one file after another, the marker last
        for name in info["files"]:
            if os.path.lexists(new / name):
                os.replace(new / name, real / name)
                _step(f"replaced {name}")
        shutil.rmtree(new, ignore_errors=True)
    elif new.is_dir():
        if os.path.lexists(real):
            if os.path.lexists(old / "d"):
                raise OutputError(f"cannot finish replacing {real}: both it and {old}/d exist; "
                                  f"keep one, delete the other and {_journal(real)}")
            old.mkdir(exist_ok=True)
            os.rename(real, old / "d")
            _step("moved-old")
        os.rename(new, real)
        _step("moved-new")
    elif not os.path.lexists(real) and os.path.lexists(old / "d"):
        os.rename(old / "d", real)  # the new folder is gone: the old one is better than none
    os.unlink(_journal(real))
    _step("journal-removed")
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _undo(real: Path, info: dict) -> None:
    """After a failure in :func:`_finish`: the old folder back if it can be; else the journal
    stays and the next run finishes the swap."""
    new = real.parent / info["new"]
    old = real.parent / info["old"] if info["old"] else None
    try:
        if old is None and not all(os.path.lexists(new / n) for n in info["files"]):
            return  # some files are replaced already: forward is the only way
        if old is not None and new.is_dir() and not os.path.lexists(real):
            os.rename(old / "d", real)
        shutil.rmtree(new, ignore_errors=True)
        if os.path.lexists(_journal(real)):
            os.unlink(_journal(real))
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError:
        pass  # the journal stays


def _recover(real: Path, target: Path) -> None:
    """Finish the swap a journal beside ``real`` names; delete leftovers no journal names."""
    journal = _journal(real)
    try:
        if os.path.lexists(journal):
            try:
                info = json.loads(journal.read_text())
                info = {"new": str(info["new"]), "old": info["old"], "files": info["files"]}
                _check_journal(real, info)
            except (ValueError, KeyError, TypeError):
                raise OutputError(f"cannot write {target}: {journal} is not a journal of "
                                  "dobc-sym's; remove it") from None
            _finish(real, info)
        pattern = re.escape(f".{real.name}.") + r"(tmp|old)-[a-z0-9_]+"
        for entry in os.listdir(real.parent):
            if re.fullmatch(pattern, entry):
                _remove(real.parent / entry)
    except OSError as exc:
        raise OutputError(f"cannot write {target}: finishing what an earlier run left beside it "
                          f"failed: {exc.strerror or exc}") from None


def _check_journal(real: Path, info: dict) -> None:
    """ValueError unless ``info`` names what a swap of :func:`_swap` for ``real`` names: its
    staged and old folders beside it, and plain file names (an edited journal must not move
    files from or into anywhere else)."""
    stem = re.escape(f".{real.name}.")
    if not re.fullmatch(stem + r"tmp-[a-z0-9_]+", info["new"]):
        raise ValueError("new")
    if info["old"] is not None and not (isinstance(info["old"], str) and re.fullmatch(
            stem + r"old-[a-z0-9_]+", info["old"])):
        raise ValueError("old")
    if not isinstance(info["files"], list) or not all(
            isinstance(n, str) and n and "/" not in n and n not in (".", "..")
            for n in info["files"]):
        raise ValueError("files")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_files(paths: Mapping[str, str | os.PathLike | None], *,
                inputs: Mapping[str, str] | None = None, holds: Mapping | None = None) -> dict:
    """Raise OutputError unless every output file ``{kind: path}`` (kinds of
    :data:`FILE_KINDS`; a None path is not asked for) can be written: its name is not empty and
    ends as its kind needs, its folder exists and is writable, it is not a folder, no two are
    one file, none is one of ``inputs`` (:func:`~dobc_sym.ownership.inputs`) and each is new or
    an output of its kind dobc-sym wrote (:func:`~dobc_sym.ownership.refuse_foreign`; ``holds``
    {kind: output kind} where a command's differ from FILE_KINDS').  Returns {path: output
    kind}, the ``kinds`` of :func:`write_files` and :func:`streamed_file`."""
    seen: dict[str, str] = {}
    named = {}
    for kind, path in paths.items():
        if path is None:
            continue
        if os.fspath(path) == "":
            raise OutputError(f"--{kind} needs a file name, not an empty one")
        what, endings, _ = FILE_KINDS[kind]
        if endings and not Path(path).name.lower().endswith(endings):
            raise OutputError(f"--{kind} writes {what}: give a name ending in "
                              f"{' or '.join(endings)}")
        real = str(_check_file(Path(path)))
        if real in seen:
            raise OutputError(f"--{seen[real]} and --{kind} must name different files")
        seen[real], named[path] = kind, (holds or {}).get(kind) or FILE_KINDS[kind][2]
    refuse_inputs([p for p in paths.values() if p is not None], inputs)
    refuse_foreign(named)
    return named


def _check_file(path: Path) -> Path:
    real = _real(path)
    _check_parent(path, real)
    if real.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder")
    return real


def write_files(files: Mapping[str | os.PathLike, str | bytes], *,
                inputs: Mapping[str, str] | None = None, unnamed: tuple = (),
                kinds: Mapping | None = None) -> None:
    """Write several files; none is touched unless all could be written to temporary files,
    nor when one of them is one of ``inputs`` (:func:`~dobc_sym.ownership.inputs`), nor when
    one of ``unnamed`` (those of ``files`` the user did not name, as the figure beside a report)
    holds a file dobc-sym did not write (:func:`~dobc_sym.ownership.refuse_unowned`), nor when
    one of ``kinds`` ({path: output kind}, those the user named: :func:`check_files`'s answer)
    is not dobc-sym's output of that kind (checked again: it may have appeared since).  A
    symlink is written through (the file it points to is replaced, the link kept)."""
    refuse_inputs(list(files), inputs)
    refuse_unowned({path: _data(files[path]) for path in unnamed})
    refuse_foreign(kinds, among=files)
    staged: list[tuple[str, Path]] = []
    try:
        for path, content in files.items():
            real = _check_file(_named(path))
            fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.tmp-", dir=real.parent)
            staged.append((tmp, real))
            os.chmod(tmp, 0o666 & ~_umask())
            with os.fdopen(fd, "wb") as fh:
                fh.write(_data(content))
        for tmp, real in staged:
            os.replace(tmp, real)
        staged = []
    except OSError as exc:
        raise OutputError(f"cannot write output: {exc.strerror or exc}") from None
    finally:
        for tmp, _ in staged:
            _unlink(tmp)


@contextmanager
def streamed_file(path: str | os.PathLike | None, *, inputs: Mapping[str, str] | None = None,
                  kinds: Mapping | None = None) -> Iterator[TextIO | None]:
    """A text stream to ``path`` (None: no file, the block gets None) written to a temporary
    file beside it and moved into place only when the block ends without an error: a long
    output (a Monte-Carlo batch's lines) is streamed, never held whole, and a failed or
    interrupted command leaves neither a half-written file nor the old one changed.  ``kinds``:
    as :func:`write_files`, checked before the stream opens and again before the replacement."""
    if path is None:
        yield None
        return
    refuse_inputs([path], inputs)
    refuse_foreign(kinds, among=[path])
    real = _check_file(_named(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.tmp-", dir=real.parent)
        os.chmod(tmp, 0o666 & ~_umask())
    except OSError as exc:
        raise OutputError(f"cannot write output: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            yield fh
        refuse_foreign(kinds, among=[path])
        os.replace(tmp, real)
    except OSError as exc:
        _unlink(tmp)
        raise OutputError(f"cannot write output: {exc.strerror or exc}") from None
    except BaseException:
        _unlink(tmp)
        raise


def _unlink(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
