"""A file the user named (--csv, --json, --plot, --runs-csv, report -o, robust's --json FILE,
--csv and --plot, a saved design) is written when missing, replaced when it is dobc-sym's own
earlier output of that kind (told by its content, never by its name), and otherwise refused
before any work: one line, exit 2, the file unchanged and nothing else written ("nothing a user
wrote is ever overwritten")."""
import io
import json
import os
import threading

import pytest

import dobc_sym
from conftest import EXAMPLES, ROOT
from dobc_sym.cli import main
from dobc_sym.errors import OutputError
from dobc_sym.output import check_files, streamed_file, write_files
from dobc_sym.ownership import holds
from test_output import no_work  # noqa: F401  (the fixture: the model is never read)

DUFFING = EXAMPLES / "duffing.toml"
SHORT = ["--t-final", "0.3"]          # a short run: the files, not the numbers, are tested


def _matplotlib_file(fmt: str) -> bytes:
    """A figure a user made with matplotlib itself (its own metadata), not dobc-sym's."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    fig = Figure(figsize=(1, 1))
    fig.subplots().plot([0, 1])
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt)
    return buf.getvalue()


#: what a user might keep under the name an option is given: near dobc-sym's format on purpose
#: (a CSV whose first column is t, a JSON with a model and a t_final, a real PNG, SVG or PDF)
USERS = {
    "csv": b"t,x\n0,1\n1,2\n",
    "json": b'{"model": "duffing", "t_final": 1.0, "notes": "my run"}\n',
    "runs-csv": b"run,peak\n0,1.5\n",
    "md": b"# Notes\n\n- the Duffing design looks fine\n",
    "tex": b"% my paper\n\\documentclass{article}\n",
    "html": b"<!DOCTYPE html>\n<html><head><title>mine</title></head></html>\n",
}


def _users_file(kind: str) -> bytes:
    return _matplotlib_file(kind) if kind in ("png", "svg", "pdf") else USERS[kind]


def _refused(err: str, path, what: str) -> bool:
    # a figure's error adds why an older dobc-sym's figure is refused too (it has no mark)
    older = (" (figures carry dobc-sym's mark since 2026-12-19: an older one has none, and is "
             "not replaced)") if what == "a figure" else ""
    return err == (f"error: {path}: exists and is not {what} that dobc-sym wrote{older}; remove "
                   "it or name another file\n")


# --- a user's file is refused, before any work ----------------------------------------------

@pytest.mark.parametrize("flag, name, kind, what", [
    ("--csv", "notes.csv", "csv", "a CSV of samples"),
    ("--json", "notes.json", "json", "a simulation summary"),
    ("--plot", "fig.png", "png", "a figure"),
    ("--plot", "fig.svg", "svg", "a figure"),
    ("--plot", "fig.pdf", "pdf", "a figure"),
    ("--runs-csv", "runs.csv", "runs-csv", "a CSV of Monte-Carlo runs"),
])
def test_simulate_refuses_a_users_file(tmp_path, capsys, no_work, flag, name, kind, what):
    mine, before = tmp_path / name, _users_file(kind)   # matplotlib's SVG differs run to run
    mine.write_bytes(before)
    more = ["--monte-carlo", "2"] if flag == "--runs-csv" else []
    other = tmp_path / "fresh.json"        # a second output, new: not written either
    assert main(["simulate", str(DUFFING), flag, str(mine), "--json" if flag != "--json"
                 else "--csv", str(other), *more]) == 2
    assert _refused(capsys.readouterr().err, mine, what)
    assert mine.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


@pytest.mark.parametrize("name, kind", [("notes.md", "md"), ("paper.tex", "tex"),
                                        ("page.html", "html")])
def test_report_refuses_a_users_file(tmp_path, capsys, no_work, name, kind):
    mine = tmp_path / name
    mine.write_bytes(USERS[kind])
    assert main(["report", str(DUFFING), "-o", str(mine)]) == 2
    assert _refused(capsys.readouterr().err, mine, "a report")
    assert mine.read_bytes() == USERS[kind]
    assert [p.name for p in tmp_path.iterdir()] == [name]      # no figure beside it either


def _uncertain_duffing(tmp_path):
    """duffing.toml with kt uncertain in [0.9, 1.0] and a one-second step-load scenario."""
    text = DUFFING.read_text().replace("kt = 1.0 ", "kt = { value = 1.0, range = [0.9, 1.0] } ")
    assert "range" in text
    path = tmp_path / "uncertain.toml"
    path.write_text(text[:text.index("[simulation]")] + '[simulation]\nt_final = 1.0\n'
                    'dt = 0.01\nreferences = { yd = "0" }\n'
                    "disturbance = { t = [0.0, 0.5, 0.51], w = [0.0, 0.0, 20.0] }\n")
    return path


@pytest.mark.parametrize("flag, kind, what", [
    ("--json", "json", "a robust-analysis JSON"), ("--csv", "csv", "a CSV of robust-analysis runs"),
    ("--plot", "png", "a figure")])
def test_robust_refuses_a_users_file(tmp_path, capsys, no_work, flag, kind, what):
    model = _uncertain_duffing(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    mine = out / f"mine.{'png' if kind == 'png' else kind}"
    mine.write_bytes(_users_file(kind))
    assert main(["robust", str(model), flag, str(mine)]) == 2
    assert _refused(capsys.readouterr().err, mine, what)
    assert mine.read_bytes() == _users_file(kind)
    assert [p.name for p in out.iterdir()] == [mine.name]


def test_another_commands_output_is_not_of_the_kind_asked_for(tmp_path, capsys, no_work):
    """simulate's summary named as robust's --json (or its samples as --runs-csv) is refused:
    each option replaces only what it writes itself."""
    summary = tmp_path / "summary.json"
    summary.write_bytes((ROOT / "tests" / "golden" / "duffing" / "simulate.json").read_bytes())
    assert main(["robust", str(_uncertain_duffing(tmp_path)), "--json", str(summary)]) == 2
    assert _refused(capsys.readouterr().err, summary, "a robust-analysis JSON")
    samples = tmp_path / "samples.csv"
    samples.write_bytes(b"t,w,x1_dobc,error_dobc,x1_baseline,error_baseline\n0.0,0.0,0,0,0,0\n")
    assert main(["simulate", str(DUFFING), "--monte-carlo", "2", "--runs-csv",
                 str(samples)]) == 2
    assert _refused(capsys.readouterr().err, samples, "a CSV of Monte-Carlo runs")


# --- dobc-sym's own earlier output is replaced; a missing file is written ---------------------

@pytest.mark.parametrize("fig", ["png", "svg", "pdf"])
def test_simulate_replaces_its_own_earlier_outputs(tmp_path, capsys, fig):
    """A first run writes the missing files; a second, of another end time, replaces them; each
    holds what a run onto new names writes (the figure's bytes depend on the run only)."""
    def run(folder, t_final):
        folder.mkdir(exist_ok=True)
        names = {"--csv": "a.csv", "--json": "a.json", "--plot": f"a.{fig}",
                 "--runs-csv": "runs.csv"}
        args = [a for flag, n in names.items() for a in (flag, str(folder / n))]
        assert main(["simulate", str(DUFFING), "--t-final", t_final, "--monte-carlo", "2",
                     "--jobs", "1", *args]) == 0, capsys.readouterr().err
        return {n: (folder / n).read_bytes() for n in names.values()}

    first = run(tmp_path / "out", "0.3")
    again = run(tmp_path / "out", "0.4")
    fresh = run(tmp_path / "fresh", "0.4")
    assert again == fresh and all(again[n] != first[n] for n in first)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(first)


def test_report_replaces_its_own_earlier_report(tmp_path, capsys):
    for name in ("r.md", "r.tex", "r.html"):
        path = tmp_path / name
        for _ in range(2):                   # the second run is over the first one's report
            assert main(["report", str(DUFFING), "-o", str(path), "--no-simulation"]) == 0, \
                capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html", "r.md", "r.tex"]


def test_robust_replaces_its_own_earlier_outputs(tmp_path, capsys):
    model = _uncertain_duffing(tmp_path)
    out = {"--json": tmp_path / "r.json", "--csv": tmp_path / "r.csv",
           "--plot": tmp_path / "r.png"}
    args = [a for flag, p in out.items() for a in (flag, str(p))]
    written = []
    for samples in ("1", "2"):
        assert main(["robust", str(model), "--no-local", "--samples", samples, *args]) == 0, \
            capsys.readouterr().err
        written.append({f: p.read_bytes() for f, p in out.items()})
    # 2 corners + 1 and + 2 Latin-hypercube points: a header and 3, then 4 rows
    assert [w["--csv"].count(b"\n") for w in written] == [4, 5]
    assert json.loads(written[1]["--json"])["sampled"]["runs"] == 4


def test_save_design_replaces_only_a_saved_design(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(DUFFING))
    path = tmp_path / "duffing.design"
    design.save(path)
    first = path.read_bytes()
    design.save(path)                                          # over its own: replaced
    assert path.read_bytes() == first
    mine = tmp_path / "mine.json"
    mine.write_text('{"format": "mine"}\n')
    with pytest.raises(OutputError, match="is not a saved design that dobc-sym wrote"):
        design.save(mine)
    assert mine.read_text() == '{"format": "mine"}\n'


# --- how a file is told to be dobc-sym's -------------------------------------------------------

def test_the_golden_outputs_are_recognised_by_their_structure():
    golden = ROOT / "tests" / "golden" / "duffing"
    assert holds(golden / "simulate.json", "summary")
    assert not holds(golden / "derive.json", "summary")   # derive's JSON is not a summary
    assert not holds(golden / "derive.txt", "report")


#: the summary dobc-sym's first release wrote (tests/golden/duffing/simulate.json of 7618b73):
#: a re-run over an older dobc-sym's output replaces it too
FIRST_SUMMARY = """{
  "model": "duffing", "t_final": 30.0, "samples": 3001,
  "peak_error_with_observer": 0.008080808097960917, "peak_error_without_observer": 0.404,
  "final_error_with_observer": 1.283856932718235e-11, "final_error_without_observer": 0.202,
  "peak_estimation_error": 0.8000000099179516, "estimation_error_bound": 0.8,
  "disturbance_rate": 4.0, "estimation_settle_time": 1.0, "p0": 5.0, "n0": 1.0
}
"""


def test_an_older_dobc_syms_summary_is_recognised(tmp_path):
    old = tmp_path / "old.json"
    old.write_text(FIRST_SUMMARY)
    assert holds(old, "summary")
    old.write_text(FIRST_SUMMARY.replace('"samples": 3001,', ""))    # a key missing: not ours
    assert not holds(old, "summary")


@pytest.mark.parametrize("header, ours", [
    # a scalar model's, as README lists it: t, w, then the same signals of each run
    ("t,w,x1_dobc,x2_dobc,z_dobc,w_hat_dobc,u_dobc,error_dobc,x1_baseline,x2_baseline,"
     "z_baseline,w_hat_baseline,u_baseline,error_baseline,TL,TL_hat_dobc,TL_hat_baseline", True),
    # a vector model's: t, each disturbance, the states, z_1.., the estimates, inputs, errors
    ("t,d1,d2,q1_dobc,z_1_dobc,z_2_dobc,d1_hat_dobc,d2_hat_dobc,tau1_dobc,error_1_dobc,"
     "q1_baseline,z_1_baseline,z_2_baseline,d1_hat_baseline,d2_hat_baseline,tau1_baseline,"
     "error_1_baseline", True),
    ("t_,t,x_dobc,x_baseline", True),                 # a disturbance named t: the time is t_
    ("t,w,x1_dobc,x2_dobc,x1_baseline", False),        # the baseline's signals missing
    ("t,w,x1_dobc,x2_dobc", False),
    ("time,w,x_dobc,x_baseline", False),
    ("t,x_dobc,x_baseline", False),                   # no disturbance column
])
def test_a_sample_csv_is_told_by_its_header(tmp_path, header, ours):
    path = tmp_path / "a.csv"
    path.write_text(header + "\n0.0," + ",".join("0.0" for _ in header.split(",")[1:]) + "\n")
    assert holds(path, "samples") is ours


def test_a_fifo_is_refused_without_blocking(tmp_path):
    """A FIFO named as an output is not read (opening it for reading would wait for a writer)."""
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    done = []
    worker = threading.Thread(target=lambda: done.append(holds(fifo, "samples")), daemon=True)
    worker.start()
    worker.join(10)
    assert done == [False]


def test_symlinks_are_judged_by_what_they_point_to(tmp_path):
    mine = tmp_path / "mine.csv"
    mine.write_bytes(USERS["csv"])
    link = tmp_path / "link.csv"
    link.symlink_to(mine)
    with pytest.raises(OutputError, match="link.csv: exists and is not a CSV of samples"):
        check_files({"csv": link})
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "later.csv")
    assert check_files({"csv": dangling}) == {dangling: "samples"}


