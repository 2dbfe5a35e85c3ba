"""The C plants (fmus/c/plants/), stepped through the binding the plant FMUs and the
calibration use (models/compiled.py), equal the Python plants (models/, the reference) to
1e-9 (rad, rad/s, A, V) on the thesis step tests at 10 ms and 1 ms steps, in the flare
closed loop with the Python final controller, on random voltage sequences (sticking,
breaking away, hitting the end stops), through state save/restore, and with calibrated
parameter files (the base model's stick-slip Coulomb friction, every effect), which reach
the C side through plant_params_set at run time. The C FMUs' built-in thesis parameters
(generated tables) are what the binding fills from the TOML files."""

from __future__ import annotations

import ctypes
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.closed_loop import simulate_closed_loop
from analysis.results import thesis_setpoint
from controllers import make_controller
from controllers.excitation import StepTest
from fmus import c_plant_params
from fmus.catalog import STEP_TEST
from models import AXES, PLANT_KINDS, compiled, load_builtin, make_plant
from models.compiled import CompiledPlant
from models.effects import with_effects
from models.flare import FlareSetpoint
from tests.support.plants import EFFECT_SETS, MIDDLE, calibrated, fix_rest

TOL = 1e-9
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PLANTS = [(axis, kind) for axis in AXES for kind in PLANT_KINDS]


@pytest.fixture(scope="session")
def lib():
    """The compiled plant library (build/plant/, built by the session's conftest)."""
    return compiled.load()


def outputs(plant) -> np.ndarray:
    return np.array([plant.position, plant.rate, plant.current, plant.applied_voltage])


def run_both(py, c, voltages, dt, start) -> float:
    """Step both plants through ``voltages`` (one per ``dt``, or (voltage, dt) pairs); the
    largest absolute difference of the outputs and of the flat states."""
    py.reset(start)
    c.reset(start)
    worst = float(np.max(np.abs(np.subtract(py.get_state(), c.get_state()))))
    for item in voltages:
        v, h = item if isinstance(item, tuple) else (item, dt)
        py.step(v, h)
        c.step(v, h)
        worst = max(worst, float(np.max(np.abs(outputs(py) - outputs(c)))))
        s_py, s_c = np.array(py.get_state()), np.array(c.get_state())
        assert len(s_py) == len(s_c)
        if "friction.state" in py.state_names and s_py[-1] != s_c[-1]:
            # stuck on one side, sliding at a rate of rounding size on the other: a gimbal
            # at rest pressed into an end stop (the outputs above still agree)
            assert abs(py.rate) <= TOL and abs(c.rate) <= TOL, (s_py, s_c)
            s_py, s_c = s_py[:-1], s_c[:-1]
        worst = max(worst, float(np.max(np.abs(s_py - s_c))))
    return worst


def assert_runs_on_from(py, c, saved, rest) -> None:
    """The C plant, its state ``saved`` set back, runs on (``rest(plant)``: rows of what
    it gives) bit for bit as it did from there; with the Python plant's state set into it,
    as the Python plant does (to TOL)."""
    first = rest(c)
    c.set_state(saved)
    assert c.get_state() == saved
    np.testing.assert_array_equal(rest(c), first)
    c.set_state(py.get_state())
    assert np.max(np.abs(rest(c) - rest(py))) < TOL


def pair(lib, axis, kind, params=None, max_step=None):
    kw = {} if max_step is None else {"max_step": max_step}
    py = make_plant(axis, kind, params, **kw)
    return py, CompiledPlant(params or load_builtin(axis), kind, **kw)


def scenario_step_test(axis: str) -> tuple[StepTest, float]:
    scenario = tomllib.loads((SCENARIOS / f"step_test_{axis}.toml").read_text())
    steps = scenario["components"]["steps"]["parameters"]
    start = scenario["components"]["plant"]["parameters"]["initial_position"]
    return StepTest(**{**STEP_TEST, **steps}), start


