"""Real-time pacing of a co-simulation against hardware: each step starts on an absolute
schedule t_wall0 + n h (never sleep(h), which accumulates drift), and the lateness of each
start, the duration of each step and the overruns are recorded.

An overrun is a step that ends after the next step's scheduled start; its lateness is by how
much (s). By default a run tolerates the overrun budget below (a shared machine stalls a
process now and then); a strict run gives its own largest number of overruns instead.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import numpy as np

from hardware.errors import HardwareError

SPIN = 0.0005  # s: sleep until this close to the deadline, then spin (sleep overshoots)
#: overrun budget. An overrun later than this many periods is late; one earlier is jitter,
#: counted and reported only (the next set-point goes out less than half a period late)
OVERRUN_JITTER_PERIODS = 0.5
#: at most this share of a run's steps may be late (rounded down; more: the machine does not
#: keep real time) ...
OVERRUN_SHARE = 0.02
#: ... and no overrun may be this many periods late (at 100 Hz 50 ms: the rig holds one
#: voltage for 60 ms, inside the device watchdog's default 100 ms). Measured overruns:
#: docs/performance.md.
OVERRUN_PERIODS = 5.0

#: niceness a real-time process asks for (the virtual gimbal stands in for a microprocessor
#: that nothing else runs on; the PC side of a paced run keeps the rig's schedule)
REALTIME_NICENESS = -20


def raise_priority(niceness: int = REALTIME_NICENESS) -> str:
    """Ask the scheduler to favour this process (a lower niceness); what it got, in words.

    Permitted to root or with CAP_SYS_NICE; otherwise the process keeps its priority and
    the text says so. Never raises.

    Parameters
    ----------
    niceness : int
        The niceness asked for (-20 .. 19; lower is favoured).
    """
    try:
        current = os.getpriority(os.PRIO_PROCESS, 0)
        if current > niceness:
            os.setpriority(os.PRIO_PROCESS, 0, niceness)
        return f"priority: niceness {os.getpriority(os.PRIO_PROCESS, 0)}"
    except (OSError, AttributeError) as exc:
        return f"priority: unchanged ({exc.__class__.__name__}: not permitted here)"


def overrun_budget_text() -> str:
    """The default overrun budget in words (help texts, the operator view)."""
    return (f"up to {OVERRUN_SHARE * 100:g} % of the steps later than "
            f"{OVERRUN_JITTER_PERIODS:g} period, none {OVERRUN_PERIODS:g} periods late")


#: how many overrun step indices the summary lists (the first ones)
OVERRUN_STEPS_LISTED = 20


def summarize(values: list[float]) -> dict:
    """Median, 99th percentile, maximum and count of a list of durations (s)."""
    if not values:
        return {"median_s": None, "p99_s": None, "max_s": None, "count": 0}
    a = np.asarray(values)
    return {"median_s": float(np.median(a)), "p99_s": float(np.percentile(a, 99)),
            "max_s": float(np.max(a)), "count": len(values)}


class PacingError(HardwareError):
    """Too many overruns: the run is stopped (safely: the master terminates every FMU)."""


class Pacer:
    """Absolute-schedule pacer for :func:`cosim.master.run`.

    Parameters
    ----------
    period : float
        Communication step h (s).
    max_overruns : int or None
        A strict run: steps allowed to end after the next step's start time, however
        late; one more stops the run. None: the overrun budget (up to
        :data:`OVERRUN_SHARE` of the steps :meth:`start` is given later than
        :data:`OVERRUN_JITTER_PERIODS` periods, none :data:`OVERRUN_PERIODS` periods
        late).
    clock, sleep : callables
        ``time.perf_counter`` and ``time.sleep`` by default (injectable for tests).

    Attributes
    ----------
    overruns : int
        Steps that ended after the next step's start.
    late_overruns : int
        Those later than the jitter (the budget's count; all of them in a strict run).
    overrun_steps : list of int
        Their indices, in order.
    worst_overrun : float
        The largest lateness of an overrun (s; 0 when none).
    """

    def __init__(self, period: float, max_overruns: int | None = None,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep):
        if not period > 0:
            raise ValueError(f"period must be positive, got {period!r}")
        self.period = period
        self.strict = max_overruns is not None
        self.max_overruns = max_overruns if self.strict else 0
        self.max_lateness = math.inf if self.strict else OVERRUN_PERIODS * period
        self.jitter = 0.0 if self.strict else OVERRUN_JITTER_PERIODS * period
        self.clock, self.sleep = clock, sleep
        self.t0 = 0.0
        self.lateness: list[float] = []   # start of step n minus its scheduled time (s)
        self.durations: list[float] = []  # wall time of step n (s)
        self.overruns = 0
        self.late_overruns = 0
        self.overrun_steps: list[int] = []
        self.worst_overrun = 0.0
        self._started = 0.0

    def start(self, steps: int | None = None) -> None:
        """The run begins; it has ``steps`` steps (the overrun budget's base; None: a
        budget of no overrun)."""
        if not self.strict:
            self.max_overruns = math.floor(OVERRUN_SHARE * steps) if steps else 0
        # the first step starts one period from now: initialisation jitter is not lateness
        self.t0 = self.clock() + self.period

    def deadline(self, n: int) -> float:
        return self.t0 + n * self.period

    def wait(self, n: int) -> None:
        """Block until step n's scheduled start."""
        target = self.deadline(n)
        now = self.clock()
        if target - now > SPIN:
            self.sleep(target - now - SPIN)
        while self.clock() < target:
            pass
        self._started = self.clock()
        self.lateness.append(self._started - target)

    def done(self, n: int) -> None:
        """Step n finished: count an overrun if it ended after step n + 1 should start."""
        end = self.clock()
        self.durations.append(end - self._started)
        late = end - self.deadline(n + 1)
        if late > 0:
            self.overruns += 1
            self.overrun_steps.append(n)
            self.worst_overrun = max(self.worst_overrun, late)
            if late > self.jitter:
                self.late_overruns += 1
            if self.late_overruns > self.max_overruns or late >= self.max_lateness:
                budget = (f"{self.overruns} overruns; {self.max_overruns} allowed"
                          if self.strict else
                          f"{self.late_overruns} later than {self.jitter * 1e3:g} ms; the "
                          f"budget allows {self.max_overruns}, none {self.max_lateness * 1e3:g}"
                          " ms late")
                raise PacingError(f"real-time overrun: step {n} ended {late * 1e3:.2f} ms "
                                  f"after the next step's start ({budget})")

    def summary(self) -> dict:
        """Median, 99th percentile and maximum of lateness and step time; the overruns
        (count, worst lateness in s, the first :data:`OVERRUN_STEPS_LISTED` step indices)
        and what was allowed."""
        step_time = summarize(self.durations)
        return {"period_s": self.period, "steps": len(self.durations),
                "lateness": summarize(self.lateness), "step_time": step_time,
                "overruns": self.overruns, "late_overruns": self.late_overruns,
                "max_overruns": self.max_overruns,
                "overrun_worst_s": self.worst_overrun,
                "overrun_steps": self.overrun_steps[:OVERRUN_STEPS_LISTED],
                "overrun_budget": "strict" if self.strict else {
                    "share": OVERRUN_SHARE, "jitter_s": self.jitter,
                    "max_lateness_s": self.max_lateness},
                "budget_used_p99": (step_time["p99_s"] or math.nan) / self.period}
