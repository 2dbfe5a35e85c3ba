"""The standalone C FMUs (build/fmus-c/, fmus/c_build.py): valid FMI 2.0, the interface of
the pythonfmu FMU of the same name, its outputs to 1e-9 (thesis scenarios, random input
sequences, FMU state round trips), no Python in the binary, and rebuildable from sources/."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers.tuning_file import SHIPPED_TUNINGS, read_tuning_file
from fmus.c_build import C_DIR, c_models
from tests.support.c_fmus import (
    STEP,
    STEP_TESTS,
    Messages,
    free,
    outputs,
    plant_inputs,
    run_pair,
)
from tests.support.fmu_driver import FmuDriver

REPO = Path(__file__).resolve().parents[2]
HOST_SOURCE = REPO / "tests" / "fmus" / "c_host" / "fmi_host.c"
FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"
TOLERANCE = 1e-9  # what "the pythonfmu FMU's outputs" means for a C FMU
CONTROLLERS = [f"{a}{s}Controller" for a in ("Inner", "Outer")
               for s in ("Linear", "GainScheduling", "Final")]
PLANTS = [f"{a}{k}Plant" for a in ("Inner", "Outer") for k in ("Nonlinear", "Simplified",
                                                               "Linear")]
#: the C FMUs whose C sources are in the tree
C_FMUS = sorted(n for n, m in c_models().items() if not m.missing())
#: the largest difference found per test (printed with -s, for the record)
DIFFERENCES: dict[str, float] = {}
RANDOM = settings(derandomize=True, max_examples=12, deadline=None,
                  suppress_health_check=[HealthCheck.function_scoped_fixture,
                                         HealthCheck.too_slow])


def record(name: str, difference: float) -> None:
    DIFFERENCES[name] = max(DIFFERENCES.get(name, 0.0), difference)


def assert_equivalent(label: str, py: np.ndarray, c: np.ndarray) -> None:
    assert py.shape == c.shape
    assert np.isfinite(py).all()
    difference = float(np.max(np.abs(py - c))) if py.size else 0.0
    record(label, difference)
    np.testing.assert_allclose(c, py, rtol=0, atol=TOLERANCE, err_msg=label)


@pytest.fixture(scope="module", autouse=True)
def report_differences():
    yield
    for label, difference in sorted(DIFFERENCES.items()):
        print(f"max |C - pythonfmu| {label}: {difference:.3g}")


# -- the build ---------------------------------------------------------------------------

def test_every_c_model_is_written():
    assert {"FlareSetpoint", "VoltageSteps", *CONTROLLERS, *PLANTS} <= set(C_FMUS)
    assert "GimbalHardware" not in c_models()


@pytest.mark.parametrize("name", C_FMUS)
def test_c_fmu_is_valid(c_fmu_dir, name):
    assert validate_fmu(str(c_fmu_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", C_FMUS)
def test_c_fmu_has_the_pythonfmu_interface(fmu_dir, c_fmu_dir, name):
    py = fmpy.read_model_description(str(fmu_dir / f"{name}.fmu"))
    c = fmpy.read_model_description(str(c_fmu_dir / f"{name}.fmu"))

    def interface(md):
        return [(v.name, v.valueReference, v.causality, v.variability, v.initial, v.type,
                 v.unit, v.start, v.declaredType.name if v.declaredType else None,
                 v.min, v.max, v.description) for v in md.modelVariables]

    assert interface(c) == interface(py)
    for attr in ("startTime", "stopTime", "stepSize", "tolerance"):
        assert getattr(c.defaultExperiment, attr) == getattr(py.defaultExperiment, attr)
    assert [u.name for u in c.unitDefinitions] == [u.name for u in py.unitDefinitions]
    assert [t.name for t in c.typeDefinitions] == [t.name for t in py.typeDefinitions]
    assert [o.variable.name for o in c.outputs] == [o.variable.name for o in py.outputs]
    cs_c, cs_py = c.coSimulation, py.coSimulation
    assert cs_c.modelIdentifier == cs_py.modelIdentifier == name
    assert cs_c.canHandleVariableCommunicationStepSize == \
        cs_py.canHandleVariableCommunicationStepSize
    assert cs_c.canGetAndSetFMUstate and cs_c.canSerializeFMUstate
    source_files = c.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert set(source_files) == {p.name for p in _sources(c_fmu_dir, name) if
                                     p.suffix == ".c"}
    assert "libpython" not in c.description and "standalone c" in c.description.lower()


def _sources(c_fmu_dir: Path, name: str) -> list[Path]:
    with zipfile.ZipFile(c_fmu_dir / f"{name}.fmu") as z:
        return [Path(n) for n in z.namelist() if n.startswith("sources/")]


@pytest.fixture(scope="module")
def unzipped(c_fmu_dir, tmp_path_factory) -> Path:
    """Every C FMU, unzipped."""
    root = tmp_path_factory.mktemp("c_fmus")
    for name in C_FMUS:
        with zipfile.ZipFile(c_fmu_dir / f"{name}.fmu") as z:
            z.extractall(root / name)
    return root


@pytest.mark.parametrize("name", C_FMUS)
def test_binary_needs_only_libc_and_libm(unzipped, name):
    library = unzipped / name / "binaries" / "linux64" / f"{name}.so"
    symbols = subprocess.run(["nm", "-D", str(library)], capture_output=True, text=True,
                             check=True).stdout
    assert "Py" not in symbols and "python" not in symbols.lower()
    exported = {line.split()[-1] for line in symbols.splitlines()
                if line.split()[-2:-1] == ["T"]}
    assert exported and all(s.startswith("fmi2") for s in exported), exported
    needed = subprocess.run(["ldd", str(library)], capture_output=True, text=True,
                            check=True).stdout
    libraries = {line.split()[0] for line in needed.splitlines() if line.strip()}
    allowed = ("linux-vdso", "libc.so", "libm.so", "ld-linux", "/lib64/ld-linux")
    assert all(lib.startswith(allowed) for lib in libraries), libraries


# -- equivalence -------------------------------------------------------------------------

def flare_inputs(steps: int = 250) -> list[dict[str, float]]:
    from models.flare import FlareSetpoint

    flare = FlareSetpoint()
    return [{"inner": flare(k * STEP)[0], "outer": flare(k * STEP)[1],
             "inner_rate": flare.rate(k * STEP)[0], "outer_rate": flare.rate(k * STEP)[1],
             "inner_acceleration": flare.acceleration(k * STEP)[0],
             "outer_acceleration": flare.acceleration(k * STEP)[1]}
            for k in range(steps)]


def test_flare_setpoint_matches(fmu_dir, c_fmu_dir):
    py, c = run_pair(fmu_dir, c_fmu_dir, "FlareSetpoint", [{}] * 300)  # beyond the duration
    assert_equivalent("FlareSetpoint", py, c)


@RANDOM
@given(duration=st.floats(0.05, 4.0), h=st.sampled_from([0.001, 0.01, 0.0137, 0.1]),
       steps=st.integers(1, 60), lead=st.sampled_from([0.0, 0.004, 0.01, 0.0333, 0.5]))
def test_flare_setpoint_matches_on_random_runs(fmu_dir, c_fmu_dir, duration, h, steps, lead):
    py, c = run_pair(fmu_dir, c_fmu_dir, "FlareSetpoint", [{}] * steps,
                     {"duration": duration, "lead": lead}, h=h)
    assert_equivalent("FlareSetpoint random", py, c)


def test_voltage_steps_match(fmu_dir, c_fmu_dir):
    py, c = run_pair(fmu_dir, c_fmu_dir, "VoltageSteps", [{}] * 170)
    assert_equivalent("VoltageSteps", py, c)


@RANDOM
@given(amplitude=st.floats(-24, 24), on_time=st.floats(0.01, 0.5),
       off_time=st.floats(0.0, 0.5), delay=st.floats(0.0, 0.3), cycles=st.integers(1, 3),
       alternate=st.booleans(), h=st.sampled_from([0.001, 0.01, 0.025]))
def test_voltage_steps_match_on_random_runs(fmu_dir, c_fmu_dir, amplitude, on_time,
                                            off_time, delay, cycles, alternate, h):
    parameters = {"amplitude": amplitude, "on_time": on_time, "off_time": off_time,
                  "delay": delay, "cycles": cycles, "alternate": alternate}
    py, c = run_pair(fmu_dir, c_fmu_dir, "VoltageSteps", [{}] * 80, parameters, h=h)
    assert_equivalent("VoltageSteps random", py, c)


def controller_inputs(name: str, steps: int = 250, lag: int = 5) -> list[dict[str, float]]:
    """The thesis flare set point with a lagging measured position (open loop)."""
    axis = "inner" if name.startswith("Inner") else "outer"
    flare = flare_inputs(steps + lag)
    out = []
    for k in range(steps):
        values = {"setpoint": flare[k + lag][axis], "position": flare[k][axis]}
        if "Final" in name:
            values["setpoint_rate"] = flare[k + lag][f"{axis}_rate"]
            values["setpoint_acceleration"] = flare[k + lag][f"{axis}_acceleration"]
        out.append(values)
    return out


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("tuning", ["nonlinear", "simplified", "gimbal", "linear"])
def test_controller_matches_on_the_flare(fmu_dir, c_fmu_dir, name, tuning):
    py, c = run_pair(fmu_dir, c_fmu_dir, name, controller_inputs(name), {"tuning": tuning})
    assert_equivalent(f"{name} flare", py, c)
    assert np.max(np.abs(py)) > 0.1  # V: the controller acted


def test_linear_controller_design_gain_matches(fmu_dir, c_fmu_dir):
    for name in ("InnerLinearController", "OuterLinearController"):
        py, c = run_pair(fmu_dir, c_fmu_dir, name, controller_inputs(name),
                         {"tuning": "design"})
        assert_equivalent(f"{name} design", py, c)


def test_final_controller_with_the_extension_matches(fmu_dir, c_fmu_dir):
    for name in ("InnerFinalController", "OuterFinalController"):
        py, c = run_pair(fmu_dir, c_fmu_dir, name, controller_inputs(name),
                         {"kI": 20.0, "kV": 3.0, "kA": 0.05, "uC": 0.3, "tF": 0.008})
        assert_equivalent(f"{name} extension", py, c)


def test_final_controller_with_the_set_point_at_rest_matches(fmu_dir, c_fmu_dir):
    """The dead-zone inverse (uD): the set point coming to rest and standing, the gimbal a
    few tenths of a mrad either side of it."""
    for name, start in (("InnerFinalController", 5.1), ("OuterFinalController", 2.0)):
        rng = np.random.default_rng(7)
        inputs = [{"setpoint": start, "position": start + rng.normal(0.0, 3e-4),
                   "setpoint_rate": rate, "setpoint_acceleration": 0.0}
                  for rate in np.concatenate((np.linspace(0.004, 0.0, 10), np.zeros(30)))]
        py, c = run_pair(fmu_dir, c_fmu_dir, name, inputs,
                         {"kI": 20.0, "kV": 3.0, "kA": 0.05, "uC": 0.3, "tF": 0.008,
                          "uD": 0.25})
        assert_equivalent(f"{name} at rest", py, c)
        # the voltage: uD both ways, against a few hundredths of a volt of PD output
        assert np.ptp(py[12:, 0]) > 0.4, name


def _gain_strategy(name: str):
    if "Linear" in name:
        return st.fixed_dictionaries({"gain": st.floats(1.0, 100.0)})
    gains = {"kP": st.floats(5.0, 300.0), "kD": st.floats(0.05, 30.0),
             "kN": st.floats(5.0, 300.0)}
    if "Final" in name:
        gains |= {"kFF": st.floats(0.0, 300.0), "ff_corner_hz": st.floats(1.0, 80.0),
                  "kI": st.floats(0.0, 50.0), "kV": st.floats(0.0, 5.0),
                  "kA": st.floats(0.0, 0.1), "uC": st.floats(0.0, 1.0),
                  "tF": st.floats(0.0, 0.05), "uD": st.floats(0.0, 1.0)}
    return st.fixed_dictionaries({}, optional=gains)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_matches_on_random_inputs(fmu_dir, c_fmu_dir, name):
    axis_start = 4.805 if name.startswith("Inner") else 2.08

    @RANDOM
    @given(data=st.data())
    def check(data):
        steps = data.draw(st.integers(1, 40), label="steps")
        sample = st.fixed_dictionaries({
            "setpoint": st.floats(axis_start - 0.3, axis_start + 0.3),
            "position": st.floats(axis_start - 0.3, axis_start + 0.3),
            **({"setpoint_rate": st.floats(-0.5, 0.5),
                "setpoint_acceleration": st.floats(-5.0, 5.0)} if "Final" in name else {})})
        inputs = data.draw(st.lists(sample, min_size=steps, max_size=steps), label="inputs")
        # a frozen sensor: readings repeated exactly (the final controller's stale guard)
        frozen = data.draw(st.lists(st.booleans(), min_size=steps, max_size=steps),
                           label="frozen")
        for k in range(1, steps):
            if frozen[k]:
                inputs[k]["position"] = inputs[k - 1]["position"]
        parameters = data.draw(_gain_strategy(name), label="gains")
        changes = data.draw(st.dictionaries(st.integers(0, steps - 1), _gain_strategy(name),
                                            max_size=2), label="retunes")
        # the inputs in initialisation mode too: the first sample's command there
        initial = data.draw(sample, label="initial inputs")
        py, c = run_pair(fmu_dir, c_fmu_dir, name, inputs, parameters, changes=changes,
                         initial=initial)
        assert_equivalent(f"{name} random", py, c)

    check()


@pytest.mark.parametrize("name", PLANTS)
def test_plant_matches_on_the_step_test(fmu_dir, c_fmu_dir, name):
    """The thesis step test (Sect. 3.3, scenarios/step_test_*.toml) call by call; ten times
    the amplitude too (the travel's stops)."""
    start = {"initial_position": STEP_TESTS[name[:5]][1]}
    for scale in (1.0, 10.0):
        inputs = plant_inputs(name, scale=scale)
        py, c = run_pair(fmu_dir, c_fmu_dir, name, inputs, start)
        assert_equivalent(f"{name} step test", py, c)
        assert np.ptp(py[:, 0]) > 1e-3  # rad: the gimbal moved


def test_plant_parameters_act_as_in_the_pythonfmu_fmu(fmu_dir, c_fmu_dir):
    """Model parameters, an effect the thesis model lacks, the encoder and max_step."""
    for name, parameters in (
            ("InnerNonlinearPlant", {"motor.R": 3.0, "effects.torque_bias.torque": 0.002,
                                     "effects.cogging.amplitude": 0.001,
                                     "effects.cogging.cycles": 12.0, "encoder_counts": 4096}),
            ("OuterNonlinearPlant", {"effects.harness_spring.stiffness": 0.05,
                                     "effects.input_delay.delay": 0.015, "max_step": 0.002}),
            ("InnerSimplifiedPlant", {"simplified.lowpass_hz": 25.0, "encoder_counts": 1000}),
            ("OuterLinearPlant", {"linear.gain": 1.5, "initial_position": 2.0})):
        start = {"initial_position": STEP_TESTS[name[:5]][1]} | parameters
        py, c = run_pair(fmu_dir, c_fmu_dir, name, plant_inputs(name, scale=3.0), start)
        assert_equivalent(f"{name} parameters", py, c)


def _assert_refused_at_initialisation(c_fmu_dir, name: str, values: dict, expected: str):
    """The C FMU ``name`` with ``values`` set fails exitInitializationMode with fmi2Error
    (status 3) and logs ``expected``."""
    d, messages = _c_driver(c_fmu_dir, name)
    d.set(**values)
    with pytest.raises(FMICallException):
        d.fmu.exitInitializationMode()
    assert any(expected in text and status == 3 for status, text in messages), messages
    d.fmu.freeInstance()


def test_plant_parameter_file_and_foreign_parameters_are_refused(fmu_dir, c_fmu_dir):
    for values, expected in (({"parameter_file": "calibrated.toml"},
                              "does not read parameter files"),
                             ({"friction.coulomb": 0.01},
                              "friction.coulomb: not a parameter of the model"),
                             ({"encoder_counts": -1}, "encoder counts per revolution")):
        _assert_refused_at_initialisation(c_fmu_dir, "InnerNonlinearPlant", values, expected)
        if "parameter_file" not in values:  # the pythonfmu FMU refuses them too
            py = FmuDriver(fmu_dir, "InnerNonlinearPlant", Messages())
            py.set(**values)
            with pytest.raises(FMICallException):
                py.fmu.exitInitializationMode()
            py.fmu.freeInstance()


@pytest.mark.parametrize("name", PLANTS)
def test_plant_matches_on_random_voltages(fmu_dir, c_fmu_dir, name):
    """Random voltages (beyond the drive's clamp), step sizes, initial positions in the
    travel, with and without the encoder."""
    from models.params import load_builtin

    travel = load_builtin(name[:5].lower())
    lower, upper = travel.value("travel.lower"), travel.value("travel.upper")

    @settings(derandomize=True, max_examples=20, deadline=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture,
                                     HealthCheck.too_slow])
    @given(data=st.data())
    def check(data):
        steps = data.draw(st.integers(1, 60), label="steps")
        h = data.draw(st.sampled_from([0.001, 0.01, 0.0137, 0.05]), label="h")
        voltages = data.draw(st.lists(st.floats(-30.0, 30.0), min_size=steps,
                                      max_size=steps), label="voltages")
        parameters = {"initial_position": data.draw(st.floats(lower, upper),
                                                    label="initial_position"),
                      "encoder_counts": data.draw(st.sampled_from([0, 0, 4096]),
                                                  label="encoder_counts")}
        py, c = run_pair(fmu_dir, c_fmu_dir, name, [{"voltage": u} for u in voltages],
                         parameters, h=h)
        assert_equivalent(f"{name} random", py, c)

    check()


