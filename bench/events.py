"""What scenario events cost the co-simulation master, measured in one run (ratios):

1. a run without events or faults, this master against the master of a git revision
   (``--baseline``, default ``main``; its cosim/master.py loaded beside this one): the demo
   flare_final_mil.toml on its standalone C FMUs and on the pass-through C FMUs of
   bench/cosim.py (the ceiling, where the master's own time is largest);
2. this master on the C demo with events: a stuck fault on the inner position connection
   from 1.0 s for 0.3 s and a ``when`` event on the outer mRMS that never fires (the events
   path: every step through cosim/event_engine.py).

    .venv/bin/python bench/events.py [--repeats 7] [--baseline main]

Each figure is the best of 3 x --repeats runs of the simulation loop (instantiation and
loading excluded), the variants interleaved run by run so that a change of machine load
hits all alike; each ratio is also given as the median over the rounds of two runs one
after the other.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.cosim import build_pass_through_c, ceiling_scenario, load_c_demo  # noqa: E402
from cosim.events import Condition, Event, FaultSpec  # noqa: E402
from cosim.master import run  # noqa: E402


def baseline_master(revision: str, folder: Path):
    """cosim/master.py as it is at git ``revision``, imported as a module of its own."""
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{revision}:cosim/master.py"],
                          check=True, capture_output=True, text=True).stdout
    path = folder / "baseline_master.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("baseline_master", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def with_events(scenario):
    """``scenario`` (the demo) with a stuck fault and a when event that never fires."""
    index = next(i for i, c in enumerate(scenario.connections)
                 if str(c) == "inner_plant.position -> inner_controller.position")
    events = [Event("freeze", at=1.0, fault=FaultSpec("stuck", index, {}, duration=0.3)),
              Event("never", when=Condition("max_mrms.outer > 1.0", None, "outer",
                                            "max_mrms", ">", 1.0), log="never")]
    return replace(scenario, events=events)


def rtf(master_run, scenario) -> float:
    result = master_run(scenario)
    if not result.completed:
        raise SystemExit(f"{scenario.name}: {result.error}")
    return result.real_time_factor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--baseline", default="main", metavar="REV",
                        help="the git revision whose master is the reference (default main)")
    args = parser.parse_args()
    rounds = 3 * args.repeats
    from cosim.scenario import load_scenario

    demo_c = load_c_demo()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = baseline_master(args.baseline, tmp)
        ceiling = load_scenario(ceiling_scenario(build_pass_through_c(tmp / "c", demo_c),
                                                 demo_c))
        eventful = with_events(demo_c)
        variants = {
            "demo_c": lambda: rtf(run, demo_c),
            "demo_c_old": lambda: rtf(old.run, demo_c),
            "ceiling": lambda: rtf(run, ceiling),
            "ceiling_old": lambda: rtf(old.run, ceiling),
            "demo_c_events": lambda: rtf(run, eventful),
        }
        best = dict.fromkeys(variants, 0.0)
        pairs = {"demo_c": [], "ceiling": [], "events": []}
        for _ in range(rounds):
            this = {key: function() for key, function in variants.items()}
            for key, value in this.items():
                best[key] = max(best[key], value)
            pairs["demo_c"].append(this["demo_c"] / this["demo_c_old"])
            pairs["ceiling"].append(this["ceiling"] / this["ceiling_old"])
            pairs["events"].append(this["demo_c_events"] / this["demo_c"])
    print(f"real-time factor, best of {rounds} runs (baseline: the master at {args.baseline}):")
    rows = (("demo on 5 C FMUs, no events", "demo_c", "demo_c_old"),
            ("5 pass-through C FMUs (the ceiling), no events", "ceiling", "ceiling_old"))
    for label, new, base in rows:
        print(f"  {label:48s} this {best[new]:8.1f}x  baseline {best[base]:8.1f}x  "
              f"ratio {best[new] / best[base]:.3f} (median of pairs "
              f"{float(np.median(pairs[new])):.3f})")
    print(f"  {'demo on 5 C FMUs with a fault and a when event':48s} "
          f"{best['demo_c_events']:8.1f}x, {best['demo_c_events'] / best['demo_c']:.3f} of "
          f"the run without (median of pairs {float(np.median(pairs['events'])):.3f})")


if __name__ == "__main__":
    main()
