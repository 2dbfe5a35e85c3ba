"""The whole loop on the rig (``gimbal loop``, docs/calibration.md), for both gimbals.

1. Power up the virtual gimbal (``gimbal emulate``, orchestration/rig/device.toml: gimbals
   with other values than the thesis's, stick-slip friction and an effect no PC-side model
   has) and run each gimbal's step-test scenario against it (``--hardware``), one run per
   amplitude.
2. Calibrate each gimbal on its logs (calibration/session.py), as ``gimbal calibrate``
   would.
3. Rerun every step test model-in-the-loop, with the thesis plant and with the calibrated
   one (the plant FMU loading ``calibrated.toml``), and compare each with the device.
4. Power the rig up again at the flare scenario's start, run the flare scenario against it,
   then model-in-the-loop with the thesis plants and with both calibrated plants, and
   compare.
5. Write ``loop.json``, ``loop.md`` and ``loop.png`` with the model-versus-device errors
   before (thesis model) and after (calibrated model), per gimbal.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.metrics import fit_percent, rms
from calibration.report import PARAMETER_FILE
from calibration.session import calibrate_files
from cosim.master import run as run_scenario
from cosim.report import write_outputs
from cosim.scenario import load_scenario
from hardware.link_defaults import LOCKSTEP
from models.params import load_builtin
from orchestration.emulator_process import EmulatorProcess

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "orchestration" / "rig" / "device.toml"
AXES = ("inner", "outer")
STEP_SCENARIOS = {axis: ROOT / "scenarios" / f"step_test_{axis}_rig.toml" for axis in AXES}
FLARE_SCENARIO = ROOT / "scenarios" / "flare_final_mil.toml"
#: step amplitudes (V) per gimbal: both directions, from just above break-away to a fast
#: move that stays inside the travel (the light inner gimbal is driven for a shorter time)
AMPLITUDES = {"inner": (0.26, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, -0.3, -0.4, -0.5),
              "outer": (0.25, 0.3, 0.35, 0.45, 0.55, 0.7, 0.8, -0.3, -0.45, -0.6)}
#: the device's soft limits opened to the travel's end stops (a scenario that starts at an
#: end of the travel, like the flare, would otherwise find its first move refused)
SOFT_LIMITS = {"inner.soft_lower": 4.7, "inner.soft_upper": 5.2, "outer.soft_lower": 1.8,
               "outer.soft_upper": 2.2}
MODELS = ("thesis", "calibrated")


class LoopError(RuntimeError):
    """A stage of the loop failed (the message says which and why)."""


@dataclass
class LoopSettings:
    """What the loop runs: the rig's device settings, the calibrated gimbals, their step
    amplitudes and scenarios, and the flare scenario."""

    rig: Path = RIG
    axes: Sequence[str] = AXES
    amplitudes: Mapping[str, Sequence[float]] = field(default_factory=lambda: AMPLITUDES)
    step_scenarios: Mapping[str, Path] = field(default_factory=lambda: STEP_SCENARIOS)
    flare_scenario: Path = FLARE_SCENARIO


@dataclass
class Comparison:
    """A model's run against the device's same run (one recorded position channel)."""

    axis: str
    name: str
    model: str
    rms: float      # rad, RMS of model - device position
    fit: float      # fit % (3.9) of the device position
    role: str = ""  # estimation / validation / flare


@dataclass
class LoopResult:
    calibrations: dict[str, dict] = field(default_factory=dict)  # axis -> report.json
    steps: list[Comparison] = field(default_factory=list)
    flare: list[Comparison] = field(default_factory=list)
    flare_mrms: dict[str, dict[str, float]] = field(default_factory=dict)


@dataclass
class Outcome:
    """One scenario run of the loop: its recorded columns and its metrics (metrics.json)."""

    columns: dict[str, np.ndarray]
    metrics: dict

    def __getitem__(self, column: str) -> np.ndarray:
        return self.columns[column]

    @property
    def max_mrms(self) -> dict[str, float]:
        """Max mRMS position error per gimbal (rad)."""
        return self.metrics["max_mrms"]


def _run(scenario_path: Path, out: Path,
         settings: Mapping[str, Mapping[str, object]] | None = None,
         hardware: str | None = None) -> Outcome:
    """Run a scenario (against ``hardware`` if given, unpaced), write its outputs into
    ``out`` and return its recorded columns and metrics."""
    # the rig is a lockstep virtual gimbal: no real-time reply deadline
    extra = {**SOFT_LIMITS, **LOCKSTEP} if hardware else None
    scenario = load_scenario(scenario_path, hardware=hardware, hardware_parameters=extra,
                             settings=settings)
    result = run_scenario(scenario)
    metrics, _ = write_outputs(result, out)
    if result.error is not None:
        raise LoopError(f"{scenario.name} ({'rig' if hardware else 'models'}) stopped: "
                        f"{result.error}; see {out}")
    return Outcome({c: result.data[:, j] for j, c in enumerate(result.columns)}, metrics)


def _compare(axis: str, name: str, model: str, device: np.ndarray, simulated: np.ndarray,
             role: str) -> Comparison:
    return Comparison(axis, name, model, rms(simulated - device),
                      fit_percent(device, simulated), role)


def record_step_tests(settings: LoopSettings, axis: str, out: Path, say) -> list[Path]:
    """Stage 1: the step tests of gimbal ``axis`` against the rig; returns the
    measured-data logs."""
    logs = []
    amplitudes = settings.amplitudes[axis]
    with EmulatorProcess(settings.rig, out / "device.log") as device:
        say(f"rig up at {device.url} ({settings.rig})")
        for k, amplitude in enumerate(amplitudes):
            run_dir = out / f"step_{k:02d}"
            _run(settings.step_scenarios[axis], run_dir, {"steps": {"amplitude": amplitude}},
                 hardware=device.url)
            log = out / f"{axis}_step_{k:02d}_{amplitude:+.2f}V.csv"
            shutil.copyfile(run_dir / "log.csv", log)
            logs.append(log)
            say(f"{axis} step test {k + 1}/{len(amplitudes)} on the rig: {amplitude:+.2f} V "
                f"-> {log.name}")
    return logs


def rerun_step_tests(settings: LoopSettings, axis: str, logs: Sequence[Path],
                     calibrated: Path, report: dict, out: Path, say) -> list[Comparison]:
    """Stage 3: every step test of gimbal ``axis`` model-in-the-loop, thesis and
    calibrated plant."""
    from calibration.data import read_run

    roles = {**{Path(n).name: "estimation" for n in report["estimation"]},
             **{Path(n).name: "validation" for n in report["validation"]}}
    comparisons = []
    for k, (log, amplitude) in enumerate(zip(logs, settings.amplitudes[axis], strict=True)):
        device = read_run(log)
        for model in MODELS:
            plant = {"initial_position": float(device.position[0])}
            if model == "calibrated":
                plant["parameter_file"] = str(calibrated)
            columns = _run(settings.step_scenarios[axis], out / model / f"step_{k:02d}",
                           {"steps": {"amplitude": amplitude}, "plant": plant})
            comparisons.append(_compare(axis, log.name, model, device.position,
                                        columns["plant.position"],
                                        roles.get(log.name, "left out")))
        say(f"{axis} step test {k + 1}/{len(logs)} model-in-the-loop: "
            + ", ".join(f"{c.model} {1e6 * c.rms:.0f} µrad" for c in comparisons[-2:]))
    return comparisons


def _flare_start(settings: LoopSettings) -> list[str]:
    """``--initial-position`` options: where the flare scenario's plants start."""
    scenario = load_scenario(settings.flare_scenario)
    args = []
    for name, axis in scenario.hardware.items():
        args += ["--initial-position",
                 f"{axis}={scenario.components[name].parameters['initial_position']}"]
    return args


