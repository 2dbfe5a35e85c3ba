"""Does the live view slow a paced hardware run? Paced ``gimbal run --hardware`` runs against
``gimbal emulate`` of five kinds, repeated and interleaved: without the monitor; with
``--monitor`` and nobody watching; with a browser (Debian's chromium via playwright)
watching the page (started, as an operator's browser runs, without the right to raise its
threads' priority; ``--browser-privileged`` keeps it); and, to tell what a browser's cost
is, without the monitor beside a plain CPU load of the browser's size (``--load-share``)
and without the monitor while the browser draws an unrelated page as often as the
monitor's page updates. The overruns and the link's round-trip p99 of each, and whether the
other kinds lie within the unmonitored runs' run-to-run spread: the median of each kind
within the range of the unmonitored runs; a median above that range is a cost of the kind
and the exit code 1, one below it is only named.

    .venv/bin/python bench/monitor.py [--repeats 3] [--seconds 20]

Each run gets a fresh virtual gimbal (started at the scenario's start position) and runs
with ``--max-overruns 100000`` and a watchdog and reply timeout for a loaded machine
(``--watchdog``, ``--timeout``), so that its stalls are counted, not fatal, in both kinds.
Figures: docs/performance.md (Live view).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import quote

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from monitor.server import STREAM_PERIOD_S  # noqa: E402
from orchestration.emulator_process import EmulatorProcess  # noqa: E402
from tests.support.browser import chromium, open_page, url_of  # noqa: E402
from tests.support.scenarios import long_flare  # noqa: E402

#: where each scenario's virtual gimbal starts: at the scenario's start (no move to it)
START = {"flare": ("--initial-position", "inner=4.805", "--initial-position", "outer=2.08"),
         "step": ("--initial-position", "inner=4.9", "--initial-position", "outer=1.9675")}
STEP_TEST = ROOT / "scenarios" / "step_test_outer_rig.toml"


def scenario_file(kind: str, seconds: float, work: Path) -> Path:
    """The benchmark's scenario lasting ``seconds``: the demo flare (closed loop), or the
    outer gimbal's voltage step test (open loop: the loaded machine's stalls cannot make a
    controller trip the device's over-current limit), one +/- step pair every 2 s."""
    if kind == "flare":
        return long_flare(work, seconds)
    path = work / "steps.toml"
    cycles = max(1, int(seconds / 2))
    path.write_text(STEP_TEST.read_text().replace("stop_time = 2.2", f"stop_time = {seconds}")
                    .replace("delay = 0.1 }", f"delay = 0.1, cycles = {cycles} }}"))
    return path


#: the kinds of run compared: no monitor, the monitor's server with nobody watching, the
#: server with a browser watching the page; and, to tell what a browser's cost is, no
#: monitor beside a plain CPU load of the browser's size, and no monitor beside the browser
#: drawing an unrelated page (:data:`OTHER_PAGE`) as often as the monitor's page updates
KINDS = ("off", "server", "browser", "load", "page")
#: the kinds that only tell what the browser's cost is: the issue's bound is not on them
DIAGNOSTIC = ("load", "page")
#: the load's share of one core, by default the browser's while it watches a paced run
#: (utime + stime of chromium's processes, docs/performance.md)
LOAD_SHARE = 0.2
#: the load: busy for a share of each of the page's update periods, asleep for the rest
DUTY_LOAD = """
import sys, time
share, period = float(sys.argv[1]), float(sys.argv[2])
while True:
    start = time.perf_counter()
    while time.perf_counter() - start < share * period:
        pass
    time.sleep((1.0 - share) * period)
"""


#: a page that is not the monitor's: a 2,000-point line redrawn every stream period
OTHER_PAGE = """<canvas id="c" width="1300" height="900"></canvas><script>
const g = document.getElementById("c").getContext("2d"); let k = 0;
setInterval(() => {
  g.clearRect(0, 0, 1300, 900); g.beginPath();
  for (let i = 0; i < 2000; i++) g.lineTo(i * 0.65, 450 + 300 * Math.sin((i + k) / 50));
  g.stroke(); k += 8;
}, PERIOD_MS);
</script>"""


def one_run(work: Path, scenario: Path, kind: str, browser, tag: str, link: list[str],
            start: tuple[str, ...], load_share: float = LOAD_SHARE) -> dict:
    """One paced hardware run of ``kind`` (:data:`KINDS`); ``load_share`` (of one core)
    is the ``load`` kind's."""
    config = work / "device.toml"
    config.write_text("")
    out = work / tag
    with EmulatorProcess(config, work / f"{tag}.device.log", start) as device:
        args = [sys.executable, "-m", "cli.main", "run", str(scenario), "--hardware",
                device.url, "--max-overruns", "100000", "--out", str(out), *link]
        if kind in ("server", "browser"):
            args += ["--monitor", "0", "--linger", "0"]
        load = subprocess.Popen([sys.executable, "-c", DUTY_LOAD, str(load_share),
                                 str(STREAM_PERIOD_S)]) if kind == "load" else None
        run = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        page = None
        if kind == "browser":
            page = open_page(browser, url_of(run, r"monitor: (http://\S+/)"))
        elif kind == "page":
            html = OTHER_PAGE.replace("PERIOD_MS", str(round(STREAM_PERIOD_S * 1e3)))
            page = open_page(browser, "data:text/html," + quote(html))
        output = run.communicate(timeout=900)[0]
        if load is not None:
            load.kill()
            load.wait()
        watched = page.evaluate("window.monitor.updates") if kind == "browser" else None
        if page is not None:
            page.context.close()
    metrics = json.loads((out / "metrics.json").read_text())
    timing = metrics.get("timing", {})
    if metrics["status"] != "completed":
        raise SystemExit(f"{tag}: the run stopped: {metrics['error']}\n{output[-2000:]}")
    return {"tag": tag, "kind": kind, "overruns": timing["overruns"],
            "late_overruns": timing["late_overruns"],
            "round_trip_p99_ms": timing["round_trip"]["p99_s"] * 1e3,
            "lateness_p99_ms": timing["lateness"]["p99_s"] * 1e3,
            "step_p99_ms": timing["step_time"]["p99_s"] * 1e3,
            "page_updates": watched}


