"""Calibration speed, measured in one run (ratios; the machine is shared and noisy).

The goal: a full calibration of ten 2-3 s step tests finishes in under a minute on a
2-core machine with the other core busy. Two data sets, each split into estimation and
validation runs and calibrated against the thesis file as ``gimbal calibrate`` does:

- ``virtual``: the ten step tests of ``gimbal loop`` (the amplitudes of
  orchestration/loop.py) recorded in-process on the virtual gimbal of the emulated rig
  (orchestration/rig/outer_gimbal.toml with Stribeck friction and sensor noise);
- ``independent``: a case of the independent rig (tests/independent_rig, code that shares
  nothing with the project's), ten 2-3 s step tests of the outer gimbal with Stribeck
  friction.

    .venv/bin/python bench/calibration.py [--repeats 2]

Printed: the numba compile time of the batched simulator (once, into an empty temporary
cache, so a fresh checkout's cost whatever the on-disk cache holds) and, per data set, the
best of --repeats calibrations on an idle machine and with another process keeping one core
busy (interleaved, so that a change of machine load hits both alike), those times relative
to the one-minute budget, to the seconds of data calibrated on and to one batched simulation
of the ten runs (best of --simulations calls), with what the calibration simulated, where
its time went and the effect it found."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np
from threadpoolctl import threadpool_info

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import calibration.fit as fit  # noqa: E402
import calibration.simulate as simulate  # noqa: E402
from calibration.data import Run, split_runs  # noqa: E402
from calibration.fit import Problem  # noqa: E402
from calibration.pipeline import Calibration, calibrate, file_values, travel_of  # noqa: E402
from calibration.rig import record_virtual_step_tests, step_tests  # noqa: E402
from calibration.variables import base_variables  # noqa: E402
from hardware.device import DeviceConfig, GimbalConfig  # noqa: E402
from models.params import load_builtin  # noqa: E402
from orchestration.loop import AMPLITUDES  # noqa: E402

AXIS = "outer"
RIG = ROOT / "orchestration" / "rig" / "outer_gimbal.toml"
#: the rig's unmodelled effect (orchestration/rig/device.toml), which the calibration must find
STRIBECK = {"torque": 0.003, "velocity": 0.05}
BUDGET = 60.0  # s, for ten 2-3 s step tests on a 2-core machine, the other core busy
#: machine states compared, interleaved: (label, whether a busy-loop process runs beside)
VARIANTS = (("idle machine", False), ("other core busy", True))
#: the independent rig's case the benchmark calibrates
INDEPENDENT_CASE = "outer-stribeck_friction-medium-s0"


def device_config() -> DeviceConfig:
    """The emulated rig's outer gimbal (orchestration/rig/device.toml), in lockstep.

    Returns
    -------
    DeviceConfig
        Virtual-gimbal settings: the rig's parameter file, start position, sensor noise
        and Stribeck friction.
    """
    outer = GimbalConfig(parameter_file=RIG, initial_position=1.9675, current_noise=0.005,
                         position_noise=2e-5, effects={"stribeck_friction": STRIBECK})
    return DeviceConfig(clock="lockstep", seed=1, outer=outer)


def record(on_time: float, off_time: float, delay: float, tail: float) -> list[Run]:
    """Record one step test per amplitude of orchestration/loop.py on the virtual gimbal.

    Parameters
    ----------
    on_time, off_time, delay, tail : float
        Step, pause, rest before the first step and recorded rest after the test (s).

    Returns
    -------
    list of Run
        One run per amplitude (+A, 0, -A, 0; ``delay + 2 (on_time + off_time) + tail``
        long at the device's 100 Hz).
    """
    tests = step_tests(AMPLITUDES["outer"], on_time=on_time, off_time=off_time, delay=delay)
    return record_virtual_step_tests(device_config(), AXIS, tests, tail=tail)


def cold_compile(problem: Problem, x: np.ndarray) -> float:
    """Compile the simulator's numba kernels from scratch and return the first call's time.

    The kernels' caches are pointed at an empty temporary directory (deleted afterwards),
    so the figure is a compilation, not a load of calibration/__pycache__; they are
    pointed back at the usual cache afterwards.

    Parameters
    ----------
    problem : Problem
        Any problem; its :meth:`Problem.outputs` is the first call.
    x : ndarray
        One parameter set of ``problem``.

    Returns
    -------
    float
        Wall time of the first call (s): compilation plus one simulation.
    """
    dispatcher = numba.core.registry.CPUDispatcher
    kernels = [k for k in vars(simulate).values() if isinstance(k, dispatcher)]
    saved = numba.config.CACHE_DIR
    with tempfile.TemporaryDirectory() as cache:
        numba.config.CACHE_DIR = cache
        for kernel in kernels:
            kernel.enable_caching()
        t0 = time.perf_counter()
        problem.outputs(x[None, :])
        seconds = time.perf_counter() - t0
    if sum(sum(k.stats.cache_hits.values()) for k in kernels):
        raise SystemExit("the simulator was loaded from a cache, not compiled")
    numba.config.CACHE_DIR = saved
    for kernel in kernels:  # back to the usual cache, should another signature compile
        kernel.enable_caching()
    return seconds


class Hog:
    """Context manager: another process keeping one core busy (a busy loop), or nothing.

    Parameters
    ----------
    busy : bool
        Whether to start it.
    """

    def __init__(self, busy: bool):
        self.busy = busy
        self.process: subprocess.Popen | None = None

    def __enter__(self) -> Hog:
        if self.busy:
            self.process = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        return self

    def __exit__(self, *exc) -> None:
        if self.process is not None:
            self.process.kill()
            self.process.wait()


@dataclass
class Counter:
    """What went through the batched simulator (calibration.fit.simulate) in one calibration.

    Attributes
    ----------
    calls : int
        Simulator calls.
    sets : int
        Parameter sets simulated (each on every run of its batch).
    trajectories : int
        Parameter sets times runs.
    seconds : float
        Wall time inside the simulator (s).
    cpu : float
        CPU time of the whole calibration, every thread of the process (s).
    marks : list of (float, str)
        The calibration's progress lines with the time each came (s since it started).
    """

    calls: int = 0
    sets: int = 0
    trajectories: int = 0
    seconds: float = 0.0
    cpu: float = 0.0
    marks: list[tuple[float, str]] = field(default_factory=list)

    def __enter__(self) -> Counter:
        original = self._original = fit.simulate

        def counted(batch, travel, coefficients):
            t0 = time.perf_counter()
            out = original(batch, travel, coefficients)
            self.seconds += time.perf_counter() - t0
            self.calls += 1
            self.sets += out[0].shape[0]
            self.trajectories += out[0].shape[0] * batch.n_runs
            return out

        fit.simulate = counted
        return self

    def __exit__(self, *exc) -> None:
        fit.simulate = self._original


def timed_calibration(estimation: Sequence[Run], validation: Sequence[Run]
                      ) -> tuple[Calibration, Counter]:
    """One full calibration of the outer gimbal against the thesis file, counted.

    Parameters
    ----------
    estimation, validation : sequence of Run
        The split runs.

    Returns
    -------
    Calibration
        Its result; ``seconds`` is its wall time.
    Counter
        What it simulated.
    """
    with Counter() as counter:
        cpu, t0 = time.process_time(), time.perf_counter()

        def mark(line: str) -> None:
            counter.marks.append((time.perf_counter() - t0, line.split("] ", 1)[-1]))

        cal = calibrate(AXIS, estimation, validation, load_builtin(AXIS), progress=mark)
        counter.cpu = time.process_time() - cpu
    return cal, counter


def stages(cal: Calibration, marks: Sequence[tuple[float, str]]) -> dict[str, float]:
    """Wall time of the base fit, of each candidate's first-round trial, and of the rest.

    Parameters
    ----------
    cal : Calibration
        The calibration.
    marks : sequence of (float, str)
        Its progress lines and their times (s since it started).

    Returns
    -------
    dict of str to float
        Seconds per stage, in the calibration's order; "rest" sums the setup, the
        validations and the second round.
    """
    names = [t.candidate.name for t in cal.rounds[0]] if cal.rounds else []
    out = {"base fit": 0.0, **dict.fromkeys(names, 0.0), "rest": 0.0}
    previous = 0.0
    for t, line in marks:
        head = line.split(":", 1)[0]
        label = "base fit" if line.startswith("base model fitted") else head
        out[label if label in out else "rest"] += t - previous
        previous = t
    out["rest"] += cal.seconds - previous
    return out


def whole_data_problem(cal: Calibration, runs: Sequence[Run]) -> tuple[Problem, np.ndarray]:
    """The calibrated model's problem on all the runs, and its fitted parameter set.

    Parameters
    ----------
    cal : Calibration
        A calibration (its final structure and values are used).
    runs : sequence of Run
        Every run, estimation and validation.

    Returns
    -------
    Problem, ndarray
        The problem and the calibrated parameter set in its coordinates.
    """
    problem = cal.final.problem.on(simulate.RunBatch(runs))
    return problem, problem.to_x(cal.final.values)


def best_simulation(problem: Problem, x: np.ndarray, calls: int) -> float:
    """Best wall time of ``calls`` simulations of one parameter set on ``problem``'s runs (s)."""
    best = np.inf
    for _ in range(calls):
        t0 = time.perf_counter()
        problem.outputs(x[None, :])
        best = min(best, time.perf_counter() - t0)
    return best


def base_problem(runs: Sequence[Run]) -> tuple[Problem, np.ndarray]:
    """The base model's problem on all the runs at the thesis file's values.

    Parameters
    ----------
    runs : sequence of Run
        Every run.

    Returns
    -------
    Problem, ndarray
        The problem and the file's parameter set in its coordinates.
    """
    params = load_builtin(AXIS)
    batch = simulate.RunBatch(runs)
    variables = base_variables(params)
    problem = Problem(batch, travel_of(params), {}, variables,
                      fit.Sigma.of(runs, batch.quantum))
    return problem, problem.to_x(file_values(params, variables))


@dataclass
class Figures:
    """What :func:`measure` measured.

    Attributes
    ----------
    compile_s : float
        The simulator's first call, compilation included (s).
    seconds : dict of str to list of float
        Wall time of each calibration (s), per label of :data:`VARIANTS`.
    fastest : dict of str to (Calibration, Counter)
        Per label, the fastest calibration and what it simulated.
    single_s, single_base_s : float
        Best time of one simulation of all the runs, one parameter set, idle machine: the
        calibrated model, and the base model at the thesis file's values (s).
    same : dict of str to bool
        Per label: every calibration found the same effects and simulated as many
        parameter sets as the first one on the idle machine (the load does not change the
        result).
    """

    compile_s: float
    seconds: dict[str, list[float]]
    fastest: dict[str, tuple[Calibration, Counter]]
    single_s: float
    single_base_s: float
    same: dict[str, bool]

    @property
    def cal(self) -> Calibration:
        """The fastest calibration on the idle machine."""
        return self.fastest[VARIANTS[0][0]][0]

    @property
    def counter(self) -> Counter:
        """What it simulated."""
        return self.fastest[VARIANTS[0][0]][1]

    @property
    def best(self) -> float:
        """Its wall time (s)."""
        return self.cal.seconds


def measure(runs: Sequence[Run], repeats: int, calls: int, compile_s: float) -> Figures:
    """``repeats`` times: calibrate on the idle machine, time ``calls`` simulations of all
    the runs, and calibrate with the other core busy (:data:`VARIANTS`).

    Parameters
    ----------
    runs : sequence of Run
        The step tests.
    repeats : int
        Calibrations of each variant.
    calls : int
        Timed simulations of each model after each calibration on the idle machine.
    compile_s : float
        The simulator's measured compile time (s), carried into the figures.

    Returns
    -------
    Figures
    """
    base = base_problem(runs)
    estimation, validation = split_runs(runs)
    seconds = {label: [] for label, _ in VARIANTS}
    same = dict.fromkeys(seconds, True)
    fastest, single, single_base, result = {}, np.inf, np.inf, None
    for _ in range(repeats):
        for label, busy in VARIANTS:
            with Hog(busy):
                cal, counter = timed_calibration(estimation, validation)
            seconds[label].append(cal.seconds)
            result = result or (found(cal), counter.sets)
            same[label] &= (found(cal), counter.sets) == result
            if label not in fastest or cal.seconds < fastest[label][0].seconds:
                fastest[label] = (cal, counter)
            if label != VARIANTS[0][0]:
                continue
            single = min(single, best_simulation(*whole_data_problem(cal, runs), calls))
            single_base = min(single_base, best_simulation(*base, calls))
    return Figures(compile_s, seconds, fastest, single, single_base, same)


def found(cal: Calibration) -> str:
    """The accepted effects and their calibrated parameters, one string."""
    if not cal.accepted:
        return "none"
    middle = cal.travel.middle
    return "; ".join(f"{t.candidate.name} (" + ", ".join(
        f"{k} = {v:.4g}" for k, v in t.effect_parameters(middle).items()) + ")"
        for t in cal.accepted)


def print_machine() -> None:
    """Print the machine."""
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    blas = [f"{i['internal_api']} {i['num_threads']}" for i in threadpool_info()
            if i["user_api"] == "blas"]
    print(f"machine: os.cpu_count() = {os.cpu_count()}, usable CPUs = {affinity}, BLAS "
          f"threads outside calibrate() = {', '.join(blas) or '?'}; load average "
          f"{os.getloadavg()[0]:.1f}")


def print_setting(runs: Sequence[Run], cal: Calibration, truth: str) -> None:
    """Print the data and what the calibration found."""
    durations = sorted({round(r.duration, 3) for r in runs})
    within = all(2.0 <= d <= 3.0 for d in durations)
    print(f"data: {len(runs)} step tests of {', '.join(f'{d:g}' for d in durations)} s "
          f"({'within' if within else 'NOT within'} the goal's 2-3 s) at "
          f"{1 / runs[0].dt:.0f} Hz, {sum(r.duration for r in runs):.1f} s in all "
          f"({len(cal.estimation)} estimation + {len(cal.validation)} validation runs); "
          f"simulator at {simulate.SUBSTEPS} sub-steps per sample")
    print(f"effect found: {found(cal)}  (in the data: {truth})")
    print(f"residual left on the validation runs: {cal.structure_ratio:.2f} x its noise level")


def print_table(f: Figures, runs: int) -> None:
    """Print the measured times."""
    rows = []
    for label, times in f.seconds.items():
        counter = f.fastest[label][1]
        rows += [(f"calibration {label}, best of {len(times)} "
                  f"({', '.join(f'{s:.1f}' for s in times)} s)", f"{min(times):8.2f} s"),
                 ("  its CPU time, all threads", f"{counter.cpu:8.2f} s"),
                 ("  of which in the simulator (wall)", f"{counter.seconds:8.2f} s")]
    rows += [(f"one simulation of the {runs} runs, calibrated model",
              f"{1e3 * f.single_s:8.2f} ms"),
             (f"one simulation of the {runs} runs, base model", f"{1e3 * f.single_base_s:8.2f} ms")]
    width = max(len(label) for label, _ in rows)
    for label, value in rows:
        print(f"  {label:<{width}} {value}")


def print_ratios(f: Figures, runs: Sequence[Run]) -> None:
    """Print the ratios and what the calibration simulated."""
    data = sum(r.duration for r in runs)
    c = f.counter
    equivalents = c.trajectories / len(runs)
    print(f"calibration / seconds of data: {f.best / data:.2f}  ({data / f.best:.2f} s of "
          f"data calibrated per wall second)")
    print(f"calibration / one simulation of the data set (calibrated model): "
          f"{f.best / f.single_s:.0f}")
    print(f"simulated: {c.sets} parameter sets ({f.cal.base.evaluations} in the base fit) in "
          f"{c.calls} batched calls, {c.trajectories} run trajectories = {equivalents:.0f} "
          f"simulations of the data set")
    print(f"in the simulator: {c.seconds / f.best:.0%} of the calibration's wall time, "
          f"{1e3 * c.seconds / c.calls:.1f} ms per call, {1e3 * c.seconds / equivalents:.2f} "
          f"ms per simulation of the data set")
    print("stages (wall): " + ", ".join(f"{k} {v:.1f} s"
                                        for k, v in stages(f.cal, c.marks).items()))
    for label, times in f.seconds.items():
        print(f"calibration {label} / {BUDGET:.0f} s budget: {min(times) / BUDGET:.3f}  (goal "
              f"< 1: {'met' if min(times) < BUDGET else 'NOT met'})")
    for label, times in list(f.seconds.items())[1:]:
        print(f"calibration {label} / {VARIANTS[0][0]}: {min(times) / f.best:.2f}")
    print("same result (effects found, parameter sets simulated) in every calibration: " +
          ", ".join(f"{label} {'yes' if ok else 'NO'}" for label, ok in f.same.items()))


def independent_runs() -> tuple[list[Run], str]:
    """The independent rig's case :data:`INDEPENDENT_CASE`, as measured-data runs, and
    what is in it."""
    from calibration.data import read_runs
    from tests.independent_rig.cases import case_named, write_case

    case = case_named(INDEPENDENT_CASE)
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_case(case, Path(tmp))
        runs = read_runs(sorted(folder.glob("run_*.csv")))
    return runs, f"{case.effect} " + ", ".join(f"{k} = {v:.4g}" for k, v in
                                                 case.parameters.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=2, help="calibrations (best of)")
    parser.add_argument("--simulations", type=int, default=20,
                        help="timed simulations of each model after each calibration")
    parser.add_argument("--on-time", type=float, default=0.3, help="step duration (s)")
    parser.add_argument("--off-time", type=float, default=0.7, help="pause after a step (s)")
    parser.add_argument("--delay", type=float, default=0.1, help="rest before the steps (s)")
    parser.add_argument("--tail", type=float, default=0.1, help="rest recorded after (s)")
    args = parser.parse_args()
    virtual = record(args.on_time, args.off_time, args.delay, args.tail)
    data = {"virtual gimbal (gimbal loop's rig)": (virtual, "stribeck_friction torque = "
                                                   f"{STRIBECK['torque']:g}, velocity = "
                                                   f"{STRIBECK['velocity']:g}"),
            f"independent rig ({INDEPENDENT_CASE})": independent_runs()}
    compile_s = cold_compile(*base_problem(virtual))
    print_machine()
    print(f"simulator compile, empty numba cache (first call): {compile_s:.2f} s")
    for label, (runs, truth) in data.items():
        figures = measure(runs, args.repeats, args.simulations, compile_s)
        print()
        print(f"== {label}")
        print_setting(runs, figures.cal, truth)
        print_table(figures, len(runs))
        print_ratios(figures, runs)


if __name__ == "__main__":
    main()
