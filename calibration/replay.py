"""Replay measured runs through the plant the plant FMUs run (the compiled plant,
models/compiled.py), one run at a time as an FMU steps it.

The figures a calibration reports (fit before and after) are computed here, with the
non-linear plant built from the parameter files it writes, so they hold for the model a
user actually loads (``build.py --calibrated``, a plant FMU's ``parameter_file``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calibration.data import Run
from measures.accuracy import fit_percent, pooled_fit_percent, rms
from models.compiled import CompiledPlant
from models.params import ParameterSet
from models.plant import Plant


@dataclass(frozen=True)
class Replay:
    """A model's outputs at the samples of one run.

    Attributes
    ----------
    run : Run
        The measured run.
    position : ndarray
        Model position (rad).
    current : ndarray
        Model current (A).
    """

    run: Run
    position: np.ndarray
    current: np.ndarray

    @property
    def position_error(self) -> np.ndarray:
        """Model minus measured position (rad)."""
        return self.position - self.run.position

    @property
    def current_error(self) -> np.ndarray:
        """Model minus measured current (A)."""
        return self.current - self.run.current

    def fit(self, noise: float) -> Figure:
        """Fit % (3.9) of the position, for a run that moves (:func:`moves`)."""
        if not moves(self.run, noise):
            return Figure(None, f"not computed: the run moves by "
                                f"{1e6 * float(np.ptp(self.run.position)):.0f} µrad, less "
                                f"than {MOVING_SPREAD:g} x the position noise, and fit "
                                f"(3.9) divides by that spread")
        return bounded(fit_percent(self.run.position, self.position))


#: a run moves, for fit % (3.9), when its position spread is at least this many times the
#: position noise; a smaller spread in the denominator makes the figure meaningless
MOVING_SPREAD = 10.0


def moves(run: Run, noise: float) -> bool:
    """Whether ``run``'s position spans at least :data:`MOVING_SPREAD` x ``noise`` (rad)."""
    return float(np.ptp(run.position)) >= MOVING_SPREAD * noise


@dataclass(frozen=True)
class Figure:
    """A fit % (3.9) figure (None where it cannot be computed) and, where it is None or
    below -100 %, why."""

    value: float | None
    reason: str | None = None


def bounded(value: float) -> Figure:
    """``value`` with the reason a fit below -100 % has: an error more than twice the
    spread."""
    if value < -100.0:
        return Figure(value, "below -100 %: the model's error is more than twice the runs' "
                             "own spread about their means")
    return Figure(value)


def replay(params: ParameterSet, run: Run, quantum: float = 0.0) -> Replay:
    """Simulate ``run``'s voltages with the non-linear plant of ``params``.

    Sample k of a run is the measurement at ``t_k``; the voltage of row k is applied from
    ``t_k`` to ``t_{k+1}`` (the rig's zero-order hold). The plant starts at rest at the
    run's first measured position. That position is the true one rounded to an encoder
    count (``quantum``, rad): as in the fit (calibration.fit.Problem.errors), the model's
    trajectory is shifted by its mean error over the run, within half a count, so that the
    rounding of where a run starts is not counted as a model error.
    """
    plant = CompiledPlant(params, "nonlinear")
    lower, upper = params.value("travel.lower"), params.value("travel.upper")
    margin = Plant.START_MARGIN
    plant.reset(float(np.clip(run.position[0], lower - margin, upper + margin)))
    n = run.samples
    position, current = np.empty(n), np.empty(n)
    position[0], current[0] = plant.position, plant.current
    for k in range(1, n):
        plant.step(float(run.voltage[k - 1]), float(run.time[k] - run.time[k - 1]))
        position[k], current[k] = plant.position, plant.current
    offset = float(np.mean(position[1:] - run.position[1:])) if n > 1 else 0.0
    position -= float(np.clip(offset, -0.5 * quantum, 0.5 * quantum))
    return Replay(run, position, current)


def replay_all(params: ParameterSet, runs: Sequence[Run], quantum: float = 0.0
               ) -> list[Replay]:
    """:func:`replay` of every run."""
    return [replay(params, run, quantum) for run in runs]


def pooled_fit(replays: Sequence[Replay]) -> Figure:
    """Fit % (3.9) of the position pooled over every sample of the runs
    (:func:`measures.accuracy.pooled_fit_percent`): a run that barely moves weighs little
    instead of dividing by its own tiny spread."""
    try:
        value = pooled_fit_percent([r.run.position for r in replays],
                                   [r.position for r in replays])
    except ValueError:
        return Figure(None, "not computed: no held-out run moves")
    return bounded(value)


def position_rms(replays: Sequence[Replay]) -> float:
    """RMS position error over all samples of all runs (rad)."""
    return rms(np.concatenate([r.position_error for r in replays]))


def current_rms(replays: Sequence[Replay]) -> float:
    """RMS current error over all samples of all runs (A)."""
    return rms(np.concatenate([r.current_error for r in replays]))
