"""Atomic outputs: a generated folder or a set of files appears whole or not at all."""
import json
import os

import pytest

from dobc_sym.cli import main
from dobc_sym.errors import ModelError
from dobc_sym.output import MARKER, write_directory, write_files


def test_new_folder_and_regeneration(tmp_path):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "int a;\n", "a.h": b"/* h */\n"})
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.c", "a.h"]
    assert json.loads((out / MARKER).read_text())["files"] == ["a.c", "a.h"]
    # regenerating over an earlier output replaces it whole (a.h is gone)
    write_directory(out, {"b.c": "int b;\n"})
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "b.c"]
    mask = os.umask(0)
    os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~mask       # not mkdtemp's private 0700
    assert [p.name for p in tmp_path.iterdir()] == ["gen"]          # nothing left beside it


def test_foreign_files_need_force(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(ModelError, match="use --force"):
        write_directory(out, {"a.c": "x"})
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    write_directory(out, {"a.c": "x"}, force=True)
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.c", "notes.txt"]
    assert (out / "notes.txt").read_text() == "keep me"


def test_failure_midway_leaves_the_target_untouched(tmp_path):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "old"})

    class Boom(dict):
        def items(self):
            yield "b.c", "new"
            raise RuntimeError("renderer failed")

    with pytest.raises(RuntimeError):
        write_directory(out, Boom(x=1))
    assert (out / "a.c").read_text() == "old" and not (out / "b.c").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["gen"]


def test_unwritable_and_missing_parents(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        write_directory(tmp_path / "no" / "such", {"a": "x"})
    with pytest.raises(ModelError, match="refusing"):
        write_directory(tmp_path / "gen", {"../evil": "x"})
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.geteuid() != 0:   # root writes anywhere
            with pytest.raises(ModelError, match="not writable"):
                write_directory(ro / "gen", {"a": "x"})
    finally:
        ro.chmod(0o700)


def test_files_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "sub" / "b.csv"
    with pytest.raises(ModelError, match="does not exist"):
        write_files({a: "1", b: "2"})
    assert not a.exists()
    write_files({a: "1", tmp_path / "c.csv": "2"})
    assert a.read_text() == "1"


def test_cli_generate_is_atomic(duffing_path, tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # a bad option: nothing changes
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(out),
                 "--discretization", "tustin"]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # a folder of someone else's
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep").write_text("1")
    assert main(["generate", str(duffing_path), "--target", "casadi", "--out", str(other)]) == 2
    assert "use --force" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["keep"]
    assert main(["generate", str(duffing_path), "--target", "casadi", "--out", str(other),
                 "--force"]) == 0
    assert (other / "keep").exists() and (other / "duffing_params.json").exists()
    # the same model and options give byte-identical files
    again = tmp_path / "again"
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(again)]) == 0
    assert {p.name: p.read_bytes() for p in again.iterdir() if p.name != MARKER} == {
        k: v for k, v in before.items() if k != MARKER}
