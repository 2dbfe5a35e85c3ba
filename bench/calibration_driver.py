"""One calibration in this process, of the checkout at ``--root``, for bench/calibration.py.

    python bench/calibration_driver.py --root ROOT --data DIR --axis outer

``ROOT`` is this repository or an older checkout of it (bench/calibration.py runs the
calibration as it was with the numba fitting simulator from git history beside this one),
so only what both have is used: calibration.data.read_runs and split_runs,
calibration.pipeline.calibrate, calibration.report's effects_of, intervals_of and
file_values, calibration.fit.simulate, calibration.simulate.RunBatch and
models.params.load_builtin. Prints one JSON line: the calibration's wall and CPU seconds,
what it found (effects, fitted parameters, their 95 % intervals), what went through its
fitting simulator, and the simulator's cost per sample on the data set.

    python bench/calibration_driver.py --root ROOT --cases NAME [NAME ...]

instead calibrates each named case of the independent rig (tests/support/independent_rig,
tests/independent_rig in checkouts before the tests were grouped by layer: the same code in
both) as ``gimbal calibrate`` does (calibration.session.calibrate_files)
and prints one JSON line per case: what report.json says of the effects, the parameters and
their 95 % intervals (bench/calibration.py --record keeps the numba checkout's).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--data", type=Path, help="folder of run_*.csv")
    parser.add_argument("--cases", nargs="+", help="independent-rig cases to calibrate")
    parser.add_argument("--axis", default="outer")
    parser.add_argument("--simulations", type=int, default=20,
                        help="timed simulations of the data set, 20 parameter sets each")
    args = parser.parse_args()
    sys.path.insert(0, str(args.root.resolve()))  # before any of the project's imports
    if args.cases:
        for name in args.cases:
            print(json.dumps(case_report(name)), flush=True)
        return
    if args.data is None:
        parser.error("--data or --cases is required")

    import numpy as np

    import calibration.fit as fit
    from calibration.data import read_runs, split_runs
    from calibration.pipeline import calibrate
    from calibration.report import effects_of, file_values, intervals_of
    from models.params import load_builtin

    runs = read_runs(sorted(args.data.glob("run_*.csv")))
    estimation, validation = split_runs(runs)
    params = load_builtin(args.axis)
    counted = {"calls": 0, "sets": 0, "computed": 0, "trajectory_samples": 0, "seconds": 0.0}
    original = fit.simulate

    def simulate(batch, travel, coefficients):
        kept = getattr(batch, "trajectories", None)  # the numba checkout keeps none
        misses = kept.misses if kept is not None else 0
        t0 = time.perf_counter()
        out = original(batch, travel, coefficients)
        counted["seconds"] += time.perf_counter() - t0
        counted["calls"] += 1
        counted["sets"] += out[0].shape[0]
        counted["computed"] += kept.misses - misses if kept is not None else out[0].shape[0]
        counted["trajectory_samples"] += out[0].size
        return out

    per_sample = simulator_cost(runs, params, args.simulations)  # also the warm-up
    fit.simulate = simulate
    cpu = time.process_time()
    cal = calibrate(args.axis, estimation, validation, params)
    cpu = time.process_time() - cpu
    fit.simulate = original
    effects = effects_of(cal)
    parameters = {**file_values(cal.final),
                  **{f"effects.{e}.{k}": v for e, p in effects.items() for k, v in p.items()}}
    print(json.dumps({
        "root": str(args.root), "seconds": cal.seconds, "cpu": cpu,
        "effects": sorted(effects), "parameters": parameters,
        "intervals": intervals_of(cal, False), "simulator": counted,
        "simulator_per_sample": per_sample,
        "samples": int(sum(r.samples for r in runs)),
        "finite": bool(all(np.isfinite(v) for v in parameters.values())),
    }))


def case_report(name: str) -> dict:
    """The independent rig's case ``name`` calibrated as ``gimbal calibrate`` does: its
    report.json's effects, parameters, intervals and whether the start was kept."""
    import tempfile

    from calibration.session import calibrate_files
    from models.params import load_builtin

    try:
        from tests.support.independent_rig.cases import case_named, write_case
    except ModuleNotFoundError as exc:  # a checkout from before tests/ was grouped by layer
        if exc.name != "tests.support":
            raise
        from tests.independent_rig.cases import case_named, write_case

    case = case_named(name)
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_case(case, Path(tmp) / name)
        report = calibrate_files(case.axis, sorted(folder.glob("run_*.csv")),
                                 Path(tmp) / "report", load_builtin(case.axis), plots=False)
    keys = ("effects", "kept_start", "parameters", "parameter_intervals")
    return {"case": name, **{k: report[k] for k in keys}}


def simulator_cost(runs, params, calls: int) -> float:
    """CPU seconds per simulated sample of the fitting simulator: the least of ``calls``
    simulations of all ``runs`` for 20 parameter sets at the file's values (the first call,
    which compiles numba's kernels or loads the compiled plant, not counted). The sets
    differ by 1e-9 in their coordinates, and from call to call, so that each is simulated
    (this checkout keeps the trajectories of sets it has simulated before)."""
    import numpy as np

    from calibration.fit import Problem, Sigma
    from calibration.pipeline import file_values, travel_of
    from calibration.simulate import RunBatch
    from calibration.variables import base_variables

    variables = base_variables(params)
    problem = Problem(RunBatch(runs), travel_of(params), {}, variables, Sigma(1.0, 1.0))
    x = problem.to_x(file_values(params, variables))
    def distinct(call: int) -> np.ndarray:
        return x[None, :] + 1e-9 * (np.arange(20)[:, None] + 20 * call)

    problem.outputs(distinct(0))
    best = np.inf
    for call in range(1, calls + 1):
        X = distinct(call)
        t0 = time.process_time()
        position, _, _ = problem.outputs(X)
        best = min(best, time.process_time() - t0)
    return best / position.size


if __name__ == "__main__":
    main()
