"""Stick-slip friction (models/friction.py) in the non-linear plant: against solve_ivp with
events for the break-away and the stop (tests/support/plant_reference.py), and the behaviour a
true rest state must show: a gimbal under a torque below break-away does not move at all,
a sliding gimbal stops and stays, and the threshold is where the friction law puts it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models import load_builtin
from models.nonlinear import NonlinearPlant
from models.params import ParameterSet
from tests.support import plant_reference as ref
from tests.support.plants import COULOMB, MIDDLE, base_model

DT = 0.01  # s
ON = {"inner": 12, "outer": 30}  # samples of a step: the light inner gimbal is fast


def threshold_voltage(params: ParameterSet, breakaway: float) -> float:
    """Steady voltage whose stall torque K u / R equals ``breakaway`` (V)."""
    return breakaway * params.value("motor.R") / params.value("motor.K")


def steps(levels, on=30, off=50):
    out = [0.0] * 10
    for level in levels:
        out += [level] * on + [0.0] * off
    return out


def run(plant, volts, start):
    plant.reset(start)
    rows = []
    for v in volts:
        plant.step(v, DT)
        rows.append(list(plant.x))
    return np.array(rows)


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize(("effects", "extra", "stribeck"), [
    (None, None, {}),
    ({"stribeck_friction": {"torque": 0.003, "velocity": 0.05}}, None,
     {"stribeck": 0.003, "velocity": 0.05}),
    ({"harness_spring": {"stiffness": 0.05, "rest_position": 0.0}}, "spring", {}),
    ({"cogging": {"amplitude": 0.002, "cycles": 60.0, "phase": 0.3}},
     lambda th, w: 0.002 * math.sin(60.0 * th + 0.3), {}),
], ids=["coulomb", "stribeck", "spring", "cogging"])
def test_stick_slip_matches_solve_ivp_with_events(axis, effects, extra, stribeck):
    if extra == "spring":  # the spring is slack a little off the middle
        rest = MIDDLE[axis] - 0.01
        effects = {"harness_spring": {"stiffness": 0.05, "rest_position": rest}}
        extra = lambda th, w: -0.05 * (th - rest)  # noqa: E731
    params = base_model(axis, effects=effects)
    u0 = threshold_voltage(params, COULOMB[axis] + stribeck.get("stribeck", 0.0))
    # steps well above break-away, barely above it, and below it, both ways
    volts = steps([2.2 * u0, -2.2 * u0, 1.08 * u0, -1.08 * u0, 0.9 * u0, -1.6 * u0], on=ON[axis])
    plant = NonlinearPlant(params)
    got = run(plant, volts, MIDDLE[axis])
    want = ref.integrate_stick_slip(params, [0, 0, 0, MIDDLE[axis]], volts, DT,
                                    COULOMB[axis], extra=extra, **stribeck)
    assert np.ptp(want[:, 3]) > 5e-3  # it moves, and stays clear of the end stops
    assert plant.lower < np.min(want[:, 3]) and np.max(want[:, 3]) < plant.upper
    assert np.max(np.abs(got[:, 3] - want[:, 3])) < 5e-6  # rad
    assert np.max(np.abs(got[:, 2] - want[:, 2])) < 5e-5  # rad/s
    # the rest phases are the reference's, sample for sample, and exactly at rest
    assert np.array_equal(got[:, 2] == 0.0, want[:, 2] == 0.0)
    assert (got[:, 2] == 0.0).sum() > 100


@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_a_torque_below_break_away_moves_nothing(axis):
    params = base_model(axis)
    plant = NonlinearPlant(params)
    u = 0.97 * threshold_voltage(params, COULOMB[axis])
    assert u > plant.dead_zone  # the voltage passes, current flows
    got = run(plant, [u] * 200 + [-u] * 200, MIDDLE[axis])
    assert np.all(got[:, 3] == MIDDLE[axis]) and np.all(got[:, 2] == 0.0)
    # the armature still follows the voltage: i = u / R at rest
    assert got[190, 1] == pytest.approx(u / params.value("motor.R"), rel=1e-6)
    assert plant.stuck


@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_break_away_is_at_the_coulomb_torque(axis):
    params = base_model(axis)
    u = threshold_voltage(params, COULOMB[axis])
    below = run(NonlinearPlant(params), [0.995 * u] * 150, MIDDLE[axis])
    above = run(NonlinearPlant(params), [1.005 * u] * 150, MIDDLE[axis])
    assert np.all(below[:, 3] == MIDDLE[axis])
    assert above[-1, 3] > MIDDLE[axis] + 1e-6


def test_stribeck_raises_break_away_but_not_the_sliding_friction():
    params = base_model("outer", effects={"stribeck_friction": {"torque": 0.003,
                                                                "velocity": 0.05}})
    plant = NonlinearPlant(params)
    assert plant.friction.breakaway == pytest.approx(0.008)
    # between Fc and Fc + Fs: the gimbal at rest stays at rest ...
    u = threshold_voltage(params, 0.0065)
    at_rest = run(plant, [u] * 100, MIDDLE["outer"])
    assert np.all(at_rest[:, 2] == 0.0)
    # ... but once sliding (pushed off by a pulse) it keeps sliding at that torque
    sliding = run(plant, [3 * u] * 20 + [u] * 100, MIDDLE["outer"])
    assert np.all(sliding[20:, 2] > 0.0)


def test_a_spring_stronger_than_friction_pulls_the_gimbal_until_friction_holds():
    k, rest = 0.5, 1.93
    params = base_model("outer", effects={"harness_spring": {"stiffness": k,
                                                             "rest_position": rest}})
    plant = NonlinearPlant(params)
    got = run(plant, [0.0] * 300, MIDDLE["outer"])
    assert plant.stuck and got[-1, 2] == 0.0
    end = got[-1, 3]
    # friction holds it where the spring torque is below break-away, away from the rest
    # position (it stopped where friction caught it, it did not creep to the rest position)
    assert abs(k * (end - rest)) <= COULOMB["outer"] * (1 + 1e-9)
    assert abs(end - rest) > 1e-3 and abs(end - MIDDLE["outer"]) > 0.01


@pytest.mark.parametrize("when", [45, 60, 130])  # sliding, stopping, stuck
def test_friction_state_round_trip_reproduces_the_trajectory(when):
    params = base_model("outer")
    u = threshold_voltage(params, COULOMB["outer"])
    volts = steps([2 * u, -1.1 * u, 0.5 * u], on=30, off=30)
    plant = NonlinearPlant(params)
    plant.reset(MIDDLE["outer"])
    for v in volts[:when]:
        plant.step(v, DT)
    saved = plant.get_state()
    assert len(saved) == len(plant.state_names)
    first = [(plant.step(v, DT), plant.position)[1] for v in volts[when:]]
    other = NonlinearPlant(params)
    other.set_state(saved)
    assert [(other.step(v, DT), other.position)[1] for v in volts[when:]] == first


def test_the_thesis_plants_have_no_rest_state():
    for axis in ("inner", "outer"):
        plant = NonlinearPlant(load_builtin(axis))
        assert not plant.sticks and "friction.state" not in plant.state_names
