"""Late and duplicate replies (docs/protocol.md), the overrun budget under a CPU hog, and
Ctrl-C / SIGTERM during a hardware run (docs/hardware.md).

The link-level tests drive :class:`hardware.link.GimbalLink` against an in-process
:class:`hardware.device.VirtualGimbal` on a fake clock (exact and fast); the end-to-end tests
run ``gimbal emulate`` and ``gimbal run --hardware`` as on the rig.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hardware import protocol as p
from hardware.device import VirtualGimbal
from hardware.device_config import DeviceConfig, DeviceConfigError, parse_device_config
from hardware.faults import FaultKind, FaultPlan
from hardware.link import GimbalLink, LinkError, LinkFailure
from hardware.link_defaults import RETRIES, TIMEOUT
from hardware.realtime import (
    OVERRUN_JITTER_PERIODS,
    OVERRUN_PERIODS,
    OVERRUN_SHARE,
    Pacer,
    PacingError,
)
from tests.support.cli import FLARE, ROOT, default_sigint
from tests.support.cpu_hog import (
    MachineState,
    assert_kept_real_time_or_stopped_safely,
    one_core_busy,
)
from tests.support.emulator import (
    WIDE,
    assert_completed,
    assert_failed_safely,
    emulator,
    run_cli,
)

WIRE = 1e-5  # s of fake time each read of the simulated port costs
LATE = 5     # the exchange whose reply is held back
OPEN = (-100.0, 100.0)  # soft limits that never act


# -- an in-process device behind a fake clock ----------------------------------------------

class FakeClock:
    """Seconds that pass only when the link sleeps or reads."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += max(seconds, 1e-7)


class SimulatedPort:
    """What GimbalLink needs of a pyserial port, wired to a VirtualGimbal on a fake clock.

    ``stalls``: (start, end) windows of fake time (s) in which the device reads nothing
    (its process not scheduled): what the PC sends then is handled at the window's end,
    in order, as a busy machine does."""

    def __init__(self, device: VirtualGimbal, clock: FakeClock, stalls=()):
        self.device, self.clock, self.stalls = device, clock, list(stalls)
        self.rx = bytearray()
        self.unread = bytearray()  # sent by the PC while the device is stalled

    def _stalled(self) -> bool:
        return any(a <= self.clock.now < b for a, b in self.stalls)

    def _pump(self) -> None:
        now = self.clock.now
        if self.unread and not self._stalled():
            self.rx += self.device.receive(bytes(self.unread), now)
            self.unread.clear()
        self.rx += self.device.advance(now)

    def write(self, data: bytes) -> int:
        self.unread += data
        self._pump()
        return len(data)

    @property
    def in_waiting(self) -> int:
        self._pump()
        return len(self.rx)

    def read(self, size: int = 1) -> bytes:
        self.clock.now += WIRE
        self._pump()
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    def inject(self, frame: bytes) -> None:
        """A frame of our own, as if the device had sent it."""
        self.rx += frame

    def close(self) -> None:
        pass


def session(faults: FaultPlan | None = None, stalls=()
            ) -> tuple[GimbalLink, VirtualGimbal, SimulatedPort]:
    """A configured, enabled session with the default timeout and retransmissions."""
    clock = FakeClock()
    device = VirtualGimbal(DeviceConfig(clock="lockstep", watchdog=0.0,
                                        faults=faults or FaultPlan()), 0.0)
    link = GimbalLink("simulated")
    link.clock, link.sleep = clock, clock.sleep
    port = SimulatedPort(device, clock, stalls)
    link.serial = port
    link.handshake()
    link.disable()
    link.configure(p.Configuration(10_000, 0, 24.0, *OPEN, *OPEN))
    link.clear_fault()
    link.enable()
    return link, device, port


def delayed(factor: float) -> FaultPlan:
    return FaultPlan(delays=((LATE, factor * TIMEOUT * 1e3),))


def exchanges(link: GimbalLink, n: int) -> None:
    for _ in range(n):
        link.exchange(0.1, -0.1)


@pytest.mark.parametrize("factor", [1.2, 2.0])
def test_a_late_reply_is_used_and_its_duplicate_discarded(factor):
    """1.2x and 2x the timeout: the PC retransmits; the held reply comes (at 2x just as the
    retransmission's wait ends: a read of the port costs wire time, so the PC reads it
    before giving up), then the device's answer to the retransmission, the identical frame,
    which is discarded and counted. The device seq is never taken from the duplicate."""
    link, device, _ = session(delayed(factor))
    exchanges(link, 10)
    assert link.stats.exchanges == 10 == device.exchanges
    assert link.stats.retransmissions == 1 == device.retransmissions
    assert link.stats.late_replies == 1
    assert link.stats.duplicate_replies == 1
    assert link.device_seq == (device._seq - 1) & 0xFFFF  # the last frame the device sent


