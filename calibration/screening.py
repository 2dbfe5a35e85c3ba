"""Which measured runs a calibration can use, checked before any fitting.

Refused as a whole (:class:`calibration.data.DataError`, every reason at once):

- fewer than :data:`MIN_RUNS` runs (four to fit on, two to judge on);
- fewer than :data:`MIN_MOVING_RUNS` runs in which the gimbal moves (a position spread of
  at least :data:`calibration.replay.MOVING_SPREAD` times the position noise);
- runs that move the gimbal one way only: Coulomb friction and a constant torque cannot be
  told apart when every step goes the same way.

Left out, with the reason as a warning: a run that does not start at rest (its first rate
sample faster than :data:`calibration.data.START_RATE_LIMIT`), since every simulator
starts each run at rest. A run that barely moves is kept: where the gimbal stays put
it shows how much torque friction holds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calibration.data import DataError, Run, motion_at_start
from calibration.fit import Sigma
from calibration.replay import MOVING_SPREAD, moves
from calibration.simulate import position_quantum

MIN_RUNS = 6
MIN_MOVING_RUNS = 4


@dataclass(frozen=True)
class Screened:
    """The runs to calibrate on, and what was left out and why."""

    runs: list[Run]
    warnings: list[str]
    noise: Sigma


def screen(runs: Sequence[Run], axis: str) -> Screened:
    """The runs the calibration of gimbal ``axis`` can use (see the module notes).

    Raises
    ------
    DataError
        When the runs as a whole cannot be calibrated on, naming every reason and what
        is expected.
    """
    warnings = []
    kept = []
    for run in runs:
        reason = motion_at_start(run)
        if reason is None:
            kept.append(run)
        else:
            warnings.append(f"{reason}; left out")
    noise = Sigma.of(kept or list(runs), position_quantum(kept or list(runs)))
    problems = []
    if len(kept) < MIN_RUNS:
        left_out = f" ({len(runs) - len(kept)} left out: not at rest at the start)" \
            if len(kept) < len(runs) else ""
        problems.append(f"{len(kept)} usable run{'s' if len(kept) != 1 else ''}{left_out}: "
                        f"the calibration needs at least {MIN_RUNS} step tests of the {axis} "
                        f"gimbal (about two thirds to fit on, the rest held out to judge on)")
    moving = [r for r in kept if moves(r, noise.position)]
    if len(moving) < MIN_MOVING_RUNS:
        problems.append(f"the gimbal moves in {len(moving)} of the {len(kept)} runs (a position "
                        f"spread of at least {MOVING_SPREAD:g} x the noise, "
                        f"{1e6 * MOVING_SPREAD * noise.position:.0f} µrad); expected at least "
                        f"{MIN_MOVING_RUNS} runs with voltages that break the gimbal away")
    directions = {direction for r in moving for direction in travel_directions(r, noise)}
    if moving and len(directions) == 1:
        way = "up" if directions == {1} else "down"
        problems.append(f"every run moves the {axis} gimbal {way} only: friction and a constant "
                        f"torque cannot be told apart; expected steps of both signs (the "
                        f"thesis's step tests go +A, 0, -A, 0)")
    if problems:
        raise DataError(problems)
    return Screened(kept, warnings, noise)


def travel_directions(run: Run, noise: Sigma) -> set[int]:
    """The directions (+1 up, -1 down) in which ``run`` moves the gimbal by more than
    :data:`calibration.replay.MOVING_SPREAD` x the position noise from a point it visited
    before."""
    limit = MOVING_SPREAD * noise.position
    low = np.minimum.accumulate(run.position)
    high = np.maximum.accumulate(run.position)
    out = set()
    if np.any(run.position - low > limit):
        out.add(1)
    if np.any(high - run.position > limit):
        out.add(-1)
    return out