def spread(values: list[float]) -> tuple[float, float, float]:
    return min(values), statistics.median(values), max(values)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each kind (default 3)")
    parser.add_argument("--seconds", type=float, default=20.0,
                        help="length of the flare scenario run (s, default 20)")
    parser.add_argument("--scenario", choices=("step", "flare"), default="step",
                        help="the outer gimbal's voltage steps (default, open loop) or the "
                             "demo flare (closed loop)")
    parser.add_argument("--watchdog", type=float, default=1.0,
                        help="the device watchdog (s, default 1.0: the stalls of a loaded "
                             "machine would trip the default 0.1 s in both kinds of run)")
    parser.add_argument("--timeout", type=float, default=0.5,
                        help="the link's reply timeout (s, default 0.5, for the same reason)")
    parser.add_argument("--browser-niceness", type=int, default=0,
                        help="the browser's niceness (default 0, as the bench's own; the runs "
                             "and the virtual gimbal raise their own priority, "
                             "hardware/realtime.py)")
    parser.add_argument("--browser-privileged", action="store_true",
                        help="let the browser raise its own threads' priority, as chromium "
                             "run as root does (default: dropped, as an operator's browser "
                             "runs; tests/support/browser.py)")
    parser.add_argument("--load-share", type=float, default=LOAD_SHARE,
                        help=f"the load kind's share of one core (default {LOAD_SHARE}: the "
                             "browser's)")
    args = parser.parse_args(argv)
    if not 0.0 < args.load_share < 1.0:
        parser.error(f"--load-share {args.load_share:g}: expected a share of one core "
                     "between 0 and 1")
    # the browser inherits the bench's niceness; the runs and devices set their own
    os.setpriority(os.PRIO_PROCESS, 0, args.browser_niceness)
    link = [f"--set=hardware.watchdog={args.watchdog}", f"--set=hardware.timeout={args.timeout}"]
    rows = []
    with (tempfile.TemporaryDirectory(prefix="bench_monitor_") as tmp,
          chromium(args.browser_privileged) as browser):
        work = Path(tmp)
        scenario = scenario_file(args.scenario, args.seconds, work)
        for k in range(args.repeats):
            for kind in KINDS:  # interleaved: the machine's load drifts
                tag = f"{kind}{k}"
                started = time.monotonic()
                rows.append(one_run(work, scenario, kind, browser, tag, link,
                                    START[args.scenario], args.load_share))
                print(f"  {tag}: {rows[-1]} ({time.monotonic() - started:.0f} s)", flush=True)
    print(f"\npaced hardware runs ({args.scenario}) of {args.seconds:g} s "
          f"({args.seconds * 100:.0f} steps) against gimbal emulate: no monitor (off), the "
          f"monitor's server alone (server), the server and a browser (browser), no monitor "
          f"beside a load of {args.load_share:g} of a core (load), no monitor beside the "
          f"browser drawing another page (page); "
          f"{' '.join(link)}; the browser at niceness {args.browser_niceness}, "
          f"{'allowed' if args.browser_privileged else 'not allowed'} to raise it")
    print(f"{'':>28}{'min':>10}{'median':>10}{'max':>10}")
    verdict, diagnosis = [], []
    for key in ("overruns", "late_overruns", "round_trip_p99_ms", "lateness_p99_ms",
                "step_p99_ms"):
        figures = {}
        for kind in KINDS:
            figures[kind] = spread([r[key] for r in rows if r["kind"] == kind])
            label = f"{key} {kind}"
            print(f"{label:>28}" + "".join(f"{v:>10.3f}" for v in figures[kind]))
        if key in ("overruns", "round_trip_p99_ms"):
            off = figures["off"]
            for kind in KINDS[1:]:
                # the monitored median within the unmonitored runs' range (overlapping
                # ranges alone are not agreement: with three runs a kind they nearly always
                # overlap); a median below the range is named, but only one above it is a
                # cost of the kind (the exit code): added work cannot speed a run up
                on = figures[kind]
                agree = off[0] <= on[1] <= off[2]
                slower = on[1] > off[2]
                above = sum(1 for r in rows if r["kind"] == kind and r[key] > off[2])
                word = "agree" if agree else "SLOWER" if slower else "faster"
                verdict.append((kind, not slower,
                                f"{key} {kind}: {word} (median {on[1]:.3f}, off "
                                f"{off[0]:.3f}..{off[2]:.3f}; {above} of {args.repeats} "
                                "runs above the off runs' max)"))
            seen = figures["browser"][1]
            for other in DIAGNOSTIC:
                low, _, high = figures[other]
                like = low <= seen <= high
                diagnosis.append(f"{key} browser against {other}: "
                                 f"{'alike' if like else 'unlike'} (browser median "
                                 f"{seen:.3f}, {other} {low:.3f}..{high:.3f})")
    updates = [r["page_updates"] for r in rows if r["kind"] == "browser"]
    print(f"page updates per run: {updates} (about {statistics.median(updates) / args.seconds:.1f}"
          " a second of run)")
    for line in [text for _, _, text in verdict] + diagnosis:
        print(line)
    return 0 if all(fine for kind, fine, _ in verdict if kind not in DIAGNOSTIC) else 1


if __name__ == "__main__":
    sys.exit(main())
