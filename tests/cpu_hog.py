"""Another process keeping one core busy, for the real-time tests that must hold under load
(the brief's "a busy machine"): on this 2-core machine the run keeps the other core."""

from __future__ import annotations

import contextlib
import multiprocessing
import time


def _spin() -> None:
    while True:
        pass


@contextlib.contextmanager
def one_core_busy():
    """A busy-loop process (not pinned: the scheduler places it), killed at the end."""
    hog = multiprocessing.get_context("spawn").Process(target=_spin, daemon=True)
    hog.start()
    try:
        yield hog
    finally:
        hog.kill()
        hog.join(10)


#: share of a core a spinning process must get for the machine to count as "one core
#: busy" (the hog) and no more: alone on a free core it gets about 1.0; sharing a core with
#: one more runnable process about 0.5
FREE_CORE_SHARE = 0.8


def free_core_share(seconds: float = 0.5) -> float:
    """The share of one core this process gets while it spins for ``seconds`` of wall
    time (its CPU time over the wall time): about 1 when a core is free for it."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        pass
    return (time.process_time() - cpu0) / (time.perf_counter() - wall0)


def assert_kept_real_time_or_stopped_safely(metrics: dict, share: float, said: str) -> bool:
    """The bound of a real-time test under load. With a core free for the run (``share``
    at least :data:`FREE_CORE_SHARE`, measured beside the hog) the run must have completed;
    on a machine loaded beyond the hog it may instead have stopped safely on the overrun
    budget (the drives off, its rows kept) — never otherwise. Returns whether it completed.
    """
    if metrics["status"] == "completed":
        return True
    assert share < FREE_CORE_SHARE, (
        f"a core was free (share {share:.2f}) and the run did not complete: {said}")
    assert "real-time overrun" in (metrics.get("error") or ""), said
    assert metrics["failed_component"] is None, said
    return False
