"""Calibration speed and results: this checkout, whose fitting simulator is the compiled
plant (the C plants of fmus/c/plants through models/compiled.py), against the calibration
as it was with its own numba simulator (:data:`NUMBA_COMMIT`, the last commit with it, run
from git history beside this one), in one run.

The goal: a full calibration of ten 2-3 s step tests is at least as fast as with the numba
simulator. Two data sets, each split into estimation and validation runs and calibrated
against the thesis file as ``gimbal calibrate`` does:

- ``virtual``: the ten step tests of ``gimbal loop`` (the amplitudes of
  orchestration/loop.py) recorded in-process on the virtual gimbal of the emulated rig
  (orchestration/rig/outer_gimbal.toml with Stribeck friction and sensor noise);
- ``independent``: a case of the independent rig (tests/support/independent_rig, code that shares
  nothing with the project's), ten 2-3 s step tests of the outer gimbal with Stribeck
  friction.

    .venv/bin/python bench/calibration.py [--repeats 2] [--numba-commit HASH]
    .venv/bin/python bench/calibration.py --record tests/calibration/data/calibration_numba.json

Each calibration runs in a fresh process (bench/calibration_driver.py, with either
checkout's packages first on its path), this checkout's and the numba one's interleaved,
on an idle machine and with another process keeping one core busy, so that a change of
machine load hits both alike. Printed per data set: the best wall and CPU time of each
(and the ratio, this / numba), what went through each fitting simulator, its CPU time per
simulated sample, the effects each found and, for every parameter, the difference of this
checkout's value from the numba one's in per cent of the width of the numba one's 95 %
interval (the issue's equivalence: the same effects, each parameter within 1 %).

``--record FILE`` instead calibrates the independent rig's cases of
tests/calibration/test_calibration_independent.py with the numba checkout and writes what it found
(effects, parameters, 95 % intervals) into FILE: the recorded results that test holds this
checkout's calibration to (the same effects, each parameter within 1 % of its interval's
width), made once, as the numba simulator is gone from the code.

The numba calibration needs git (``git archive`` of :data:`NUMBA_COMMIT`) and numba, which
the project installs with its test extras (its independent rig uses it); without either
the bench says so and compares with the figure recorded in docs/performance.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calibration.data import Run  # noqa: E402
from calibration.rig import record_virtual_step_tests, step_tests  # noqa: E402
from hardware.device import DeviceConfig, GimbalConfig  # noqa: E402
from measures.measured_csv import COLUMNS, write_measured  # noqa: E402
from orchestration.loop import AMPLITUDES  # noqa: E402

AXIS = "outer"
RIG = ROOT / "orchestration" / "rig" / "outer_gimbal.toml"
#: the rig's unmodelled effect (orchestration/rig/device.toml), which the calibration must find
STRIBECK = {"torque": 0.003, "velocity": 0.05}
#: the independent rig's case the benchmark calibrates
INDEPENDENT_CASE = "outer-stribeck_friction-medium-s0"
#: the last commit whose calibration fits with the numba simulator (calibration/simulate.py)
NUMBA_COMMIT = "07e78b4e7c9ecba41c8dd46d2b9889ae85678471"
DRIVER = Path(__file__).resolve().parent / "calibration_driver.py"
#: machine states compared, interleaved: (label, whether a busy-loop process runs beside)
VARIANTS = (("idle machine", False), ("other core busy", True))
#: the issue's equivalence: each parameter within this share of its interval's width
EQUIVALENCE = 0.01
#: what docs/performance.md recorded for the numba calibration (2026-12-15, idle, best of 2)
RECORDED_NUMBA_S = {"virtual": 21.1, "independent": 15.0}


def device_config() -> DeviceConfig:
    """The emulated rig's outer gimbal (orchestration/rig/device.toml), in lockstep."""
    outer = GimbalConfig(parameter_file=RIG, initial_position=1.9675, current_noise=0.005,
                         position_noise=2e-5, effects={"stribeck_friction": STRIBECK})
    return DeviceConfig(clock="lockstep", seed=1, outer=outer)


def record(on_time: float, off_time: float, delay: float, tail: float) -> list[Run]:
    """One step test per amplitude of orchestration/loop.py on the virtual gimbal
    (``delay + 2 (on_time + off_time) + tail`` s each at the device's 100 Hz)."""
    tests = step_tests(AMPLITUDES["outer"], on_time=on_time, off_time=off_time, delay=delay)
    return record_virtual_step_tests(device_config(), AXIS, tests, tail=tail)


