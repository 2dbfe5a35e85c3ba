"""The FMUs and the exported demo in two independent co-simulation engines: OSP libcosim
(PyPI libcosimpy) and Ecos (PyPI ecospy, needs Debian libtbb12). docs/fmu_hosts.md.

Both load the FMUs in this process (the pythonfmu FMUs then reuse this interpreter) and step
them with a fixed step on the outputs of the previous communication point (Jacobi), which
is `gimbal run --algorithm jacobi`.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FLARE = ROOT / "scenarios" / "flare_final_mil.toml"
H = 0.01
STEPS = 50
#: the inputs each FMU alone gets (inputs it does not have are left out)
INPUTS = {"voltage": 2.0, "setpoint": 0.1}
#: every FMU of build/fmus but the hardware FMU (it needs the gimbals at a serial port)
MODEL_FMUS = ["FlareSetpoint", "VoltageSteps",
              *(f"{axis}{model}Plant" for axis in ("Inner", "Outer")
                for model in ("Linear", "Simplified", "Nonlinear")),
              *(f"{axis}{strategy}Controller" for axis in ("Inner", "Outer")
                for strategy in ("Linear", "GainScheduling", "Final"))]

# test dependencies (pyproject's test extra): a missing one fails loudly rather than skip
import libcosimpy  # noqa: E402, F401

try:
    import ecospy  # noqa: F401  (loads libecosc.so, which needs libtbb.so.12)
except OSError as exc:
    raise ImportError(f"ecospy cannot load its library ({exc}): install Debian libtbb12 "
                      "(`make tbb` does when root)") from exc


def _interface(fmu: Path) -> tuple[list[str], dict[str, float]]:
    """(the Real outputs, the inputs to set) of ``fmu``."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and
               v.type == "Real"]
    inputs = {v.name: INPUTS[v.name] for v in md.modelVariables
              if v.causality == "input" and v.name in INPUTS}
    return outputs, inputs


# ---------------------------------------------------------------------------------------
# the hosts


def fmpy_alone(fmu: Path, outputs: list[str], inputs: dict[str, float]) -> np.ndarray:
    """Rows t = 0, h, ..., N h of ``outputs`` with fmpy."""
    from fmpy import simulate_fmu

    res = simulate_fmu(str(fmu), stop_time=STEPS * H, step_size=H, output_interval=H,
                       start_values=inputs, output=outputs, validate=False)
    return np.column_stack([res[name] for name in outputs])


def libcosim_alone(fmu: Path, outputs: list[str], inputs: dict[str, float]) -> np.ndarray:
    """Rows t = h, ..., N h (libcosim initialises in its first step)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    quiet_libcosim()
    ex = CosimExecution.from_step_size(step_size=round(H * 1e9))
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    i = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="x"))
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
    for name, value in inputs.items():
        ex.real_initial_value(i, vr[name], value)
    rows = []
    for _ in range(STEPS):
        assert ex.step(1), ex.status()
        rows.append(observer.last_real_values(i, [vr[n] for n in outputs]))
    return np.array(rows)


def ecos_alone(fmu: Path, outputs: list[str], inputs: dict[str, float]) -> np.ndarray:
    """Rows t = 0, h, ..., N h."""
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.EcosSimulationStructure import EcosSimulationStructure

    quiet_ecos()
    with EcosSimulationStructure() as structure:
        structure.add_model("x", str(fmu))
        structure.add_parameter_set("inputs", {f"x::{n}": v for n, v in inputs.items()})
        with EcosSimulation(structure=structure, step_size=H) as sim:
            assert sim.init(parameter_set="inputs")
            rows = [[sim.get_real(f"x::{n}") for n in outputs]]
            for _ in range(STEPS):
                sim.step(1)
                rows.append([sim.get_real(f"x::{n}") for n in outputs])
            sim.terminate()
    return np.array(rows)


def quiet_libcosim() -> None:
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)


def quiet_ecos() -> None:
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("err")


def libcosim_ssp(ssp: Path, refs: list[tuple[str, str]], steps: int,
                 step_size: float | None = None) -> tuple[np.ndarray, bool]:
    """Rows t = h .. steps h of ``refs`` running ``ssp`` (its own step, from the OSP
    annotation, unless ``step_size``); and whether every step succeeded."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    quiet_libcosim()
    ex = CosimExecution.from_ssp_file(str(ssp), None if step_size is None
                                      else round(step_size * 1e9))
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    index = {}
    for comp, var in refs:
        i = ex.slave_index_from_instance_name(comp)
        vr = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
        index[(comp, var)] = (i, vr[var])
    rows, ok = [], True
    for _ in range(steps):
        if not ex.step(1):
            ok = False
            break
        rows.append([observer.last_real_values(*index[r][:1], [index[r][1]])[0]
                     for r in refs])
    return np.array(rows), ok