def test_a_users_file_made_while_the_command_ran_is_kept(tmp_path):
    """The writers check again when they write: a file that appeared after check_files (made
    while a long run ran) is refused then, and the stream's temporary file is removed."""
    path = tmp_path / "a.csv"
    kinds = check_files({"csv": path})
    path.write_bytes(USERS["csv"])
    with pytest.raises(OutputError, match="a.csv: exists and is not a CSV of samples"):
        write_files({path: "t,w,x_dobc,x_baseline\n0,0,0,0\n"}, kinds=kinds)
    runs = tmp_path / "runs.csv"
    kinds = check_files({"runs-csv": runs})
    with pytest.raises(OutputError, match="runs.csv: exists and is not a CSV of Monte-Carlo"):
        with streamed_file(runs, kinds=kinds) as fh:
            fh.write("run,plant.m,diverged_with_observer,diverged_without_observer\n")
            runs.write_bytes(USERS["runs-csv"])
    assert path.read_bytes() == USERS["csv"] and runs.read_bytes() == USERS["runs-csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "runs.csv"]


def test_an_empty_file_is_written(tmp_path, capsys):
    """An empty file (what `mktemp` makes for a script to name) holds nothing to lose."""
    empty = tmp_path / "tmp.XXXX"
    empty.write_bytes(b"")
    assert main(["simulate", str(DUFFING), *SHORT, "--json", str(empty)]) == 0
    assert json.loads(empty.read_text())["samples"] == 31      # t = 0, 0.01, ..., 0.3

