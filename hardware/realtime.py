"""Real-time pacing of a co-simulation against hardware: each step starts on an absolute
schedule t_wall0 + n h (never sleep(h), which accumulates drift), and the lateness of each
start, the duration of each step and the overruns are recorded."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

SPIN = 0.0005  # s: sleep until this close to the deadline, then spin (sleep overshoots)


def summarize(values: list[float]) -> dict:
    """Median, 99th percentile, maximum and count of a list of durations (s)."""
    if not values:
        return {"median_s": None, "p99_s": None, "max_s": None, "count": 0}
    a = np.asarray(values)
    return {"median_s": float(np.median(a)), "p99_s": float(np.percentile(a, 99)),
            "max_s": float(np.max(a)), "count": len(values)}


class PacingError(Exception):
    """Too many overruns: the run is stopped (safely: the master terminates every FMU)."""


class Pacer:
    """Absolute-schedule pacer for :func:`cosim.master.run`.

    Parameters
    ----------
    period : float
        Communication step h (s).
    max_overruns : int
        Steps allowed to end after the next step's start time; one more stops the run.
    clock, sleep : callables
        ``time.perf_counter`` and ``time.sleep`` by default (injectable for tests).
    """

    def __init__(self, period: float, max_overruns: int = 0,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep):
        if not period > 0:
            raise ValueError(f"period must be positive, got {period!r}")
        self.period = period
        self.max_overruns = max_overruns
        self.clock, self.sleep = clock, sleep
        self.t0 = 0.0
        self.lateness: list[float] = []   # start of step n minus its scheduled time (s)
        self.durations: list[float] = []  # wall time of step n (s)
        self.overruns = 0
        self._started = 0.0

    def start(self) -> None:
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
        if end > self.deadline(n + 1):
            self.overruns += 1
            if self.overruns > self.max_overruns:
                raise PacingError(f"real-time overrun: step {n} ended "
                                  f"{(end - self.deadline(n + 1)) * 1e3:.2f} ms after the next "
                                  f"step's start ({self.overruns} overruns, "
                                  f"{self.max_overruns} allowed)")

    def summary(self) -> dict:
        """Median, 99th percentile and maximum of lateness and step time, overruns."""
        step_time = summarize(self.durations)
        return {"period_s": self.period, "steps": len(self.durations),
                "lateness": summarize(self.lateness), "step_time": step_time,
                "overruns": self.overruns, "max_overruns": self.max_overruns,
                "budget_used_p99": (step_time["p99_s"] or math.nan) / self.period}