@pytest.mark.parametrize("dt", [0.01, 0.001], ids=["10ms", "1ms"])
@pytest.mark.parametrize(("axis", "kind"), PLANTS)
def test_step_tests_equal_python(lib, axis, kind, dt):
    """The thesis step tests (scenarios/step_test_<axis>.toml, and the catalog's
    VoltageSteps defaults from the lower end of the travel)."""
    test, start = scenario_step_test(axis)
    n = round(test.duration / dt) + round(0.5 / dt)
    assert run_both(*pair(lib, axis, kind), [test(k * dt) for k in range(n)], dt, start) < TOL
    default = StepTest(**STEP_TEST)
    n = round(default.duration / dt)
    lower = load_builtin(axis).value("travel.lower")
    assert run_both(*pair(lib, axis, kind), [default(k * dt) for k in range(n)], dt,
                    lower) < TOL


def test_thesis_parameters_come_from_the_toml_files(lib):
    """The generated header's values are the parameter files' (one fact in one place), and
    the generated tables the C FMUs start from (plant_params_thesis) are byte for byte what
    the binding fills from the TOML files."""
    text = c_plant_params.header_text()
    for axis in AXES:
        params = load_builtin(axis)
        for f in c_plant_params.FIELDS:
            if f.key in params and f.shape == "scalar":
                assert f"= {c_plant_params._c(params.value(f.key))},  /* {f.key} */" in text
    assert "PLANT_PARAMS_INNER" in text and "PLANT_PARAMS_OUTER" in text
    size = lib.plant_params_sizeof()
    for axis in AXES:
        generated = ctypes.string_at(lib.plant_params_thesis(c_plant_params.AXIS_CODES[axis]),
                                     size)
        assert generated == compiled.parameters(load_builtin(axis), lib=lib).raw, axis


def closed_loop(plant, axis, duration):
    flare = FlareSetpoint()
    index = AXES.index(axis)
    return simulate_closed_loop(plant, make_controller(axis, "final", "gimbal"),
                                thesis_setpoint(axis), duration,
                                setpoint_rate=lambda t: flare.rate(t)[index])


def closed_loop_difference(lib, axis, kind, duration) -> float:
    py, c = pair(lib, axis, kind)
    a, b = closed_loop(py, axis, duration), closed_loop(c, axis, duration)
    return max(float(np.max(np.abs(getattr(a, name) - getattr(b, name))))
               for name in ("position", "rate", "current", "voltage"))


@pytest.mark.parametrize(("axis", "kind"), PLANTS)
def test_flare_closed_loop_equals_python(lib, axis, kind):
    """The thesis flare under the Python final controller (gimbal tuning, with the set
    point's rate), over the flare's duration."""
    duration = load_builtin("flare").value("ejection.duration")
    assert closed_loop_difference(lib, axis, kind, duration) < TOL


def voltage_sequences(axis: str):
    dz = load_builtin(axis).value("input.dead_zone")
    near_dead_zone = st.floats(0.8 * dz, 1.3 * dz).flatmap(
        lambda v: st.sampled_from([v, -v]))
    level = st.one_of(near_dead_zone, st.floats(-3.0, 3.0), st.sampled_from([0.0, 24.0, -30.0]))
    hold = st.integers(1, 40)
    steps = st.lists(st.tuples(level, hold), min_size=1, max_size=12)
    dt = st.sampled_from([0.01, 0.001, 0.0037])
    return st.tuples(steps, dt)


def start_positions(axis: str):
    p = load_builtin(axis)
    lower, upper = p.value("travel.lower"), p.value("travel.upper")
    return st.one_of(st.floats(lower, upper), st.sampled_from([lower, upper, lower + 0.002]))


