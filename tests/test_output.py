"""Atomic outputs: a generated folder or a set of files appears whole or not at all."""
import errno
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

from dobc_sym.cli import main
from dobc_sym.errors import ModelError, OutputError
from dobc_sym.output import MARKER, check_directory, check_files, write_directory, write_files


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
    # missing parents of a folder are made (#20 item 15), but not through a file
    write_directory(tmp_path / "no" / "such", {"a": "x"})
    assert (tmp_path / "no" / "such" / "a").read_text() == "x"
    (tmp_path / "file").write_text("keep")
    with pytest.raises(ModelError, match="the folder .*file is not a folder"):
        write_directory(tmp_path / "file" / "sub" / "gen", {"a": "x"})
    assert (tmp_path / "file").read_text() == "keep"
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


# --- replacement is recoverable at every instant (#12 item 15) --------------------------------

CHILD = """
import sys
from dobc_sym.output import write_directory
write_directory(sys.argv[1], {"a.c": "new a", "README.md": "new readme"},
                force=sys.argv[2] == "force")
"""


def _crash_at(step, out, force=False):
    """Run write_directory in a child process that is killed (SIGKILL) at ``step``."""
    env = {**os.environ, "_DOBC_SYM_CRASH_AT": step}
    run = subprocess.run([sys.executable, "-c", CHILD, str(out), "force" if force else "-"],
                         env=env, cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == -signal.SIGKILL, (step, run.returncode, run.stderr)


def _contents(folder):
    return {p.name: p.read_text() for p in folder.iterdir() if p.name != MARKER}


def test_kill_between_the_two_renames_is_finished_by_the_next_run(tmp_path):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "old a", "a.h": "old h"})
    _crash_at("moved-old", out)
    # the moment of the crash: no gen, the old output aside, a journal naming the swap
    assert not out.exists()
    beside = sorted(p.name for p in tmp_path.iterdir())
    assert ".gen.dobc-swap" in beside and any(n.startswith(".gen.old-") for n in beside)
    check_directory(out)                     # what every run does first: finish the swap
    assert _contents(out) == {"a.c": "new a", "README.md": "new readme"}
    assert json.loads((out / MARKER).read_text())["files"] == ["README.md", "a.c"]
    assert [p.name for p in tmp_path.iterdir()] == ["gen"]


@pytest.mark.parametrize("step, done", [("staged", False), ("journal", True),
                                        ("moved-old", True), ("moved-new", True),
                                        ("journal-removed", True)])
def test_kill_at_any_step_of_a_replacement_leaves_old_or_new(tmp_path, step, done):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "old a", "a.h": "old h"})
    _crash_at(step, out)
    write_directory(out, {"b.c": "third"}) if step == "staged" else None
    if not done:
        assert _contents(out) == {"b.c": "third"}
    else:
        check_directory(out)
        assert _contents(out) == {"a.c": "new a", "README.md": "new readme"}
    assert [p.name for p in tmp_path.iterdir()] == ["gen"]
    write_directory(out, {"c.c": "again"})   # and the next run is not refused
    assert _contents(out) == {"c.c": "again"}


@pytest.mark.parametrize("step", ["staged", "journal", "replaced a.c", "replaced README.md"])
def test_kill_while_writing_into_a_foreign_folder(tmp_path, step):
    out = tmp_path / "mine"
    write_directory(out, {"README.md": "old readme"})   # dobc-sym's: it may be replaced
    (out / "notes.txt").write_text("keep me")
    _crash_at(step, out, force=True)
    check_directory(out, force=True)
    expect = {"notes.txt": "keep me", "README.md": "old readme"} if step == "staged" else {
        "notes.txt": "keep me", "a.c": "new a", "README.md": "new readme"}
    assert _contents(out) == expect
    assert [p.name for p in tmp_path.iterdir()] == ["mine"]


def test_a_failing_rename_puts_the_old_folder_back(tmp_path, monkeypatch):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "old"})
    real_rename = os.rename

    def rename(src, dst):
        if Path(src).name.startswith(".gen.tmp-") and Path(dst) == out:  # step 4
            raise OSError(errno.EIO, "I/O error")
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OutputError, match="I/O error"):
        write_directory(out, {"b.c": "new"})
    assert _contents(out) == {"a.c": "old"}
    assert [p.name for p in tmp_path.iterdir()] == ["gen"]


