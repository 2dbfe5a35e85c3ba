"""docs/sweep.md's examples, run as written (issue 25, item 2): every ``gimbal sweep``
command of the page's ``sh`` blocks. The laptop and calibration examples run unchanged but
for their output directories (under the test's own); the cluster examples run on a Dask
scheduler and worker started here from the page's own ``dask`` commands, on localhost,
scaled down (one worker, 2 samples instead of 1000). A command of another kind fails the
test: teach it here, so that no example goes untried."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli.main import main
from tests.support.sweep import INTERVALS, write_calibration

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "sweep.md"
CLUSTER_SAMPLES = "2"  # instead of the page's 1000


def examples(text: str) -> list[tuple[str, list[str]]]:
    """Every command of the page's ``sh`` blocks (continuation lines joined, comments
    dropped), with the ``##`` section it is in."""
    found, section = [], ""
    for match in re.finditer(r"^(## [^\n]*)$|^```sh\n(.*?)^```", text, re.MULTILINE | re.DOTALL):
        if match.group(1):
            section = match.group(1)
            continue
        for line in match.group(2).replace("\\\n", " ").splitlines():
            argv = shlex.split(line, comments=True)
            if argv:
                found.append((section, argv))
    return found


def local_paths(argv: list[str], tmp_path: Path) -> list[str]:
    """The example's ``out/...`` paths under ``tmp_path`` (the repository's out/ stays
    untouched)."""
    return [str(tmp_path / a.removeprefix("out/")) if a.startswith("out/") else a
            for a in argv]


def option(argv: list[str], name: str) -> str:
    return argv[argv.index(name) + 1]


def replaced(argv: list[str], name: str, value: str) -> list[str]:
    out = list(argv)
    out[out.index(name) + 1] = value
    return out


def rows(out: Path) -> list[dict]:
    with (out / "sweep.csv").open() as f:
        return list(csv.DictReader(f))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def cluster(scheduler: list[str], worker: list[str], cwd: Path):
    """The page's ``dask scheduler`` and ``dask worker`` commands on localhost: a free port
    for 8786, one worker process for ``--nworkers 8``, no dashboards (another session's may
    hold 8787). Yields the scheduler's address."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = [*replaced(scheduler, "--port", str(port)), "--no-dashboard"]
    worker = [address if a == "tcp://HOST:8786" else a for a in worker]
    worker = [*replaced(worker, "--nworkers", "1"), "--no-dashboard"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    procs = []
    try:
        for argv in (scheduler, worker):
            assert argv[0] == "dask"
            procs.append(subprocess.Popen([sys.executable, "-m", *argv], cwd=cwd, env=env,
                                          stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from distributed import Client

        for _ in range(600):  # until the scheduler listens (no time bound on the run)
            assert procs[0].poll() is None, "the documented dask scheduler ended"
            try:
                with Client(address, timeout="2s") as client:
                    client.wait_for_workers(1)
                break
            except OSError:
                time.sleep(0.2)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(timeout=60)


def check_laptop(out: Path) -> None:
    """10 runs, each completed; the two tunings give different rows on the same plants
    (before issue 25 they were identical: the scenario's tuning_file won silently)."""
    found = rows(out)
    assert len(found) == 10 and all(r["status"] == "completed" for r in found)
    by_plant: dict[tuple, dict] = {}
    for r in found:
        plant = (r["outer_plant.motor.J"], r["inner_plant.motor.B"])
        by_plant.setdefault(plant, {})[r["inner_controller.tuning"]] = \
            float(r["max_mrms.inner"])
    assert len(by_plant) == 5
    for tunings in by_plant.values():
        assert set(tunings) == {"nonlinear", "gimbal"}
        assert abs(tunings["nonlinear"] - tunings["gimbal"]) > 1e-3  # rad


def check_calibrated(out: Path, report: Path) -> None:
    found = rows(out)
    assert len(found) == 5 and all(r["status"] == "completed" for r in found)
    for r in found:
        for name, (low, high) in INTERVALS.items():
            assert low <= float(r[f"outer_plant.{name}"]) <= high
    settings = json.loads((out / "summary.json").read_text())["settings"]
    assert settings == {"outer_controller.tuning": "gimbal", "outer_plant.parameter_file":
                        str((report.parent / "calibrated.toml").resolve())}


@pytest.mark.slow
def test_every_example_of_docs_sweep_md_runs(fmu_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # the examples' scenario paths are the repository's
    commands = examples(PAGE.read_text(encoding="utf-8"))
    report = write_calibration(tmp_path / "cal")
    cluster_commands = {argv[1]: argv for section, argv in commands if argv[0] == "dask"}
    assert set(cluster_commands) == {"scheduler", "worker"}
    ran = []
    with contextlib.ExitStack() as stack:
        address = None
        for section, argv in commands:
            if argv[0] == "dask":
                continue
            assert argv[:2] == ["gimbal", "sweep"], f"an example this test cannot run: {argv}"
            argv = local_paths(argv, tmp_path)
            if "--scheduler" in argv:
                assert section == "## On a cluster"
                if address is None:
                    address = stack.enter_context(cluster(
                        cluster_commands["scheduler"], cluster_commands["worker"], tmp_path))
                argv = replaced(replaced(argv, "--scheduler", address), "--samples",
                                CLUSTER_SAMPLES)
            out = Path(option(argv, "--out"))
            if out.exists():  # two examples with one --out (by path, then uploaded)
                out = out.with_name(f"{out.name}_{len(ran)}")
                argv = replaced(argv, "--out", str(out))
            code = main(argv[1:])
            assert code in (0, 1), (argv, code)
            ran.append((argv, out))
    laptop = [out for argv, out in ran if "--workers" in argv and "--from-calibration"
              not in argv]
    calibrated = [out for argv, out in ran if "--from-calibration" in argv]
    on_cluster = [(argv, out) for argv, out in ran if "--scheduler" in argv]
    assert len(laptop) == len(calibrated) == 1 and len(on_cluster) == 2
    check_laptop(laptop[0])
    check_calibrated(calibrated[0], report)
    assert {"--upload" in argv for argv, _ in on_cluster} == {True, False}
    for _, out in on_cluster:
        found = rows(out)
        assert len(found) == int(CLUSTER_SAMPLES)
        assert all(r["status"] == "completed" for r in found)
    assert (on_cluster[0][1] / "sweep.csv").read_text() == \
        (on_cluster[1][1] / "sweep.csv").read_text()  # the same rows, by path or uploaded