def _closed_loop(fmu_dir: Path, c_fmu_dir: Path | None, axis: str, gains=None, tuning_file="",
                 plant_dir: Path | None = None, tuning: str = ""):
    """The thesis flare run of one gimbal: set point and final controller (pythonfmu, or C
    when ``c_fmu_dir``) around the non-linear plant (pythonfmu, or that of ``plant_dir``);
    (voltage, position) per step."""
    control_dir = c_fmu_dir or fmu_dir
    Axis = axis.capitalize()
    setpoint = FmuDriver(control_dir, "FlareSetpoint", Messages())
    controller = FmuDriver(control_dir, f"{Axis}FinalController", Messages())
    plant = FmuDriver(plant_dir or fmu_dir, f"{Axis}NonlinearPlant", Messages())
    try:
        plant.set(initial_position=4.805 if axis == "inner" else 2.08)
        controller.set(**(gains or {}))
        if tuning:
            controller.set(tuning=tuning)
        if tuning_file:
            controller.set(tuning_file=tuning_file)
        for d in (setpoint, controller, plant):
            d.fmu.exitInitializationMode()
        trace = []
        for k in range(250):
            t = k * STEP
            controller.set(setpoint=setpoint.get(axis), position=plant.get("position"),
                           setpoint_rate=setpoint.get(f"{axis}_rate"))
            plant.set(voltage=controller.get("voltage"))
            for d in (setpoint, controller, plant):
                d.step(t, STEP)
            trace.append((controller.get("voltage"), plant.get("position")))
        return np.array(trace)
    finally:
        free(setpoint, controller, plant)


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("tuned", [False, True], ids=["thesis", "shipped_tuning"])
def test_flare_closed_loop_matches(fmu_dir, c_fmu_dir, axis, tuned):
    """The flare run with the C set point and controller around the pythonfmu plant equals
    the all-pythonfmu run; the shipped tuning file goes to the C controller as its gains."""
    path = str(SHIPPED_TUNINGS[axis]) if tuned else ""
    gains = read_tuning_file(path, axis, "final") if tuned else None
    reference = _closed_loop(fmu_dir, None, axis, tuning_file=path)
    c = _closed_loop(fmu_dir, c_fmu_dir, axis, gains=gains)
    assert_equivalent(f"flare closed loop {axis} {'tuned' if tuned else 'thesis'}",
                      reference, c)


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("tuning", ["gimbal", "nonlinear"])
def test_all_c_flare_closed_loop_matches(fmu_dir, c_fmu_dir, axis, tuning):
    """The flare run all in C (set point, final controller, non-linear plant) equals the
    all-pythonfmu run."""
    reference = _closed_loop(fmu_dir, None, axis, tuning=tuning)
    c = _closed_loop(fmu_dir, c_fmu_dir, axis, tuning=tuning, plant_dir=c_fmu_dir)
    assert_equivalent(f"all-C flare closed loop {axis} {tuning}", reference, c)
    assert np.ptp(reference[:, 1]) > 0.05  # rad: the gimbal followed the flare


