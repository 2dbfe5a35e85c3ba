"""The live view's parts without a browser (monitor/): the shared-memory ring, the address,
the state the page shows against cosim/report.py's figures, a stalled server that must not
block the run, /api/status over a real run, bad input. The pages in a real browser:
tests/monitor/test_monitor_browser.py."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from cli.main import main
from measures.accuracy import moving_rms
from monitor.address import AddressError, listen, parse, warning
from monitor.feed import Monitor
from monitor.ring import Ring
from monitor.state import PACER_COLUMNS, RunState, from_folder, mrms_tail
from tests.support.cli import FLARE, ROOT
from tests.support.scenarios import long_flare


def meta(steps: int = 100, hardware: bool = False) -> dict:
    columns = ["time", "sp.inner", "plant.position"]
    if hardware:
        columns += ["hardware.device_status", "hardware.device_fault"]
    return {"scenario": "unit", "start_time": 0.0, "stop_time": steps * 0.01, "step": 0.01,
            "steps": steps, "columns": columns,
            "gimbals": {"inner": {"setpoint": "sp.inner", "position": "plant.position"}},
            "mrms_window": 50, "hardware": hardware, "paced": False, "criteria": []}


# ---------------------------------------------------------------------------- the ring

def test_ring_hands_on_every_row_in_order_while_the_reader_keeps_up():
    ring = Ring(8, 3)
    got = []
    for n in range(20):
        ring.write(n, [n, 2 * n, 3 * n])
        if n % 3 == 2:
            idx, rows = ring.read()
            got += list(zip(idx.tolist(), rows.tolist(), strict=True))
    idx, rows = ring.read()
    got += list(zip(idx.tolist(), rows.tolist(), strict=True))
    assert [i for i, _ in got] == list(range(20))
    assert all(r == [i, 2 * i, 3 * i] for i, r in got)
    assert ring.dropped == 0


def test_ring_drops_the_oldest_rows_for_a_reader_that_falls_behind():
    ring = Ring(4, 1)
    for n in range(10):
        ring.write(n, [float(n)])
    idx, rows = ring.read()
    assert idx.tolist() == [6, 7, 8, 9] and rows[:, 0].tolist() == [6, 7, 8, 9]
    assert ring.dropped == 6
    assert ring.read()[0].size == 0  # nothing new: nothing again


def test_ring_leaves_out_a_slot_the_writer_is_rewriting():
    """A slot whose header says "being written" (-1) or holds another index is not handed on
    as the row asked for."""
    ring = Ring(4, 2)
    for n in range(3):
        ring.write(n, [n, n])
    ring._slots[1, 0] = -1.0  # the writer is in the middle of row 5 (slot 1)
    idx, _ = ring.read()
    assert idx.tolist() == [0, 2]
    assert ring.dropped == 1


def test_ring_memory_is_shared_with_a_child_process():
    ring = Ring(16, 2)
    for n in range(5):
        ring.write(n, [n, -n])
    code = ("import json, sys; from monitor.ring import Ring; "
            "r = Ring.attach(json.loads(sys.argv[1])); i, rows = r.read(); "
            "print(json.dumps([i.tolist(), rows.tolist()]))")
    out = subprocess.run([sys.executable, "-c", code, json.dumps(ring.spec())], cwd=ROOT,
                         pass_fds=(ring.fd,), capture_output=True, text=True, check=True)
    idx, rows = json.loads(out.stdout)
    assert idx == [0, 1, 2, 3, 4] and rows == [[n, -n] for n in range(5)]


# ---------------------------------------------------------------------------- the address

@pytest.mark.parametrize(("text", "host", "port"), [
    ("8123", "127.0.0.1", 8123), ("0.0.0.0:8123", "0.0.0.0", 8123),
    ("localhost:1", "localhost", 1), ("[::1]:8123", "::1", 8123), ("0", "127.0.0.1", 0)])
def test_address_forms(text, host, port):
    address = parse(text)
    assert (address.host, address.port) == (host, port)


@pytest.mark.parametrize("text", ["", "abc", "8123x", "70000", "host.example:8123", ":-1",
                                  "1.2.3:80"])
def test_malformed_addresses_are_refused_with_what_was_expected(text):
    with pytest.raises(AddressError, match=r"expected \[HOST:\]PORT"):
        parse(text)


def test_only_a_loopback_address_binds_without_a_warning():
    assert warning(parse("8123")) is None and warning(parse("localhost:8123")) is None
    assert "WARNING" in warning(parse("0.0.0.0:8123"))


def test_a_port_in_use_is_refused():
    taken = listen(parse("0"))
    try:
        with pytest.raises(AddressError, match="cannot listen there"):
            listen(parse(str(taken.getsockname()[1])))
    finally:
        taken.close()


# ---------------------------------------------------------------------------- the state

def test_mrms_tail_equals_the_moving_rms_of_the_whole_error():
    rng = np.random.default_rng(0)
    e = rng.normal(0.0, 1e-3, 400)
    whole = moving_rms(e, 50)
    for start in (0, 1, 49, 50, 51, 399):
        np.testing.assert_allclose(mrms_tail(e, start, 50), whole[start:], rtol=1e-12)


def feed_rows(state: RunState, rows: np.ndarray, chunks: int = 7) -> None:
    pacer = np.full((len(rows), len(PACER_COLUMNS)), np.nan)
    full = np.hstack([pacer, rows])
    for part in np.array_split(np.arange(len(rows)), chunks):
        state.add_rows(part, full[part])


def test_live_max_mrms_equals_the_run_report_on_the_same_rows():
    """The max mRMS the page shows while rows arrive in chunks equals cosim/report.py's
    (error of samples 1..N, the (4.3) window)."""
    rng = np.random.default_rng(1)
    steps = 300
    t = np.arange(steps + 1) * 0.01
    sp = np.sin(t)
    pos = sp + rng.normal(0.0, 2e-3, t.size) * (1 + t)
    state = RunState(meta(steps))
    feed_rows(state, np.column_stack([t, sp, pos]))
    expected = float(np.max(moving_rms((sp - pos)[1:], 50)))
    assert state.status()["max_mrms"]["inner"] == pytest.approx(expected, rel=1e-12)
    assert state.status()["time"] == pytest.approx(t[-1])
    assert state.status()["steps_completed"] == steps


def test_device_status_and_fault_changes_are_events():
    steps = 10
    t = np.arange(steps + 1) * 0.01
    status = np.full(t.size, 3.0)    # CONFIGURED | ENABLED
    fault = np.zeros(t.size)
    status[6:] = 0x1 | 0x4 | 0x20    # drives off: FAULT, LIMIT_INNER
    fault[6:] = 1                    # LIMIT_SWITCH
    state = RunState(meta(steps, hardware=True))
    feed_rows(state, np.column_stack([t, t, t, status, fault]), chunks=3)
    events = state.data()["events"]
    assert [(e["name"], e["what"]) for e in events] == [
        ("device status", "+FAULT, +LIMIT_INNER, -ENABLED"), ("device fault", "LIMIT_SWITCH")]
    assert events[0]["time"] == pytest.approx(0.06)
    assert state.status()["device"] == {"status": ["CONFIGURED", "FAULT", "LIMIT_INNER"],
                                        "fault": "LIMIT_SWITCH"}


def test_the_data_endpoint_resumes_from_any_point():
    """A page that reloads asks from 0 and gets everything; one that polls gets what is new."""
    steps = 40
    t = np.arange(steps + 1) * 0.01
    state = RunState(meta(steps))
    feed_rows(state, np.column_stack([t, t, t]))
    first = state.data(0)
    time_col = state.point_columns().index("time")
    assert first["points"][time_col] == pytest.approx(t.tolist())
    later = state.data(30)
    assert later["rows_from"] == 30 and later["points"][time_col] == pytest.approx(t[30:])


# ---------------------------------------------------------------------------- the feed

def get(url: str, timeout: float = 10.0) -> dict:
    with urllib.request.urlopen(url, timeout=timeout) as response:
        return json.loads(response.read())


def test_events_reach_the_page_through_the_documented_entry_point():
    m = Monitor(listen(parse("0")), parse("0"), meta())
    try:
        m.event(0.25, "step.inner", "set point += 0.1 rad")
        m.event(None, "fault", "encoder dropout on the inner gimbal")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            events = get(m.url + "api/data")["events"]
            if len(events) == 2:
                break
            time.sleep(0.05)
        assert events == [{"time": 0.25, "name": "step.inner", "what": "set point += 0.1 rad"},
                          {"time": None, "name": "fault",
                           "what": "encoder dropout on the inner gimbal"}]
    finally:
        m.close()


def test_a_stalled_server_never_blocks_the_run():
    """The server process stopped (SIGSTOP, as a hung server would be): a run's worth of
    rows and more events than the pipe holds go through the hooks without waiting; the
    events beyond the pipe's room are counted lost, the ring keeps the newest rows, and the
    server catches up when it runs again."""
    steps = 20_000
    m = Monitor(listen(parse("0")), parse("0"), meta(steps))
    m.process.send_signal(signal.SIGSTOP)
    done = threading.Event()

    def feed():
        row = np.zeros(3)
        for n in range(steps + 1):
            row[0] = n * 0.01
            m.observe(n, row[0], row)
        for k in range(5_000):
            m.event(k * 0.01, "event", "x" * 100)
        done.set()

    try:
        threading.Thread(target=feed, daemon=True).start()
        # a blocked hook would never finish; 120 s is far beyond the work on a loaded machine
        assert done.wait(120), "a hook blocked on the stalled server"
        assert m.lost > 0  # the pipe's room is less than 5,000 lines of 150 bytes
        m.process.send_signal(signal.SIGCONT)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            status = get(m.url + "api/status")
            if status["steps_completed"] == steps:
                break
            time.sleep(0.1)
        assert status["steps_completed"] == steps
        assert status["dropped_rows"] >= steps + 1 - 1024  # only the ring's newest were kept
    finally:
        m.process.send_signal(signal.SIGCONT)
        m.close()


def test_a_browser_that_stops_reading_holds_up_nothing():
    """A client opens the page's stream and never reads it (a stalled browser): the rows go
    on arriving for everyone else."""
    steps = 10_000
    m = Monitor(listen(parse("0")), parse("0"), meta(steps))
    stalled = socket.create_connection(("127.0.0.1", m.port))
    try:
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.sendall(b"GET /api/stream HTTP/1.0\r\n\r\n")
        row = np.zeros(3)
        for n in range(steps + 1):
            row[0] = n * 0.01
            m.observe(n, row[0], row)
            if n % 1000 == 0:
                time.sleep(0.02)  # the ring's depth: the server keeps up with a slower feed
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            status = get(m.url + "api/status")
            if status["steps_completed"] == steps:
                break
            time.sleep(0.1)
        assert status["steps_completed"] == steps
        assert get(m.url + "api/data?rows=100000")["status"]["steps_completed"] == steps
    finally:
        stalled.close()
        m.close()


def test_the_server_exits_when_the_run_process_dies(tmp_path):
    """The run killed (SIGKILL, no clean-up): its server process ends by itself."""
    code = ("import sys, time; from monitor.address import parse, listen; "
            "from monitor.feed import Monitor; from tests.monitor.test_monitor import meta; "
            "m = Monitor(listen(parse('0')), parse('0'), meta()); "
            "print(m.process.pid, flush=True); time.sleep(600)")
    run = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE,
                           text=True)
    server_pid = int(run.stdout.readline())
    run.kill()
    run.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(server_pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.kill(server_pid, signal.SIGKILL)
    pytest.fail("the server process outlived the run")


def test_the_view_is_read_only():
    m = Monitor(listen(parse("0")), parse("0"), meta())
    try:
        for method in ("POST", "PUT", "DELETE"):
            request = urllib.request.Request(m.url + "api/status", data=b"{}", method=method)
            with pytest.raises(urllib.error.HTTPError) as refused:
                urllib.request.urlopen(request, timeout=10)
            assert refused.value.code == 405
        with pytest.raises(urllib.error.HTTPError) as missing:
            urllib.request.urlopen(m.url + "static/..%2Fserver.py", timeout=10)
        assert missing.value.code == 404
    finally:
        m.close()


def test_a_ctrl_c_before_the_linger_waits_still_stops_the_server(capsys):
    """Ctrl-C lands while the run's end is being sent to the server, before the linger's
    own wait: the end returns (the run is done, its exit code stays its own), says so,
    and the server process is stopped rather than left holding the run's output."""
    from types import SimpleNamespace

    from monitor import live

    m = Monitor(listen(parse("0")), parse("0"), meta())

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    m.finish = interrupted
    t0 = time.monotonic()
    live.end(m, ROOT, SimpleNamespace(completed=True, error=None), linger=600.0)
    assert time.monotonic() - t0 < 60.0  # the linger (600 s) was not served
    assert m.process.poll() is not None
    assert "monitor: stopped" in capsys.readouterr().out


