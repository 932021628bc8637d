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
