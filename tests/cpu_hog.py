"""Another process keeping one core busy, for the real-time tests that must hold under load
(the brief's "a busy machine"): on this 2-core machine the run keeps the other core."""

from __future__ import annotations

import contextlib
import multiprocessing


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
