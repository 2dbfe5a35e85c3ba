"""Step-test experiments: the thesis's identification experiment (Sect. 3.3).

A run is a rest at 0 V, a step of ``+A`` (or ``-A``) for ``t_on``, 0 V for ``t_off``, the
opposite step for ``t_on`` and 0 V for ``t_off``, 2 to 3 s in all. A data set is ten such runs
of one gimbal: eight with amplitudes spread over the gimbal's range and two in which the gimbal
barely breaks away (the stall torque ``K A / R`` 10 to 40 % above the break-away torque).

Every run is designed by simulating it: a run that comes within ``margin`` of an end of the
travel (in the recording or its pre-roll) is redrawn (another start position inside the
allowed range, which the failed attempt tells; a shorter ``t_on`` when the excursion itself is
too wide), and a barely-breaking-away run must move its encoder shaft by 5 counts to 8 mrad
before its second step starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .physics import (
    PERIOD,
    Plant,
    Sensors,
    Trajectory,
    breakaway_torque,
    settle,
    simulate,
    static_torque,
)

__all__ = [
    "BARELY_FACTOR",
    "DESIGNS",
    "Design",
    "DesignError",
    "DesignedRun",
    "StepTest",
    "barely_feasible",
    "design_runs",
]

BARELY_FACTOR = (1.15, 1.35)
"""Range the stall torque of a barely-breaking-away run is drawn in, relative to the break-away
torque (the brief asks for 1.1 to 1.4; the margin absorbs the 1 mV rounding)."""

_BARELY_MAX = 1.38
_DEAD_ZONE_MARGIN = 1.03  # a barely run's amplitude is at least 3 % above the dead zone


class DesignError(RuntimeError):
    """No run satisfying the design rules was found."""


@dataclass(frozen=True)
class StepTest:
    """One step test (all times whole multiples of the sample period).

    Parameters
    ----------
    amplitude : float
        Step height A (V), positive.
    first_sign : int
        +1: the run steps to +A first, then to -A; -1: the other way round.
    t_on : float
        Length of each step (s).
    t_off : float
        Length of the 0 V phase after each step (s).
    t_rest : float
        Length of the initial 0 V phase (s).
    period : float
        Sample period (s).
    """

    amplitude: float
    first_sign: int
    t_on: float
    t_off: float
    t_rest: float = 0.2
    period: float = PERIOD

    def _n(self, t: float) -> int:
        return round(t / self.period)

    @property
    def n_samples(self) -> int:
        """Number of samples (rows) of the run."""
        return self._n(self.t_rest) + 2 * self._n(self.t_on) + 2 * self._n(self.t_off)

    @property
    def duration(self) -> float:
        """Length of the run (s)."""
        return self.n_samples * self.period

    @property
    def second_step(self) -> int:
        """Index of the first sample of the second (opposite) step."""
        return self._n(self.t_rest) + self._n(self.t_on) + self._n(self.t_off)

    def voltage(self) -> np.ndarray:
        """The commanded voltage, one value per sample (V)."""
        n_rest, n_on, n_off = self._n(self.t_rest), self._n(self.t_on), self._n(self.t_off)
        u = np.zeros(self.n_samples)
        a = self.first_sign * self.amplitude
        u[n_rest : n_rest + n_on] = a
        k = n_rest + n_on + n_off
        u[k : k + n_on] = -a
        return u

    def with_t_on(
        self, t_on: float, min_duration: float = 2.0, max_duration: float = 3.0
    ) -> StepTest:
        """The same test with another ``t_on`` (rounded to the period, at least one sample),
        kept between ``min_duration`` and ``max_duration`` (s): ``t_off`` grows when the run
        would be shorter, and shrinks (to 0.5 s at least, then ``t_on`` too) when longer."""
        n_on = max(1, round(t_on / self.period))
        n_off = self._n(self.t_off)
        n_min = math.ceil(round(min_duration / self.period, 6))
        n_max = math.floor(round(max_duration / self.period, 6))
        n_rest = self._n(self.t_rest)
        if n_rest + 2 * n_on + 2 * n_off < n_min:
            n_off = math.ceil((n_min - n_rest - 2 * n_on) / 2)
        if n_rest + 2 * n_on + 2 * n_off > n_max:
            n_off = max(self._n(0.5), (n_max - n_rest - 2 * n_on) // 2)
            if n_rest + 2 * n_on + 2 * n_off > n_max:
                n_on = max(1, (n_max - n_rest - 2 * n_off) // 2)
        return StepTest(
            self.amplitude,
            self.first_sign,
            round(n_on * self.period, 9),
            round(n_off * self.period, 9),
            self.t_rest,
            self.period,
        )


@dataclass(frozen=True)
class Design:
    """Per-gimbal choices of the experiment.

    Parameters
    ----------
    amplitudes : tuple of float
        Lowest and highest amplitude of the ordinary runs (V).
    t_on : tuple of float
        ``t_on`` at the lowest and at the highest amplitude, interpolated linearly (s).
    t_off : tuple of float
        Range ``t_off`` is drawn from (s).
    barely_t_on : float
        ``t_on`` of the barely-breaking-away runs (s).
    margin : float
        Smallest distance to an end of the travel the true position may come (rad).
    middle : float
        Share of the travel at each end excluded from the first draw of a start position.
    """

    amplitudes: tuple[float, float]
    t_on: tuple[float, float]
    t_off: tuple[float, float]
    barely_t_on: float
    margin: float = 0.0125
    middle: float = 0.25


DESIGNS = {
    # light and fast: short steps
    "inner": Design(amplitudes=(0.3, 0.8), t_on=(0.25, 0.15), t_off=(0.8, 1.0), barely_t_on=0.15),
    "outer": Design(amplitudes=(0.25, 0.8), t_on=(0.5, 0.3), t_off=(0.75, 0.9), barely_t_on=0.3),
}
"""The experiment of each gimbal."""


@dataclass(frozen=True)
class DesignedRun:
    """A run of a data set with its noise-free simulation.

    Attributes
    ----------
    test : StepTest
        The voltage sequence.
    drawn_position : float
        Where the gimbal was put at rest before the pre-roll (rad).
    trajectory : Trajectory
        The simulated run (truth).
    barely : bool
        Whether the run is one in which the gimbal barely breaks away.
    stall_torque : float
        ``K A / R`` (N.m).
    breakaway : float
        The break-away torque in the first step's direction at the start position,
        ``Fc(theta) + Fs - s T_static(theta)`` (N.m), which a barely run's amplitude is set
        against.
    vibration_phase : float
        Phase of the vibration torque at the start of the pre-roll (rad); drawn for every run.
    """

    test: StepTest
    drawn_position: float
    trajectory: Trajectory
    barely: bool
    stall_torque: float
    breakaway: float
    vibration_phase: float

    @property
    def start_position(self) -> float:
        """True position at the start of the recording (rad)."""
        return self.trajectory.start_position


def barely_feasible(plant: Plant) -> bool:
    """Whether a barely-breaking-away amplitude above the dead zone exists for any effect.

    True when ``1.38 Fc R / K >= 1.03 dead_zone``: the amplitude whose stall torque is 38 %
    above the Coulomb friction (the smallest break-away torque of all the cases) clears the
    dead zone by 3 %.
    """
    return _BARELY_MAX * plant.coulomb * plant.R / plant.K >= _DEAD_ZONE_MARGIN * plant.dead_zone


def _excursion_first_half(traj: Trajectory, test: StepTest) -> float:
    shaft = traj.shaft[: test.second_step]
    return float(np.max(np.abs(shaft - shaft[0])))


def _design_one(
    plant: Plant,
    design: Design,
    rng: np.random.Generator,
    amplitude: float,
    first_sign: int,
    t_on: float,
    t_off: float,
    barely: bool,
    max_attempts: int = 40,
) -> DesignedRun:
    lsb = Sensors().lsb
    lo_ok = plant.lower + design.margin
    hi_ok = plant.upper - design.margin
    allowed = (plant.lower + design.middle * plant.span, plant.upper - design.middle * plant.span)
    phase = float(rng.uniform(0.0, 2.0 * math.pi))
    factor = float(rng.uniform(*BARELY_FACTOR))
    test = StepTest(amplitude, first_sign, t_on, t_off).with_t_on(t_on)
    travel_failures = 0
    for _ in range(max_attempts):
        x0 = float(rng.uniform(*allowed))
        stall = plant.K * test.amplitude / plant.R
        breakaway = 0.0
        if barely:
            start, _ = settle(plant, x0, vibration_phase=phase)
            t_static = static_torque(plant, start)
            sign = first_sign if t_static == 0.0 else (-1 if t_static > 0.0 else 1)
            breakaway = breakaway_torque(plant, start) + abs(t_static)
            amp = factor * breakaway * plant.R / plant.K
            amp = max(amp, _DEAD_ZONE_MARGIN * plant.dead_zone)
            amp = math.ceil(amp * 1000.0) / 1000.0
            stall = plant.K * amp / plant.R
            if stall / breakaway > _BARELY_MAX:
                allowed = (lo_ok, hi_ok)  # another start may see a smaller static torque
                continue
            test = StepTest(amp, sign, test.t_on, test.t_off)
        traj = simulate(plant, test.voltage(), x0, vibration_phase=phase)
        if not barely:
            start = traj.start_position
            breakaway = breakaway_torque(plant, start) - test.first_sign * static_torque(
                plant, start
            )
        lo = min(traj.theta_min, traj.preroll_min)
        hi = max(traj.theta_max, traj.preroll_max)
        inside = lo >= lo_ok and hi <= hi_ok
        moved = _excursion_first_half(traj, test)
        barely_ok = 5 * lsb <= moved <= 8e-3
        if inside and (barely_ok or not barely):
            return DesignedRun(test, x0, traj, barely, stall, breakaway, phase)
        if barely and not barely_ok:
            if moved < 5 * lsb:
                if factor < _BARELY_MAX - 0.02:
                    factor = min(factor * 1.05, _BARELY_MAX - 0.01)
                else:
                    test = test.with_t_on(test.t_on * 1.25)
            else:
                test = test.with_t_on(test.t_on * 0.8)
        if not inside:
            travel_failures += 1
            width = hi - lo
            if width > 0.85 * (hi_ok - lo_ok) or travel_failures % 4 == 0:
                test = test.with_t_on(test.t_on * 0.85)
            else:
                # the excursion relative to the drawn start tells where a start fits
                a = max(lo_ok, x0 + (lo_ok - lo) + 0.1 * (hi_ok - lo_ok - width))
                b = min(hi_ok, x0 + (hi_ok - hi) - 0.1 * (hi_ok - lo_ok - width))
                allowed = (a, b) if a < b else (lo_ok, hi_ok)
    raise DesignError(
        f"no run found for amplitude {amplitude} V (barely={barely}) in {max_attempts} attempts"
    )


def design_runs(
    plant: Plant,
    axis: str,
    rng: np.random.Generator,
    *,
    n_runs: int = 10,
    n_barely: int = 2,
    design: Design | None = None,
) -> list[DesignedRun]:
    """Design and simulate (noise-free) the step tests of a data set.

    Parameters
    ----------
    plant : Plant
        The gimbal with its effect (SI units).
    axis : str
        ``"inner"`` or ``"outer"``: chooses :data:`DESIGNS` unless ``design`` is given.
    rng : numpy.random.Generator
        Source of the amplitudes, signs, times, start positions and vibration phases.
    n_runs : int
        Number of runs (default 10).
    n_barely : int
        How many of them barely break away (default 2).
    design : Design, optional
        Overrides the per-gimbal choices.

    Returns
    -------
    list of DesignedRun
        In a random order; the ordinary runs' signs alternate between the orders
        (+A first, -A first), the barely runs step against the static torque first.

    Raises
    ------
    DesignError
        When a run cannot be placed inside the travel.
    """
    design = design or DESIGNS[axis]
    n_normal = n_runs - n_barely
    a_lo, a_hi = design.amplitudes
    if n_normal > 1:
        base = np.linspace(a_lo, a_hi, n_normal)
        spacing = (a_hi - a_lo) / (n_normal - 1)
        amps = base + rng.uniform(-0.3, 0.3, n_normal) * spacing
    else:
        amps = rng.uniform(a_lo, a_hi, max(n_normal, 0))
    amps = np.round(np.clip(amps, 0.05, 24.0), 3)
    signs = np.resize(np.array([1, -1]), n_normal)
    signs = rng.permutation(signs)
    barely_signs = rng.permutation(np.resize(np.array([1, -1]), n_barely))
    plan: list[tuple[float, int, float, float, bool]] = []
    for a, s in zip(amps.tolist(), signs.tolist(), strict=True):
        x = (a - a_lo) / (a_hi - a_lo) if a_hi > a_lo else 0.0
        t_on = design.t_on[0] + min(max(x, 0.0), 1.0) * (design.t_on[1] - design.t_on[0])
        t_off = float(rng.uniform(*design.t_off))
        plan.append((a, int(s), t_on, t_off, False))
    for s in barely_signs.tolist():
        t_off = float(rng.uniform(*design.t_off))
        plan.append((0.0, int(s), design.barely_t_on, t_off, True))
    order = rng.permutation(len(plan))
    runs = []
    for k in order.tolist():
        a, s, t_on, t_off, barely = plan[k]
        runs.append(_design_one(plant, design, rng, a, s, t_on, t_off, barely))
    return runs
