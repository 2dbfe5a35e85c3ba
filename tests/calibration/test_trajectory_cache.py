"""The fitting simulator keeps the trajectories of the parameter sets it has simulated
(calibration/trajectory_cache.py): a parameter set asked for again on the same runs gets
the same bits the compiled plant computes anew, and what is kept stays within its bound."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.data import Run
from calibration.pipeline import travel_of
from calibration.simulate import RunBatch, simulate
from calibration.trajectory_cache import TrajectoryCache
from models.compiled import ParameterSets, run_sets, template
from models.params import load_builtin

PARAMS = load_builtin("outer")
DT = 0.01


def step_run(name: str, volts: float, start: float) -> Run:
    """0.2 s at rest, ``volts`` for 0.4 s, 0.4 s at rest (1 s at 100 Hz); the measured
    values are the start position, only the voltage and the start matter here."""
    time = np.arange(100) * DT
    voltage = np.where((time >= 0.2) & (time < 0.6), volts, 0.0)
    flat = np.full(100, start)
    return Run(name, time, voltage, flat, np.zeros(100), np.zeros(100))


RUNS = [step_run("up", 0.6, 1.95), step_run("down", -0.5, 2.0)]
TRAVEL = travel_of(PARAMS)
#: the base model's Coulomb friction (N.m): the gimbal sticks at rest and breaks away
COULOMB = 0.005


def coefficients(inertia_scales) -> dict[str, np.ndarray]:
    """One parameter set per scale of the file's inertia J, the rest the file's (and
    :data:`COULOMB`)."""
    v = PARAMS.value
    base = {"J": v("motor.J"), "B": v("motor.B"), "coulomb": COULOMB,
            "dead_zone": v("input.dead_zone"), "filter_hz": v("input.filter_hz"),
            "R": v("motor.R"), "K": v("motor.K")}
    return {k: np.array([value * (s if k == "J" else 1.0) for s in inertia_scales])
            for k, value in base.items()}


def test_kept_trajectories_are_the_bits_the_plant_computes_again():
    """A call with two sets simulated before, and a new set asked for twice, gives what a
    batch that kept nothing gives, bit for bit; only the new set is simulated."""
    batch = RunBatch(RUNS)
    simulate(batch, TRAVEL, coefficients([1.0, 1.3]))
    assert (batch.trajectories.hits, batch.trajectories.misses) == (0, 2)
    asked = coefficients([1.3, 0.7, 0.7, 1.0])
    again = simulate(batch, TRAVEL, asked)
    assert (batch.trajectories.hits, batch.trajectories.misses) == (3, 3)
    fresh = simulate(RunBatch(RUNS), TRAVEL, asked)
    for kept, anew in zip(again, fresh, strict=True):
        assert kept.tobytes() == anew.tobytes()
    position = again[0]
    assert np.ptp(position[0, 0]) > 1e-3  # the gimbal moved: the trajectories are not trivial
    assert not np.array_equal(position[0], position[1])  # and the sets differ


def test_what_a_caller_does_with_the_outputs_does_not_reach_what_is_kept():
    batch = RunBatch(RUNS)
    asked = coefficients([1.0])
    first = simulate(batch, TRAVEL, asked)
    want = first[0].copy()
    first[0][:] = np.nan
    assert np.array_equal(simulate(batch, TRAVEL, asked)[0], want)


def sets_of(inertias) -> ParameterSets:
    sets = ParameterSets(template(PARAMS), len(inertias))
    sets.set("motor.J", inertias)
    return sets


def test_the_least_recently_used_go_first_within_the_budget():
    voltage = np.stack([r.voltage for r in RUNS])
    start = np.array([1.95, 2.0])
    computed = []

    def compute(sets: ParameterSets) -> np.ndarray:
        computed.append(sets.count)
        return run_sets("nonlinear", sets, voltage, start, DT)[0]

    one = np.empty((len(RUNS), 100, 4)).nbytes
    cache = TrajectoryCache(budget=2 * one)
    j = PARAMS.value("motor.J")
    cache.trajectories(sets_of([j, 1.1 * j]), compute)
    cache.trajectories(sets_of([j]), compute)          # j is now the most recent
    cache.trajectories(sets_of([1.2 * j]), compute)    # 1.1 j goes
    assert len(cache) == 2 and cache.kept_bytes <= cache.budget
    cache.trajectories(sets_of([j, 1.2 * j]), compute)
    assert computed == [2, 1]
    cache.trajectories(sets_of([1.1 * j]), compute)
    assert computed == [2, 1, 1]


def test_a_trajectory_larger_than_the_budget_is_computed_and_not_kept():
    voltage = np.stack([r.voltage for r in RUNS])
    cache = TrajectoryCache(budget=1000)
    out = cache.trajectories(sets_of([PARAMS.value("motor.J")]),
                             lambda s: run_sets("nonlinear", s, voltage, np.array([1.95, 2.0]),
                                                DT)[0])
    assert out.shape == (1, len(RUNS), 100, 4) and len(cache) == 0 and cache.kept_bytes == 0


@pytest.mark.parametrize("count", [1, 3])
def test_parameter_set_rows_and_subsets(count):
    """ParameterSets.row is a set's bytes and subset keeps the rows asked for, in order."""
    j = PARAMS.value("motor.J")
    sets = sets_of([j * (1 + k / 10) for k in range(count)])
    sub = sets.subset(list(range(count))[::-1])
    assert [sub.row(k) for k in range(count)] == [sets.row(k) for k in range(count)][::-1]
    assert len(sets.row(0)) == sets.size
