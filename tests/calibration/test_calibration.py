"""The calibration on the virtual gimbal's data with an undeclared effect in it.

Every dataset is recorded from the virtual gimbal (hardware/device.py: models.NonlinearPlant,
the Python reference, behind the protocol, encoder and current-sensor rounding, seeded
sensor noise); the fit steps the compiled plant (calibration/simulate.py, the C code the
tests hold to that reference). The rig's outer gimbal differs from the thesis model
(orchestration/rig/outer_gimbal.toml); the calibration starts from the thesis file and is
told neither the values nor the effect. The virtual gimbal has the project's plant
equations (stick-slip friction included): the calibration on data of a simulator that
shares nothing with the project is tests/calibration/test_calibration_independent.py.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from calibration.analysis import Trial
from calibration.data import Run, split_runs
from calibration.fit import Problem, Sigma
from calibration.pipeline import calibrate, travel_of
from calibration.replay import pooled_fit
from calibration.report import Models
from calibration.rig import record_virtual_step_tests, step_tests
from calibration.simulate import RunBatch, simulate
from calibration.variables import base_variables
from hardware.device import DeviceConfig, GimbalConfig
from models.effects import with_effects
from models.nonlinear import NonlinearPlant
from models.params import load, load_builtin
from tests.support.calibration import EFFECTS, OFF, ON, RIG, calibrated, inner_rig, record

#: relative tolerance on each recovered effect parameter (absolute for positions/phases)
TOLERANCE = {"stiffness": 0.1, "torque": 0.1, "velocity": 0.2, "delay": 0.1, "offset": 0.05,
             "amplitude": 0.1, "cycles": 0.01}
ABSOLUTE = {"rest_position": 0.005, "phase": 0.2}


def names(trials: list[Trial]) -> list[str]:
    return [t.candidate.name for t in trials]


#: effect parameters in units of torque: known only as well as K (docs/calibration.md), so
#: compared at the true torque scale
TORQUES = {"stiffness", "torque", "amplitude"}


def torque_scale(cal, truth_k: float) -> float:
    """K_true / K_fitted: the factor every fitted torque is off by for K alone."""
    return truth_k / cal.final.values["K"]


def check_recovered(found: dict[str, float], truth: dict[str, float], scale: float) -> None:
    for key, value in truth.items():
        value_found = found[key] * (scale if key in TORQUES else 1.0)
        if key in ABSOLUTE:
            assert abs(value_found - value) <= ABSOLUTE[key], (key, value_found, value)
        else:
            assert value_found == pytest.approx(value, rel=TOLERANCE[key]), (key, found, truth)


# -- every candidate effect is named, with its size, and improves the held-out fit -----------

@pytest.mark.slow
@pytest.mark.parametrize("seed", [1])
@pytest.mark.parametrize("effect", list(EFFECTS))
def test_each_candidate_effect_is_found_on_the_outer_gimbal(effect, seed):
    cal = calibrated("outer", effect, seed)
    assert names(cal.accepted) == [effect]
    trial = cal.accepted[0]
    truth_k = load(RIG["outer"]).value("motor.K")
    check_recovered(trial.effect_parameters(cal.travel.middle), EFFECTS[effect],
                    torque_scale(cal, truth_k))
    # and the torque scale itself is what the back-emf allows (docs/calibration.md: a few
    # per cent; the virtual gimbal's outer gimbal is slow and its current noisy)
    assert cal.final.values["K"] == pytest.approx(truth_k, rel=0.25)
    # the validation runs were held out: the model with the effect predicts them better
    assert cal.final_validation.weighted_rms < 0.5 * cal.base_validation.weighted_rms
    assert not cal.structure_left


@pytest.mark.slow
@pytest.mark.parametrize("effect", ["stribeck_friction", "cogging"])
def test_the_plant_code_confirms_the_improvement(effect):
    """fit % (3.9) on the held-out runs with models.NonlinearPlant from the written
    parameter files (the FMUs' code), before and after."""
    cal = calibrated("outer", effect, 1)
    models = Models.of(cal, "test")
    before, after = (pooled_fit(models.replays[k]).value for k in ("before", "after"))
    assert after > before + 1.0 and after > 98.0
    assert f"effects.{effect}.{next(iter(EFFECTS[effect]))}" in models.after
    assert not any(n.startswith("effects.") for n in models.before)


# -- nothing is invented ---------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_no_effect_is_claimed_on_clean_data(seed):
    cal = calibrated("outer", "none", seed)
    assert cal.accepted == []
    assert not cal.structure_left
    # and the base model's values are those of the rig, not the thesis's
    truth = load(RIG["outer"])
    fitted = cal.base.values
    scale = truth.value("motor.K") / fitted["K"]  # torques at the true torque scale
    R = truth.value("motor.R")
    damping = {"B": lambda v, K: v["B"] + K * K / R}
    for v in base_variables(truth):
        if v.name == "K":
            continue
        want = truth.value(v.key)
        got = fitted[v.name]
        if v.name in ("J", "coulomb"):
            got *= scale
        if v.name == "B":  # the damping the mechanics see: viscous plus back-emf
            got = damping["B"](fitted, fitted["K"]) * scale
            want = want + truth.value("motor.K") ** 2 / R
        # the dead zone is seen only in the few current samples where the gate switches
        rel = 0.1 if v.name == "dead_zone" else 0.05
        assert got == pytest.approx(want, rel=rel, abs=2e-4), v.name


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1])
def test_an_effect_outside_the_list_is_not_named_but_flagged(seed):
    cal = calibrated("outer", "vibration", seed)
    assert cal.accepted == []
    assert cal.structure_left
    # every candidate was tried and refused for a stated reason
    assert all(t.reasons for t in cal.rounds[0])