def write_runs(runs: Sequence[Run], folder: Path) -> Path:
    """``runs`` as measured-data CSVs ``run_00.csv``... in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for k, run in enumerate(runs):
        write_measured(folder / f"run_{k:02d}.csv", {c: getattr(run, c) for c in COLUMNS})
    return folder


def independent_data(folder: Path) -> tuple[Path, str]:
    """The independent rig's case :data:`INDEPENDENT_CASE` written into ``folder``, and
    what is in it."""
    from tests.support.independent_rig.cases import case_named, write_case

    case = case_named(INDEPENDENT_CASE)
    write_case(case, folder)
    return folder, f"{case.effect} " + ", ".join(f"{k} = {v:.4g}"
                                                 for k, v in case.parameters.items())


def numba_checkout(commit: str, folder: Path) -> tuple[Path | None, str]:
    """The repository at ``commit`` unpacked into ``folder`` (git archive), or None and
    why not."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None, "numba is not installed (pip install -e '.[test]')"
    archive = folder / "numba.tar"
    result = subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), commit],
                            capture_output=True, text=True)
    if result.returncode != 0:
        return None, f"git archive {commit} failed: {result.stderr.strip()}"
    target = folder / "numba"
    with tarfile.open(archive) as tar:
        tar.extractall(target, filter="data")
    return target, ""


class Hog:
    """Context manager: another process keeping one core busy (a busy loop), or nothing."""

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


def calibrate_in(root: Path, data: Path) -> dict:
    """One calibration of the runs in ``data`` by the checkout at ``root``, in a fresh
    process (bench/calibration_driver.py): its JSON line."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    result = subprocess.run([sys.executable, str(DRIVER), "--root", str(root), "--data",
                             str(data), "--axis", AXIS], capture_output=True, text=True,
                            cwd=root, env=env)
    if result.returncode != 0:
        raise SystemExit(f"the calibration of {root} failed:\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def measure(roots: dict[str, Path], data: Path, repeats: int) -> dict[tuple[str, str], list]:
    """``repeats`` rounds: each checkout calibrates ``data`` in every variant, interleaved.
    Returns ``{(checkout, variant): [result, ...]}``."""
    results: dict[tuple[str, str], list] = {}
    for _ in range(repeats):
        for label, busy in VARIANTS:
            for name, root in roots.items():
                with Hog(busy):
                    results.setdefault((name, label), []).append(calibrate_in(root, data))
    return results


def equivalence(this: dict, numba: dict) -> list[tuple[str, float, float, float]]:
    """Per parameter of ``numba``'s result: its value, this checkout's and the difference
    in shares of the width of numba's 95 % interval."""
    rows = []
    for key, reference in numba["parameters"].items():
        low, high = numba["intervals"].get(key, (float("nan"), float("nan")))
        value = this["parameters"].get(key, float("nan"))
        rows.append((key, reference, value, abs(value - reference) / (high - low)))
    return rows


def print_data_set(label: str, truth: str, results: dict, names: Sequence[str]) -> None:
    """Print the times, the simulators and the equivalence of one data set."""
    print(f"\n== {label} (in the data: {truth})")
    best = {}
    for name in names:
        for variant, _ in VARIANTS:
            runs = results[name, variant]
            fastest = min(runs, key=lambda r: r["seconds"])
            best[name, variant] = fastest
            walls = ", ".join(f"{r['seconds']:.1f}" for r in runs)
            print(f"  {name:6s} {variant:15s}: wall {fastest['seconds']:7.2f} s, CPU "
                  f"{min(r['cpu'] for r in runs):7.2f} s (best of {len(runs)}: {walls} s "
                  f"wall); found {', '.join(fastest['effects']) or 'nothing'}")
    for name in names:
        r = best[name, VARIANTS[0][0]]
        s = r["simulator"]
        print(f"  {name:6s} simulator: {s['calls']} calls, {s['sets']} parameter sets "
              f"({s['computed']} simulated, {s['sets'] - s['computed']} kept from before), "
              f"{s['seconds']:.1f} s wall of the calibration's {r['seconds']:.1f} s; "
              f"{1e9 * r['simulator_per_sample']:.0f} ns CPU per simulated sample")
    if "numba" not in names:
        return
    for variant, _ in VARIANTS:
        this, numba = best["C", variant], best["numba", variant]
        cpu = min(r["cpu"] for r in results["C", variant]) / \
            min(r["cpu"] for r in results["numba", variant])
        ratio = this["seconds"] / numba["seconds"]
        print(f"  {variant}: C / numba {ratio:.2f} wall, {cpu:.2f} CPU (goal <= 1: "
              f"{'met' if ratio <= 1.0 else 'NOT met'})")
    this, numba = best["C", VARIANTS[0][0]], best["numba", VARIANTS[0][0]]
    same = this["effects"] == numba["effects"]
    print(f"  effects: C {this['effects']}, numba {numba['effects']}: "
          f"{'the same' if same else 'DIFFERENT'}")
    print(f"  {'parameter':38s} {'numba':>12s} {'C':>12s}  difference / interval width")
    worst = 0.0
    for key, reference, value, share in equivalence(this, numba):
        worst = max(worst, share)
        print(f"  {key:38s} {reference:12.6g} {value:12.6g}  {100 * share:6.2f} %"
              f"{'' if share <= EQUIVALENCE else '  > 1 %'}")
    print(f"  equivalence (same effects, each parameter within {100 * EQUIVALENCE:g} % of its "
          f"interval's width): {'met' if same and worst <= EQUIVALENCE else 'NOT met'} "
          f"(worst {100 * worst:.2f} %)")


