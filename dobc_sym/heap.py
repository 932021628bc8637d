"""The cyclic garbage collector around dobc-sym's work, and the command's exit (#25 items 2 and 5).

CPython's cyclic collector runs a full pass, which visits every tracked object of the process,
once enough new objects have survived.  sympy's import leaves ~85 000 of them (numpy, scipy and
CasADi more), so one full pass costs 25-40 ms on this machine; `import sympy` alone spends
~45 ms of its ~330 ms in passes that free nothing, and a derivation of the 12-state chain met one
such pass (40 of its 160 ms).  The symbolic work makes few reference cycles: reference counting
frees nearly all it drops (``gc.collect()`` after a paused derivation finds nothing for the
chains, 43 objects for Duffing, 3 739 for arm2_torques: sympy's polynomial rings and
self-referring closures), and the first pass after the block frees those.

* :func:`paused`: a block run with the collector off, the caller's setting restored after
  (``derive`` runs in one).
* :func:`hold` / :func:`release`: the command's start-up.  The imports run with the collector
  off; what they made (modules, classes, sympy's caches: alive until the process exits) is then
  moved out of the collector's sight (``gc.freeze``), so no later pass, nor the one at exit,
  visits it again.  Nothing is collected differently: those objects were never garbage.
* :func:`end`: the command's exit.  After the atexit handlers, the threads' join and the
  standard streams' flush, CPython's exit frees the heap object by object: 15-20 ms after
  `dobc-sym derive` on the 12-state chain (sympy's ~110 000 objects and the design's), work no
  one sees.  When nothing else is left to do, the streams are flushed and the process ends.
"""
from __future__ import annotations

import atexit
import gc
import os
import sys
import threading
from contextlib import contextmanager
from typing import NoReturn


@contextmanager
def paused():
    """Run the block with the cyclic collector off; back on after only if it was on."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def hold() -> bool:
    """Turn the collector off for the imports that follow; whether it was on (for release)."""
    was = gc.isenabled()
    gc.disable()
    return was


def release(was: bool) -> None:
    """After the imports: keep what they made out of every later pass, the collector back on
    if it was on."""
    gc.freeze()
    if was:
        gc.enable()


def end(status: int) -> NoReturn:
    """End the command's process with exit ``status``.  With an atexit handler registered,
    another thread running, a profiler or a tracer watching (all of which the usual exit serves),
    or a standard stream that cannot be flushed (a closed pipe: the usual exit reports it), the
    process exits as usual; otherwise, its output flushed, it ends without freeing its heap."""
    handlers = getattr(atexit, "_ncallbacks", None)     # CPython's count of atexit handlers
    if (handlers is None or handlers() or threading.active_count() > 1
            or sys.getprofile() is not None or sys.gettrace() is not None):
        sys.exit(status)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except BrokenPipeError:
        sys.exit(closed_pipe())
    except (OSError, ValueError):
        sys.exit(status)
    os._exit(status)


#: the exit status of a command whose standard output was closed by its reader: 128 + SIGPIPE,
#: what a shell reports for a program the signal ended
CLOSED_PIPE = 141


def closed_pipe() -> int:
    """After a write to a closed standard output: point it at the null device, so that the
    exit's own flush of what is still buffered does not fail again, and return
    :data:`CLOSED_PIPE` (the Python documentation's recipe for SIGPIPE, `signal` module)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass
    return CLOSED_PIPE
