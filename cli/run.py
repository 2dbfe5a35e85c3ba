"""``gimbal run SCENARIO [--out DIR]``: run a scenario headless."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from cli.main import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, UserError, check_output_dir
from cosim.errors import ScenarioError
from cosim.hardware_swap import HARDWARE_COMPONENT
from cosim.junit import scenario_suite, write_junit
from cosim.master import ALGORITHMS, RunResult
from cosim.master import run as run_scenario
from cosim.recording_formats import FORMATS
from cosim.report import write_outputs
from cosim.scenario import load_scenario
from hardware import protocol as p
from hardware.approach import REST_RATE
from hardware.link import GimbalLink, LinkError
from hardware.link_defaults import BAUDRATE, LOCKSTEP
from hardware.port_check import port_problem
from hardware.realtime import Pacer, overrun_budget_text, raise_priority
from models.sensors import Encoder

PROGRESS_AFTER_S = 2.0  # show progress only for runs longer than this
APPROACH_FILE = "approach.csv"  # the move to the start's trace, in the output directory
DEFAULT_OUT = Path("out")  # the outputs go to out/<scenario name>/ by default


def _integer(minimum: int, what: str):
    """An argparse type: an integer >= ``minimum`` (else a usage error, exit code 2)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value
    return parse


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="run a scenario file headless (results.csv, metrics.json, plots)",
        description="Run a scenario (docs/scenarios.md) headless with fmpy and write "
                    "DIR/results.csv, DIR/metrics.json, one PNG per gimbal and, for a "
                    "scenario with a [log] table (the step tests), DIR/log.csv. With "
                    "--hardware URL the components of the scenario's [hardware] table are "
                    "replaced by the gimbals (or the virtual gimbal of gimbal emulate) at URL "
                    "and the run is paced in real time: it first shows the device, the "
                    "gimbals' positions, the move to the start and the limits, then moves "
                    "each gimbal to the scenario's start (DIR/approach.csv) and runs "
                    "(docs/hardware.md). --format writes the recording as ASAM MDF 4 "
                    "(results.mf4) or MATLAB (results.mat) too, --junit a JUnit report. A "
                    "scenario may hold [[events]]: timed and conditional set points of "
                    "tunable parameters, log lines, stop, and signal-level faults on any "
                    "connection (stuck, offset, gain, noise, delay, quantise, saturate, nan; a "
                    "link dropout under --hardware), with criteria on any recorded variable, "
                    "the recovery after a fault and the device's faults (docs/scenarios.md). "
                    "--monitor serves a live page of the run in a browser (set point and "
                    "position, error and mRMS against the 2 mrad goal, voltages, currents, "
                    "the link, overruns, the device's status, events, criteria; "
                    "docs/monitor.md), --pace paces a model-in-the-loop run to watch it. "
                    "Exit code 0 when every criterion passes, 1 when one fails or the run "
                    "stops early, 2 for bad input, 130 on Ctrl-C (the rows recorded so far "
                    "are kept).")
    parser.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario file (TOML)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default: out/<scenario name>)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="COMPONENT.VARIABLE=VALUE",
                        help="set a parameter or input start value (repeatable), e.g. "
                             "--set steps.amplitude=0.4")
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=ALGORITHMS[0],
                        help="master algorithm: gauss-seidel (default) steps the controllers "
                             "first, on this communication point's positions; jacobi steps "
                             "every FMU on the outputs of the previous point, as libcosim and "
                             "Ecos do (one sample more of delay; docs/scenarios.md)")
    add_report_options(parser)
    parser.add_argument("--junit", type=Path, default=None, metavar="FILE",
                        help="write a JUnit XML report: one testsuite for the scenario, one "
                             "testcase per criterion")
    add_hardware_options(parser)
    live = parser.add_argument_group("live view (docs/monitor.md)")
    live.add_argument("--monitor", metavar="[HOST:]PORT", default=None,
                      help="serve a live page of the run at http://HOST:PORT/ (HOST "
                           "127.0.0.1 unless given; another address is reachable from other "
                           "machines and prints a warning)")
    live.add_argument("--pace", action="store_true",
                      help="pace a model-in-the-loop run in real time, as --hardware runs "
                           "are (to watch it)")
    live.add_argument("--linger", type=float, default=None, metavar="S",
                      help="with --monitor: go on serving the final state S seconds after "
                           "the run (default 5; Ctrl-C ends it)")
    parser.set_defaults(run=run)