def record_numba(root: Path, commit: str, out: Path) -> None:
    """Calibrate the cases of tests/calibration/test_calibration_independent.py with the checkout at
    ``root`` (``commit``) and write their results into ``out`` (JSON)."""
    from tests.support.independent_rig.cases import CALIBRATION_CASES as CASES

    env = {**os.environ, "PYTHONPATH": str(root)}
    process = subprocess.Popen([sys.executable, str(DRIVER), "--root", str(root), "--cases",
                                *CASES], stdout=subprocess.PIPE, text=True, cwd=root, env=env)
    cases = {}
    for line in process.stdout:
        result = json.loads(line)
        cases[result.pop("case")] = result
        print(f"  {len(cases)}/{len(CASES)} {next(reversed(cases))}: "
              f"{', '.join(result['effects']) or 'nothing'}", flush=True)
    if process.wait() != 0:
        raise SystemExit(f"the calibration of {root} failed (exit {process.returncode})")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "how": "made by `.venv/bin/python bench/calibration.py --record "
               f"{out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}`: the "
               "independent rig's cases of tests/calibration/test_calibration_independent.py, "
               "calibrated as `gimbal calibrate` does by the checkout of the commit below, "
               "whose fitting simulator was numba (calibration/simulate.py); report.json's "
               "effects, parameters and 95 % intervals",
        "commit": commit, "cases": cases}, indent=1) + "\n")
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=2, help="calibrations (best of)")
    parser.add_argument("--numba-commit", default=NUMBA_COMMIT,
                        help="the commit whose calibration uses the numba simulator")
    parser.add_argument("--on-time", type=float, default=0.3, help="step duration (s)")
    parser.add_argument("--off-time", type=float, default=0.7, help="pause after a step (s)")
    parser.add_argument("--delay", type=float, default=0.1, help="rest before the steps (s)")
    parser.add_argument("--tail", type=float, default=0.1, help="rest recorded after (s)")
    parser.add_argument("--record", type=Path, metavar="FILE",
                        help="write the numba calibration's results on the independent "
                             "rig's test cases into FILE instead")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="gimbal_bench_calibration_") as tmp:
        tmp = Path(tmp)
        numba_root, why = numba_checkout(args.numba_commit, tmp)
        if args.record:
            if numba_root is None:
                raise SystemExit(f"cannot record the numba calibration: {why}")
            record_numba(numba_root, args.numba_commit, args.record.resolve())
            return
        roots = {"C": ROOT} | ({"numba": numba_root} if numba_root else {})
        if numba_root is None:
            print(f"the numba calibration is not run ({why}); docs/performance.md recorded "
                  f"{RECORDED_NUMBA_S} s (idle) for it")
        data = {
            "virtual": (write_runs(record(args.on_time, args.off_time, args.delay,
                                          args.tail), tmp / "virtual"),
                        f"stribeck_friction torque = {STRIBECK['torque']:g}, velocity = "
                        f"{STRIBECK['velocity']:g}"),
            "independent": independent_data(tmp / "independent"),
        }
        for label, (folder, truth) in data.items():
            results = measure(roots, folder, args.repeats)
            print_data_set(f"{label} ({len(list(folder.glob('run_*.csv')))} runs)", truth,
                           results, list(roots))


if __name__ == "__main__":
    main()
