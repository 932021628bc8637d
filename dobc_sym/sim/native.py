"""How a batch's runs call into CasADi's native code in this process: quietly, off the main
thread, and with a cheap process CPU clock (#25 item 6).  None of it changes a number: each
run is the same evaluation of the same Function with the same inputs.

Two costs of CasADi's own (3.7, 3.8: ``OracleFunction::calc_function``, unconditionally,
whatever ``print_time`` and ``record_time`` say) come with every right-hand side and Jacobian
CVODES evaluates (1 270 and 1 500 in the two 30 s loops of a nominal Duffing run):

* it reads the process CPU clock (``std::clock``, a system call, no vDSO) before and after.
  Linux answers it by visiting each thread of the process under the scheduler's lock, unless
  a process CPU timer is armed: then from the timer's running sums.  :func:`cheap_cpu_clock`
  arms ``ITIMER_PROF`` for :data:`CPU_TIMER` seconds of CPU time (never reached) while runs
  are computed, when nothing else has it armed (13 % of a Duffing run's CPU);
* in the thread that imported CasADi (the main thread) it takes Python's GIL to look for a
  Ctrl-C; in any other thread it does not.  :func:`beside_main` runs the runs of a chunk in a
  thread of its own (4 %); Ctrl-C then stops the chunk between two runs.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Callable

#: seconds of process CPU time the profiling timer is armed for, afresh for each chunk (31
#: years: a chunk never spends them, so SIGPROF never comes); a 32-bit time_t holds them
CPU_TIMER = 1e9


class _Shared:
    """A process-wide state that nested and concurrent users (threads of one process, as a
    Dask worker's) share: the first in sets it up (``enter()`` returns what ``leave`` gets),
    the last out restores it."""

    def __init__(self, enter: Callable, leave: Callable):
        self.enter, self.leave = enter, leave
        self.lock, self.depth, self.saved = threading.Lock(), 0, None

    @contextmanager
    def __call__(self):
        with self.lock:
            if self.depth == 0:
                self.saved = self.enter()
            self.depth += 1
        try:
            yield
        finally:
            with self.lock:
                self.depth -= 1
                if self.depth == 0:
                    self.leave(self.saved)


def _silence() -> list[int]:
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        os.dup2(null.fileno(), 2)
    return saved


def _restore(saved: list[int]) -> None:
    os.dup2(saved[0], 1)
    os.dup2(saved[1], 2)
    for fd in saved:
        os.close(fd)


#: Silence what CasADi and CVODES print from C while runs fail (the failure itself is
#: recorded: the run counts as diverged); nested and concurrent uses share one redirection.
quiet_native = _Shared(_silence, _restore)


def _arm() -> bool:
    """Arm ITIMER_PROF if it is free; whether it was."""
    if not hasattr(signal, "setitimer") or signal.getitimer(signal.ITIMER_PROF) != (0.0, 0.0):
        return False         # not POSIX, or somebody's profiler: theirs, left alone
    try:
        signal.setitimer(signal.ITIMER_PROF, CPU_TIMER)
    except (OverflowError, OSError):     # a platform whose timers hold less: no fast path
        return False
    return True


def _disarm(armed: bool) -> None:
    value, interval = signal.getitimer(signal.ITIMER_PROF) if armed else (0.0, 0.0)
    if interval == 0.0 and value > CPU_TIMER / 2:    # still ours
        signal.setitimer(signal.ITIMER_PROF, 0)


#: While inside, the process CPU clock CasADi reads around every evaluation is a cheap system
#: call (the module's docstring); the timer is disarmed after, as it was found.
cheap_cpu_clock = _Shared(_arm, _disarm)


def beside_main(work: Callable, *args):
    """``work(*args, stop)``, in a thread of its own when called from the main thread (where
    CasADi takes the GIL before each evaluation to look for a Ctrl-C), else here.  ``stop``
    (a ``threading.Event``) is set when the main thread is interrupted: ``work`` should end
    after the run under way, which the main thread waits for (so nothing is left printing
    into a redirected stream) before it raises."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return work(*args, stop)
    box = []

    def target():
        try:
            box.append((True, work(*args, stop)))
        except BaseException as exc:         # handed to the caller's thread
            box.append((False, exc))
    thread = threading.Thread(target=target, name="dobc-sym runs", daemon=True)
    try:
        thread.start()
        thread.join()
    except BaseException:                    # Ctrl-C: the runs stop after the one under way
        stop.set()
        if thread.is_alive():                # (it may not have started: then nothing runs)
            thread.join()
        raise
    ok, value = box[0]
    if not ok:
        raise value
    return value
