"""models/shared_work.py: pieces shared among threads, every piece published once, the
same results as one thread, and a calling thread that does not wait for a stalled helper."""

from __future__ import annotations

import threading
import time

import pytest

from models import shared_work


def squares(count: int, threads: int, compute=None) -> tuple[list, list]:
    published, calls = [None] * count, []

    def default(i, work):
        calls.append(i)
        return i * i

    def publish(i, result):
        assert published[i] is None, f"piece {i} published twice"
        published[i] = result

    shared_work.run_shared(count, compute or default, publish, lambda: None, threads=threads)
    return published, calls


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_every_piece_is_published_once_with_its_result(threads):
    published, calls = squares(50, threads)
    assert published == [i * i for i in range(50)]
    assert sorted(set(calls)) == list(range(50))


def test_each_thread_has_its_own_scratch():
    seen: dict[int, set] = {}

    def compute(i, work):
        seen.setdefault(id(work), set()).add(threading.get_ident())
        time.sleep(0.001)  # releases the GIL: the helper takes pieces too
        return i

    published = [None] * 40
    shared_work.run_shared(40, compute, published.__setitem__, object, threads=2)
    assert published == list(range(40))
    assert all(len(threads) == 1 for threads in seen.values())


def test_a_stalled_helper_does_not_hold_the_batch():
    """A helper that stalls in its piece for 3 s (as one the OS descheduled would, for a
    time slice): the calling thread does every piece itself, that one too, and returns
    before the helper wakes; the helper's late result is not published again. (The calling
    thread's first piece waits until the helper holds one; its other pieces take
    microseconds, so 3 s is beyond any load.)"""
    caller = threading.get_ident()
    holding, woke = threading.Event(), threading.Event()

    def compute(i, work):
        if threading.get_ident() != caller:
            holding.set()
            time.sleep(3.0)
            woke.set()
        elif not holding.is_set():
            assert holding.wait(10.0), "the helper never took a piece"
        return -i

    published, _ = squares(20, 2, compute)
    assert holding.is_set() and not woke.is_set()
    assert published == [-i for i in range(20)]
    assert woke.wait(10.0)  # the helper ends; its result changed nothing
    assert published == [-i for i in range(20)]


def test_threads_setting_is_checked_and_bounds_the_batch(monkeypatch):
    with pytest.raises(ValueError, match="threads must be at least 1"):
        shared_work.set_threads(0)
    monkeypatch.setattr(shared_work, "_threads", None)
    assert shared_work.threads_for(1) == 1
    assert shared_work.threads_for(1000) == shared_work.usable_cpus()
    monkeypatch.setattr(shared_work, "_threads", 1)
    assert shared_work.threads_for(1000) == 1


def test_an_error_in_a_piece_reaches_the_caller():
    def compute(i, work):
        if i == 7:
            raise RuntimeError("piece 7")
        return i

    with pytest.raises(RuntimeError, match="piece 7"):
        shared_work.run_shared(10, compute, lambda i, r: None, lambda: None, threads=1)