def test_a_reply_later_than_every_retransmission_is_a_timeout_drives_off():
    """5x the timeout exceeds timeout * (retries + 1): a timeout; DISABLE reaches the
    device at once (its ACK waits behind the held reply) and the drives are off."""
    assert 5 * TIMEOUT > TIMEOUT * (RETRIES + 1)
    link, device, _ = session(delayed(5.0))
    exchanges(link, LATE - 1)
    with pytest.raises(LinkError) as failure:
        link.exchange(0.1, -0.1)
    assert failure.value.reason is LinkFailure.TIMEOUT
    link.disable(best_effort=True)
    assert not device.enabled
    assert all(g.setpoint == 0.0 for g in device.gimbals.values())


def test_a_stalled_device_answers_original_and_retransmission_in_order():
    """The failure of the issue: the device process is not scheduled for 70 ms, so it
    handles the SETPOINT and its retransmission together and answers both, the original
    first. The PC uses the first (late) and discards the second."""
    link, _, port = session()
    exchanges(link, 3)
    t = port.clock.now
    port.stalls.append((t, t + 0.07))
    exchanges(link, 5)
    assert (link.stats.late_replies, link.stats.duplicate_replies) == (1, 1)
    assert link.stats.exchanges == 8


def test_a_command_answered_twice_is_survived():
    """A stalled device also carries a retransmitted command out twice; its second ACK
    has the next device seq (not a resent frame): discarded, counted, the device seq
    follows it, and the session goes on."""
    clock = FakeClock()
    device = VirtualGimbal(DeviceConfig(clock="lockstep", watchdog=0.0), 0.0)
    link = GimbalLink("simulated")
    link.clock, link.sleep = clock, clock.sleep
    link.serial = port = SimulatedPort(device, clock, [(0.0, 0.07)])
    link.handshake()  # the HELLO is sent twice, both answered
    link.disable()
    link.configure(p.Configuration(10_000, 0, 24.0, *OPEN, *OPEN))
    link.clear_fault()
    link.enable()
    exchanges(link, 3)
    assert (link.stats.late_replies, link.stats.duplicate_replies) == (1, 1)
    assert port.device.frames_received == 9


@pytest.mark.parametrize(("fault", "reason", "words"), [
    ("stale_ack", LinkFailure.STALE, "acknowledges seq"),
    ("repeat_seq", LinkFailure.REPEATED, "repeated sequence number"),
])
def test_genuine_sequence_faults_stay_faults_next_to_a_late_reply(fault, reason, words):
    """A reply to an older request with a new device seq (stale_ack), the previous device
    seq on a new exchange (repeat_seq): still faults, after a late reply was survived."""
    plan = FaultPlan({FaultKind(fault): (LATE + 3,)}, delays=delayed(1.2).delays)
    link, _, _ = session(plan)
    exchanges(link, LATE + 2)
    with pytest.raises(LinkError) as failure:
        link.exchange(0.1, -0.1)
    assert failure.value.reason is reason and words in str(failure.value)


def test_an_old_reply_not_explained_by_a_retransmission_is_a_fault():
    """A frame acknowledging the retransmitted request but with another device seq (going
    back further than a resent frame) is not a duplicate: the sequence went back."""
    link, _, port = session(delayed(1.2))
    exchanges(link, LATE + 1)
    answered = next(iter(link._answered))
    old = (link.device_seq - 3) & 0xFFFF
    port.inject(p.encode_frame(p.MessageType.TELEMETRY, old, answered,
                               link.last_telemetry.pack()))
    with pytest.raises(LinkError) as failure:
        link.exchange(0.1, -0.1)
    assert failure.value.reason is LinkFailure.STALE and "went back" in str(failure.value)


def test_delay_reply_settings():
    config = parse_device_config("[faults]\ndelay_reply = [[40, 60.0], [41, 100]]\n", "t")
    assert config.faults.delay(40) == pytest.approx(0.06)
    assert config.faults.delay(41) == pytest.approx(0.1)
    assert config.faults.delay(42) == 0.0
    assert config.faults.of(FaultKind.DELAY_REPLY) == (40, 41)
    for bad in ("[40, 60.0]", "[[0, 60.0]]", "[[40, -1.0]]", "[[40]]", '"soon"'):
        with pytest.raises(DeviceConfigError, match=r"faults\.delay_reply"):
            parse_device_config(f"[faults]\ndelay_reply = {bad}\n", "t")


