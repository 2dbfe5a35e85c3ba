"""``gimbal sweep`` speed: the speed-up of 2 local workers over 1, and the overhead per run.

    .venv/bin/python bench/sweep.py [--runs 24] [--repeats 3] [--scenario FILE]

1. ``gimbal sweep`` of --runs samples (plant.motor.J over a range) with ``--workers 1``
   and ``--workers 2``, --repeats times each, interleaved (1, 2, 1, 2, ...) so that a change
   of machine load hits both alike: the least wall time of each from summary.json (first
   submission to last result; the LocalCluster's start-up and the workers' warm-up run
   excluded); the speed-up is their ratio (the issue's goal: >= 1.7 on a 2-core machine
   with both cores free).
2. The same run in this process, without Dask: load_scenario + run + evaluate, as a worker
   does (the median of --runs); the overhead per run is the 1-worker sweep's time per run
   minus it.

Reading the figures: the sweeps' samples are seeded (``--seed`` 0), so both sweeps run the
same plants. Before the clock starts each worker runs the scenario once, unrecorded, so its
first FMU loads (about ten runs' worth with the pythonfmu FMUs) are not counted. What
remains per run is Dask's (the task's hand-off and result) and the other processes' share
of the two cores: with 2 workers the scheduler and the client share the cores with them.
The figures need both cores free: with another process busy, the 2-worker sweep shares one
core (docs/sweep.md, "Speed").
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli.main import main as gimbal  # noqa: E402
from cosim.master import run  # noqa: E402
from cosim.report import evaluate  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402

DEFAULT_SCENARIO = ROOT / "scenarios" / "thesis" / "outer_final_nonlinear.toml"
VARY = "plant.motor.J=0.015:0.022"


def sweep_time(scenario: Path, runs: int, workers: int, out: Path) -> float:
    """Wall time (s) of a sweep of ``runs`` samples on ``workers`` local workers."""
    gimbal(["sweep", str(scenario), "--out", str(out), "--vary", VARY, "--samples", str(runs),
            "--workers", str(workers)])
    return json.loads((out / "summary.json").read_text())["wall_time_s"]


def plain_time(scenario: Path, runs: int) -> float:
    """Median wall time (s) of one run in this process: load, run, evaluate."""
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        evaluate(run(load_scenario(scenario, settings={"plant": {"motor.J": 0.018}})))
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    args = parser.parse_args()
    one = two = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            one = min(one, sweep_time(args.scenario, args.runs, 1, Path(tmp) / f"one{k}"))
            two = min(two, sweep_time(args.scenario, args.runs, 2, Path(tmp) / f"two{k}"))
    plain = plain_time(args.scenario, args.runs)
    print(f"{args.runs} runs of {args.scenario.name}, the least of {args.repeats} sweeps each:")
    print(f"  1 worker  {one:7.2f} s ({one / args.runs * 1e3:7.1f} ms/run)")
    print(f"  2 workers {two:7.2f} s ({two / args.runs * 1e3:7.1f} ms/run): speed-up "
          f"{one / two:.2f}x")
    print(f"  plain run {plain * 1e3:7.1f} ms (median, in process): sweep overhead "
          f"{(one / args.runs - plain) * 1e3:+.1f} ms/run")


if __name__ == "__main__":
    main()