def add_report_options(parser) -> None:
    """``--format``, shared with ``gimbal test``."""
    parser.add_argument("--format", dest="formats", action="append", default=[],
                        choices=list(FORMATS),
                        help="also write the recording as results.<format> beside results.csv "
                             "(repeatable): mf4 (ASAM MDF 4.10), mat (MATLAB)")


def add_hardware_options(parser) -> None:
    """``--hardware`` and its options, shared with ``gimbal test``."""
    hw = parser.add_argument_group("hardware in the loop")
    hw.add_argument("--hardware", metavar="URL", default=None,
                    help="replace the scenario's [hardware] components by the gimbals at this "
                         "pyserial URL (a device path such as the virtual gimbal's /dev/pts/N, "
                         "socket://host:port); the run is then paced in real time")
    hw.add_argument("--baudrate", type=_integer(1, "a positive line speed in baud"),
                    default=None, help="line speed in baud (default: the hardware FMU's, "
                    f"{BAUDRATE})")
    hw.add_argument("--no-pace", action="store_true",
                    help="do not pace against wall time, and let the hardware FMU take the "
                         "SETPOINT reply as the state a step later (a lockstep virtual "
                         "gimbal)")
    hw.add_argument("--max-overruns", type=_integer(0, "a number of steps >= 0"),
                    default=None, metavar="N",
                    help="a strict run: stop safely after more than N steps overrun their "
                         "period, however little (default: the overrun budget, "
                         + overrun_budget_text().replace("%", "%%") + ")")