def test_a_held_reply_keeps_the_order_of_the_wire():
    """The held reply leaves at its release time (next_deadline tells when), and what the
    device sends meanwhile follows it."""
    link, device, port = session(delayed(1.2))
    exchanges(link, LATE - 1)
    now = port.clock.now
    out = device.receive(p.encode_frame(p.MessageType.SETPOINT, link._next_seq(), 0,
                                        p.SETPOINT.pack(0.0, 0.0)), now)
    assert out == b"" and device.next_deadline() == pytest.approx(now + 0.06)
    again = device.receive(p.encode_frame(p.MessageType.SETPOINT, link.seq, 0,
                                          p.SETPOINT.pack(0.0, 0.0)), now + 0.05)
    assert again == b""  # the answer to the retransmission waits behind the held reply
    assert device.advance(now + 0.059) == b""
    released = list(p.FrameDecoder().feed(device.advance(now + 0.06)))
    assert len(released) == 2 and released[0] == released[1]
    assert device.next_deadline() is None


# -- end to end: gimbal emulate and gimbal run --hardware ------------------------------------

def link_counts(out: str) -> list[int]:
    """The hardware FMU's 'link:' line: exchanges, corrupted frames, retransmissions, late
    replies used, duplicates discarded."""
    line = next(line for line in out.splitlines() if "link:" in line)
    return [int(w) for w in line.replace(",", "").split() if w.isdigit()]


# a 0.2 s timeout, 4x the default: the same ratios with more room for a loaded machine to
# send the retransmission before the held reply comes (1.2x: 40 ms); the device watchdog
# above the longest hold
SLOW = ("--set", "hardware.timeout=0.2", "--set", "hardware.watchdog=2.0")


@pytest.mark.realtime
def test_end_to_end_a_late_reply_completes_the_run(fmu_dir, tmp_path, capsys):
    with emulator(tmp_path, extra="[faults]\ndelay_reply = [[40, 240.0]]") as device:
        code, metrics, rows = run_cli(tmp_path, device, *SLOW)
    assert_completed(code, metrics)
    assert len(rows) == 252
    counted = link_counts(capsys.readouterr().out)
    assert counted[2] >= 1 and counted[3] >= 1 and counted[4] >= 1, counted
    # every retransmission is answered twice: one answer used, the other discarded
    assert counted[2] == counted[3] == counted[4], counted
    assert "exchange 40 reply held back 240 ms" in device.log()


@pytest.mark.realtime
def test_end_to_end_a_reply_too_late_stops_the_run_safely(fmu_dir, tmp_path):
    with emulator(tmp_path, extra="[faults]\ndelay_reply = [[40, 1000.0]]") as device:
        code, metrics, rows = run_cli(tmp_path, device, *SLOW)
    assert_failed_safely(code, metrics, rows, device, "no reply to SETPOINT", 39)


# -- the overrun budget --------------------------------------------------------------------

class StepClock:
    """A clock for the Pacer: each step takes ``durations[n]`` s."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def paced(durations: list[float], max_overruns: int | None = None) -> Pacer:
    clock = StepClock()
    pacer = Pacer(0.01, max_overruns, clock=clock, sleep=clock.sleep)
    pacer.start(len(durations))
    for n, duration in enumerate(durations):
        clock.now = max(clock.now, pacer.deadline(n))  # wait() without spinning
        pacer.wait(n)
        clock.now += duration
        pacer.done(n)
    return pacer


def test_the_overrun_budget():
    """Jitter (overruns of less than the jitter) is counted, not budgeted; up to the
    budget's share of the steps may be later; one more may not, nor one step late by the
    tolerated lateness."""
    steps, period = 200, 0.01
    allowed = int(OVERRUN_SHARE * steps)
    jitter = OVERRUN_JITTER_PERIODS * period
    # each long step is followed by one short enough to catch up
    alternating = [period + 0.5 * jitter, period - jitter] * (steps // 2)
    summary = paced(alternating).summary()
    assert summary["overruns"] == steps // 2 and summary["late_overruns"] == 0
    assert summary["overrun_steps"][:3] == [0, 2, 4] and len(summary["overrun_steps"]) == 20
    assert summary["overrun_worst_s"] == pytest.approx(0.5 * jitter)
    assert summary["max_overruns"] == allowed
    assert summary["overrun_budget"] == {"share": OVERRUN_SHARE, "jitter_s": jitter,
                                         "max_lateness_s": OVERRUN_PERIODS * period}
    late = [period + 1.2 * jitter, period - 1.5 * jitter]
    summary = paced(late * allowed + [0.005] * (steps - 2 * allowed)).summary()
    assert summary["late_overruns"] == summary["overruns"] == allowed
    with pytest.raises(PacingError, match=f"the budget allows {allowed}"):
        paced(late * (allowed + 1) + [0.005] * (steps - 2 * allowed - 2))
    with pytest.raises(PacingError, match="ms late"):
        paced([0.005] * 10 + [period * (1 + OVERRUN_PERIODS) + 0.001] + [0.005] * 189)


def test_max_overruns_makes_a_strict_run():
    with pytest.raises(PacingError, match="1 overruns; 0 allowed"):
        paced([0.005] * 10 + [0.011] + [0.005] * 10, max_overruns=0)
    pacer = paced([0.005] * 10 + [0.5] + [0.005] * 10, max_overruns=1000)  # however late
    assert pacer.summary()["overrun_budget"] == "strict"
    assert pacer.summary()["overrun_worst_s"] == pytest.approx(0.49)


# -- under load, and interrupted -------------------------------------------------------------

def gimbal(*args: str, **kwargs) -> subprocess.Popen:
    """``gimbal ARGS`` in a child process with Ctrl-C's default disposition (a child
    inherits an ignored SIGINT from a runner that ignores it)."""
    return subprocess.Popen([sys.executable, "-m", "cli.main", *args], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            preexec_fn=default_sigint,
                            **kwargs)


START_ARGS = ("--initial-position", "inner=4.805", "--initial-position", "outer=2.08")


@contextlib.contextmanager
def realtime_emulator(tmp_path: Path):
    """``gimbal emulate`` with its default settings (realtime clock, default watchdog),
    the gimbals resting at the scenario's start (the approach move is another change)."""
    from orchestration.emulator_process import EmulatorProcess

    config = tmp_path / "device.toml"
    config.write_text("")
    with EmulatorProcess(config, tmp_path / "device.log", START_ARGS) as device:
        yield device


