"""``gimbal sweep SCENARIO... --out DIR``: parameter sweeps and Monte Carlo runs on Dask
(docs/sweep.md; the core is :mod:`cosim.sweep`)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from contextlib import suppress
from pathlib import Path
from typing import Any

from cli.main import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, UserError, check_output_dir, say
from cli.run import _integer, check_junit
from cosim.errors import ScenarioError
from cosim.scenario import load_scenario
from cosim.sweep import (
    Bundle,
    Variation,
    bundle,
    design,
    empty_row,
    parse_vary,
    run_one,
    summarize,
    write_outputs,
)
from cosim.sweep_inputs import (
    CalibrationReport,
    calibration_component,
    calibration_variations,
    check_sweep,
    parse_settings,
    read_calibration,
)

RETRIES = 2  # default --retries: a run that raises inside Dask is tried this often again
#: a worker's directory of uploaded bundles, under its local directory (--upload)
UPLOADED = "gimbal-sweep"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep", help="run scenarios over varied parameters on Dask (sweep.csv, summary.json)",
        description="Run each scenario once per sample of the varied parameters (--vary, or "
                    "a calibration's intervals with --from-calibration), on a Dask "
                    "LocalCluster of processes (default) or an existing cluster "
                    "(--scheduler), and write DIR/sweep.csv, DIR/summary.json and "
                    "DIR/sweep.png (docs/sweep.md). Each run is the gimbal run code path "
                    "with the sample and the --set values as settings; the workers read the "
                    "FMUs by path on a shared filesystem, or have them uploaded (--upload). "
                    "Bad input (a name, a setting, a listed value or a range's end that the "
                    "scenario refuses) is exit code 2 before any run. Exit code 0 when every "
                    "run passes, 1 when one fails, 130 on Ctrl-C (the finished rows are "
                    "written).")
    parser.add_argument("scenarios", type=Path, nargs="+", metavar="SCENARIO",
                        help="scenario file(s) (TOML); several run as one batch")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="output directory")
    parser.add_argument("--vary", action="append", default=[], metavar="COMP.VAR=SPEC",
                        help="a varied variable (repeatable): COMP.VAR=LOW:HIGH (uniform "
                             "on [LOW, HIGH]), COMP.VAR=normal:MEAN:SD (normal), or "
                             "COMP.VAR=a,b,c (a list: TOML scalars, or bare words as strings; "
                             "the lists form a full grid), in the unit of the FMU variable")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="COMPONENT.VARIABLE=VALUE",
                        help="set a parameter or input start value in every run (repeatable), "
                             "as gimbal run --set does")
    parser.add_argument("--from-calibration", type=Path, default=None, metavar="REPORT",
                        help="a sweep of the calibrated plant: the component --component "
                             "gets the calibration's calibrated.toml (beside the gimbal "
                             "calibrate report.json REPORT) as its parameter_file, and every "
                             "parameter of the report's parameter_intervals is varied "
                             "uniformly over its interval (a zero-width one is held; a --vary "
                             "of the same parameter wins)")
    parser.add_argument("--component", default=None, metavar="NAME",
                        help="with --from-calibration: the component that takes the "
                             "calibrated parameters (default: the scenario's one plant of the "
                             "calibrated gimbal, e.g. outer_plant)")
    parser.add_argument("--samples", type=_integer(1, "a number of samples >= 1"), default=10,
                        metavar="N", help="Latin hypercube points "
                                          "(scipy.stats.qmc.LatinHypercube, seeded with "
                                          "--seed) over all the ranges together, each run "
                                          "for every point of the grid of the lists "
                                          "(default 10)")
    parser.add_argument("--seed", type=_integer(0, "a seed >= 0"), default=0,
                        help="seed of the Latin hypercube; run i is seeded with SEED + i "
                             "(default 0)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_integer(1, "a number of workers >= 1"),
                       default=None, metavar="N",
                       help="worker processes of the LocalCluster, one thread each "
                            "(default: the CPU count)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="use the Dask cluster of this scheduler, e.g. tcp://host:8786")
    parser.add_argument("--retries", type=_integer(0, "a number of retries >= 0"),
                        default=RETRIES, metavar="N",
                        help=f"Dask's retries of a run that raises (default {RETRIES})")
    parser.add_argument("--upload", action="store_true",
                        help="send the scenarios, their FMUs and *_file files to the workers "
                             "(for workers without the shared filesystem; default: the "
                             "workers read them by path)")
    parser.add_argument("--junit", type=Path, default=None, metavar="FILE",
                        help="write a JUnit XML report: one testsuite for the sweep, one "
                             "testcase per run (run 3 (inner_controller.kP=52)), a failing "
                             "run's failure naming its failing criteria with their values and "
                             "bounds (cosim/junit.py)")
    parser.set_defaults(run=run)


def plan(args: argparse.Namespace
         ) -> tuple[list[str], list[tuple[str, str, dict]], dict[str, str | None], dict]:
    """Check the input and list the runs, before any cluster starts: every name, the
    settings, and each listed value and range end against each scenario
    (:func:`cosim.sweep_inputs.check_sweep`).

    Returns
    -------
    (list of str, list of (str, str, dict), dict, dict)
        The varied names; per run: the scenario as given, its absolute path (what the
        workers read) and the sample; the varied variables' units; the settings of every
        run (``{"comp.var": value}``).

    Raises
    ------
    UserError
        Bad ``--vary``, ``--set``, ``--from-calibration``, ``--component``, scenario or
        ``--out``.
    """
    if args.component is not None and args.from_calibration is None:
        raise UserError(f"--component {args.component}: applies only with --from-calibration "
                        "REPORT (it names the component that takes the calibrated parameters)")
    try:
        variations = [parse_vary(text) for text in args.vary]
        fixed = parse_settings(args.overrides)
        report = None if args.from_calibration is None else \
            read_calibration(args.from_calibration)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    check_output_dir(args.out)
    check_junit(args.junit, args.out)
    labels = {v.name: f"--vary {v.name}" for v in variations}
    if report is not None:
        apply_calibration(report, args, fixed, variations, labels)
    both = sorted(set(fixed) & {v.name for v in variations})
    if both:
        raise UserError(f"{', '.join(both)}: both set (--set) and varied; give one")
    try:
        samples = design(variations, args.samples, args.seed)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    problems, units = check_sweep(args.scenarios, variations, fixed, labels)
    if problems:
        raise UserError(f"{len(problems)} problem(s):\n  " + "\n  ".join(problems))
    runs = [(str(path), str(path.resolve()), sample)
            for path in args.scenarios for sample in samples]
    return [v.name for v in variations], runs, units, fixed


def apply_calibration(report: CalibrationReport, args: argparse.Namespace, fixed: dict,
                      variations: list[Variation], labels: dict[str, str]) -> None:
    """``--from-calibration``: the component (``--component``, else the scenarios' one
    plant of the calibrated gimbal) gets the calibrated parameter file in every run
    (``fixed``), and the report's intervals join ``variations`` (a ``--vary`` of the same
    name wins); ``labels`` name them in messages."""
    component = args.component
    if component is None:
        scenarios, problems = {}, []
        for path in args.scenarios:
            try:
                scenarios[str(path)] = load_scenario(path)
            except ScenarioError as exc:
                problems += exc.problems
        if problems:
            raise UserError(f"{len(problems)} problem(s):\n  " + "\n  ".join(problems))
        try:
            component = calibration_component(report, scenarios)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    name = f"{component}.parameter_file"
    if name in fixed:
        raise UserError(f"--set {name}: {report.option} sets it to the calibrated parameter "
                        f"file {report.parameter_file}; give one of them")
    fixed[name] = str(report.parameter_file)
    labels[name] = f"{report.option} ({name})"
    explicit = {v.name for v in variations}
    for v in calibration_variations(report, component):
        if v.name not in explicit:
            variations.append(v)
            labels[v.name] = f"{report.option} ({v.name})"


class Progress:
    """One line on standard error, when it is a terminal: runs done, failed, elapsed."""

    def __init__(self, total: int, stream=None):
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty()
        self.started = time.perf_counter()

    def __call__(self, done: int, failed: int) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(width * done / self.total) if self.total else width
        self.stream.write(f"\r  [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total}"
                          f" runs, {failed} not passed, "
                          f"{time.perf_counter() - self.started:6.1f} s ")
        self.stream.flush()
        if done == self.total:
            self.stream.write("\n")


def bundles(runs: list[tuple[str, str, dict]]) -> dict[str, Bundle]:
    """The scenarios of ``runs`` packed for upload (:func:`cosim.sweep.bundle`), by
    absolute path.

    Raises
    ------
    UserError
        A file of a scenario cannot be read, or the scenario cannot be written back.
    """
    out = {}
    for _, absolute, _ in runs:
        if absolute not in out:
            try:
                out[absolute] = bundle(absolute)
            except OSError as exc:
                raise UserError(f"--upload {absolute}: cannot read {exc.filename} "
                                f"({exc.strerror})") from None
            except ValueError as exc:
                raise UserError(f"--upload {absolute}: {exc}") from None
    return out


def run_uploaded(index: int, where: str, sample: dict, seed: int,
                 fixed: dict | None = None) -> dict:
    """On a worker: :func:`cosim.sweep.run_one` of the uploaded scenario ``where``
    (``KEY/NAME`` under the worker's directory of bundles)."""
    from distributed import get_worker

    path = Path(get_worker().local_directory) / UPLOADED / where
    return run_one(index, str(path), sample, seed, fixed)


def _retried(dask_scheduler, keys: list[str]) -> int:
    """On the scheduler: how often the tasks ``keys`` were run again: each worker that died
    while it held one (running, or queued on it: ``suspicious``), and the retries used
    after a raised exception."""
    count = 0
    for key in keys:
        ts = dask_scheduler.tasks.get(key)
        if ts is not None:
            count += ts.suspicious
            count += max(0, ts.annotations.get("retries", 0) - (ts.retries or 0))
    return count


def _warm_up(where: str, uploaded: bool, dask_worker=None) -> None:
    """On a worker: one unrecorded run of the first scenario (``where``: its path, or its
    ``KEY/NAME`` when ``uploaded``), so that the runs' times do not include the worker's
    first FMU loads (the project's and, in the pythonfmu FMUs, numpy's and scipy's imports:
    about ten runs' worth). Done before the clock starts, like the cluster's start-up;
    :func:`cosim.sweep.run_one` never raises for a bad scenario or an FMU error."""
    from cosim.sweep import run_one as run_unrecorded  # not a name a test may patch here

    if uploaded:  # Client.run passes the worker as dask_worker (no get_worker() there)
        where = str(Path(dask_worker.local_directory) / UPLOADED / where)
    run_unrecorded(-1, where, {}, 0)


def start_client(args: argparse.Namespace):
    """A Dask client of ``--scheduler``, else of a new LocalCluster of processes with one
    thread each; returns (client, cluster or None)."""
    from distributed import Client, LocalCluster

    from cosim.sweep_plugins import IgnoreCtrlC

    if args.scheduler is not None:
        try:
            return Client(args.scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as exc:
            raise UserError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None
    workers = args.workers or os.cpu_count() or 1
    # ":0": the scheduler's HTTP server (and dashboard, with bokeh) on a free port; the
    # default 8787 clashes with any other cluster on the machine
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    client = Client(cluster)
    client.register_plugin(IgnoreCtrlC())
    return client, cluster


def upload(client, packed: dict[str, Bundle]) -> str:
    """Register the worker plugin that writes the ``packed`` bundles on every worker,
    present and future (:class:`cosim.sweep_plugins.UploadPlugin`); returns its name."""
    from cosim.sweep_plugins import UploadPlugin

    plugin = UploadPlugin(list(packed.values()), UPLOADED)
    client.register_plugin(plugin)
    return plugin.name


def targets(runs: list[tuple[str, str, dict]], packed: dict[str, Bundle] | None
            ) -> tuple[Any, list[str]]:
    """The task and where each run's scenario is on the workers: by path, or the uploaded
    ``packed`` bundles' ``KEY/NAME``."""
    task, where = run_one, [absolute for _, absolute, _ in runs]
    if packed is not None:
        task = run_uploaded
        where = [f"{packed[w].key}/{packed[w].name}" for w in where]
    return task, where


def submit(client, args: argparse.Namespace, runs: list[tuple[str, str, dict]], task,
           where: list[str], fixed: dict) -> dict:
    """Submit the runs as one graph of ``task`` on the scenarios ``where`` (:func:`targets`)
    with the settings ``fixed``; returns {future: run index}."""
    futures = client.map(task, range(len(runs)), where, [sample for _, _, sample in runs],
                         [args.seed] * len(runs), [fixed] * len(runs), pure=False,
                         retries=args.retries)
    return {future: i for i, future in enumerate(futures)}


def collect(client, futures: dict, runs: list[tuple[str, str, dict]]
            ) -> tuple[list[dict], bool]:
    """The rows, as the runs finish (with the progress line); on Ctrl-C, the outstanding
    runs are cancelled. Returns the rows and whether the sweep was interrupted."""
    from distributed import as_completed

    rows: list[dict] = []
    progress = Progress(len(runs))
    failed = 0
    try:
        for future in as_completed(futures):
            i = futures[future]
            try:
                row = future.result()
            except Exception as exc:  # a worker lost too often (KilledWorker)...
                row = empty_row(i, runs[i][0], runs[i][2],
                                f"error: {type(exc).__name__}: {exc}")
            row["scenario"] = runs[i][0]  # as given, not the path the worker read
            rows.append(row)
            failed += not row["passed"]
            progress(len(rows), failed)
    except KeyboardInterrupt:
        if progress.enabled:
            sys.stderr.write("\n")
        say("  interrupted: writing the finished runs")
        client.cancel(list(futures))
        return rows, True
    return rows, False


def report(summary: dict, local: bool) -> None:
    """The closing lines: counts, retries, time, max mRMS quantiles, interruption."""
    retried = summary["retried"]
    say(f"  {summary['passed']}/{summary['runs']} passed, {summary['errors']} error(s), "
        f"{'retries not counted' if retried is None else f'{retried} retried'}, "
        f"{summary['wall_time_s']:.1f} s")
    for gimbal, q in summary["max_mrms_quantiles_rad"].items():
        if q["p50"] is not None:
            say(f"  max mRMS {gimbal}: 5 % {q['p5'] * 1e3:.3f}, median {q['p50'] * 1e3:.3f}, "
                f"95 % {q['p95'] * 1e3:.3f} mrad")
    if summary["interrupted"]:
        say(f"  interrupted: {summary['runs']} of {summary['planned']} run(s) finished; "
            + ("the cluster is stopped" if local else "the others are cancelled"))


def run(args: argparse.Namespace) -> int:
    varied, runs, units, fixed = plan(args)
    packed = bundles(runs) if args.upload else None
    say(f"sweep: {len(runs)} run(s) of {len(args.scenarios)} scenario(s), varying "
        f"{', '.join(varied) or 'nothing'}"
        + (f", setting {', '.join(f'{k}={v}' for k, v in fixed.items())}" if fixed else "")
        + (", uploading them" if packed else ""))
    client, cluster = start_client(args)
    retried = None
    workers = None
    uploaded = None
    started = time.perf_counter()
    try:
        workers = len(client.scheduler_info()["workers"])
        say(f"  on {workers} worker(s)" + (f" of {args.scheduler}" if args.scheduler else
                                           " (LocalCluster)"))
        if packed is not None:
            uploaded = upload(client, packed)
        task, where = targets(runs, packed)
        if runs:
            client.run(_warm_up, where[0], packed is not None)
        started = time.perf_counter()
        futures = submit(client, args, runs, task, where, fixed)
        rows, interrupted = collect(client, futures, runs)
        if not interrupted:
            try:
                retried = client.run_on_scheduler(_retried, keys=[f.key for f in futures])
            except Exception:  # an old scheduler: not counted (None in summary.json)
                retried = None
    finally:
        wall = time.perf_counter() - started
        if uploaded is not None:  # a cluster that outlives the sweep forgets the files
            with suppress(Exception):
                client.unregister_worker_plugin(uploaded)
        client.close()
        if cluster is not None:
            cluster.close()
    summary = summarize(rows, len(runs), workers, wall, retried, interrupted, fixed)
    for path in write_outputs(rows, varied, summary, args.out, units):
        say(f"wrote {path}")
    if args.junit is not None:
        from cosim.junit import sweep_suite, write_junit

        say(f"wrote {write_junit(args.junit, [sweep_suite(args.out.name, rows, wall)])}")
    report(summary, cluster is not None)
    if interrupted:
        return EXIT_INTERRUPTED
    return EXIT_OK if summary["failed"] == 0 else EXIT_FAILED
