"""Time budgets for symbolic work: one wall-clock budget bounds everything a command does.

:func:`scope` opens a budget (``--time-budget``): every stage inside it — Lie derivatives,
simplification, certification, printing, code generation — runs under one deadline, and the work
that passes it stops with :class:`BudgetExceeded` (a DerivationError) naming the stage it was in
(:func:`stage`).  :func:`time_limit` nests: an inner limit (an exact-zero search of a few seconds)
ends only its own work, while the outer deadline still holds.  It uses SIGALRM, so it acts only in
the main thread of a Unix process; elsewhere the work runs unlimited, and the size limits in front
of every simplify and on the expression graph still bound it.
"""
from __future__ import annotations

import contextlib
import contextvars
import itertools
import signal
import sys
import threading
import time
from contextlib import contextmanager

from .errors import DerivationError


class BudgetExceeded(DerivationError):
    """Symbolic work or a certification took longer than its time budget."""


class _Alarm(BaseException):
    """Raised by the timer; a BaseException so that no ``except Exception`` in sympy eats it.
    ``token`` names the limit whose deadline passed."""

    def __init__(self, token: int, stage: str):
        super().__init__(token)
        self.token, self.stage = token, stage     # the stage is read when the alarm rings


_state = threading.local()           # .limits: [(deadline, token)], innermost last
_tokens = itertools.count(1)
_budget = contextvars.ContextVar("dobc_sym_time_budget", default=60.0)
_stage = contextvars.ContextVar("dobc_sym_stage", default="the derivation")


def current() -> float | None:
    """The time budget (seconds) of the command under way."""
    return _budget.get()


def current_stage() -> str:
    """The stage the work is in (see :func:`stage`)."""
    return _stage.get()


def remaining() -> float | None:
    """Seconds left before the innermost deadline, None when no limit is armed."""
    limits = getattr(_state, "limits", None)
    if not limits:
        return None
    return max(0.0, min(d for d, _ in limits) - time.monotonic())


@contextmanager
def scope(seconds: float | None, what: str = "the derivation"):
    """Run a command's work with this budget, all of it under one deadline."""
    token = _budget.set(seconds)
    try:
        with time_limit(seconds, what, stage_names=True), stage(what):
            yield
    finally:
        _budget.reset(token)


@contextmanager
def stage(what: str):
    """Name the stage that the work inside is in (for the message if the budget runs out)."""
    token = _stage.set(what)
    try:
        yield
    finally:
        _stage.reset(token)


def limited(what: str):
    """A stage of the current budget: inside :func:`scope` the scope's deadline bounds it; alone
    (a Python API call outside any scope) it gets a budget of its own."""
    if getattr(_state, "limits", None):
        return stage(what)
    return time_limit(current(), what)


def _usable() -> bool:
    return hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()


#: the longest the interval timer is set for at once (the C library's time_t and timeval
#: hold no more): a budget beyond it (1e308 s, inf: no limit in practice) re-arms it on expiry
MAX_TIMER = 1e8


def _arm() -> None:
    limits = getattr(_state, "limits", [])
    if not limits:
        signal.setitimer(signal.ITIMER_REAL, 0)
        return
    left = min(d for d, _ in limits) - time.monotonic()
    # after the first expiry the timer repeats: an alarm raised where Python discards
    # exceptions (a garbage-collector callback) is raised again 50 ms later
    signal.setitimer(signal.ITIMER_REAL, min(max(left, 1e-3), MAX_TIMER), 0.05)


def _alarm_in_hand() -> bool:
    """Whether an alarm is being handled where the work was interrupted (an except or finally
    clause, a with statement's exit during its propagation, an exception raised from it)."""
    exc, seen = sys.exc_info()[1], 0
    while exc is not None and seen < 100:
        if isinstance(exc, _Alarm):
            return True
        exc, seen = exc.__context__, seen + 1
    return False


def _may_raise(frame) -> bool:
    """Whether a repeat of the timer may raise where it landed.  Not while an alarm is being
    handled: the alarm under way would be replaced, and in the exit of a context manager around
    the limit (``scope``'s, on its way to the limit that catches it) the new one would leave the
    with statement outside every limit and escape as a traceback.  Not in the exit machinery of
    a context manager either (contextlib's, this module's): a raise there ends the with statement
    outside the limit's try.  The timer repeats every 50 ms, so the alarm rings again where the
    work goes on; one that Python discarded (a garbage-collector callback) is raised again."""
    return not _alarm_in_hand() and (frame is None or frame.f_code not in _EXIT_CODES)


def _ring(signum, frame):
    limits = getattr(_state, "limits", [])
    if not getattr(_state, "armed", False) or not limits or not _may_raise(frame):
        return
    now = time.monotonic()
    expired = [tok for d, tok in limits if d <= now]
    if expired:
        raise _Alarm(expired[0], _stage.get())   # the outermost expired limit ends all inside it
    _arm()                                       # a deadline beyond MAX_TIMER: wait on


@contextmanager
def time_limit(seconds: float | None, what: str, *, stage_names: bool = False):
    """Interrupt the work inside after ``seconds`` with BudgetExceeded naming ``what`` (or, with
    ``stage_names``, the :func:`stage` the work was in)."""
    if seconds is None or not _usable():
        yield
        return
    token = next(_tokens)
    outermost = not getattr(_state, "limits", None)
    if outermost:
        _state.limits = []
        _state.old = signal.signal(signal.SIGALRM, _ring)
    _state.limits.append((time.monotonic() + max(float(seconds), 0.0), token))
    _state.armed = True
    _arm()
    caught = None
    try:
        yield
    except _Alarm as alarm:
        caught = alarm
    finally:
        _state.armed = False               # from here on the handler raises nothing
        _state.limits = [lim for lim in _state.limits if lim[1] != token]
        if outermost:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, _state.old)
            _state.limits = []
        elif caught is None or caught.token == token:
            _state.armed = True            # the outer limits go on
            _arm()
    if caught is not None:
        if caught.token != token:
            raise caught                   # an outer limit's deadline: it is theirs to report
        at = caught.stage if stage_names else what
        raise BudgetExceeded(f"{at} took longer than the time budget of {seconds:g} s "
                             "(raise it with --time-budget)")


#: the code of the context managers' exits, where the timer must not raise (:func:`_may_raise`)
_EXIT_CODES = frozenset({contextlib._GeneratorContextManager.__exit__.__code__,
                         time_limit.__wrapped__.__code__, scope.__wrapped__.__code__,
                         stage.__wrapped__.__code__})
