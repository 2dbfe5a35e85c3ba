"""The whole loop on the rig (``gimbal loop``, docs/calibration.md), for both gimbals.

1. Power up the virtual gimbal (``gimbal emulate``, orchestration/rig/device.toml: gimbals
   with other values than the thesis's, stick-slip friction and an effect no PC-side model
   has) and run each gimbal's step-test scenario against it (``--hardware``), one run per
   amplitude.
2. Calibrate each gimbal on its logs (calibration/session.py), as ``gimbal calibrate``
   would.
3. Rerun every step test model-in-the-loop, with the thesis plant and with the calibrated
   one (the plant FMU loading ``calibrated.toml``), and compare each with the device.
4. Tune each gimbal's final controller on its calibrated model, as ``gimbal tune
   --plant-parameters calibrated.toml`` would (analysis/tuning.py, docs/tuning.md).
5. Power the rig up again at the flare scenario's start, run the flare scenario against it,
   then model-in-the-loop with the thesis plants and with both calibrated plants, and
   compare; then once more on the rig and with the calibrated plants, the controllers
   reading the tunings of stage 4.
6. Write ``loop.json``, ``loop.md`` and ``loop.png`` with the model-versus-device errors
   before (thesis model) and after (calibrated model), per gimbal, and the flare's max
   mRMS of the thesis tuning and the tuned controllers, on the rig and on the model.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.tuning import DEFAULT_BUDGET, Budget, Problem, tune
from analysis.tuning_report import REPORT_MD, TUNING_TOML, infeasible_cases, result_json
from analysis.tuning_report import write_outputs as write_tuning_outputs
from analysis.tuning_setup import PlantFileError, plant_parameters, provenance
from calibration.report import PARAMETER_FILE
from calibration.session import calibrate_files
from controllers.tuning_file import PREVIEW_LEAD
from cosim.master import run as run_scenario
from cosim.report import write_outputs
from cosim.scenario import load_scenario
from hardware.link_defaults import LOCKSTEP
from measures.accuracy import fit_percent, rms
from models.params import load_builtin
from orchestration.emulator_process import EmulatorProcess
from orchestration.errors import OrchestrationError

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "orchestration" / "rig" / "device.toml"
AXES = ("inner", "outer")
STEP_SCENARIOS = {axis: ROOT / "scenarios" / f"step_test_{axis}_rig.toml" for axis in AXES}
#: the flare scenario with the thesis's rig tuning (the thesis-tuning runs and the
#: model-versus-rig comparisons), and the demo, which reads the set point's rate: the
#: tuned runs, its controllers given the loop's tuning files
FLARE_SCENARIO = ROOT / "scenarios" / "flare_final_thesis_tuning.toml"
TUNED_FLARE_SCENARIO = ROOT / "scenarios" / "flare_final_mil.toml"
#: step amplitudes (V) per gimbal: both directions, from just above break-away to a fast
#: move that stays inside the travel (the light inner gimbal is driven for a shorter time)
AMPLITUDES = {"inner": (0.26, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, -0.3, -0.4, -0.5),
              "outer": (0.25, 0.3, 0.35, 0.45, 0.55, 0.7, 0.8, -0.3, -0.45, -0.6)}
#: the device's soft limits opened to the travel's end stops (a scenario that starts at an
#: end of the travel, like the flare, would otherwise find its first move refused)
SOFT_LIMITS = {"inner.soft_lower": 4.7, "inner.soft_upper": 5.2, "outer.soft_lower": 1.8,
               "outer.soft_upper": 2.2}
MODELS = ("thesis", "calibrated")
#: the controllers of the flare scenario, the ones the loop tunes
TUNED_STRATEGY = "final"
#: seed of the tunings' differential evolution
TUNING_SEED = 0
#: where the tunings go in the loop's output directory
TUNING_DIR = "tuning"
#: the flare runs of the tuning table: tuning -> where it ran -> the run's name in
#: ``flare_max_mrms`` (the model: both plants calibrated)
TUNING_TABLE = {"thesis_tuning": {"rig": "rig", "model": "calibrated"},
                "tuned": {"rig": "rig_tuned", "model": "calibrated_tuned"}}


class LoopError(OrchestrationError, RuntimeError):
    """A stage of the loop failed (the message says which and why)."""


@dataclass
class LoopSettings:
    """What the loop runs: the rig's device settings, the calibrated gimbals, their step
    amplitudes and scenarios, the flare scenario, and the budget of each tuning."""

    rig: Path = RIG
    axes: Sequence[str] = AXES
    amplitudes: Mapping[str, Sequence[float]] = field(default_factory=lambda: AMPLITUDES)
    step_scenarios: Mapping[str, Path] = field(default_factory=lambda: STEP_SCENARIOS)
    flare_scenario: Path = FLARE_SCENARIO
    tuned_flare_scenario: Path = TUNED_FLARE_SCENARIO
    tuning_budget: Budget = DEFAULT_BUDGET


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
class Tuned:
    """A gimbal's controller tuned on its calibrated model (stage 4)."""

    file: Path     # tuning.toml, the controller FMU's tuning_file
    figures: dict  # tuning.json: max mRMS in rad, gains in controllers.tuning_file.GAIN_UNITS