class TerminalProgress:
    """Progress on standard error for runs that take more than a few seconds."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty()
        self.shown = False
        self.started = time.perf_counter()

    def __call__(self, n: int, steps: int, wall: float) -> None:
        if not self.enabled or time.perf_counter() - self.started < PROGRESS_AFTER_S:
            return
        fraction = n / steps if steps else 1.0
        eta = f"~{wall * (1 - fraction) / fraction:5.1f} s to go" if fraction > 0 else \
            "starting"
        self.stream.write(f"\r  step {n}/{steps} ({fraction:5.1%}), {wall:6.1f} s elapsed, "
                          f"{eta} ")
        self.stream.flush()
        self.shown = True

    def finish(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def _open_monitor(args: argparse.Namespace):
    """--monitor's listening socket, before anything else (port in use: exit 2; a socket
    never handed to a server closes with the process)."""
    if args.linger is not None and (args.monitor is None or args.linger < 0):
        raise UserError(f"--linger {args.linger:g}: expected seconds >= 0, with --monitor")
    if args.pace and (args.no_pace or args.hardware is not None):
        raise UserError("--pace paces a model-in-the-loop run; a --hardware run is paced "
                        "already (--no-pace turns that off)")
    if args.monitor is None:
        return None
    from monitor import live

    try:
        return live.open_listener(args.monitor)
    except live.AddressError as exc:
        raise UserError(f"--monitor {exc}") from None


def check_hardware_options(args: argparse.Namespace) -> None:
    """``--no-pace`` without ``--hardware``, and a ``--hardware`` port that cannot be a link,
    are usage errors (before anything runs)."""
    if args.no_pace and args.hardware is None:
        raise UserError("--no-pace applies only with --hardware URL (a run without hardware "
                        "is never paced)")
    if args.hardware is not None:
        problem = port_problem(args.hardware)
        if problem is not None:
            raise UserError(f"--hardware {args.hardware}: {problem} (expected a serial device "
                            "such as /dev/ttyUSB0 or the virtual gimbal's /dev/pts/N, or "
                            "socket://host:port of a listening gimbal)")


def check_junit(path: Path | None, out: Path | None = None) -> None:
    """``--junit FILE`` must be a file that can be written: in an existing, writable
    directory, or in the output directory ``out`` (or one of its parents) that the command
    creates; not a directory itself. Checked before anything runs."""
    if path is None:
        return
    expected = "expected the path of a file in an existing directory or in the output " \
        "directory"
    if path.is_dir():
        raise UserError(f"--junit {path}: is a directory ({expected})")
    parent = path.parent
    created = out is not None and parent.resolve() in (out.resolve(), *out.resolve().parents)
    if created and not parent.exists():
        check_output_dir(parent, "--junit")
        return
    if not parent.is_dir():
        what = "does not exist" if not parent.exists() else "is not a directory"
        raise UserError(f"--junit {path}: the directory {parent} {what} ({expected})")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"--junit {path}: the directory {parent} is not writable ({expected})")


def load(path: Path, args: argparse.Namespace, hardware: str | None = None):
    """The scenario at ``path`` as ``args`` (``--set``, ``--hardware`` and its options) run
    it; a bad one is a :class:`UserError` listing every problem. ``hardware``: a URL used
    instead of ``--hardware`` (``gimbal test`` checks a hardware-only scenario with one)."""
    hardware = hardware or args.hardware
    extra = {"baudrate": args.baudrate} if args.baudrate else {}
    if args.no_pace:  # a lockstep device: no real-time reply deadline (--set wins)
        extra.update(LOCKSTEP)
    try:
        return load_scenario(path, getattr(args, "overrides", []), hardware=hardware,
                             hardware_parameters=extra)
    except ScenarioError as exc:
        raise UserError(f"{len(exc.problems)} problem(s) in the scenario:\n  " +
                        "\n  ".join(exc.problems)) from None


def run(args: argparse.Namespace) -> int:
    listener = _open_monitor(args)
    check_hardware_options(args)
    check_junit(args.junit, args.out or DEFAULT_OUT)
    if args.out is not None:
        check_output_dir(args.out)
    scenario = load(args.scenario, args)
    out = args.out or DEFAULT_OUT / scenario.name
    check_output_dir(out)
    result, metrics, paths, monitor = execute(scenario, out, args, listener)
    for path in paths:
        print(f"wrote {path}")
    if args.junit is not None:
        print(f"wrote {write_junit(args.junit, [scenario_suite(metrics)])}")
    if monitor is not None:
        from monitor import live

        live.end(monitor, out, result, live.LINGER_S if args.linger is None else args.linger)
    if result.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_OK if metrics["passed"] else EXIT_FAILED


def execute(scenario, out: Path, args: argparse.Namespace, listener=None
            ) -> tuple[RunResult, dict, list[Path], object]:
    """Run a loaded scenario as ``gimbal run`` does (against the hardware with
    ``args.hardware``: the operator's view first, paced unless ``args.no_pace``; in real time
    with ``args.pace``; watched live through ``listener``, the socket of
    :func:`_open_monitor`), write its outputs into ``out`` and print the outcome; returns
    (result, metrics, paths written, the live monitor or None, still serving)."""
    print(f"running {scenario.name}: {len(scenario.components)} FMUs, {scenario.steps} steps "
          f"of {scenario.step:g} s", flush=True)
    pacer = None
    timed: tuple[str, ...] = ()
    trace = out / APPROACH_FILE
    if args.hardware is not None:
        timed = (HARDWARE_COMPONENT,)
        if not args.no_pace:
            pacer = Pacer(scenario.step, args.max_overruns)
            print(f"  real time: {raise_priority()}", flush=True)
        print(f"  hardware at {args.hardware} replaces {', '.join(scenario.hardware)}"
              + ("" if pacer is None else f"; paced at {1 / scenario.step:g} Hz"), flush=True)
        for line in operator_view(scenario, args.hardware, args.max_overruns, pacer is not None):
            print(f"  {line}", flush=True)
        # the hardware FMU writes the move to the start's trace there (a stale one goes)
        out.mkdir(parents=True, exist_ok=True)
        trace.unlink(missing_ok=True)
        scenario.components[HARDWARE_COMPONENT].parameters["approach.file"] = str(trace)
    if getattr(args, "pace", False):
        pacer = Pacer(scenario.step, args.max_overruns)
        print(f"  real time: {raise_priority()}; paced at {1 / scenario.step:g} Hz", flush=True)
    monitor = None
    if listener is not None:
        from monitor import live

        monitor = live.start(listener, scenario, pacer, args.hardware is not None)
    progress = TerminalProgress()
    try:
        result = run_scenario(
            scenario, progress=progress, pacer=pacer, timed=timed, algorithm=args.algorithm,
            observer=monitor.observe if monitor is not None else None,
            on_event=(lambda fired: monitor.event(fired.time, fired.event, fired.what))
            if monitor is not None else None)
    except BaseException:
        if monitor is not None:
            monitor.close()
        raise
    progress.finish()
    metrics, paths = write_outputs(result, out, tuple(args.formats))
    if trace.exists():
        paths.insert(1, trace)
    for record in result.log:  # what the hardware FMU said (first lines: no tracebacks)
        if record.component == HARDWARE_COMPONENT and not record.text.startswith("Traceback"):
            print(f"  {str(record).splitlines()[0]}")
    for event in metrics["events"]:
        print(f"  event at {event['time_s']:.6g} s: {event['event']}: {event['what']}")
    report(metrics)
    return result, metrics, paths, monitor


def parameter(component, name: str):
    """The value a component's parameter ``name`` has in the run: as the scenario (or the
    swap) sets it, else its FMU's start value."""
    if name in component.parameters:
        return component.parameters[name]
    info = component.variables[name]
    convert = {"Real": float, "Integer": int, "Boolean": lambda s: s == "true"}
    return convert.get(info.type, str)(info.start)


