"""The documented hardware-in-the-loop run under load, measured in one run: a plain
``gimbal emulate`` (default settings, the gimbals resting mid-travel), then ``gimbal run
scenarios/flare_final_mil.toml --hardware URL`` twice in a row against it (the second
starts where the first left the gimbals), with the machine idle and with another process
keeping one core busy; beside the model-in-the-loop run of the same scenario.

    .venv/bin/python bench/hil_under_load.py [--repeats 1] [--config device.toml]

``--config`` runs the emulator with that settings file instead of the defaults (e.g.
docs/hardware.md's example with the outer gimbal's harness spring).

Prints per run: the exit code and status, the approach move's duration and final errors,
the overruns (count, late ones against the budget, the worst lateness), each gimbal's max
mRMS and the outer gimbal's against the model-in-the-loop run's.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli.main import main  # noqa: E402
from orchestration.emulator_process import EmulatorProcess  # noqa: E402
from tests.support.cpu_hog import one_core_busy  # noqa: E402

FLARE = ROOT / "scenarios" / "flare_final_mil.toml"


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def two_runs(folder: Path, label: str, config: str = "") -> list[dict]:
    """Two documented runs against one emulator with the settings ``config`` (default:
    none, a plain emulator); their metrics."""
    (folder / "device.toml").write_text(config)
    found = []
    with EmulatorProcess(folder / "device.toml", folder / "device.log") as device:
        for k in (1, 2):
            out = folder / f"{label}_run{k}"
            code = main(["run", str(FLARE), "--hardware", device.url, "--out", str(out)])
            m = _metrics(out)
            m["exit_code"] = code
            found.append(m)
    return found


def line(label: str, k: int, m: dict, mil: float) -> str:
    t = m.get("timing", {})
    a = m.get("approach", {})
    errors = ", ".join(f"{ch} {1e3 * e:+.3f}" for ch, e in
                       (a.get("final_error_rad") or {}).items())
    outer = m["max_mrms"]["outer"] or float("nan")
    each = ", ".join(f"{g} {1e3 * (v or float('nan')):.3f}" for g, v in m["max_mrms"].items())
    return (f"{label:5s} run {k}: exit {m['exit_code']}, {m['status']}; approach "
            f"{a.get('duration_s') or 0:.2f} s (final error {errors} mrad); overruns "
            f"{t.get('overruns')} ({t.get('late_overruns')} late, budget "
            f"{t.get('max_overruns')}), worst {1e3 * (t.get('overrun_worst_s') or 0):.1f} ms;"
            f" max mRMS {each} mrad; outer against the MIL run's {1e3 * mil:.3f}: "
            f"{1e3 * (outer - mil):+.3f}")


def main_bench(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--config", type=Path, help="the emulator's device.toml (default: "
                        "none, its defaults)")
    args = parser.parse_args(argv)
    config = args.config.read_text() if args.config else ""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        assert main(["run", str(FLARE), "--out", str(folder / "mil")]) == 0
        mil = _metrics(folder / "mil")["max_mrms"]["outer"]
        for r in range(args.repeats):
            for label in ("idle", "busy"):
                sub = folder / f"{label}{r}"
                sub.mkdir()
                if label == "busy":
                    with one_core_busy():
                        runs = two_runs(sub, label, config)
                else:
                    runs = two_runs(sub, label, config)
                for k, m in enumerate(runs, 1):
                    print(line(label, k, m, mil), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
