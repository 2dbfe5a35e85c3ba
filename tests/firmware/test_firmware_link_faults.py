"""Link faults from outside the firmware: a byte-level fault proxy (tests/firmware/fault_proxy.py)
between the PC's GimbalLink and the posix firmware.

The virtual gimbal's fault list (hardware/faults.py: garbage before a reply, a flipped bit,
a truncated reply, a dropped exchange, a repeated device seq, a stale ack, a reply held
back) put on the firmware's replies by the proxy gives the PC the same session, counter
for counter, as the virtual gimbal injecting the fault itself. The faults of the line on
the way to the device (a SETPOINT dropped, duplicated, a byte of it lost, doubled or
flipped, a pause inside it) and a reply lost or doubled give the same outcome as against
the virtual gimbal behind the same proxy; the firmware answers a repeated request from its
reply cache with the identical frame.

The link's reply timeout is 0.5 s here (the specification's default is 50 ms): each case
depends on the faults alone, not on a shared machine stalling a process for longer than
the timeout.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import pytest

from hardware import protocol as p
from hardware.link import GimbalLink, LinkError
from tests.firmware.fault_proxy import FaultProxy, ProxyFault, decode
from tests.support.firmware_session import posix_firmware, virtual_gimbal

TIMEOUT = 0.5    # s
EXCHANGES = 20
AT = 10          # the exchange the fault hits
WIDE = (-100.0, 100.0)


def session(url: str) -> tuple[str, tuple[int, int, int, int, int]]:
    """The hardware FMU's session over ``url``: handshake, configure (watchdog off), enable,
    EXCHANGES set-points of 0 V, disable. Its outcome (``completed`` or the LinkFailure
    code) and the link's counters (exchanges, bad frames, retransmissions, late replies,
    duplicates)."""
    link = GimbalLink(url, timeout=TIMEOUT)
    link.open()
    try:
        link.handshake()
        link.disable()
        link.configure(p.Configuration(10_000, 0, 3.0, *WIDE, *WIDE))
        link.clear_fault()
        link.enable()
        for _ in range(EXCHANGES):
            link.exchange(0.0, 0.0)
        link.disable()
        outcome = "completed"
    except LinkError as exc:
        outcome = str(exc.reason)
    finally:
        link.close()
    s = link.stats
    return outcome, (s.exchanges, s.bad_frames, s.retransmissions, s.late_replies,
                     s.duplicate_replies)


def virtual_with_fault(tmp_path: Path, key: str, value: str) -> str:
    """A ``virtual://`` URL of an in-process virtual gimbal (wall clock) with ``[faults]``
    ``key = value``."""
    config = tmp_path / f"device_{key}.toml"
    config.write_text(f'[device]\nwatchdog = 0.0\n[faults]\n{key} = {value}\n')
    return f"virtual://{config}"


@pytest.fixture(scope="module")
def devices(firmware_dir, tmp_path_factory):
    """The posix firmware and a virtual gimbal process, both on TCP, for the whole module
    (each serves one PC at a time: the helpers' own sessions are closed)."""
    tmp = tmp_path_factory.mktemp("devices")
    (tmp / "fw").mkdir()
    (tmp / "vg").mkdir()
    with contextlib.ExitStack() as stack:
        firmware, raw = stack.enter_context(posix_firmware(tmp / "fw"))
        raw.close()
        virtual, raw = stack.enter_context(virtual_gimbal(tmp / "vg", "[device]\nwatchdog = 0.0\n"))
        raw.close()
        yield {"firmware": firmware.url, "virtual": virtual.url}


def through(url: str, *faults: ProxyFault) -> tuple[tuple, FaultProxy]:
    with FaultProxy(url, list(faults)) as proxy:
        return session(proxy.url), proxy


VIRTUAL_GIMBAL_FAULTS = [
    ("garbage_before", f"[{AT}]", ProxyFault("garbage_before", AT)),
    ("flip_bit", f"[{AT}]", ProxyFault("flip_bit", AT)),
    ("truncate", f"[{AT}]", ProxyFault("truncate", AT)),
    ("drop", f"[{AT}]", ProxyFault("drop", AT)),
    ("repeat_seq", f"[{AT}]", ProxyFault("repeat_seq", AT)),
    ("stale_ack", f"[{AT}]", ProxyFault("stale_ack", AT)),
    ("delay_reply", f"[[{AT}, {1.5 * TIMEOUT * 1e3}]]",
     ProxyFault("delay_reply", AT, 1.5 * TIMEOUT * 1e3)),
    ("delay_reply", f"[[{AT}, {5 * TIMEOUT * 1e3}]]",
     ProxyFault("delay_reply", AT, 5 * TIMEOUT * 1e3)),
]


@pytest.mark.parametrize(("key", "value", "fault"), VIRTUAL_GIMBAL_FAULTS,
                         ids=[f"{k}={v}" for k, v, _ in VIRTUAL_GIMBAL_FAULTS])
def test_the_virtual_gimbals_faults_through_the_proxy(devices, tmp_path, key, value, fault):
    expected = session(virtual_with_fault(tmp_path, key, value))
    got, proxy = through(devices["firmware"], fault)
    assert proxy.log and proxy.log[0][:2] == (fault.kind, AT)
    assert got == expected
    assert through(devices["virtual"], fault)[0] == expected   # the proxy is the fault


LINE_FAULTS = {
    # the device never sees the request: the retransmission is its first
    "drop_request": ("completed", (EXCHANGES, 0, 1, 1, 0)),
    # the device drops a damaged request (a bad frame of its own); the retransmission is new
    "drop_byte": ("completed", (EXCHANGES, 0, 1, 1, 0)),
    "duplicate_byte": ("completed", (EXCHANGES, 0, 1, 1, 0)),
    "flip_byte": ("completed", (EXCHANGES, 0, 1, 1, 0)),
    # a pause inside a frame shorter than the timeout changes nothing
    "delay_bytes": ("completed", (EXCHANGES, 0, 0, 0, 0)),
    # the retransmission is answered from the reply cache
    "drop_reply": ("completed", (EXCHANGES, 0, 1, 1, 0)),
}


@pytest.mark.parametrize("kind", list(LINE_FAULTS))
def test_line_faults_on_the_way_to_the_device_are_survived(devices, kind):
    fault = ProxyFault(kind, AT, 0.5 * TIMEOUT * 1e3)
    got, proxy = through(devices["firmware"], fault)
    assert got == LINE_FAULTS[kind]
    assert through(devices["virtual"], fault)[0] == got
    if kind == "drop_reply":   # the cached answer is the very frame that was lost
        lost = proxy.log[0][2]
        assert proxy.to_pc.count(lost) == 2


@pytest.mark.parametrize("kind", ["duplicate_request", "duplicate_reply"])
def test_a_doubled_frame_is_answered_from_the_cache_and_judged_as_by_the_virtual_gimbal(
        devices, kind):
    """A line does not double frames, so the PC judges the second, identical TELEMETRY a
    fault (the specification's repeated device seq): the same against both devices. The
    firmware answers a doubled SETPOINT twice with the identical frame (applied once)."""
    got, proxy = through(devices["firmware"], ProxyFault(kind, AT))
    assert got[0] == "repeated"
    assert through(devices["virtual"], ProxyFault(kind, AT))[0] == got
    replies = [f for f in proxy.to_pc if (d := decode(f)) is not None
               and d.type == p.MessageType.TELEMETRY]
    if kind == "duplicate_request":
        assert len(replies) == len(set(replies)) + 1   # one frame twice, all else unique
