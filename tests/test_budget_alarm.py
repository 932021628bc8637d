"""The time budget's alarm stays inside its limit (audit finding 1).

`dobc-sym derive fq50.toml --time-budget 5` (a harmonic model of 50 rad/s, the Euler step limit
running when the budget ran out) printed a traceback ``dobc_sym.budget._Alarm: 1`` and exited 1
or 142: the timer repeats every 50 ms after its deadline, and the repeat rang while the first
alarm was on its way to the limit, in the exit of ``scope``'s context manager, where a new
exception leaves the with statement outside the limit that would have caught it.
"""
import contextlib
import signal
import sys
import time

import pytest

from dobc_sym import budget
from dobc_sym.budget import BudgetExceeded, time_limit
from test_exosystem_numerics import _model


def _spin():
    while True:
        sum(range(1000))


def test_a_repeat_tick_while_the_alarm_propagates_raises_nothing():
    got = []
    with pytest.raises(BudgetExceeded, match="spinning took longer"):
        with time_limit(0.05, "spinning"):
            try:
                _spin()
            finally:
                # the alarm is under way (the deadline has passed, the limit is armed): the
                # timer's next tick lands here; it used to raise a second alarm
                budget._ring(signal.SIGALRM, sys._getframe())
                got.append("no second alarm")
    assert got == ["no second alarm"]
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def test_a_tick_in_a_context_managers_exit_raises_nothing():
    got = []

    @contextlib.contextmanager
    def closing():
        yield
        # the caller of this generator is contextlib's __exit__: a raise there would end the
        # with statement outside the limit's try
        budget._ring(signal.SIGALRM, sys._getframe(1))
        got.append("no alarm in the exit")

    with pytest.raises(BudgetExceeded, match="the work took longer"):
        with time_limit(60.0, "the work"):
            # the deadline has passed and the timer has not rung yet (the timer's own signal
            # cannot be held back: another thread, BLAS's, may take it)
            token = budget._state.limits[-1][1]
            budget._state.limits[-1] = (time.monotonic() - 1.0, token)
            with closing():
                pass
            budget._ring(signal.SIGALRM, sys._getframe())    # the next tick, in the work
    assert got == ["no alarm in the exit"]
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def test_an_alarm_swallowed_by_the_work_is_raised_again():
    """The repeat's purpose is kept: an alarm some code discarded rings again 50 ms later."""
    swallowed = []
    with pytest.raises(BudgetExceeded, match="careless took longer"):
        with time_limit(0.05, "careless"):
            try:
                _spin()
            except BaseException:     # noqa: B036 - the careless code under test
                swallowed.append(True)
            _spin()
    assert swallowed == [True]


def test_the_budget_ending_in_the_euler_limit_is_a_one_line_error(monkeypatch, capsys,
                                                                    write_model):
    """The audit's case in process: the budget provably runs out in the Euler step limit's
    stage (made to spin there), the CLI prints one line and exits 2, nothing on stdout."""
    from dobc_sym.cli import main
    from dobc_sym.design import exo_discrete

    def endless(design):
        _spin()
    monkeypatch.setattr(exo_discrete, "euler_limit", endless)
    path = write_model(_model("50"))       # duffing, w harmonic at 50 rad/s, bandwidth 5
    assert main(["derive", str(path), "--time-budget", "1"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.strip().count("\n") == 0 and "took longer than the time budget of 1 s" in err
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
