"""Real-time hardware in the loop against the virtual gimbal, measured in one run:
flare_final_mil.toml paced at 100 Hz (set-point + end-of-step SAMPLE) and at 1 kHz (one
exchange per step, controllers still at 10 ms), each against a realtime `gimbal emulate`
on a pseudo-terminal.

    .venv/bin/python bench/realtime.py [--repeats 3]

Prints per-step lateness, step time, round trip and overruns (median / p99 / max); the
run is not stopped by overruns here, they are counted.
"""

from __future__ import annotations

import argparse
import select
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.master import run  # noqa: E402
from cosim.report import evaluate  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from hardware.realtime import Pacer  # noqa: E402

FLARE = ROOT / "scenarios" / "flare_final_mil.toml"
DEVICE = ('[device]\nclock = "realtime"\nperiod = {period}\nwatchdog = 0.0\n'
          "[gimbals.inner]\ninitial_position = 4.805\n"
          "[gimbals.outer]\ninitial_position = 2.08\n")


def start_device(folder: Path, period: float) -> tuple[subprocess.Popen, str]:
    config = folder / f"device_{period}.toml"
    config.write_text(DEVICE.format(period=period))
    proc = subprocess.Popen([sys.executable, "-m", "cli.emulate", "--config", str(config)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            cwd=ROOT)
    if not select.select([proc.stdout], [], [], 20)[0]:
        proc.kill()
        raise SystemExit("the virtual gimbal did not start")
    return proc, proc.stdout.readline().strip()


def one_run(folder: Path, rate: int) -> dict:
    step = 1.0 / rate
    text = FLARE.read_text().replace("step = 0.01", f"step = {step}")
    path = folder / f"flare_{rate}.toml"
    path.write_text(text)
    proc, port = start_device(folder, step)
    try:
        extra = {"realtime": True, "sample_lead": 0.004 if rate <= 100 else 0.0}
        scenario = load_scenario(path, hardware=port, hardware_parameters=extra)
        result = run(scenario, pacer=Pacer(step, max_overruns=10 ** 9), timed=("hardware",))
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    metrics = evaluate(result)
    return {"completed": result.completed, "error": result.error, **metrics["timing"],
            "max_mrms": metrics["max_mrms"]}


def ms(x: float | None) -> str:
    return "  n/a " if x is None else f"{x * 1e3:6.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for rate in (100, 1000):
            for i in range(args.repeats):
                r = one_run(Path(tmp), rate)
                late, st, rt = r["lateness"], r["step_time"], r["round_trip"]
                mrms = ", ".join(f"{g} {v * 1e3:.2f}" for g, v in r["max_mrms"].items()
                                 if v is not None)
                print(f"{rate:5d} Hz run {i + 1}: overruns {r['overruns']:4d}/{r['steps']}  "
                      f"lateness ms med/p99/max {ms(late['median_s'])} {ms(late['p99_s'])} "
                      f"{ms(late['max_s'])}  step time p99/max {ms(st['p99_s'])} "
                      f"{ms(st['max_s'])}  round trip med/p99/max {ms(rt['median_s'])} "
                      f"{ms(rt['p99_s'])} {ms(rt['max_s'])}  max mRMS mrad {mrms}"
                      + ("" if r["completed"] else f"  STOPPED: {r['error']}"))


if __name__ == "__main__":
    main()
