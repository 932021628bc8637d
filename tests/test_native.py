"""How a batch calls into CasADi in this process (#25 item 6, dobc_sym/sim/native.py): off the
main thread (CasADi then skips its GIL-taking Ctrl-C check before every evaluation), with the
profiling timer armed while runs are computed (the process CPU clock CasADi reads around every
evaluation is then cheap), quietly; Ctrl-C still stops a chunk, and nobody's timer or stream is
left changed."""
import os
import signal
import threading

import numpy as np
import pytest

from dobc_sym.sim import native, parallel

pytestmark = pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="POSIX timers")


def prof_timer():
    return signal.getitimer(signal.ITIMER_PROF)


def test_the_timer_is_armed_inside_only_when_free_and_disarmed_after():
    assert prof_timer() == (0.0, 0.0)
    with native.cheap_cpu_clock():
        value, interval = prof_timer()
        assert interval == 0.0 and native.CPU_TIMER / 2 < value <= native.CPU_TIMER + 1
        with native.cheap_cpu_clock():           # nested: the outer one keeps it
            pass
        assert prof_timer()[0] > native.CPU_TIMER / 2
    assert prof_timer() == (0.0, 0.0)


def test_somebody_elses_timer_is_left_alone():
    old = signal.signal(signal.SIGPROF, signal.SIG_IGN)    # theirs must not kill the tests
    try:
        signal.setitimer(signal.ITIMER_PROF, 1000.0)
        with native.cheap_cpu_clock():
            assert 900.0 < prof_timer()[0] <= 1001.0
        assert 900.0 < prof_timer()[0] <= 1001.0             # still armed: not ours to stop
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old)


def test_beside_main_runs_elsewhere_and_hands_back_the_value_or_the_error():
    seen = []

    def work(x, stop):
        seen.append(threading.current_thread() is threading.main_thread())
        if x < 0:
            raise ValueError("negative")
        return 2 * x
    assert native.beside_main(work, 21) == 42
    with pytest.raises(ValueError, match="negative"):
        native.beside_main(work, -1)
    out = []
    t = threading.Thread(target=lambda: out.append(native.beside_main(work, 5)))
    t.start()
    t.join()
    # from the main thread in a thread of its own; from another thread in that thread
    assert seen == [False, False, False] and out == [10]


def test_ctrl_c_stops_the_runs_and_raises_after_the_run_under_way():
    ended = []

    def work(stop):
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)   # Ctrl-C
        told = stop.wait(10.0)                 # the run under way, told to stop by the main
        ended.append(told)
        return "done"
    with pytest.raises(KeyboardInterrupt):
        native.beside_main(work)
    assert ended == [True]                     # it was told, and ended before the raise


def test_quiet_native_nests_and_restores_the_streams(capfd):
    with native.quiet_native():
        with native.quiet_native():
            os.write(1, b"inner ")
        os.write(1, b"outer ")
    os.write(1, b"shown")
    assert capfd.readouterr().out == "shown"


class _Where:
    """A run Function (through its buffer, as parallel._runner calls it) that records, for
    each run, whether it ran in the main thread and the profiling timer's value then."""

    def __init__(self, fn):
        self.fn, self.runs = fn, []

    def buffer(self):
        buf, run = self.fn.buffer()

        def recorded():
            self.runs.append((threading.current_thread() is threading.main_thread(),
                              prof_timer()[0]))
            run()
        return buf, recorded

    def __getattr__(self, name):
        return getattr(self.fn, name)


def test_a_chunks_runs_are_computed_off_the_main_thread_with_the_timer_armed():
    import casadi as ca
    x, p = ca.MX.sym("x", 2), ca.MX.sym("p", 1)
    fn = _Where(ca.Function("f", [x, p], [x * p, x[0] + x[1] + p]))
    X0, P = np.array([[1.0, 2.0, 3.0], [0.5, 0.0, -1.0]]), np.array([[3.0, 5.0, 7.0]])
    out = parallel.run_chunk({"dobc": fn}, X0, P)["dobc"]
    assert len(fn.runs) == 3
    assert all(not main and value > native.CPU_TIMER / 2 for main, value in fn.runs)
    assert prof_timer() == (0.0, 0.0)
    # each column its own run: x p and x_1 + x_2 + p by hand
    assert np.array_equal(out[0], [[3.0, 10.0, 21.0], [1.5, 0.0, -7.0]])
    assert np.array_equal(out[1], [[4.5, 7.0, 9.0]])