@dataclass
class LoopResult:
    calibrations: dict[str, dict] = field(default_factory=dict)  # axis -> report.json
    steps: list[Comparison] = field(default_factory=list)
    tunings: dict[str, Tuned] = field(default_factory=dict)
    flare: list[Comparison] = field(default_factory=list)
    # run (MODELS, the names of TUNING_TABLE) -> gimbal -> max mRMS (rad)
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


def tune_on_calibrated(settings: LoopSettings, calibrated: Mapping[str, Path], out: Path,
                       say) -> dict[str, Tuned]:
    """Stage 4: each gimbal's :data:`TUNED_STRATEGY` controller tuned on its calibrated model.

    Parameters
    ----------
    settings : LoopSettings
        Its ``tuning_budget`` is the budget of each tuning.
    calibrated : mapping
        Gimbal -> calibrated parameter file; the calibration's ``report.json`` beside it
        gives the plant corners (its ``parameter_intervals``), as for ``gimbal tune``.
    out : Path
        The tunings go into ``out/<axis>/`` (the files of ``gimbal tune``).
    say : callable
        Progress lines.

    Returns
    -------
    dict
        Gimbal -> :class:`Tuned`.
    """
    tunings = {}
    for axis, path in calibrated.items():
        try:
            params, plant_text, intervals = plant_parameters(path, axis)
        except PlantFileError as exc:
            raise LoopError(f"tuning the {axis} gimbal: {exc}") from None
        problem = Problem(axis, params, TUNED_STRATEGY, intervals=intervals,
                          lead=PREVIEW_LEAD)
        result = tune(problem, seed=TUNING_SEED, budget=settings.tuning_budget, progress=say)
        write_tuning_outputs(result, problem, out / axis,
                             provenance(plant_text, intervals, TUNING_SEED,
                                        lead=PREVIEW_LEAD),
                             settings.tuning_budget)
        tunings[axis] = Tuned((out / axis / TUNING_TOML).resolve(), result_json(result))
        say(f"{axis} tuning on the calibrated model: max mRMS {1e3 * result.max_mrms:.3f} mrad "
            f"(thesis tuning {1e3 * result.baseline_max_mrms:.3f}), worst case "
            f"{1e3 * result.max_mrms_worst:.3f} mrad ({out / axis / REPORT_MD})")
        if not result.feasible:
            say(f"warning: {axis} gimbal: {infeasible_cases(result)}")
    return tunings


def _on_rig(settings: LoopSettings, out: Path,
            run_settings: Mapping[str, Mapping[str, object]] | None = None,
            scenario: Path | None = None) -> Outcome:
    """A flare scenario (default ``settings.flare_scenario``) on the rig, powered up at the
    scenario's start (its device log into ``out``)."""
    with EmulatorProcess(settings.rig, out / "device.log", _flare_start(settings)) as device:
        return _run(scenario or settings.flare_scenario, out, run_settings,
                    hardware=device.url)