@pytest.mark.slow
def test_scenario_run_on_the_c_fmus_gives_the_same_results(fmu_dir, c_fmu_dir, tmp_path):
    """`GIMBAL_FMU_DIR=build/fmus-c gimbal run scenarios/flare_final_mil.toml` (the demo, a
    process of its own, as from the shell): every FMU of the scenario is the C one, the C
    controllers get the shipped tuning files' gains as parameters (they read no TOML), and
    results.csv is the pythonfmu run's to 1e-9."""
    import csv
    import sys

    from cosim.fmu_files import FMU_DIR_ENV, resolve_fmu

    scenario = REPO / "scenarios" / "flare_final_mil.toml"
    gimbal = "import sys; from cli.main import main; sys.exit(main(sys.argv[1:]))"
    tables = {}
    for label, directory in (("pythonfmu", None), ("C", c_fmu_dir)):
        environment = {k: v for k, v in os.environ.items() if k != FMU_DIR_ENV}
        environment["PYTHONPATH"] = str(REPO)
        if directory is not None:
            environment[FMU_DIR_ENV] = str(directory)
        out = tmp_path / label
        result = subprocess.run([sys.executable, "-c", gimbal, "run", str(scenario), "--out",
                                 str(out)], cwd=REPO, env=environment, capture_output=True,
                                text=True, timeout=300)
        assert result.returncode in (0, 1), result.stderr  # 1: a criterion failed
        with (out / "results.csv").open() as f:
            rows = list(csv.reader(f))
        tables[label] = (rows[0], np.array(rows[1:], dtype=float))
    for name in ("FlareSetpoint", "InnerFinalController", "OuterNonlinearPlant"):
        os.environ[FMU_DIR_ENV] = str(c_fmu_dir)
        try:
            assert resolve_fmu(name, scenario.parent) == c_fmu_dir / f"{name}.fmu"
        finally:
            del os.environ[FMU_DIR_ENV]
    (py_header, py), (c_header, c) = tables["pythonfmu"], tables["C"]
    assert c_header == py_header and len(py) == 251
    assert_equivalent("gimbal run flare_final_mil results.csv", py, c)
    # the tuned loop, not the thesis table's: the inner gimbal well below the rig tuning
    error = py[:, c_header.index("setpoint.inner")] - py[:, c_header.index("inner_plant.position")]
    assert np.max(np.abs(error)) < 5e-3  # rad; the thesis rig tuning's exceeds 12e-3


