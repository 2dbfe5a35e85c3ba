"""Screenshots of the monitor's pages for the README (``make screenshots``): the live page
of a paced run, a hardware run's page (the move to the start, the device, the link), and
``gimbal view`` of a sweep, a calibration and a tuning, each made here from scratch.

    .venv/bin/python -m tests.monitor.screenshots --out docs
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.support.browser import ROOT, chromium, gimbal, open_page, stop, url_of
from tests.support.cli import FLARE
from tests.support.scenarios import long_flare

START = ("--initial-position", "inner=4.83", "--initial-position", "outer=2.05")


def shoot(page, path: Path) -> None:
    page.screenshot(path=str(path), full_page=True)
    print(f"wrote {path}", flush=True)


def live(browser, work: Path, out: Path) -> None:
    """A paced model-in-the-loop run, 12 s or more into it (a long run: on a loaded machine
    the browser's commands may lag the page by tens of seconds)."""
    run = gimbal("run", str(long_flare(work, 300.0)), "--pace", "--max-overruns", "100000",
                 "--monitor", "0", "--linger", "0", "--out", str(work / "live"))
    page = open_page(browser, url_of(run, r"monitor: (http://\S+/)"))
    page.wait_for_function("window.monitor.log.length > 0 && window.monitor.log.at(-1)[3] > 12",
                           polling=100)
    shoot(page, out / "monitor_live.png")
    page.context.close()
    stop(run)


def hardware(browser, work: Path, out: Path) -> None:
    """The demo against the virtual gimbal started off the start position: its page at the
    end (the move to the start, the device's status, the link's counts, the criteria)."""
    from orchestration.emulator_process import EmulatorProcess

    config = work / "device.toml"
    config.write_text("")
    with EmulatorProcess(config, work / "device.log", START) as device:
        run = gimbal("run", str(FLARE), "--hardware", device.url, "--max-overruns", "100000",
                     "--monitor", "0", "--linger", "60", "--out", str(work / "hardware"))
        page = open_page(browser, url_of(run, r"monitor: (http://\S+/)"))
        page.wait_for_function("window.monitor.done === true", polling=100)
        shoot(page, out / "monitor_hardware.png")
        page.context.close()
        stop(run)


def view(browser, folder: Path, path: Path) -> None:
    process = gimbal("view", str(folder), "--port", "0")
    page = open_page(browser, url_of(process))
    page.wait_for_function("window.viewReady === true || window.monitor?.done === true",
                           polling=100)
    time.sleep(1.0)  # the figures' images
    shoot(page, path)
    page.context.close()
    stop(process)


def folders(work: Path) -> dict[str, Path]:
    """A sweep, a calibration and a tuning, made by the project's own commands."""
    from calibration.report import write_report
    from tests.support.calibration import calibrated

    made = {k: work / k for k in ("sweep", "calibration", "tuning")}
    subprocess.run([sys.executable, "-m", "cli.main", "sweep", str(FLARE), "--out",
                    str(made["sweep"]), "--vary", "inner_plant.initial_position=4.805:4.812",
                    "--vary", "outer_plant.initial_position=2.075:2.08", "--samples", "24",
                    "--workers", "2", "--seed", "0"], cwd=ROOT, check=False)
    write_report(calibrated("outer", "cogging", 1), made["calibration"], "tests")
    subprocess.run([sys.executable, "-m", "cli.main", "tune", "--axis", "inner", "--out",
                    str(made["tuning"]), "--generations", "3", "--rounds", "0",
                    "--polish-sweeps", "0", "--seed", "0"],
                   cwd=ROOT, check=True)
    return made


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    parser.add_argument("--live-only", action="store_true", help="the live page only")
    parser.add_argument("--folders", type=Path, default=None,
                        help="take the sweep, calibration and tuning folders from here "
                             "(FOLDERS/sweep ...) instead of making them")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="monitor_shots_") as tmp, chromium() as browser:
        work = Path(tmp)
        live(browser, work, args.out)
        if args.live_only:
            return 0
        hardware(browser, work, args.out)
        made = {k: args.folders / k for k in ("sweep", "calibration", "tuning")} \
            if args.folders else folders(work)
        for kind, folder in made.items():
            view(browser, folder, args.out / f"monitor_{kind}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