def run_flare(settings: LoopSettings, calibrated: Mapping[str, Path], out: Path, say,
              tunings: Mapping[str, Path] | None = None
              ) -> tuple[list[Comparison], dict[str, dict[str, float]]]:
    """Stage 5: the flare scenario on the rig and model-in-the-loop, with the thesis plants
    and with the calibrated plant of every gimbal in ``calibrated``.

    Parameters
    ----------
    settings : LoopSettings
    calibrated : mapping
        Gimbal -> calibrated parameter file.
    out : Path
        One directory per run (the names of :data:`MODELS` and :data:`TUNING_TABLE`).
    say : callable
        Progress lines.
    tunings : mapping, optional
        Gimbal -> tuning file: the flare runs once more, on the rig and with the calibrated
        plants, the controllers of these gimbals reading them (``tuning_file``).

    Returns
    -------
    tuple
        (the model-versus-rig position comparisons of the thesis tuning, run -> gimbal ->
        max mRMS (rad)).
    """
    rig = _on_rig(settings, out / "rig")
    say(f"flare scenario on the rig: done ({out / 'rig'})")
    mrms = {"rig": rig.max_mrms}
    comparisons = []
    calibrated_plants = {f"{axis}_plant": {"parameter_file": str(path)}
                         for axis, path in calibrated.items()}
    for model in MODELS:
        plants = calibrated_plants if model == "calibrated" else {}
        columns = _run(settings.flare_scenario, out / model, plants)
        mrms[model] = columns.max_mrms
        for axis in calibrated:
            comparisons.append(_compare(axis, settings.flare_scenario.stem, model,
                                        rig[f"hardware.{axis}.position"],
                                        columns[f"{axis}_plant.position"], "flare"))
        say(f"flare scenario model-in-the-loop, {model} plants: " + ", ".join(
            f"{c.axis} {1e6 * c.rms:.0f} µrad" for c in comparisons[-len(calibrated):])
            + " RMS from the rig")
    if tunings:
        controllers = {f"{axis}_controller": {"tuning_file": str(path)}
                       for axis, path in tunings.items()}
        rig_run, model_run = TUNING_TABLE["tuned"]["rig"], TUNING_TABLE["tuned"]["model"]
        mrms[rig_run] = _on_rig(settings, out / rig_run, controllers,
                                settings.tuned_flare_scenario).max_mrms
        mrms[model_run] = _run(settings.tuned_flare_scenario, out / model_run,
                               {**calibrated_plants, **controllers}).max_mrms
        say("flare scenario with the tuned controllers: max mRMS " + ", ".join(
            f"{axis} {1e3 * mrms[rig_run][axis]:.3f} mrad (rig) / "
            f"{1e3 * mrms[model_run][axis]:.3f} (model)" for axis in tunings))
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
    result.tunings = tune_on_calibrated(settings, calibrated, out / TUNING_DIR, say)
    result.flare, result.flare_mrms = run_flare(
        settings, calibrated, out / "flare", say,
        {axis: tuned.file for axis, tuned in result.tunings.items()})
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
        "tuning": tuning_summary(result),
        "runs": [c.__dict__ for c in [*result.steps, *result.flare]],
    }


#: the figures of tuning.json the loop's summary takes over (max mRMS in rad)
TUNING_FIGURES = ("gains", "baseline_gains", "feasible", "max_mrms", "max_mrms_delayed",
                  "max_mrms_worst", "baseline_max_mrms", "baseline_max_mrms_delayed",
                  "baseline_max_mrms_worst")


def tuning_summary(result: LoopResult) -> dict:
    """Per tuned gimbal: the figures of its tuning on the calibrated model and the flare's
    max mRMS (rad) of the thesis tuning and the tuned controller, on the rig and on the
    calibrated model (the ``tuning`` section of loop.json)."""
    return {axis: {"report": f"{TUNING_DIR}/{axis}/{REPORT_MD}",
                   **{k: tuned.figures[k] for k in TUNING_FIGURES},
                   "flare_max_mrms": {tuning: {where: result.flare_mrms[run][axis]
                                               for where, run in runs.items()}
                                      for tuning, runs in TUNING_TABLE.items()}}
            for axis, tuned in result.tunings.items()}


def write_loop_report(result: LoopResult, settings: LoopSettings, out: Path) -> None:
    from orchestration.loop_report import write_loop_files

    write_loop_files(summary(result), settings, out)
