"""``gimbal sweep`` under faults (docs/sweep.md, "Faults"): a worker that dies has its run
retried and counted, on its own files or uploaded ones, and so has a run that raises;
Ctrl-C keeps the finished rows and stops the cluster."""

from __future__ import annotations

import functools
import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import cli.sweep
from cosim.sweep import design, parse_vary
from tests.support.cli import default_sigint
from tests.support.sweep import DEMO, run_sweep, sweep_rows


def _fail_once(marker: str, how: str, task, *args):
    """``task(*args)``, except that the first call of the sweep, whichever worker runs it,
    creates ``marker`` and fails: ``how`` = ``"die"`` kills its worker process,
    ``"raise"`` raises. Deterministic, whatever the timing: the file is created
    atomically, so exactly one attempt fails."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return task(*args)
    if how == "die":
        os._exit(1)
    raise RuntimeError("the first attempt fails")


@pytest.fixture
def fail_once(tmp_path, monkeypatch):
    """Make the first run of the next sweep fail: returns a function of the task name
    (``run_one`` by path, ``run_uploaded`` with --upload) and ``how`` (see
    :func:`_fail_once`) that installs the failure and returns its marker file."""
    import cloudpickle
    import dask
    import distributed  # noqa: F401 - its defaults in dask.config before the set below

    marker = tmp_path / "failed"

    def install(name: str, how: str):
        monkeypatch.setattr(cli.sweep, name, functools.partial(
            _fail_once, str(marker), how, getattr(cli.sweep, name)))
        return marker

    # the workers cannot import this module by name: send _fail_once itself
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        # one run at a time on the one worker (Dask's default, 1.1, hands it the next one
        # as well, which a death would also count as retried)
        with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
            yield install
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@pytest.mark.slow
@pytest.mark.parametrize("task, how, extra", [("run_one", "die", []),
                                              ("run_uploaded", "die", ["--upload"]),
                                              ("run_one", "raise", [])])
def test_a_failed_attempt_is_retried_and_counted(fmu_dir, tmp_path, monkeypatch, fail_once,
                                                 task, how, extra):
    """A worker that dies (its nanny restarts it, the scheduler reschedules the run), or a
    run that raises (Dask's retries)."""
    marker = fail_once(task, how)
    code, failing = run_sweep(tmp_path, "failing", "--workers", "1", *extra)
    assert marker.exists()  # an attempt did fail
    monkeypatch.undo()
    _, clean = run_sweep(tmp_path, "clean", "--workers", "1")
    assert code == 1  # a negative motor.B drawn fails, as in the clean sweep
    # the run was run again (on the restarted worker: uploaded, with the files again)
    assert sweep_rows(failing) == sweep_rows(clean)
    summary = json.loads((failing / "summary.json").read_text())
    assert (summary["runs"], summary["retried"]) == (4, 1)
    assert json.loads((clean / "summary.json").read_text())["retried"] == 0


@pytest.mark.slow
def test_a_run_whose_worker_dies_too_often_is_a_row(fmu_dir, tmp_path, fail_once):
    """Past ``allowed-failures`` (0 here: the first death) the run is Dask's KilledWorker:
    a row with that status, the other runs done."""
    import dask

    fail_once("run_one", "die")
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        code, out = run_sweep(tmp_path, "killed", "--workers", "1")
    assert code == 1
    rows = sweep_rows(out)
    assert [r["run"] for r in rows] == ["0", "1", "2", "3"]
    killed = [r for r in rows if "KilledWorker" in r["status"]]
    assert len(killed) == 1 and killed[0]["passed"] == "false"
    assert killed[0]["status"].startswith("error: KilledWorker")
    good = [r for r in rows if float(r["plant.motor.B"]) >= 0 and r not in killed]
    assert good and all(r["status"] == "completed" for r in good)  # the other good samples


def _read(fd: int, proc: subprocess.Popen, pattern: bytes | None = None) -> bytes:
    """Read the terminal ``fd`` until ``pattern`` (a regular expression) shows, or with no
    pattern until ``proc`` ends (the terminal drained, so that ``proc`` never blocks on a
    full one); fails when ``proc`` ends before the pattern, and after a generous 10 minutes
    (a bound against hanging, not a measure of anything)."""
    seen = b""
    deadline = time.monotonic() + 600
    while pattern is None or not re.search(pattern, seen):
        if proc.poll() is not None:
            assert pattern is None, f"ended before {pattern!r}: {seen.decode()!r}"
            break
        assert time.monotonic() < deadline, f"still waiting: {seen.decode()!r}"
        if select.select([fd], [], [], 1.0)[0]:
            try:
                seen += os.read(fd, 4096)
            except OSError:  # the other side closed: proc has ended
                proc.wait(timeout=600)
    return seen


def _group_gone(pgid: int) -> bool:
    """True once no process of the group ``pgid`` is left (polled for up to a minute)."""
    for _ in range(600):
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


#: the interrupted sweep's runs: a run takes tens of milliseconds, so enough that many are
#: still to run when Ctrl-C comes on a loaded machine
INTERRUPTED_RUNS = 2000


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_rows_and_stops_the_cluster(fmu_dir, tmp_path):
    """Ctrl-C as a terminal sends it: SIGINT to the whole process group (the sweep and its
    workers), once the progress line shows a finished run (stderr is a pseudo-terminal,
    so that the line is shown); :data:`INTERRUPTED_RUNS` runs, so that many are still to
    run."""
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "out"
    terminal, stderr = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli.main", "sweep", DEMO, "--out", str(out), "--vary",
         "plant.motor.J=0.012:0.025", "--samples", str(INTERRUPTED_RUNS), "--seed", "5",
         "--workers", "1"],
        cwd=root, env={**os.environ, "PYTHONPATH": str(root)}, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=stderr, start_new_session=True,
        # as a terminal's foreground job: SIGINT not ignored, also when the tests themselves
        # run as a background job of a shell without job control (which ignores it, and a
        # Python started so never installs its KeyboardInterrupt handler)
        preexec_fn=default_sigint)
    os.close(stderr)
    try:
        _read(terminal, proc, rb" [1-9][0-9]*/%d runs" % INTERRUPTED_RUNS)
        os.killpg(proc.pid, signal.SIGINT)
        _read(terminal, proc)
        stdout = proc.communicate(timeout=600)[0].decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        os.close(terminal)
    assert proc.returncode == 130, stdout
    assert "interrupted: " in stdout and "the cluster is stopped" in stdout
    assert _group_gone(proc.pid)  # no worker left behind
    rows = sweep_rows(out)
    summary = json.loads((out / "summary.json").read_text())
    assert 1 <= len(rows) == summary["runs"] < summary["planned"] == INTERRUPTED_RUNS
    assert summary["interrupted"] is True
    samples = design([parse_vary("plant.motor.J=0.012:0.025")], INTERRUPTED_RUNS, seed=5)
    for r in rows:  # finished runs, each with its own sample
        assert r["status"] == "completed" and r["max_mrms.outer"]
        assert float(r["plant.motor.J"]) == samples[int(r["run"])]["plant.motor.J"]