def run_flare(settings: LoopSettings, calibrated: Mapping[str, Path], out: Path, say
              ) -> tuple[list[Comparison], dict[str, dict[str, float]]]:
    """Stage 4: the flare scenario on the rig and model-in-the-loop, with the thesis plants
    and with the calibrated plant of every gimbal in ``calibrated``."""
    with EmulatorProcess(settings.rig, out / "device.log", _flare_start(settings)) as device:
        rig = _run(settings.flare_scenario, out / "rig", hardware=device.url)
    say(f"flare scenario on the rig: done ({out / 'rig'})")
    mrms = {"rig": rig.max_mrms}
    comparisons = []
    for model in MODELS:
        plants = {f"{axis}_plant": {"parameter_file": str(path)}
                  for axis, path in calibrated.items()} if model == "calibrated" else {}
        columns = _run(settings.flare_scenario, out / model, plants)
        mrms[model] = columns.max_mrms
        for axis in calibrated:
            comparisons.append(_compare(axis, settings.flare_scenario.stem, model,
                                        rig[f"hardware.{axis}.position"],
                                        columns[f"{axis}_plant.position"], "flare"))
        say(f"flare scenario model-in-the-loop, {model} plants: " + ", ".join(
            f"{c.axis} {1e6 * c.rms:.0f} µrad" for c in comparisons[-len(calibrated):])
            + " RMS from the rig")
    return comparisons, mrms


