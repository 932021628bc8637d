"""Time budgets for symbolic work that can run long (sympy's simplify) and for certification.

:func:`time_limit` interrupts the work inside it after ``seconds`` with :class:`BudgetExceeded`
(a DerivationError).  It uses SIGALRM, so it acts only in the main thread of a Unix process;
elsewhere the work runs unlimited, and the size limits in front of every simplify still bound it.
"""
from __future__ import annotations

import contextvars
import signal
import threading
from contextlib import contextmanager

from .errors import DerivationError


class BudgetExceeded(DerivationError):
    """Symbolic work or a certification took longer than its time budget."""


class _Alarm(BaseException):
    """Raised by the timer; a BaseException so that no ``except Exception`` in sympy eats it."""


_active = threading.local()
_budget = contextvars.ContextVar("dobc_sym_time_budget", default=60.0)


def current() -> float | None:
    """The time budget (seconds) of the derivation under way."""
    return _budget.get()


@contextmanager
def scope(seconds: float | None):
    """Run a derivation with this time budget for each long step."""
    token = _budget.set(seconds)
    try:
        yield
    finally:
        _budget.reset(token)


def limited(what: str):
    """:func:`time_limit` with the current budget."""
    return time_limit(current(), what)


@contextmanager
def time_limit(seconds: float | None, what: str):
    usable = (seconds is not None and hasattr(signal, "setitimer")
              and threading.current_thread() is threading.main_thread()
              and not getattr(_active, "on", False))
    if not usable:
        yield
        return

    def ring(signum, frame):
        if _active.armed:
            raise _Alarm()

    old = signal.signal(signal.SIGALRM, ring)
    _active.on = _active.armed = True
    # after the first expiry the timer repeats: an alarm raised where Python discards
    # exceptions (a garbage-collector callback) is raised again 50 ms later
    signal.setitimer(signal.ITIMER_REAL, max(float(seconds), 1e-3), 0.05)
    expired = False
    try:
        try:
            yield
        finally:
            _active.armed = False          # from here on the handler raises nothing
            signal.setitimer(signal.ITIMER_REAL, 0)
    except _Alarm:
        expired = True
    finally:
        signal.signal(signal.SIGALRM, old)
        _active.on = False
    if expired:
        raise BudgetExceeded(f"{what} took longer than the time budget of {seconds:g} s "
                             "(raise it with --time-budget)")
