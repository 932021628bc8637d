"""Where the runs of a batch are computed: in this process, in worker processes (every core
by default) or on a Dask cluster, always chunk by chunk in run order.

A chunk is a block of columns (x0, p) of the batch; its result depends on those columns only,
so the same runs give the same numbers whatever executes them and in whatever order the chunks
finish (:func:`ordered` hands them back in run order).  The run Functions travel as CasADi's
serialised bytes, deserialised once per worker process (:func:`_function`), to a Dask worker
or a spawned process; a forked worker has them already.  Each run of a
chunk is one evaluation (through one buffer a chunk, :func:`_runner`): a run whose integration
fails (the closed loop diverged) costs its own evaluation and gives NaN, the others of its
chunk are not computed again.  The runs call CasADi as :mod:`.native` says (off the main
thread, with a cheap process CPU clock): the same numbers, less of CasADi's own overhead.
"""
from __future__ import annotations

import hashlib
import os
import sys
import time
from collections import deque
from contextlib import contextmanager
from itertools import islice
from typing import Callable, Iterable, Iterator

import casadi as ca
import numpy as np

from ..errors import ModelError
from .native import beside_main, cheap_cpu_clock, quiet_native

CHUNK = 16            # runs per task at most (a task is one submission to a pool or cluster)
IN_FLIGHT = 4         # tasks per worker submitted ahead of the one awaited

_FUNCTIONS: dict = {}     # digest -> Function, per process
_PAYLOAD: dict = {}       # what a pool worker was started with (its run Functions)


def cores() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:        # not Linux
        return os.cpu_count() or 1


def check_jobs(jobs) -> int:
    """``jobs``: a positive integer, or None for every core."""
    if jobs is None:
        return cores()
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ModelError(f"jobs must be a positive integer, not {jobs!r}")
    return int(jobs)


def payload(fns: dict) -> dict:
    """{tag: (digest, serialised Function)}: what a worker needs to compute a chunk."""
    out = {}
    for tag, fn in fns.items():
        blob = fn.serialize()
        out[tag] = (hashlib.sha256(blob.encode()).hexdigest(), blob)
    return out


def _function(digest: str, blob: str) -> ca.Function:
    fn = _FUNCTIONS.get(digest)
    if fn is None:
        fn = _FUNCTIONS[digest] = ca.Function.deserialize(blob)
    return fn


def evaluate(fn: ca.Function, X0: np.ndarray, P: np.ndarray, threads: int = 1
             ) -> list[np.ndarray]:
    """The outputs of ``fn`` for each column of (X0, P), side by side (a column per run); NaN
    for a run whose integration fails.  One run after the other off the main thread
    (:func:`.native.beside_main`), or with ``threads`` > 1 mapped over CasADi threads; a
    failing map is split in halves, so a failed run costs about log2(chunk) extra maps, not a
    rerun of its chunk run by run."""
    k = P.shape[1]
    with quiet_native():
        if threads > 1 and k > 1:
            try:
                return [np.array(o) for o in fn.map(k, "thread", threads)(X0, P)]
            except RuntimeError:
                h = k // 2
                halves = (evaluate(fn, X0[:, :h], P[:, :h], threads),
                          evaluate(fn, X0[:, h:], P[:, h:], threads))
                return [np.hstack(pair) for pair in zip(*halves)]
        cols = beside_main(_serial, fn, X0, P)
    return [np.hstack([c[i] for c in cols]) for i in range(fn.n_out())]


def _serial(fn: ca.Function, X0: np.ndarray, P: np.ndarray, stop) -> list:
    """The outputs of each run (column) in turn, NaN for a failed one; ends early once
    ``stop`` is set (:func:`.native.beside_main`)."""
    run, cols = _runner(fn), []
    for j in range(P.shape[1]):
        if stop.is_set():
            break
        try:
            cols.append(run(X0[:, j], P[:, j]))
        except RuntimeError:
            cols.append([np.full(fn.size_out(i), np.nan) for i in range(fn.n_out())])
    return cols


def _runner(fn: ca.Function) -> Callable:
    """(x0, p) -> the outputs of one run of ``fn`` (dense arrays).  Through one CasADi
    FunctionBuffer when every input and output is dense: its work vectors are then allocated
    once a chunk, not once a run (0.2 ms of the 2.5 ms of a Duffing run); the same numbers,
    and a failing run raises the same RuntimeError."""
    ins, outs = range(fn.n_in()), range(fn.n_out())
    if not all(fn.sparsity_in(i).is_dense() for i in ins) or \
            not all(fn.sparsity_out(i).is_dense() for i in outs):
        return lambda x0, p: [np.array(o) for o in fn(x0, p)]
    buf, evaluate_buffer = fn.buffer()
    args = [np.zeros(fn.size_in(i), order="F") for i in ins]
    res = [np.zeros(fn.size_out(i), order="F") for i in outs]
    for i in ins:
        buf.set_arg(i, memoryview(args[i]))
    for i in outs:
        buf.set_res(i, memoryview(res[i]))

    def run(x0, p, buf=buf):        # the buffer lives as long as this function
        args[0][:, 0], args[1][:, 0] = x0, p
        evaluate_buffer()
        return [r.copy() for r in res]
    return run