def run_loop(out: Path, settings: LoopSettings | None = None,
             progress: Callable[[str], None] | None = None) -> LoopResult:
    """Run the whole loop into ``out``; returns the comparisons (also written to files)."""
    settings = settings or LoopSettings()
    say = progress or (lambda line: None)
    result = LoopResult()
    calibrated = {}
    for axis in settings.axes:
        logs = record_step_tests(settings, axis, out / "rig_steps" / axis, say)
        cal_dir = out / "calibration" / axis
        report = calibrate_files(axis, logs, cal_dir, load_builtin(axis), progress=say)
        say(f"{axis} calibration: {report['verdict']} ({cal_dir / 'report.md'})")
        calibrated[axis] = (cal_dir / PARAMETER_FILE).resolve()
        result.calibrations[axis] = report
        result.steps += rerun_step_tests(settings, axis, logs, calibrated[axis], report,
                                         out / "mil_steps" / axis, say)
    result.flare, result.flare_mrms = run_flare(settings, calibrated, out / "flare", say)
    write_loop_report(result, settings, out)
    return result


# -- the loop's report ---------------------------------------------------------------------

def summary(result: LoopResult) -> dict:
    """Model-versus-device errors per gimbal, stage and model (the content of loop.json)."""
    def stats(items: list[Comparison]) -> dict:
        # pooled RMS of the per-run RMS values (the runs of a stage are of equal length)
        return {m: {"position_rms": rms([c.rms for c in items if c.model == m]),
                    "fit_mean": float(np.mean([c.fit for c in items if c.model == m]))}
                for m in MODELS}

    axes = {}
    for axis, report in result.calibrations.items():
        steps = [c for c in result.steps if c.axis == axis]
        axes[axis] = {
            "effect": report["effect"],
            "effect_parameters": report["effect_parameters"],
            "kept_start": report["kept_start"],
            "verdict": report["verdict"],
            "step_tests_all": stats(steps),
            "step_tests_validation": stats([c for c in steps if c.role == "validation"]),
            "flare": stats([c for c in result.flare if c.axis == axis]),
        }
    return {
        "axes": axes,
        "flare_max_mrms": result.flare_mrms,
        "runs": [c.__dict__ for c in [*result.steps, *result.flare]],
    }


def write_loop_report(result: LoopResult, settings: LoopSettings, out: Path) -> None:
    from orchestration.loop_report import write_loop_files

    write_loop_files(summary(result), settings, out)