# ---------------------------------------------------------------------------- runs

@pytest.mark.slow
def test_the_monitor_does_not_change_the_run(fmu_dir, tmp_path):
    """The same unpaced run with and without --monitor: identical results.csv, and the
    served final state is metrics.json's."""
    assert main(["run", str(FLARE), "--out", str(tmp_path / "off")]) == 0
    assert main(["run", str(FLARE), "--out", str(tmp_path / "on"), "--monitor", "0",
                 "--linger", "0"]) == 0
    assert (tmp_path / "on" / "results.csv").read_bytes() == \
        (tmp_path / "off" / "results.csv").read_bytes()
    metrics = json.loads((tmp_path / "on" / "metrics.json").read_text())
    assert metrics["gimbal_columns"]["inner"] == {"setpoint": "setpoint.inner",
                                                  "position": "inner_plant.position"}
    state = from_folder(tmp_path / "on")
    assert state.status()["max_mrms"] == metrics["max_mrms"]
    assert state.status()["state"] == "finished"


def start_run(*args: str) -> tuple[subprocess.Popen, str]:
    """``gimbal run ARGS`` in a child process; (process, the page's URL it printed). What
    it prints is read on in a thread into the process's ``said``, for a failure's message."""
    run = subprocess.Popen([sys.executable, "-m", "cli.main", "run", *args], cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    said: list[str] = []
    for line in run.stdout:
        said.append(line)
        if line.startswith("monitor: http"):
            threading.Thread(target=said.extend, args=(run.stdout,), daemon=True).start()
            run.said = said
            return run, line.split()[1]
    run.wait()
    raise AssertionError(f"gimbal run printed no monitor URL (exit code {run.returncode})")


@pytest.mark.realtime
def test_api_status_reports_running_with_a_growing_time_then_metrics(fmu_dir, tmp_path):
    """`gimbal run --pace --monitor`: /api/status says running with a growing time, then
    finished with metrics.json's max mRMS, overruns and state; exit code the run's.
    (--max-overruns: the loaded machine's overruns are not this test's concern.)"""
    out = tmp_path / "out"
    run, url = start_run(str(long_flare(tmp_path, 6.0)), "--pace", "--max-overruns",
                         "100000", "--monitor", "0", "--linger", "30", "--out", str(out))
    try:
        times = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            status = get(url + "api/status")
            if status["state"] == "running" and status["time"] is not None:
                times.append(status["time"])
            if status["state"] == "finished" or len(times) >= 5:
                break
            time.sleep(0.3)
        assert len(times) >= 3 and times == sorted(times) and times[-1] > times[0]
        assert status["scenario"] == "flare_final_mil" and status["stop_time"] == 6.0
        while time.monotonic() < deadline and not (out / "metrics.json").exists():
            time.sleep(0.2)
        while time.monotonic() < deadline:
            status = get(url + "api/status")
            if status["state"] in ("finished", "failed"):
                break
            time.sleep(0.2)
        metrics = json.loads((out / "metrics.json").read_text())
        assert status["state"] == "finished"
        assert status["max_mrms"] == metrics["max_mrms"]
        assert status["overruns"] == metrics["timing"]["overruns"]
        assert status["time"] == pytest.approx(6.0)
        run.send_signal(signal.SIGINT)  # Ctrl-C ends the linger; the code is the run's
        # past the flare's 2.5 s the inner set point rests on the travel's end (5.135 rad)
        # and its criterion may fail: the exit code is the criteria's
        try:
            code = run.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail("gimbal run did not end within 60 s of the Ctrl-C in its linger; it "
                        "printed:\n" + "".join(run.said))
        assert code == (0 if metrics["passed"] else 1), "".join(run.said)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()


# ---------------------------------------------------------------------------- bad input

def refused(capsys, *args: str) -> str:
    assert main(list(args)) == 2
    err = capsys.readouterr().err
    assert err.startswith("gimbal: error: ") and "Traceback" not in err
    return err


def test_a_port_in_use_is_exit_2_before_the_run(capsys, tmp_path):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    try:
        port = taken.getsockname()[1]
        err = refused(capsys, "run", str(FLARE), "--out", str(tmp_path / "o"),
                      "--monitor", str(port))
        assert f"--monitor 127.0.0.1:{port}: cannot listen there" in err
        assert not (tmp_path / "o").exists()  # nothing ran
    finally:
        taken.close()


def test_a_malformed_monitor_address_is_exit_2(capsys, tmp_path):
    err = refused(capsys, "run", str(FLARE), "--out", str(tmp_path / "o"), "--monitor", "x:y")
    assert "expected [HOST:]PORT" in err


@pytest.mark.parametrize(("args", "says"), [
    (["--linger", "3"], "with --monitor"),
    (["--monitor", "0", "--linger", "-1"], "expected seconds >= 0"),
    (["--pace", "--hardware", "/dev/null"], "paced already"),
])
def test_inconsistent_options_are_exit_2(capsys, tmp_path, args, says):
    assert says in refused(capsys, "run", str(FLARE), "--out", str(tmp_path / "o"), *args)


def test_viewing_a_folder_without_results_is_exit_2(capsys, tmp_path):
    (tmp_path / "notes.txt").write_text("nothing to see")
    err = refused(capsys, "view", str(tmp_path), "--port", "0")
    assert f"{tmp_path}: holds none of the results gimbal view shows" in err
    err = refused(capsys, "view", str(tmp_path / "missing"), "--port", "0")
    assert "not a directory" in err


def test_viewing_a_broken_report_is_exit_2(capsys, tmp_path):
    (tmp_path / "report.json").write_text("{not json")
    assert "cannot be read as JSON" in refused(capsys, "view", str(tmp_path), "--port", "0")
