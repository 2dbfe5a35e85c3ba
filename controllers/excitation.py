"""Open-loop excitation for identification: the thesis's voltage step tests (Sect. 3.3,
Figs 3.7, 3.11, 3.18: a voltage step, the voltage removed, the opposite step, removed)."""

from __future__ import annotations

import math


class StepTest:
    """Voltage steps: after ``delay``, ``cycles`` times: +amplitude for ``on_time``, 0 for
    ``off_time``, then (``alternate``) -amplitude for ``on_time`` and 0 for ``off_time``.

    Parameters
    ----------
    amplitude : float
        Step voltage (V).
    on_time, off_time : float
        Duration of a step and of the pause after it (s), > 0 and >= 0.
    delay : float
        Rest before the first step (s), >= 0.
    cycles : int
        Number of step pairs (or single steps when not alternating), >= 1.
    alternate : bool
        Follow each step by the opposite one.
    """

    def __init__(self, amplitude: float, on_time: float, off_time: float, delay: float = 0.0,
                 cycles: int = 1, alternate: bool = True):
        for name, value, low in (("on_time", on_time, 0.0), ("off_time", off_time, 0.0),
                                 ("delay", delay, 0.0)):
            if not (math.isfinite(value) and value >= low):
                raise ValueError(f"{name} must be a finite number >= {low:g}, got {value!r}")
        if on_time <= 0:
            raise ValueError(f"on_time must be positive, got {on_time!r}")
        if cycles < 1:
            raise ValueError(f"cycles must be >= 1, got {cycles!r}")
        if not math.isfinite(amplitude):
            raise ValueError(f"amplitude must be finite, got {amplitude!r}")
        self.amplitude, self.on_time, self.off_time = amplitude, on_time, off_time
        self.delay, self.cycles, self.alternate = delay, cycles, alternate
        self.period = (2 if alternate else 1) * (on_time + off_time)

    @property
    def duration(self) -> float:
        """Time until the last pause ends (s)."""
        return self.delay + self.cycles * self.period

    def __call__(self, t: float) -> float:
        """Voltage (V) held from time ``t`` on (right-continuous: the step starts at its
        instant)."""
        # shifted by a nanosecond: a communication point t0 + n h that lands on an edge up to
        # rounding counts as after the edge, whichever way the rounding went
        s = t - self.delay + 1e-9
        if s < 0 or s >= self.cycles * self.period:
            return 0.0
        phase = math.fmod(s, self.period)
        half = self.on_time + self.off_time
        sign = 1.0
        if self.alternate and phase >= half:
            phase -= half
            sign = -1.0
        return sign * self.amplitude if phase < self.on_time else 0.0

    def get_state(self) -> tuple[float, ...]:
        return ()

    def set_state(self, state: tuple[float, ...]) -> None:
        pass