def test_force_checks_every_destination_before_replacing_any(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    (out / "a.c").write_text("theirs")
    (out / "README.md").mkdir()
    with pytest.raises(OutputError, match=r"README.md: it is a folder"):
        write_directory(out, {"a.c": "new", "README.md": "new"}, force=True)
    assert (out / "a.c").read_text() == "theirs" and not (out / MARKER).exists()
    assert [p.name for p in tmp_path.iterdir()] == ["mine"]


@pytest.mark.parametrize("how", [".", "absolute"])
def test_the_current_folder_is_not_replaced_whole(tmp_path, monkeypatch, how):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "old"})
    monkeypatch.chdir(out)
    where = "." if how == "." else out
    with pytest.raises(OutputError, match="current folder"):
        write_directory(where, {"b.c": "new"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen"]
    assert _contents(out) == {"a.c": "old"}
    # --force writes the files into it one by one; the folder stays (the shell is still in it)
    write_directory(where, {"b.c": "new"}, force=True)
    assert _contents(out) == {"a.c": "old", "b.c": "new"}
    assert os.path.samefile(os.getcwd(), out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen"]
    write_directory(where, {"b.c": "newer"}, force=True)   # nothing left makes it refuse
    assert _contents(out)["b.c"] == "newer"


def test_a_symlink_to_an_earlier_output_is_written_through(tmp_path):
    real = tmp_path / "real" / "gen"
    real.parent.mkdir()
    write_directory(real, {"a.c": "old"})
    link = tmp_path / "link"
    link.symlink_to(real)
    write_directory(link, {"b.c": "new"})
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert _contents(real) == {"b.c": "new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    assert [p.name for p in real.parent.iterdir()] == ["gen"]


# --- another target's output is foreign; outputs are checked before the work (#13 items 6, 7) --

def test_another_targets_output_needs_force(tmp_path):
    out = tmp_path / "gen_c"
    write_directory(out, {"m_dobc.c": "c"}, meta={"target": "c"})
    with pytest.raises(OutputError, match="output of --target c, not casadi; use --force"):
        check_directory(out, backend="casadi")
    with pytest.raises(OutputError, match="use --force"):
        write_directory(out, {"m_f.casadi": "ca"}, meta={"target": "casadi"})
    assert _contents(out) == {"m_dobc.c": "c"}
    write_directory(out, {"m_dobc.c": "c2"}, meta={"target": "c"})   # the same target: replaced
    assert _contents(out) == {"m_dobc.c": "c2"}
    write_directory(out, {"m_f.casadi": "ca"}, force=True, meta={"target": "casadi"})
    assert _contents(out) == {"m_dobc.c": "c2", "m_f.casadi": "ca"}   # beside, kept


@pytest.fixture
def no_work(monkeypatch):
    """The model is never read: an output check that comes after the work fails the test."""
    def load_model(*args, **kwargs):
        raise AssertionError("the work started before the outputs were checked")
    monkeypatch.setattr("dobc_sym.cli.load_model", load_model)


@pytest.mark.parametrize("flags, words", [
    (["--plot", "{tmp}/out/x.png"], "the folder {tmp}/out does not exist"),
    (["--csv", "{tmp}/no/x.csv"], "the folder {tmp}/no does not exist"),
    (["--plot", "{tmp}/x.jpg"], "--plot writes a PNG, SVG or PDF file: give a name ending in "
                                ".png or .svg or .pdf"),
    (["--json", "{tmp}"], "it is a folder"),
    (["--csv", "{tmp}/a", "--json", "{tmp}/./a"], "--csv and --json must name different files"),
])
def test_simulate_checks_outputs_before_the_work(duffing_path, tmp_path, capsys, no_work,
                                                 flags, words):
    flags = [f.format(tmp=tmp_path) for f in flags]
    assert main(["simulate", str(duffing_path), *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and words.format(tmp=tmp_path) in err
    assert err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_simulate_keeps_accepting_any_csv_and_json_name(tmp_path):
    check_files({"csv": tmp_path / "run.txt", "json": tmp_path / "summary", "plot": None})
    check_files({"plot": tmp_path / "FIG.PNG"})


def test_generate_checks_the_folder_before_the_work(duffing_path, tmp_path, capsys, no_work):
    def run(out, *more):
        code = main(["generate", str(duffing_path), "--target", "casadi", "--out", str(out),
                     *more])
        return code, capsys.readouterr().err

    (tmp_path / "plain").write_text("1")
    code, err = run(tmp_path / "plain" / "gen")
    assert code == 2 and "is not a folder" in err
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "keep").write_text("1")
    code, err = run(mine)
    assert code == 2 and "use --force" in err
    gen_c = tmp_path / "gen_c"
    write_directory(gen_c, {"duffing_dobc.c": "c"}, meta={"target": "c"})
    code, err = run(gen_c)
    assert code == 2 and "--target c, not casadi" in err
    assert _contents(gen_c) == {"duffing_dobc.c": "c"}


def test_a_symlinked_output_file_is_written_through(tmp_path):
    (tmp_path / "runs").mkdir()
    real = tmp_path / "runs" / "summary.json"
    real.write_text("old")
    link = tmp_path / "summary.json"
    link.symlink_to(real)
    write_files({link: "new"})
    assert link.is_symlink() and real.read_text() == "new"


# --- no output is an input of the command (#20 item 6) ---------------------------------------

def _model_copy(tmp_path, name="m.toml"):
    model = tmp_path / name
    model.write_bytes((ROOT / "examples" / "duffing.toml").read_bytes())
    return model, model.read_bytes()


@pytest.mark.parametrize("flag, name", [("--json", "m.toml"), ("--csv", "m.toml"),
                                        ("--plot", "m.png")])
@pytest.mark.parametrize("how", ["same path", "symlink", "hard link", "./ spelling"])
def test_simulate_never_writes_over_its_model(tmp_path, capsys, no_work, flag, name, how):
    model, before = _model_copy(tmp_path, name)
    out = {"same path": model, "./ spelling": tmp_path / "." / name,
           "symlink": tmp_path / f"link-{name}", "hard link": tmp_path / f"hard-{name}"}[how]
    if how == "symlink":
        out.symlink_to(model)
    elif how == "hard link":
        os.link(model, out)
    assert main(["simulate", str(model), flag, str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is the model file" in err and str(model) in err
    assert model.read_bytes() == before


def test_write_files_refuses_an_input_even_when_checked_late(tmp_path):
    model, before = _model_copy(tmp_path)
    other = tmp_path / "other.json"
    with pytest.raises(OutputError, match="is the model file"):
        write_files({other: "x", model: "y"}, inputs={str(model): "the model file"})
    assert model.read_bytes() == before and not other.exists()     # nothing written


def test_generate_never_replaces_its_model(tmp_path):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "int a;\n"})
    for link in ("hard", "sym"):
        model = tmp_path / f"{link}.toml"     # the model is the same file as one to replace
        os.link(out / "a.c", model) if link == "hard" else model.symlink_to(out / "a.c")
        given = {str(model): "the model file"}
        with pytest.raises(OutputError, match="is the model file"):
            check_directory(out, inputs=given)
        for force in (False, True):
            with pytest.raises(OutputError, match="is the model file"):
                write_directory(out, {"a.c": "new"}, force=force, inputs=given)
        assert (out / "a.c").read_text() == "int a;\n"
        model.unlink()


def test_report_never_writes_over_its_model_or_the_listed_code(tmp_path, capsys):
    model, before = _model_copy(tmp_path, "duffing.md")
    assert main(["report", str(model), "-o", str(model), "--no-simulation"]) == 2
    assert "is the model file" in capsys.readouterr().err and model.read_bytes() == before
    code = tmp_path / "gen"
    assert main(["generate", str(model), "--target", "c", "--out", str(code)]) == 0
    listed = {p.name: p.read_bytes() for p in code.iterdir()}
    assert main(["report", str(model), "-o", str(code / "README.md"), "--code", str(code),
                 "--no-simulation"]) == 2
    err = capsys.readouterr().err
    # #20 item 6: the path was repeated ("it is a file of --code DIR DIR/README.md")
    assert err == (f"error: {model}: cannot write {code / 'README.md'}: it is a file of --code "
                   f"{code}, which this command reads; name another output\n")
    (tmp_path / "link.md").symlink_to(code / "README.md")
    assert main(["report", str(model), "-o", str(tmp_path / "link.md"), "--code", str(code),
                 "--no-simulation"]) == 2
    assert (f"cannot write {tmp_path / 'link.md'}: it is a file of --code {code} "
            f"({code / 'README.md'}), which" in capsys.readouterr().err)
    assert {p.name: p.read_bytes() for p in code.iterdir()} == listed


def test_save_design_never_writes_over_its_model(tmp_path):
    import dobc_sym
    model, before = _model_copy(tmp_path)
    design = dobc_sym.derive(dobc_sym.load_model(model))
    with pytest.raises(OutputError, match="is the model file"):
        design.save(model)
    assert model.read_bytes() == before


# --- only files dobc-sym wrote are replaced (#20 item 3) -------------------------------------

def test_force_never_overwrites_a_users_file_of_a_generated_name(duffing_path, tmp_path, capsys):
    out = tmp_path / "proj"
    out.mkdir()
    (out / "README.md").write_text("my own notes")
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(out),
                 "--force"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "README.md" in err and "dobc-sym did not write it" in err
    assert [p.name for p in out.iterdir()] == ["README.md"]        # nothing written
    assert (out / "README.md").read_text() == "my own notes"


def test_a_generated_file_edited_by_the_user_is_theirs(duffing_path, tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(out)]) == 0
    (out / "duffing_dobc.c").write_text("/* my fix */\n")
    for more in ([], ["--force"]):
        assert main(["generate", str(duffing_path), "--target", "c", "--out", str(out),
                     *more]) == 2
        err = capsys.readouterr().err
        assert "duffing_dobc.c" in err and "changed since dobc-sym wrote it" in err
        assert (out / "duffing_dobc.c").read_text() == "/* my fix */\n"


@pytest.mark.parametrize("marker", [
    {"written_by": "dobc-sym", "files": ["README.md"], "target": "c"},     # an older marker
    {"written_by": "dobc-sym", "files": ["README.md"], "target": "c",
     "sha256": {"README.md": "0" * 64}},                                  # a wrong hash
])
def test_a_marker_does_not_make_a_users_file_dobc_syms(tmp_path, marker):
    out = tmp_path / "gen"
    out.mkdir()
    (out / "README.md").write_text("mine")
    (out / MARKER).write_text(json.dumps(marker))
    with pytest.raises(OutputError, match="did not write.*README.md"):
        write_directory(out, {"README.md": "generated"}, meta={"target": "c"})   # not whole
    with pytest.raises(OutputError, match="cannot write .*README.md"):
        write_directory(out, {"README.md": "generated"}, force=True, meta={"target": "c"})
    assert (out / "README.md").read_text() == "mine"
    assert json.loads((out / MARKER).read_text()) == marker


def test_a_users_file_named_like_the_marker_is_kept(tmp_path):
    out = tmp_path / "gen"
    out.mkdir()
    (out / MARKER).write_text("my settings")
    with pytest.raises(OutputError, match="not a marker of dobc-sym's"):
        write_directory(out, {"a.c": "x"}, force=True)
    assert [p.name for p in out.iterdir()] == [MARKER]


def test_the_marker_records_what_dobc_sym_owns(tmp_path):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "int a;\n"}, meta={"target": "c"})
    marker = json.loads((out / MARKER).read_text())
    # the SHA-256 of "int a;\n", by `printf 'int a;\n' | sha256sum`
    assert marker["sha256"] == {
        "a.c": "386593f1475dc210d45a5f3d4b6bb11c065fc6fe2e08ebdd00ab4cf3a0848744"}
    write_directory(out, {"b.casadi": "ca"}, force=True, meta={"target": "casadi"})
    marker = json.loads((out / MARKER).read_text())
    assert marker["files"] == ["b.casadi"] and sorted(marker["sha256"]) == ["a.c", "b.casadi"]
    # the other target's file stays dobc-sym's: regenerating it beside is allowed
    write_directory(out, {"a.c": "int a2;\n"}, force=True, meta={"target": "c"})
    assert _contents(out) == {"a.c": "int a2;\n", "b.casadi": "ca"}


# --- small things of outputs (#20 items 15, 17) ----------------------------------------------

def test_generate_makes_missing_parent_folders(duffing_path, tmp_path, capsys):
    out = tmp_path / "gen" / "deep" / "x"
    assert main(["generate", str(duffing_path), "--target", "casadi-c", "--out", str(out)]) == 0
    assert (out / MARKER).exists()


def test_an_empty_output_name_is_refused(duffing_path, tmp_path, capsys, monkeypatch, no_work):
    monkeypatch.chdir(tmp_path)
    assert main(["generate", str(duffing_path), "--target", "c", "--out", ""]) == 2
    assert "empty" in capsys.readouterr().err
    assert main(["simulate", str(duffing_path), "--json", ""]) == 2
    assert "empty" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_an_edited_journal_moves_nothing(tmp_path):
    out = tmp_path / "gen"
    write_directory(out, {"a.c": "int a;\n"})
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "a.c").write_text("from elsewhere")
    (tmp_path / ".gen.dobc-swap").write_text(json.dumps(
        {"new": "elsewhere", "old": None, "files": ["a.c"]}))
    with pytest.raises(OutputError, match="is not a journal of dobc-sym's"):
        check_directory(out)
    assert (out / "a.c").read_text() == "int a;\n"
    assert (tmp_path / "elsewhere" / "a.c").read_text() == "from elsewhere"
