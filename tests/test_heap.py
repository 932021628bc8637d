"""The cyclic collector around the work (#25 items 2 and 5; dobc_sym/heap.py).  Not timed
(bench/cold_start.py and bench/derive_speed.py measure): what is checked is that a derivation
triggers no collector pass, that the command's start-up keeps the imported objects out of
later passes, and that the caller's collector setting comes back."""
import gc
import json
import subprocess
import sys

import pytest

import dobc_sym
from dobc_sym.heap import paused
from conftest import EXAMPLES, ROOT
from support.chain import chain_system


@pytest.fixture
def collector_on():
    was = gc.isenabled()
    gc.enable()
    yield
    if not was:
        gc.disable()


@pytest.mark.parametrize("before", [True, False])
def test_paused_turns_the_collector_off_and_gives_the_callers_setting_back(before):
    was = gc.isenabled()
    (gc.enable if before else gc.disable)()
    try:
        with paused():
            assert not gc.isenabled()
        assert gc.isenabled() is before
        with pytest.raises(KeyError), paused():      # given back on an error too
            raise KeyError
        assert gc.isenabled() is before
    finally:
        (gc.enable if was else gc.disable)()


def test_a_derivation_triggers_no_collector_pass(collector_on, monkeypatch):
    # the 8-state chain allocates far more than the 700 new objects that start a pass of the
    # youngest generation (CPython's default threshold): before, 39 passes and one full one at
    # n = 12; now none while the pipeline works (the one pass that may follow when the
    # collector is back on, over what the derivation keeps, is not the derivation's)
    from dobc_sym.design import derivation
    system, derive, pipeline = chain_system(8), dobc_sym.derive, derivation._derive
    passes, inside = [], [False]

    def watched(*args):
        inside[0] = True
        try:
            return pipeline(*args)
        finally:
            inside[0] = False
    monkeypatch.setattr(derivation, "_derive", watched)
    gc.callbacks.append(lambda phase, info: inside[0] and passes.append(info["generation"]))
    try:
        design = derive(system)
    finally:
        gc.callbacks.pop()
    assert design.relative_degree == 8 and passes == [] and gc.isenabled()


def _fresh(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code + "\nimport gc, json, sys\nprint(json.dumps("
                          "{'on': gc.isenabled(), 'frozen': gc.get_freeze_count(), "
                          "'sympy': 'sympy' in sys.modules}))"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.splitlines()[-1]
    return json.loads(out)


def test_the_commands_imports_are_kept_out_of_later_passes():
    # sympy's import alone leaves ~85 000 tracked objects: all of them frozen (more than
    # 50 000 is far above anything but that), the collector on again
    state = _fresh("import dobc_sym.cli")
    assert state["sympy"] and state["on"] and state["frozen"] > 50_000
    # a process that had turned its collector off keeps it off
    assert _fresh("import gc; gc.disable()\nimport dobc_sym.cli")["on"] is False
    # the library alone (no command) changes nothing
    assert _fresh("import dobc_sym")["frozen"] == 0



def test_the_derive_command_loads_derives_and_prints_without_a_collector_pass(tmp_path):
    # a fresh `dobc-sym derive` of the 8-state chain, watched from the model's loading to the
    # printed text: sympy's first sum imports its tensor and combinatorics modules, and the
    # printing allocates far more than the 700 new objects that start a pass; before, 23 passes
    # (1 of the middle generation) in that span; now the import is made with the others, the
    # collector off, and the load, the derivation and the printing run paused: none
    from dobc_sym.model.write import to_toml
    path = tmp_path / "chain8.toml"
    path.write_text(to_toml(chain_system(8)), encoding="utf-8")
    code = ("import gc, io, contextlib, json\nimport dobc_sym.cli as cli\n"
            "from dobc_sym.design.derivation import Derivation\n"
            "passes, inside, load, text = [], [False], cli.load_model, Derivation.to_text\n"
            "gc.callbacks.append(lambda phase, info: inside[0] and phase == 'start' and "
            "passes.append(info['generation']))\n"
            "def loaded(path):\n    inside[0] = True\n    return load(path)\n"
            "def printed(design):\n    out = text(design)\n    inside[0] = False\n"
            "    return out\n"
            "cli.load_model, Derivation.to_text = loaded, printed\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            f"    status = cli.main(['derive', {str(path)!r}])\n"
            "print(json.dumps([status, 'relative degree rho (w to h) : 8' in out.getvalue(), "
            "passes]))")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True,
                            capture_output=True, text=True).stdout.splitlines()[-1]
    assert json.loads(result) == [0, True, []]