def operator_view(scenario, url: str, max_overruns: int | None, paced: bool) -> list[str]:
    """What the rig operator reads before anything moves: the device and its firmware,
    where the gimbals are, the move to the start it will make and the limits in force.

    The device is asked with a HELLO and a SAMPLE (no CONFIGURE, no ENABLE: nothing
    moves), and the port closed again; the hardware FMU then opens its own session. When
    the device cannot be asked, the view says so and the run goes on (it then stops with
    the hardware FMU's own message).
    """
    hw = scenario.components[HARDWARE_COMPONENT]
    value = lambda name: parameter(hw, name)  # noqa: E731
    channels = [ch for ch in ("inner", "outer") if ch in scenario.hardware.values()]
    lines = []
    positions: dict[str, float] = {}
    link = GimbalLink(url, value("baudrate"), value("timeout"), value("retries"),
                      value("max_bad_frames"))
    try:
        link.open()
        info = link.handshake()
        try:
            telemetry = link.sample()
        except LinkError:  # not configured yet, a latched fault: the sample still tells
            telemetry = link.last_telemetry
            if telemetry is None:
                raise
        encoder = Encoder(info.counts_per_rev)
        positions = {ch: encoder.position(getattr(telemetry, ch).position_counts)
                     for ch in ("inner", "outer")}
        status = p.Status(telemetry.status)
        fault = p.Fault(telemetry.fault).name if telemetry.fault in \
            p.Fault._value2member_map_ else str(telemetry.fault)
        flags = [f.name.lower() for f in p.Status if f in status]
        if not status & p.Status.CONFIGURED:
            flags.insert(0, "not configured")
        lines.append(f"device {info.device_id}, firmware {info.firmware}, protocol "
                     f"{info.version}, {info.counts_per_rev} counts/rev; status "
                     f"{', '.join(flags)}" + (f"; latched fault {fault} (CLEAR_FAULT will "
                                              "be tried)" if status & p.Status.FAULT else ""))
        lines.append("the gimbals are at: " + ", ".join(
            f"{ch} {positions[ch]:.5f} rad ({getattr(telemetry, ch).rate:+.4f} rad/s)"
            for ch in ("inner", "outer")))
    except LinkError as exc:
        lines.append(f"cannot ask the device before the run ({exc}); the hardware FMU will "
                     "try")
    finally:
        link.close()
    moves = []
    for ch in channels:
        if not value(f"{ch}.approach"):
            moves.append(f"{ch}: none (left where it is)")
            continue
        target = value(f"{ch}.approach_target")
        if ch in positions:
            distance = target - positions[ch]
            moves.append(f"{ch} {positions[ch]:.5f} -> {target:.5f} rad "
                         f"({distance * 1e3:+.1f} mrad, about "
                         f"{abs(distance) / value('approach.rate_limit'):.1f} s)")
        else:
            moves.append(f"{ch} to {target:.5f} rad")
    lines.append("move to the start: " + "; ".join(moves))
    lines.append(f"  caps {value('approach.voltage_limit'):g} V, "
                 f"{value('approach.current_limit'):g} A, {value('approach.rate_limit'):g} "
                 f"rad/s; there: within {value('approach.tolerance') * 1e3:g} mrad, below "
                 f"{REST_RATE:g} rad/s, for {value('approach.settle_time'):g} s; refused "
                 f"(drives off) after {value('approach.timeout'):g} s, after "
                 f"{value('approach.stuck_time'):g} s without "
                 f"{value('approach.stuck_distance') * 1e3:g} mrad of motion, or on any "
                 "device fault")
    lines.append("limits: drive +-" + f"{value('voltage_limit'):g} V; soft limits " + ", ".join(
        f"{ch} [{value(f'{ch}.soft_lower'):.5f}, {value(f'{ch}.soft_upper'):.5f}] rad"
        for ch in ("inner", "outer")) + f"; watchdog {value('watchdog'):g} s; link timeout "
        f"{value('timeout'):g} s, {value('retries')} retransmission(s), "
        f"{value('max_bad_frames')} bad frames; "
        + ("not paced" if not paced else f"strict: {max_overruns} overrun(s) allowed"
           if max_overruns is not None else "overrun budget: " + overrun_budget_text()))
    return lines