def ecos_ssp(ssp: Path, refs: list[tuple[str, str]], steps: int, step_size: float,
             parameter_set: str | None) -> tuple[np.ndarray, bool]:
    """Rows t = 0 .. steps h; and whether init and every step succeeded."""
    from ecospy.EcosSimulation import EcosSimulation

    quiet_ecos()
    rows, ok = [], True
    with ecos_unpacks_into_a_folder_of_its_own():
        with EcosSimulation(ssp_path=str(ssp), step_size=step_size) as sim:
            if not sim.init(parameter_set=parameter_set):
                return np.array(rows), False
            rows.append([sim.get_real(f"{c}::{v}") for c, v in refs])
            for _ in range(steps):
                try:
                    sim.step(1)
                except Exception:
                    ok = False
                    break
                rows.append([sim.get_real(f"{c}::{v}") for c, v in refs])
            sim.terminate()
    return np.array(rows), ok


@contextlib.contextmanager
def ecos_unpacks_into_a_folder_of_its_own():
    """Ecos 0.7.2 unpacks an SSP into ``$TMPDIR/ecos_ssp_<uuid>`` and never removes it: the
    folder is this context's, removed on leaving (the library reads TMPDIR each time)."""
    with tempfile.TemporaryDirectory(prefix="ecos-") as folder, \
            mock.patch.dict(os.environ, {"TMPDIR": folder}):
        yield


# ---------------------------------------------------------------------------------------
# each FMU alone


@pytest.mark.parametrize("host", ["libcosim", "ecos"])
@pytest.mark.parametrize("name", MODEL_FMUS)
def test_each_fmu_alone_gives_fmpys_outputs(fmu_dir, name, host):
    fmu = fmu_dir / f"{name}.fmu"
    outputs, inputs = _interface(fmu)
    want = fmpy_alone(fmu, outputs, inputs)
    assert want.shape == (STEPS + 1, len(outputs))
    if host == "libcosim":
        got, want = libcosim_alone(fmu, outputs, inputs), want[1:]
    else:
        got = ecos_alone(fmu, outputs, inputs)
    assert got.shape == want.shape
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"{name} in {host}")
    if name.endswith("Plant") or name.endswith("Controller"):  # the inputs act
        assert np.ptp(want[:, 0]) > 0 or np.any(want[:, 0] != 0)


# ---------------------------------------------------------------------------------------
# the exported demo


def _export_demo(tmp_path_factory, label: str):
    """(the exported SSP, the jacobi run of the project's master, the refs compared, the
    scenario) of the demo with the FMUs ``$GIMBAL_FMU_DIR`` names."""
    from cosim.master import run
    from cosim.scenario import load_scenario
    from cosim.ssp_export import export_ssp

    scenario = load_scenario(FLARE)
    exported = export_ssp(scenario, tmp_path_factory.mktemp(f"ssp_{label}"))
    result = run(scenario, algorithm="jacobi")
    assert result.completed
    refs = [("inner_plant", "position"), ("outer_plant", "position"),
            ("setpoint", "inner"), ("setpoint", "outer")]
    return exported.path, result, refs, scenario


