"""Another process keeping one core busy, for the real-time tests that must hold under load
(the brief's "a busy machine"): on this 2-core machine the run keeps the other core."""

from __future__ import annotations

import contextlib
import multiprocessing
import time
from dataclasses import dataclass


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


#: CPU time the hypervisor may take from this virtual machine during a run (jiffies of
#: 10 ms, summed over its CPUs, /proc/stat "steal") before a safe stop on the overrun budget
#: counts as the machine's and not the run's: 50 ms, the budget's one step 5 periods late or
#: about its 6 steps half a period late
STOLEN_LIMIT = 5


def stolen_jiffies() -> int:
    """The machine's steal time so far (jiffies): CPU time its hypervisor gave to others
    while it wanted to run (0 on bare metal or where the kernel does not count it)."""
    with open("/proc/stat", encoding="ascii") as stat:
        fields = stat.readline().split()
    return int(fields[8]) if len(fields) > 8 else 0


@dataclass
class MachineState:
    """What the machine gave a real-time run: the share of a core measured just before it
    (:func:`free_core_share`) and the steal time since then (:meth:`stolen`)."""

    share: float
    steal_at_start: int

    @classmethod
    def now(cls) -> MachineState:
        share = free_core_share()
        return cls(share, stolen_jiffies())

    def stolen(self) -> int:
        """Jiffies of steal time since :meth:`now`."""
        return stolen_jiffies() - self.steal_at_start

    def was_free(self) -> bool:
        """A core was free for the run and the hypervisor took no more than
        :data:`STOLEN_LIMIT` from the machine during it."""
        return self.share >= FREE_CORE_SHARE and self.stolen() < STOLEN_LIMIT


def assert_kept_real_time_or_stopped_safely(metrics: dict, machine: MachineState,
                                            said: str) -> bool:
    """The bound of a real-time test under load. With a core free for the run (a share of
    at least :data:`FREE_CORE_SHARE`, measured beside the hog, and less than
    :data:`STOLEN_LIMIT` of steal time during it) the run must have completed; on a machine
    loaded beyond the hog, or whose hypervisor took its CPUs meanwhile, it may instead have
    stopped safely on the overrun budget, or on the link's reply timeout or the device's
    watchdog after a stalled process (the drives off, its rows kept) — never otherwise.
    Returns whether it completed."""
    if metrics["status"] == "completed":
        return True
    assert not machine.was_free(), (
        f"a core was free (share {machine.share:.2f}, {machine.stolen()} jiffies stolen) "
        f"and the run did not complete: {said}")
    error = metrics.get("error") or ""
    if "real-time overrun" in error:
        assert metrics["failed_component"] is None, said
    else:
        # the PC stalled past the reply timeout, or past the device's watchdog first
        assert ("no reply to" in error or "device fault WATCHDOG" in error) \
            and "drives off" in error, said
        assert metrics["failed_component"] == "hardware", said
    return False