def random_sequences_equal(lib, axis, kind, params=None):
    py, c = pair(lib, axis, kind, params)

    @settings(derandomize=True, max_examples=40, deadline=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(voltage_sequences(axis), start_positions(axis))
    def check(sequence, start):
        steps, dt = sequence
        volts = [v for v, n in steps for _ in range(n)]
        assert run_both(py, c, volts, dt, start) < TOL

    check()


@pytest.mark.parametrize(("axis", "kind"), PLANTS)
def test_random_voltage_sequences_equal_python(lib, axis, kind):
    """Hypothesis sequences of held voltages: near the dead zone (stick and break away),
    large and clamped ones that drive the gimbal into an end stop, odd step lengths."""
    random_sequences_equal(lib, axis, kind)


@pytest.mark.parametrize("effects", list(EFFECT_SETS), ids=list(EFFECT_SETS))
@pytest.mark.parametrize("axis", AXES)
def test_calibrated_base_model_equals_python(lib, axis, effects):
    """The calibration base model (no T_LG, stick-slip Coulomb friction) with effects on:
    pulses below and above break-away, and a run into the lower stop."""
    params = calibrated(axis, fix_rest(axis, EFFECT_SETS[effects]))
    dz = params.value("input.dead_zone")
    volts = [0.0] * 5
    for level in (1.1 * dz, 2.0 * dz, 4.0 * dz, -3.0 * dz, -12.0):
        volts += [level] * 30 + [0.0] * 40
    py, c = pair(lib, axis, "nonlinear", params)
    assert run_both(py, c, volts, 0.01, MIDDLE[axis]) < TOL


@pytest.mark.parametrize(("axis", "effects"), [
    ("inner", "coulomb"), ("outer", "coulomb"), ("inner", "stribeck"), ("outer", "stribeck")])
def test_calibrated_random_sequences_equal_python(lib, axis, effects):
    random_sequences_equal(lib, axis, "nonlinear", calibrated(axis, EFFECT_SETS[effects]))


@pytest.mark.parametrize(("axis", "kind"), [*PLANTS, ("inner", "coulomb"), ("outer", "coulomb")])
def test_state_round_trip(lib, axis, kind):
    """Save the state mid-run, run on, restore, run again: the same trajectory exactly; and
    the Python plant's state set into the C plant runs on like the Python plant."""
    params = calibrated(axis, EFFECT_SETS["vibration_delay"]) if kind == "coulomb" else None
    kind = "nonlinear" if kind == "coulomb" else kind
    py, c = pair(lib, axis, kind, params)
    test, start = scenario_step_test(axis)
    volts = [test(k * 0.01) for k in range(round(test.duration / 0.01))]
    half = len(volts) // 3
    c.reset(start)
    py.reset(start)
    for v in volts[:half]:
        c.step(v, 0.01)
        py.step(v, 0.01)
    saved = c.get_state()
    assert np.max(np.abs(np.subtract(saved, py.get_state()))) < TOL

    def rest(plant):
        rows = []
        for v in volts[half:]:
            plant.step(v, 0.01)
            rows.append(outputs(plant))
        return np.array(rows)

    assert_runs_on_from(py, c, saved, rest)


def test_c_plant_refuses_what_python_refuses(lib):
    c = CompiledPlant(load_builtin("inner"), "nonlinear")
    with pytest.raises(ValueError, match="outside the travel"):
        c.reset(1.0)
    with pytest.raises(ValueError, match="NaN"):
        c.step(float("nan"), 0.01)
    with pytest.raises(ValueError, match="positive"):
        c.step(1.0, 0.0)
    with pytest.raises(ValueError, match="torque balance"):
        CompiledPlant(with_effects(load_builtin("inner"), EFFECT_SETS["stribeck"], "test"),
                      "linear")


def test_encoder_quantisation_equals_python(lib):
    from models.sensors import Encoder
    encoder = Encoder(int(load_builtin("inner").value("sensors.encoder_counts")))
    for x in np.linspace(4.8, 5.2, 101):
        assert lib.plant_encoder_quantize(x, encoder.counts_per_rev) == encoder.quantize(x)


@pytest.mark.parametrize(("start", "volts"), [(2.0, 24.0), (1.9, -24.0)], ids=["upper", "lower"])
def test_creeping_out_of_the_outer_end_stop_equals_python(lib, start, volts):
    """24 V for 120 ms from 2.0 rad drives the outer gimbal into its upper end stop; 0 V
    then lets it creep back out: it slides on the rate edge -0.005 rad/s (Filippov, issue
    24: before, both crossed the edge back and forth and parted by 5.4e-4 rad/s), leaves it
    into the hold band and comes to rest. At 10 ms and at an odd step; and the mirror case
    out of the lower end stop, sliding at +0.005 rad/s."""
    for dt, n in ((0.01, 12), (0.0037, 32)):
        py, c = pair(lib, "outer", "nonlinear")
        py.reset(start)
        slid = False
        for _ in range(n):
            py.step(volts, dt)
        for _ in range(round(0.5 / dt)):
            py.step(0.0, dt)
            slid = slid or py.sliding_edge is not None
        assert slid
        assert run_both(py, c, [volts] * n + [0.0] * round(0.5 / dt), dt, start) < TOL
        assert py.sliding_edge is None and abs(py.rate) < 1e-5


@pytest.mark.xfail(strict=True, reason=(
    "found 2026-12-24, not mended: the inner gimbal settles 3 ulps (2.5e-15 rad) inside its "
    "upper end stop; driven out by -24 V, its position stays flat to rounding for the first "
    "0.1 ms, so where each plant locates the exit differs by 4e-8 s, and the stop's damper "
    "(3.11), which acts until the located exit and pulls the leaving gimbal back, makes that "
    "2.9e-8 rad/s. A stop that only pushes (min/max with 0) makes the torque continuous at "
    "the exit and removes it, but changes the physics of every exit from a stop"))
def test_leaving_the_inner_end_stop_from_a_few_ulps_inside_equals_python(lib):
    """3 V for 170 ms from 5.0 rad drives the inner gimbal into its upper end stop, 0 V for
    300 ms lets it settle there, -24 V for one step drives it out."""
    py, c = pair(lib, "inner", "nonlinear")
    assert run_both(py, c, [3.0] * 17 + [0.0] * 30 + [-24.0], 0.01, 5.0) < TOL


@pytest.mark.parametrize("volts", [0.3, 0.35])
def test_resting_in_the_outer_end_stop_under_voltage_equals_python(lib, volts):
    """0.3 V (the (3.29) band 0.2-0.4 V, t5 = +0.001 N.m) drives the outer gimbal into its
    upper end stop, where it comes to rest on the rate edge 0 of (3.27) with voltage: the
    spring's push back lies between the two one-sided load torques t5 and 0, so it slides
    there at rate 0 (before, both plants crossed the edge back and forth and parted by
    5e-5 rad/s)."""
    py, c = pair(lib, "outer", "nonlinear")
    assert run_both(py, c, [volts] * 300, 0.01, 2.0) < TOL
    assert py.sliding_edge == 0.0 and py.rate == 0.0


def test_state_round_trip_mid_slide(lib):
    """A state saved while the outer gimbal slides on a rate edge (slide.edge) runs on
    identically in the C plant, and the Python plant's state set into the C plant runs on
    like the Python plant (the slide and its end included)."""
    py, c = pair(lib, "outer", "nonlinear")
    for plant in (py, c):
        plant.reset(2.0)
        for v in [24.0] * 12 + [0.0] * 17:
            plant.step(v, 0.01)
    assert py.sliding_edge is not None
    saved = c.get_state()
    assert saved[py.state_names.index("slide.edge")] == 0.0
    assert np.max(np.abs(np.subtract(saved, py.get_state()))) < TOL

    def rest(plant):
        rows = []
        for _ in range(30):
            plant.step(0.0, 0.01)
            rows.append(np.array(plant.get_state()))
        return np.array(rows)

    assert_runs_on_from(py, c, saved, rest)