@pytest.fixture(scope="module", params=["pythonfmu", "C"])
def demo(request, fmu_dir, c_fmu_dir, tmp_path_factory):
    """The demo exported twice: with the pythonfmu FMUs (build/fmus) and with the standalone
    C FMUs (build/fmus-c, whose controllers get the tuning files' gains as parameters)."""
    from cosim.fmu_files import FMU_DIR_ENV

    if request.param == "pythonfmu":
        return _export_demo(tmp_path_factory, "pythonfmu")
    os.environ[FMU_DIR_ENV] = str(c_fmu_dir)
    try:
        exported = _export_demo(tmp_path_factory, "c")
    finally:
        del os.environ[FMU_DIR_ENV]
    scenario = exported[3]
    assert all(comp.fmu.parent == c_fmu_dir for comp in scenario.components.values())
    return exported


def _jacobi(result, refs) -> np.ndarray:
    return np.column_stack([result.column(f"{c}.{v}") for c, v in refs])


@pytest.mark.slow
def test_demo_ssp_in_libcosim_equals_gimbal_run_jacobi(demo):
    ssp, result, refs, scenario = demo
    got, ok = libcosim_ssp(ssp, refs, scenario.steps)
    assert ok
    want = _jacobi(result, refs)[1:]
    assert got.shape == want.shape
    assert np.max(np.abs(got[:, :2] - want[:, :2])) < 1e-9  # rad
    # the trajectory moves: the comparison is not of two constants
    assert np.ptp(want[:, 0]) > 0.1


@pytest.mark.slow
def test_demo_ssp_in_ecos_equals_gimbal_run_jacobi(demo):
    ssp, result, refs, scenario = demo
    got, ok = ecos_ssp(ssp, refs, scenario.steps, scenario.step, scenario.name)
    assert ok
    want = _jacobi(result, refs)
    assert got.shape == want.shape
    assert np.max(np.abs(got[:, :2] - want[:, :2])) < 1e-9  # rad
    assert np.ptp(want[:, 0]) > 0.1


# ---------------------------------------------------------------------------------------
# failures that must surface


@pytest.fixture
def bad_parameter_ssp(fmu_dir, tmp_path) -> Path:
    """The demo with inner_plant.max_step = -1 in its parameter set (written by editing the
    exported set: the scenario loader would refuse the value)."""
    import zipfile

    from cosim.scenario import load_scenario
    from cosim.ssp_export import export_ssp

    good = export_ssp(load_scenario(FLARE), tmp_path / "good").path
    bad = tmp_path / "bad.ssp"
    member = "resources/flare_final_mil.inner_plant.ssv"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == member:
                data = data.replace(b'<ssv:Parameter name="initial_position">',
                                    b'<ssv:Parameter name="max_step"><ssv:Real value="-1.0"/>'
                                    b'</ssv:Parameter>\n    '
                                    b'<ssv:Parameter name="initial_position">')
                assert b"max_step" in data
            dst.writestr(item, data)
    return bad


def libcosim_in_a_child(ssp: Path, ref: tuple[str, str], step_size: float | None = None
                        ) -> subprocess.CompletedProcess:
    """:func:`libcosim_ssp` for 5 steps in a child process: libcosimpy 0.0.6 lets the
    cosim::error that libcosim throws on an FMU's fmi2Error escape, and the C++ runtime
    then aborts the whole process (std::terminate), which would take the test runner with
    it. The child prints ``ok=True`` or ``ok=False`` when it gets that far."""
    code = (f"from pathlib import Path; from tests.fmus.test_hosts import libcosim_ssp; "
            f"print('ok=' + str(libcosim_ssp(Path({str(ssp)!r}), [{ref!r}], 5, "
            f"step_size={step_size!r})[1]), flush=True)")
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def assert_libcosim_reports(child: subprocess.CompletedProcess, reason: str) -> None:
    """The error surfaced: the FMU's reason reached the user (libcosim's error message or
    its log), and the execution did not go on as if nothing happened (it stopped, or
    aborted the host)."""
    said = child.stdout + child.stderr
    assert reason in said, said[-2000:]
    assert "ok=True" not in child.stdout, said[-2000:]
    assert child.returncode != 0 or "ok=False" in child.stdout