def test_c_controller_takes_the_tuning_file_as_gains_and_a_set_gain_wins(c_fmu_dir):
    """Loading the demo with the C FMUs: each controller's tuning_file becomes its gains
    (read independently here from the TOML file), and a gain given with --set overrides
    the file's."""
    import tomllib

    from cosim.scenario import load_scenario

    os.environ["GIMBAL_FMU_DIR"] = str(c_fmu_dir)
    try:
        scenario = load_scenario(REPO / "scenarios" / "flare_final_mil.toml",
                                 overrides=["inner_controller.kP=12.5"])
    finally:
        del os.environ["GIMBAL_FMU_DIR"]
    for axis in ("inner", "outer"):
        comp = scenario.components[f"{axis}_controller"]
        assert comp.fmu == c_fmu_dir / comp.fmu.name
        assert "tuning_file" not in comp.parameters
        with SHIPPED_TUNINGS[axis].open("rb") as f:
            gains = tomllib.load(f)["final"]["tuned"]
        assert len(gains) >= 5
        for gain, entry in gains.items():
            want = 12.5 if (axis, gain) == ("inner", "kP") else entry["value"]
            assert comp.parameters[gain] == pytest.approx(want, rel=0, abs=0), gain


def test_c_plant_refuses_a_parameter_file_at_load_time(c_fmu_dir, tmp_path):
    """A C plant reads no parameter file: `gimbal run --set plant.parameter_file=...` on the
    C FMUs is exit 2 before anything runs, naming the key and what to do instead."""
    import sys

    environment = {**os.environ, "PYTHONPATH": str(REPO), "GIMBAL_FMU_DIR": str(c_fmu_dir)}
    gimbal = "import sys; from cli.main import main; sys.exit(main(sys.argv[1:]))"
    result = subprocess.run(
        [sys.executable, "-c", gimbal, "run", str(REPO / "scenarios" / "flare_final_mil.toml"),
         "--out", str(tmp_path / "out"), "--set",
         f"inner_plant.parameter_file={REPO / 'models' / 'data' / 'inner.toml'}"],
        cwd=REPO, env=environment, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert "--set inner_plant.parameter_file" in result.stderr
    assert "build.py --calibrated" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "out" / "results.csv").exists()