def _ended(code: str) -> subprocess.CompletedProcess:
    """A fresh process that runs ``code``: its exit status, stdout and stderr."""
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True)


#: an object whose freeing at the interpreter's teardown prints a line: the witness of it
_FREED = ("import sys\nclass Witness:\n    def __del__(self):\n"
          "        sys.stdout.write('freed\\n')\nwitness = Witness()\n")


def test_end_flushes_the_output_and_skips_freeing_the_heap():
    # buffered output (stdout to a pipe is block-buffered) written before end() is all there,
    # with end()'s status; the module-level witness is never freed: no teardown ran
    res = _ended(_FREED + "from dobc_sym.heap import end\n"
                 "sys.stdout.write('x' * 10000)\nsys.stderr.write('warning: w\\n')\nend(2)")
    assert (res.returncode, res.stdout, res.stderr) == (2, "x" * 10000, "warning: w\n")
    # the usual exit frees it (what end() saves is exactly that)
    res = _ended(_FREED + "sys.exit(0)")
    assert (res.returncode, res.stdout) == (0, "freed\n")


@pytest.mark.parametrize("others", [
    "import atexit\natexit.register(sys.stdout.write, 'handler\\n')",      # an atexit handler
    "import threading, time\nthreading.Thread(target=time.sleep, args=(0.2,)).start()",
])
def test_end_exits_as_usual_when_more_than_freeing_is_left(others):
    res = _ended(_FREED + others + "\nfrom dobc_sym.heap import end\nend(3)")
    assert res.returncode == 3 and res.stdout.endswith("freed\n")
    if "atexit" in others:
        assert res.stdout == "handler\nfreed\n"


def test_a_profiled_command_still_writes_its_profile(tmp_path):
    # cProfile writes its statistics after the program's SystemExit: the command under a
    # profiler exits as usual (a process ended at once would leave no profile)
    out = tmp_path / "derive.prof"
    res = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(out), "-m", "dobc_sym",
                          "derive", str(EXAMPLES / "duffing.toml")], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0 and "relative degree rho (w to h)" in res.stdout
    assert out.stat().st_size > 0


def test_the_command_as_a_process_prints_all_of_its_output(tmp_path):
    # `python -m dobc_sym` ends through end(): the whole text (78 kB for the 12-state chain:
    # more than a pipe holds) and the exit status, the same as main() in a process that exits
    # as usual
    from dobc_sym.model.write import to_toml
    path = tmp_path / "chain12.toml"
    path.write_text(to_toml(chain_system(12)), encoding="utf-8")
    usual = _ended(f"import sys\nfrom dobc_sym.cli import main\n"
                   f"sys.exit(main(['derive', {str(path)!r}]))")
    res = subprocess.run([sys.executable, "-m", "dobc_sym", "derive", str(path)], cwd=ROOT,
                         capture_output=True, text=True)
    assert (res.returncode, usual.returncode) == (0, 0) and len(res.stdout) > 70_000
    assert res.stdout == usual.stdout           # (an error's status 2: tests/test_cli.py)


@pytest.mark.parametrize("argv", [["derive", str(EXAMPLES / "arm2_torques.toml")],
                                  ["derive", "--json", str(EXAMPLES / "duffing.toml")]])
def test_a_reader_that_closes_the_pipe_is_not_an_internal_error(argv):
    # `dobc-sym derive MODEL | head`: the reader goes away before the text is written.  That
    # is no bug of ours: no "internal error" line, no traceback, and the status a shell gives a
    # program SIGPIPE ended, 128 + 13 = 141 (it was 1 with "internal error (BrokenPipeError)")
    proc = subprocess.Popen([sys.executable, "-m", "dobc_sym", *argv], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                     # closed before the first write: EPIPE every time
    err = proc.stderr.read().decode()
    assert (proc.wait(timeout=120), err) == (141, "")
