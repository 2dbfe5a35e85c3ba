"""Replay measured runs through the plant code of models/ (the code the plant FMUs run).

The calibration fits with its own fast simulator (calibration/simulate.py); the figures it
reports (fit before and after) are computed here, with :class:`models.nonlinear.
NonlinearPlant` built from the parameter files it writes, so they hold for the model a
user actually loads.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from analysis.metrics import fit_percent
from calibration.data import Run
from models.nonlinear import NonlinearPlant
from models.params import ParameterSet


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

    @property
    def fit(self) -> float:
        """Fit % (3.9) of the position."""
        return fit_percent(self.run.position, self.position)


def replay(params: ParameterSet, run: Run) -> Replay:
    """Simulate ``run``'s voltages with the non-linear plant of ``params``.

    Sample k of a run is the measurement at ``t_k``; the voltage of row k is applied from
    ``t_k`` to ``t_{k+1}`` (the rig's zero-order hold). The plant starts at rest at the
    run's first measured position.
    """
    plant = NonlinearPlant(params)
    lower, upper = plant.lower, plant.upper
    margin = plant.START_MARGIN
    plant.reset(float(np.clip(run.position[0], lower - margin, upper + margin)))
    n = run.samples
    position, current = np.empty(n), np.empty(n)
    position[0], current[0] = plant.position, plant.current
    for k in range(1, n):
        plant.step(float(run.voltage[k - 1]), float(run.time[k] - run.time[k - 1]))
        position[k], current[k] = plant.position, plant.current
    return Replay(run, position, current)


def replay_all(params: ParameterSet, runs: Sequence[Run]) -> list[Replay]:
    """:func:`replay` of every run."""
    return [replay(params, run) for run in runs]


def mean_fit(replays: Sequence[Replay]) -> float:
    """Mean over the runs of the position fit % (3.9)."""
    return float(np.mean([r.fit for r in replays]))


def position_rms(replays: Sequence[Replay]) -> float:
    """RMS position error over all samples of all runs (rad)."""
    errors = np.concatenate([r.position_error for r in replays])
    return float(np.sqrt(np.mean(errors * errors)))