# -- FMU state ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", C_FMUS)
def test_state_round_trips(fmu_dir, c_fmu_dir, name):
    """Get/set and serialise/deserialise FMU state: rerunning from a saved state gives the
    same outputs, bit for bit in the C FMU, and those of the pythonfmu FMU doing the same."""
    inputs = controller_inputs(name, 30) if name in CONTROLLERS else \
        plant_inputs(name, 30, scale=5.0) if name in PLANTS else [{}] * 30
    results = []
    for directory in (fmu_dir, c_fmu_dir):
        d = FmuDriver(directory, name, Messages())
        try:
            d.fmu.exitInitializationMode()
            for k in range(10):
                d.set(**inputs[k])
                d.step(k * STEP, STEP)
            state = d.fmu.getFMUstate()
            serialised = d.fmu.serializeFMUstate(state)

            def rerun(d=d):
                out = []
                for k in range(10, 30):
                    d.set(**inputs[k])
                    d.step(k * STEP, STEP)
                    out.append(outputs(d))
                return np.array(out)

            first = rerun()
            d.fmu.setFMUstate(state)
            second = rerun()
            restored = d.fmu.deSerializeFMUstate(serialised)
            d.fmu.setFMUstate(restored)
            third = rerun()
            d.fmu.freeFMUstate(state)
            d.fmu.freeFMUstate(restored)
        finally:
            free(d)
        np.testing.assert_array_equal(second, first)
        np.testing.assert_array_equal(third, first)
        results.append(first)
    assert_equivalent(f"{name} state", *results)