def run_chunk(fns: dict, X0: np.ndarray, P: np.ndarray, threads: int = 1) -> dict:
    """{tag: outputs} of one chunk; ``fns`` {tag: Function or (digest, serialised)}."""
    out = {}
    with cheap_cpu_clock():
        for tag, fn in fns.items():
            if isinstance(fn, tuple):
                fn = _function(*fn)
            out[tag] = evaluate(fn, X0, P, threads)
    return out


def _start_worker(data: dict) -> None:
    _PAYLOAD.clear()
    _PAYLOAD.update(data)


def _pool_chunk(X0: np.ndarray, P: np.ndarray, threads: int) -> dict:
    return run_chunk(_PAYLOAD, X0, P, threads)


class _Done:
    """A computed result with the interface of a future (the in-process executor)."""

    def __init__(self, value):
        self._value = value

    def result(self):
        return self._value


def ordered(submit: Callable, tasks: Iterable, width: int) -> Iterator:
    """The results of ``submit(task)`` in the order of ``tasks``, at most ``width`` submitted
    ahead: what finishes early waits for its turn, so memory holds about ``width`` chunks."""
    tasks = iter(tasks)
    pending = deque(submit(t) for t in islice(tasks, width))
    while pending:
        value = pending.popleft().result()
        for t in islice(tasks, 1):
            pending.append(submit(t))
        yield value


@contextmanager
def executor(fns: dict, *, jobs: int, chunks: int, scheduler=None, threads: int = 1):
    """A ``submit((X0, P)) -> future`` for the chunks, and how many to keep in flight: on the
    Dask cluster of ``scheduler`` (an address, or a ``dask.distributed.Client``), else in
    ``jobs`` worker processes, else (one job, or one chunk) in this process."""
    if scheduler is not None:
        with _dask(scheduler) as client:
            shared = client.scatter(payload(fns), broadcast=True)
            width = IN_FLIGHT * max(1, sum(client.nthreads().values()))
            yield (lambda t: client.submit(run_chunk, shared, *t, threads, pure=False)), width
        return
    if jobs <= 1 or chunks <= 1:
        yield (lambda t: _Done(run_chunk(fns, *t, threads))), 1
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    forked = "fork" in multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if forked else None)
    # forked workers inherit the Functions themselves (no serialising, ~0.1 s, and no
    # deserialising in each worker, as long again, on Duffing); others get CasADi's bytes
    with ProcessPoolExecutor(min(jobs, chunks), mp_context=context, initializer=_start_worker,
                             initargs=(fns if forked else payload(fns),)) as pool:
        try:
            yield (lambda t: pool.submit(_pool_chunk, *t, threads)), IN_FLIGHT * jobs
        except BaseException:        # an error or Ctrl-C: the chunks not started are dropped
            pool.shutdown(wait=False, cancel_futures=True)
            raise


@contextmanager
def _dask(scheduler):
    """The client of ``scheduler``: a ``dask.distributed.Client`` as given, or one connected
    to an address (closed after)."""
    if not isinstance(scheduler, str):
        yield scheduler
        return
    try:
        from dask.distributed import Client
    except ImportError:
        raise ModelError("--scheduler needs dask[distributed] (pip install "
                         "'dobc-sym[dask]')") from None
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ModelError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
    try:
        yield client
    finally:
        client.close()


class Progress:
    """A bar with the runs done and an estimate of the time left, on stderr; redrawn at most
    ten times a second."""

    def __init__(self, total: int, enabled: bool, stream=None):
        self.total, self.enabled = total, enabled
        self.stream = stream or sys.stderr
        self.start = self.last = time.monotonic()
        self.width = 0

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if done < self.total and now - self.last < 0.1:
            return
        self.last = now
        bar = int(30 * done / self.total)
        rate = done / (now - self.start) if now > self.start else 0.0
        left = f", {_duration((self.total - done) / rate)} left" if rate > 0 and done < self.total \
            else ""
        line = f"[{'#' * bar}{'.' * (30 - bar)}] {done}/{self.total} runs{left}"
        self.stream.write("\r" + line.ljust(self.width))
        self.width = max(self.width, len(line))   # a shorter line blanks the longer one
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds // 60:.0f} min {seconds % 60:02.0f} s"
    return f"{seconds // 3600:.0f} h {seconds % 3600 // 60:02.0f} min"