def test_bad_parameter_is_an_error_in_libcosim(bad_parameter_ssp):
    child = libcosim_in_a_child(bad_parameter_ssp, ("inner_plant", "position"))
    assert_libcosim_reports(child, "max_step must be positive")


@pytest.mark.xfail(strict=True, reason=(
    "Ecos 0.7.2 runs on with NaN outputs: the FMU returns fmi2Error from its failed "
    "initialisation, but Ecos ignores the status of exit_initialization_mode and doStep "
    "(its fmi_model_instance drops the result) and instantiates with loggingOn=false"))
def test_bad_parameter_is_an_error_in_ecos(bad_parameter_ssp):
    _rows, ok = ecos_ssp(bad_parameter_ssp, [("inner_plant", "position")], 5, H,
                        "flare_final_mil")
    assert not ok


@pytest.fixture(scope="module")
def demo_ssp_only(fmu_dir, tmp_path_factory) -> Path:
    from cosim.scenario import load_scenario
    from cosim.ssp_export import export_ssp

    return export_ssp(load_scenario(FLARE), tmp_path_factory.mktemp("ssp5")).path


def test_wrong_step_size_is_an_error_in_libcosim(demo_ssp_only):
    """5 ms: the controllers (a 10 ms sample period) refuse the step."""
    child = libcosim_in_a_child(demo_ssp_only, ("inner_controller", "voltage"), 0.005)
    assert_libcosim_reports(child, "0.005")


@pytest.mark.xfail(strict=True, reason=(
    "Ecos 0.7.2 runs on with the voltage at 0: the controllers refuse a 5 ms step with "
    "fmi2Error (they declare a fixed 10 ms step), but Ecos ignores doStep's status"))
def test_wrong_step_size_is_an_error_in_ecos(demo_ssp_only):
    _rows, ok = ecos_ssp(demo_ssp_only, [("inner_controller", "voltage")], 5, 0.005,
                        "flare_final_mil")
    assert not ok


@pytest.mark.slow
def test_libcosim_applies_the_first_sample_as_closed_loops_delayed_timing(demo):
    """What libcosim does with the controllers' outputs in initialisation, against
    analysis/closed_loop.py's delayed timing directly (not through the project's master):
    the first sample's command over the first two steps, each later one a step late."""
    from analysis.closed_loop import simulate_closed_loop
    from controllers import make_controller
    from controllers.tuning_file import SHIPPED_TUNINGS, read_tuning_file
    from models import make_plant
    from models.flare import FlareSetpoint

    ssp, _, refs, scenario = demo
    got, ok = libcosim_ssp(ssp, refs, scenario.steps)
    assert ok
    flare = FlareSetpoint()
    lead = float(scenario.components["setpoint"].parameters.get("lead", 0.0))
    for index, axis in enumerate(("inner", "outer")):
        # the demo's tuning files (inlined as gains in the C FMUs' export)
        gains = read_tuning_file(SHIPPED_TUNINGS[axis], axis, "final")
        direct = simulate_closed_loop(
            make_plant(axis, "nonlinear"), make_controller(axis, "final", "gimbal",
                                                           values=gains),
            lambda t, i=index: flare(t)[i], scenario.stop_time, delay_samples=1, lead=lead,
            setpoint_rate=lambda t, i=index: flare.rate(t)[i],
            setpoint_acceleration=lambda t, i=index: flare.acceleration(t)[i])
        assert np.max(np.abs(got[:, index] - direct.position[1:])) < 1e-9, axis
    # the first command acted over the first step (0 V would have left it at rest)
    assert got[0, 0] - 4.805 > 1e-4