# -- FMI semantics -----------------------------------------------------------------------

def _c_driver(c_fmu_dir: Path, name: str) -> tuple[FmuDriver, Messages]:
    messages = Messages()
    return FmuDriver(c_fmu_dir, name, messages), messages


def test_physical_flare_is_refused_with_the_reason(c_fmu_dir):
    d, messages = _c_driver(c_fmu_dir, "FlareSetpoint")
    d.set(physical=True)
    with pytest.raises(FMICallException):
        d.fmu.exitInitializationMode()
    assert any("physical = true" in text and "not supported by the C FMU" in text
               for _, text in messages)
    with pytest.raises(FMICallException):
        d.step(0.0, STEP)
    assert "step failed: initialisation failed" in messages[-1][1]
    d.fmu.freeInstance()


def test_tuning_file_and_bad_tuning_are_refused(c_fmu_dir):
    for values, expected in (({"tuning_file": "tuned.toml"}, "does not read tuning files"),
                             ({"tuning": "rig"}, "tuning 'rig' is not one of linear")):
        _assert_refused_at_initialisation(c_fmu_dir, "OuterFinalController", values, expected)


def test_call_order_and_arguments_are_checked(c_fmu_dir):
    d, messages = _c_driver(c_fmu_dir, "InnerFinalController")
    vr = d.vars["voltage"].valueReference
    with pytest.raises(FMICallException):  # before initialisation ends
        d.step(0.0, STEP)
    assert "fmi2DoStep called in initialisation mode" in messages[-1][1]
    with pytest.raises(FMICallException):
        d.fmu.getReal([999])
    assert "unknown value reference 999" in messages[-1][1]
    with pytest.raises(FMICallException):
        d.fmu.setReal([vr], [1.0])
    assert "cannot set voltage: it is an output" in messages[-1][1]
    assert d.get("voltage") == 0.0  # in initialisation mode the model is built to answer
    d.fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        d.set(setpoint=math.nan)
    assert "input setpoint = nan refused: not a finite number" in messages[-1][1]
    with pytest.raises(FMICallException):
        d.set(tuning="gimbal")
    assert "fixed parameter" in messages[-1][1]
    with pytest.raises(FMICallException):
        d.step(0.0, 0.02)
    assert "communication step 0.02 s differs from the sample period 0.01 s" in \
        messages[-1][1]
    with pytest.raises(FMICallException):
        d.fmu.getDirectionalDerivative([vr], [0], [1.0])
    assert "not supported" in messages[-1][1]
    d.fmu.reset()
    d.fmu.setupExperiment(startTime=0.0)
    d.fmu.enterInitializationMode()
    d.fmu.exitInitializationMode()
    d.set(setpoint=4.9, position=4.805)
    d.step(0.0, STEP)
    assert d.get("voltage") != 0.0
    free(d)


