"""The documented command against the firmware, measured in one run: ``gimbal emulate
--firmware PORT`` (and, beside it, the virtual gimbal ``gimbal emulate``), then ``gimbal run
scenarios/flare_final_mil.toml --hardware URL`` twice in a row with the defaults (the move
to the start from where the gimbals rest, the link's and watchdog's defaults, the overrun
budget); beside the model-in-the-loop run.

    .venv/bin/python bench/firmware_e2e.py [--ports posix mps2-an385 netduinoplus2 virtual]

Prints per run: the exit code and status, the move to the start, the overruns against the
budget, the link round trip's median and p99, and the outer gimbal's max mRMS against the
model-in-the-loop run's (issue 20: within 0.3 mrad).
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
from firmware.ports import RUNNABLE  # noqa: E402
from orchestration.emulator_process import EmulatorProcess  # noqa: E402
from orchestration.firmware_process import FirmwareProcess  # noqa: E402

FLARE = ROOT / "scenarios" / "flare_final_mil.toml"


def documented_run(out: Path, url: str | None = None) -> dict:
    args = ["run", str(FLARE), "--out", str(out)] + (["--hardware", url] if url else [])
    code = main(args)
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["exit_code"] = code
    return metrics


def line(name: str, k: int, m: dict, mil: float) -> str:
    t, a = m.get("timing", {}), m.get("approach") or {}
    trip = t.get("round_trip") or {}
    outer = m["max_mrms"]["outer"]
    versus = "n/a" if outer is None else f"{1e3 * outer:.3f} mrad ({1e3 * (outer - mil):+.3f})"
    median, p99 = trip.get("median_s"), trip.get("p99_s")
    return (f"{name:14s} run {k}: exit {m['exit_code']} {m['status']}; approach "
            f"{a.get('duration_s') or 0:.2f} s; overruns {t.get('overruns')} "
            f"({t.get('late_overruns')} late, budget {t.get('max_overruns')}); round trip "
            f"median {1e3 * (median or 0):.2f} p99 {1e3 * (p99 or 0):.2f} ms; outer max mRMS "
            f"{versus}" + ("" if m["error"] is None else f"; {m['error'][-120:]}"))


def main_bench(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ports", nargs="+", default=[*RUNNABLE, "virtual"],
                        choices=[*RUNNABLE, "virtual"])
    args = parser.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        mil = documented_run(folder / "mil")["max_mrms"]["outer"]
        (folder / "device.toml").write_text("")
        for name in args.ports:
            device = EmulatorProcess(folder / "device.toml", folder / "device.log") \
                if name == "virtual" else FirmwareProcess(name)
            with device:
                for k in (1, 2):
                    m = documented_run(folder / f"{name}_{k}", device.url)
                    results.append(line(name, k, m, mil))
        print(f"model in the loop: outer max mRMS {1e3 * mil:.3f} mrad")
        print("\n".join(results))
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
