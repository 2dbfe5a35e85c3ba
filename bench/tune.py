"""Tuning time per axis: ``gimbal tune``'s search (analysis/tuning.py) with its default
budget on the thesis's non-linear models, seed 0, one axis after the other.

The goal (issue 13): under 5 minutes per axis on a 2-core machine.

    .venv/bin/python bench/tune.py [--axis inner|outer] [--parallel]

Printed per axis: wall-clock seconds, closed-loop simulations, the cost of one, and the
figures reached (max mRMS nominal / one extra sample / worst, mrad). ``--parallel`` tunes
both axes at once in two processes (what two cores allow; each tuning is one process).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GOAL = 300.0  # s per axis


def tune_axis(axis: str) -> str:
    from analysis.tuning import Problem, tune
    from models.params import load_builtin

    problem = Problem(axis, load_builtin(axis))
    start = time.perf_counter()
    result = tune(problem, seed=0)
    seconds = time.perf_counter() - start
    return (f"{axis}: {seconds:6.1f} s ({seconds / GOAL:.0%} of the {GOAL:.0f} s goal), "
            f"{result.evaluations} simulations, {seconds / result.evaluations * 1e3:.1f} ms "
            f"each; max mRMS {result.max_mrms * 1e3:.3f} / {result.max_mrms_delayed * 1e3:.3f}"
            f" / {result.max_mrms_worst * 1e3:.3f} mrad (nominal / delayed / worst), feasible "
            f"{result.feasible}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--axis", choices=("inner", "outer"), action="append")
    parser.add_argument("--parallel", action="store_true",
                        help="tune the axes at once, one process each")
    args = parser.parse_args()
    axes = args.axis or ["inner", "outer"]
    if args.parallel and len(axes) > 1:
        children = [subprocess.Popen([sys.executable, __file__, "--axis", a],
                                     stdout=subprocess.PIPE, text=True) for a in axes]
        for child in children:
            out, _ = child.communicate()
            print(out, end="")
        return
    for axis in axes:
        print(tune_axis(axis), flush=True)


if __name__ == "__main__":
    main()