# -- the inner gimbal ------------------------------------------------------------------------

@pytest.mark.slow
def test_inner_gimbal_clean_and_with_a_spring():
    clean = calibrated("inner", "none", 1)
    assert clean.accepted == [] and not clean.structure_left
    cal = _inner_spring()
    assert names(cal.accepted) == ["harness_spring"]
    found = cal.accepted[0].effect_parameters(cal.travel.middle)
    scale = torque_scale(cal, inner_rig().value("motor.K"))
    assert found["stiffness"] * scale == pytest.approx(0.01, rel=0.15)


@cache
def _inner_spring():
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        runs = record("inner", {"harness_spring": {"stiffness": 0.01, "rest_position": 4.9}},
                      4, Path(tmp))
    return calibrate("inner", *split_runs(runs), load_builtin("inner"))


# -- the fitting simulator against the virtual gimbal ----------------------------------------

def simulator_coefficients(params, effects: dict, middle: float) -> dict[str, float]:
    """Simulator coefficients (calibration/simulate.py) of a parameter file with effects."""
    v = params.value
    c = {"J": v("motor.J"), "B": v("motor.B"), "coulomb": v("friction.coulomb"),
         "dead_zone": v("input.dead_zone"), "filter_hz": v("input.filter_hz"),
         "R": v("motor.R"), "K": v("motor.K")}
    s = effects["harness_spring"]
    c["spring_k"], c["spring_torque"] = s["stiffness"], \
        s["stiffness"] * (s["rest_position"] - middle)
    c["bias"] = effects["torque_bias"]["torque"]
    c["stribeck_F"] = effects["stribeck_friction"]["torque"]
    c["stribeck_ws"] = effects["stribeck_friction"]["velocity"]
    c["delay"] = effects["input_delay"]["delay"]
    c["current_offset"] = effects["current_offset"]["offset"]
    g = effects["cogging"]
    angle = g["cycles"] * middle + g["phase"]
    c["cog_sin"], c["cog_cos"] = g["amplitude"] * math.cos(angle), g["amplitude"] * math.sin(angle)
    c["cog_cycles"] = g["cycles"]
    return c


def simulator_errors(runs, params, effects) -> tuple[float, float]:
    """RMS position (rad) and current (A) error of the fitting simulator with the true
    values on ``runs``; the current away from the samples where the dead-zone gate
    switches (there the simulator gives the expected current for an uncertain switching
    instant, calibration/simulate.py)."""
    travel = travel_of(params)
    problem = Problem(RunBatch(runs), travel,
                      simulator_coefficients(params, effects, travel.middle), (), Sigma(1, 1))
    e_pos, e_cur, var = problem.errors(np.zeros((1, 0)))
    settled = var[0] < 1e-8
    assert settled.mean() > 0.95
    return float(np.sqrt(np.mean(e_pos ** 2))), float(np.sqrt(np.mean(e_cur[0][settled] ** 2)))


def reference_run(params, run: Run) -> Run:
    """``run`` with the outputs of models.NonlinearPlant, the Python reference, on its
    voltages from its first position."""
    plant = NonlinearPlant(params)
    plant.reset(float(run.position[0]))
    position, current = [plant.position], [plant.current]
    for k in range(1, run.samples):
        plant.step(float(run.voltage[k - 1]), float(run.time[k] - run.time[k - 1]))
        position.append(plant.position)
        current.append(plant.current)
    return Run(run.name, run.time, run.voltage, np.array(position), run.rate,
               np.array(current))


def test_fitting_simulator_matches_the_plant_and_the_virtual_gimbal():
    """Every effect at once, simulated with the true values by the fitting simulator.

    Its positions are the Python reference plant's (models.NonlinearPlant) to 1e-9 rad: it
    steps the compiled plant, which is the reference's code in C. Its current, read
    quasi-statically from the states (calibration/simulate.py), is the plant's armature
    current to a fraction of the noise of the rig's current sensor (5 mA). With the
    noise-free device's measurements it agrees to their rounding (encoder 47.9 µrad per
    count, 13.8 µrad RMS; current 2 mA per count, 0.58 mA RMS).
    """
    config = DeviceConfig(clock="lockstep", outer=GimbalConfig(parameter_file=RIG["outer"],
                                                               effects=EFFECTS))
    runs = record_virtual_step_tests(config, "outer",
                                     step_tests((0.4, -0.6, 0.8), ON["outer"], OFF))
    params = with_effects(load(RIG["outer"]), EFFECTS, "test")
    exact = [reference_run(params, r) for r in runs]
    travel = travel_of(params)
    batch = RunBatch(exact)
    coefficients = {k: np.array([v]) for k, v in
                    simulator_coefficients(params, EFFECTS, travel.middle).items()}
    simulated = simulate(batch, travel, coefficients)[0][0]
    assert np.max(np.abs(simulated - batch.position)[batch.mask]) < 1e-9
    position, current = simulator_errors(exact, params, EFFECTS)
    assert position < 1e-9 and current < 1.0e-3
    position, current = simulator_errors(runs, params, EFFECTS)
    assert position < 35e-6 and current < 1.2e-3