@pytest.mark.realtime
def test_the_documented_run_completes_with_one_core_kept_busy(fmu_dir, tmp_path):
    """`gimbal emulate` and `gimbal run scenarios/flare_final_mil.toml --hardware` with the
    default overrun budget, while another process spins: it completes within the budget
    and metrics.json says how many steps overran, the worst lateness and which. Default
    link and watchdog settings: make test runs the real-time tests alone, so the hog is
    the load."""
    out = tmp_path / "out"
    with one_core_busy(), realtime_emulator(tmp_path) as device:
        machine = MachineState.now()
        run = gimbal("run", str(FLARE), "--hardware", device.url, "--out", str(out),
                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        # 2.5 s of scenario; the rest is start-up on a loaded machine: generous
        output = run.communicate(timeout=300)[0]
    metrics = json.loads((out / "metrics.json").read_text())
    if not assert_kept_real_time_or_stopped_safely(metrics, machine, output):
        return  # loaded beyond the hog: stopped safely, as it must (see tests/support/cpu_hog.py)
    timing = metrics["timing"]
    assert timing["steps"] == 250
    assert timing["late_overruns"] <= timing["max_overruns"] == int(OVERRUN_SHARE * 250)
    assert timing["late_overruns"] <= timing["overruns"]
    assert len(timing["overrun_steps"]) == min(timing["overruns"], 20)
    assert 0.0 <= timing["overrun_worst_s"] < OVERRUN_PERIODS * 0.01
    assert "link:" in output


@pytest.mark.realtime
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_hardware_run_disables_the_drives_and_keeps_the_rows(
        fmu_dir, tmp_path, signum):
    """Ctrl-C or SIGTERM mid-run: the drives are disabled (the FMU's terminate, before the
    files are written), results.csv has the rows so far, metrics.json says interrupted,
    exit code 130."""
    out = tmp_path / "out"
    long_flare = tmp_path / "long.toml"
    # the demo's tuning files are paths relative to scenarios/: absolute in the copy
    long_flare.write_text(FLARE.read_text().replace("stop_time = 2.5", "stop_time = 60.0")
                          .replace('"../controllers/', f'"{FLARE.parent.parent}/controllers/'))
    with realtime_emulator(tmp_path) as device:
        run = gimbal("run", str(long_flare), "--hardware", device.url, "--out", str(out),
                     "--max-overruns", "100000", "--set", "hardware.watchdog=1.0",
                     "--set", "hardware.timeout=0.5",
                     *(f"--set=hardware.{k}={v}" for k, v in WIDE.items()),
                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 120  # start-up on a loaded machine
            while "ENABLE OK" not in device.log_path.read_text() and \
                    time.monotonic() < deadline and run.poll() is None:
                time.sleep(0.05)
            time.sleep(1.0)  # mid-run: the scenario lasts 60 s
            assert run.poll() is None, run.communicate()[0]
            run.send_signal(signum)
            output = run.communicate(timeout=60)[0]
        finally:
            if run.poll() is None:
                run.kill()
                run.wait(10)
        log = device.log_path.read_text()
    assert run.returncode == 130, output
    assert "Traceback" not in output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["failed_component"] is None
    cause = "Ctrl-C" if signum == signal.SIGINT else "SIGTERM"
    assert cause in metrics["error"]
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) - 1 == metrics["steps_completed"] + 1 > 10
    # DISABLE once before ENABLE (initialisation) and once more by terminate
    assert log.split("ENABLE OK")[-1].count("DISABLE") >= 1, log
    assert "drives disabled" in output