def report(metrics: dict) -> None:
    """Print the outcome: stop reason, max mRMS per gimbal, criteria, speed."""
    if metrics["status"] != "completed":
        expected = " (as the criteria expect)" if metrics.get("stop_expected") else ""
        print(f"RUN STOPPED after {metrics['steps_completed']} of {metrics['steps_planned']} "
              f"steps{expected}: {metrics['error']}", file=sys.stderr)
    covered = {c["gimbal"] for c in metrics["criteria"]}
    uncovered = [g for g in metrics["max_mrms"] if g not in covered]
    for gimbal, value in metrics["max_mrms"].items():
        text = "n/a" if value is None else f"{value * 1e3:.3f} mrad"
        print(f"  max mRMS {gimbal}: {text}" + (" (no criterion)" if gimbal in uncovered
                                                else ""))
    for c in metrics["criteria"]:
        value = f"n/a: {c['note']}" if c["value"] is None and c.get("note") else \
            "n/a" if c["value"] is None else f"{c['value']:.6g}"
        print(f"  {'PASS' if c['pass'] else 'FAIL'}  {c['criterion']}  (value {value})")
    judged = [g for g in metrics["max_mrms"] if g in covered]
    if uncovered:
        print(f"  the criteria judge {_gimbals(judged) if judged else 'no gimbal'}; not "
              f"{_gimbals(uncovered)}: PASS/FAIL says nothing about "
              f"{'it' if len(uncovered) == 1 else 'them'}")
    rtf = metrics["real_time_factor"]
    print(f"  simulation loop {metrics['wall_time_s']:.3f} s"
          + (f", {rtf:.1f}x real time" if rtf else ""))
    timing = metrics.get("timing", {})
    if "lateness" in timing:
        late, step = timing["lateness"], timing["step_time"]
        print(f"  real time: {timing['overruns']} overrun(s); lateness median "
              f"{_ms(late['median_s'])}, p99 {_ms(late['p99_s'])}, max {_ms(late['max_s'])}; "
              f"step time p99 {_ms(step['p99_s'])} of {timing['period_s'] * 1e3:g} ms")
    if "round_trip" in timing:
        rt = timing["round_trip"]
        print(f"  link round trip: median {_ms(rt['median_s'])}, p99 {_ms(rt['p99_s'])}, "
              f"max {_ms(rt['max_s'])}")


def _gimbals(names: list[str]) -> str:
    return f"the {' and '.join(names)} gimbal{'s' if len(names) > 1 else ''}"


def _ms(seconds: float | None) -> str:
    return "n/a" if seconds is None else f"{seconds * 1e3:.3f} ms"
