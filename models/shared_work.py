"""Independent pieces of work on the cores this process may use: the calibration's
trajectories of the compiled plant (models.compiled.run_sets).

Every (parameter set, run) trajectory of a batch is independent of the others and writes
its own slice of the outputs, so running them on several threads gives the same bits as
one thread. A ctypes call of a ``CDLL`` function releases the GIL, so the threads run the
C code at the same time.

The threads share the work, they do not split it: each takes the next piece from one
counter until none is left, and the calling thread, when none is left, also computes the
pieces a helper still holds. A fixed split waits at its end for its slowest part, and on a
busy machine that is a thread the OS descheduled for a whole time slice (several pieces'
time); here a batch ends when its pieces are done, whoever did them. Every piece is
computed into its thread's own scratch and published once, under a lock, so a helper that
finishes a piece the calling thread already did changes nothing.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait
from typing import TypeVar

Work = TypeVar("Work")
Result = TypeVar("Result")

_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()
#: the threads a batch may use (None: one per CPU this process may run on)
_threads: int | None = None


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def set_threads(threads: int | None) -> None:
    """Use at most ``threads`` threads per batch from now on (None: one per usable CPU).
    A process that is one of several running batches side by side (tools/confusion.py's
    pool) sets 1, as its siblings already fill the other cores."""
    global _threads
    if threads is not None and threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    _threads = threads


def threads_for(count: int) -> int:
    """How many threads a batch of ``count`` pieces runs on."""
    return max(1, min(count, usable_cpus() if _threads is None else _threads))


def _helpers(count: int) -> ThreadPoolExecutor:
    """The process's helper threads, at least ``count`` of them (made once, kept)."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < count:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(max_workers=count, thread_name_prefix="shared-work")
            _pool_size = count
        return _pool


def run_shared(count: int, compute: Callable[[int, Work], Result],
               publish: Callable[[int, Result], None], make_work: Callable[[], Work],
               threads: int | None = None) -> None:
    """Compute every piece ``i`` of ``range(count)`` and publish it, on :func:`threads_for`
    threads (or ``threads``), the calling one among them, which never waits long for
    another: a piece a helper still holds when none is left to take, the calling thread
    computes as well, and the first result is published.

    Parameters
    ----------
    count : int
        Number of pieces.
    compute : callable
        ``compute(i, work)``: piece ``i``'s result, made with the thread's own scratch
        ``work`` and written nowhere else. Its long part must release the GIL (a ctypes
        call does) for the threads to gain; it must give the same result on every thread.
    publish : callable
        ``publish(i, result)``: puts a result where the caller reads it; called once per
        piece, under a lock, before this function returns.
    make_work : callable
        Makes one thread's scratch.
    threads : int, optional
        Threads to use instead of :func:`threads_for`'s.
    """
    n = threads_for(count) if threads is None else max(1, min(count, threads))
    if n == 1:
        work = make_work()
        for i in range(count):
            publish(i, compute(i, work))
        return
    done = bytearray(count)
    lock = threading.Lock()
    counter = itertools.count()  # next() of it is atomic under the GIL

    def finish(i: int, result) -> None:
        with lock:
            if not done[i]:
                done[i] = 1
                publish(i, result)

    def drain(work) -> float:
        """Take and finish pieces until none is left; the mean seconds of one."""
        taken, t0 = 0, time.perf_counter()
        for i in counter:
            if i >= count:
                break
            finish(i, compute(i, work))
            taken += 1
        return (time.perf_counter() - t0) / max(taken, 1)

    helpers = [_helpers(n - 1).submit(drain, make_work()) for _ in range(n - 1)]
    work = make_work()
    piece_seconds = drain(work)
    # the pieces still held: let a helper end the one it is in for about a piece's time,
    # then do it here too (a helper the OS descheduled would hold the batch a time slice)
    wait(helpers, timeout=piece_seconds)
    for i in range(count):
        if not done[i]:
            finish(i, compute(i, work))
    for helper in helpers:
        if helper.done():
            helper.result()  # raises what a helper raised


__all__ = ["run_shared", "set_threads", "threads_for", "usable_cpus"]
