"""Atomic outputs: everything is written to a temporary place beside the target and renamed into
place only when complete, so an error leaves the target as it was.

* :func:`write_directory` — a generated folder (``generate --out DIR``).  A folder that holds an
  earlier dobc-sym output (it has the marker file) is replaced whole; a folder that holds other
  files is written into only with ``force=True``, file by file (each file atomically).
* :func:`write_files` — several single files (``simulate --csv/--json/--plot``): all are written
  to temporary files first, then each is renamed into place.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Mapping

from .errors import OutputError

MARKER = ".dobc-sym.json"


def _check_parent(path: Path) -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {path}: the folder {parent} is not writable")
    return parent


def _data(content: str | bytes) -> bytes:
    return content.encode("utf-8") if isinstance(content, str) else content


def write_directory(target: str | os.PathLike, files: Mapping[str, str | bytes], *,
                    force: bool = False, meta: Mapping | None = None) -> Path:
    """Write ``files`` (relative name -> content) as the folder ``target``, atomically."""
    target = Path(target)
    parent = _check_parent(target)
    for name in files:
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts or len(rel.parts) != 1:
            raise OutputError(f"refusing to write {name!r} outside {target}")
    earlier = None
    if target.exists():
        if not target.is_dir():
            raise OutputError(f"cannot write {target}: it exists and is not a folder")
        earlier = _earlier_output(target)
        if earlier is None and any(target.iterdir()) and not force:
            raise OutputError(f"{target} holds files that dobc-sym did not write; "
                             "use --force to write into it")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=parent))
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private; a folder is not
    except OSError as exc:
        raise OutputError(f"cannot write {target}: {exc.strerror or exc}") from None
    try:
        for name, content in files.items():
            (tmp / name).write_bytes(_data(content))
        marker = {"written_by": "dobc-sym", "files": sorted(files), **(meta or {})}
        (tmp / MARKER).write_text(json.dumps(marker, indent=2, sort_keys=True) + "\n")
        if not target.exists():
            os.rename(tmp, target)
        elif earlier is not None or not any(target.iterdir()):
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=parent))
            os.rename(target, old / "d")
            os.rename(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:  # --force into a folder with other files: replace our files one by one
            for name in (*files, MARKER):
                os.replace(tmp / name, target / name)
            shutil.rmtree(tmp, ignore_errors=True)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot write {target}: {exc.strerror or exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _earlier_output(target: Path) -> dict | None:
    """The marker of an earlier dobc-sym output in ``target`` if it holds nothing else."""
    try:
        marker = json.loads((target / MARKER).read_text())
        ours = set(marker["files"]) | {MARKER}
    except (OSError, ValueError, KeyError, TypeError):
        return None
    present = {p.name for p in target.iterdir()}
    return marker if present <= ours else None


def write_files(files: Mapping[str | os.PathLike, str | bytes]) -> None:
    """Write several files; none is touched unless all could be written to temporary files."""
    staged: list[tuple[str, Path]] = []
    try:
        for path, content in files.items():
            path = Path(path)
            parent = _check_parent(path)
            if path.is_dir():
                raise OutputError(f"cannot write {path}: it is a folder")
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=parent)
            staged.append((tmp, path))
            os.chmod(tmp, 0o666 & ~_umask())
            with os.fdopen(fd, "wb") as fh:
                fh.write(_data(content))
        for tmp, path in staged:
            os.replace(tmp, path)
        staged = []
    except OSError as exc:
        raise OutputError(f"cannot write output: {exc.strerror or exc}") from None
    finally:
        for tmp, _ in staged:
            try:
                os.unlink(tmp)
            except OSError:
                pass