# -- conformance: the C host, a rebuild from sources/ ---------------------------------------

@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    executable = tmp_path_factory.mktemp("c_host") / "fmi_host"
    result = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2",
                             f"-I{FMI_HEADERS}", str(HOST_SOURCE), "-o", str(executable),
                             "-ldl"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return executable


def host_arguments(unzipped: Path, name: str, steps: int) -> list[str]:
    md = fmpy.read_model_description(str(unzipped / name / "modelDescription.xml"))
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    if name in CONTROLLERS:
        return [str(by_name["setpoint"]), "0.1", str(by_name["voltage"])]
    if name in PLANTS:
        return [str(by_name["voltage"]), "2.0", str(by_name["position"])]
    output = "inner" if name == "FlareSetpoint" else "voltage"
    return ["-", "0", str(by_name[output])]


def run_host(host: Path, fmu: Path, name: str, steps: int, arguments: list[str]):
    environment = {k: v for k, v in os.environ.items()
                   if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    return subprocess.run([str(host), str(fmu), name, str(steps), repr(STEP), *arguments],
                          capture_output=True, text=True, env=environment, timeout=60)


@pytest.mark.slow
def test_c_host_runs_every_c_fmu_100_times_without_python(host, unzipped):
    for name in C_FMUS:
        arguments = host_arguments(unzipped, name, 20)
        for _ in range(100):
            result = run_host(host, unzipped / name, name, 20, arguments)
            assert result.returncode == 0, f"{name}: {result.stderr}"
        assert len(result.stdout.splitlines()) == 21


def test_rebuilt_from_sources_gives_the_same_outputs(host, unzipped, tmp_path):
    """The documented gcc line (docs/fmu_hosts.md) on the FMU's sources/ alone."""
    for name in ("OuterFinalController", "FlareSetpoint", "InnerNonlinearPlant"):
        copy = tmp_path / name
        shutil.copytree(unzipped / name, copy)
        library = copy / "binaries" / "linux64" / f"{name}.so"
        library.unlink()
        sources = copy / "sources"
        result = subprocess.run(
            f"gcc -std=c99 -O2 -ffp-contract=off -fPIC -shared -I. *.c -o {library} -lm",
            shell=True, cwd=sources, capture_output=True, text=True)
        assert result.returncode == 0, result.stderr
        arguments = host_arguments(unzipped, name, 50)
        original = run_host(host, unzipped / name, name, 50, arguments)
        rebuilt = run_host(host, copy, name, 50, arguments)
        assert original.returncode == rebuilt.returncode == 0, rebuilt.stderr
        assert rebuilt.stdout == original.stdout


def test_c_sources_are_c99_without_warnings(tmp_path, unzipped):
    """Every model file compiles alone as strict C99 (-pedantic) without warnings."""
    for name in C_FMUS:
        sources = unzipped / name / "sources"
        result = subprocess.run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra",
                                 "-Werror", "-fsyntax-only", f"-I{sources}",
                                 *map(str, sources.glob("*.c"))],
                                capture_output=True, text=True)
        assert result.returncode == 0, f"{name}:\n{result.stderr}"
    assert (C_DIR / "fmi2_layer.c").is_file()


def test_build_without_gcc_is_a_clear_error(monkeypatch, tmp_path, capsys):
    from fmus import build

    monkeypatch.setenv("PATH", str(tmp_path))  # no gcc on it
    assert build.main(["--kind", "c", "--c-out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "gcc not found on PATH" in err and "Traceback" not in err
