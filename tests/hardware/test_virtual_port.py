"""``virtual://`` (hardware/virtual_port.py): the in-process virtual gimbal as a pyserial
port, which GimbalLink opens like any other URL; on a fake clock nothing waits on the wall
clock."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial
from serial.serialutil import PortNotOpenError

from hardware import protocol as p
from hardware import virtual_port
from hardware.device import DeviceConfig, FaultKind, FaultPlan, VirtualGimbal
from hardware.link import GimbalLink, LinkError, LinkFailure
from hardware.virtual_port import FakeClock, registered
from models.sensors import radians_per_count

ROOT = Path(__file__).resolve().parents[2]
MT = p.MessageType
HELLO = p.encode_frame(MT.HELLO, 1, 0, p.HELLO.pack(p.PROTOCOL_VERSION, 7))


def frames(data: bytes) -> list[p.Frame]:
    return [f for f in p.FrameDecoder().feed(data) if isinstance(f, p.Frame)]


def test_serial_for_url_opens_a_registered_device_and_writes_reach_it():
    clock = FakeClock(3.0)
    device = VirtualGimbal(DeviceConfig(clock="lockstep"), now=clock())
    with registered(device, clock, name="rig-a") as url:
        assert url == "virtual://rig-a"
        port = serial.serial_for_url(url, timeout=0)
        assert isinstance(port, virtual_port.Serial) and port.is_open
        assert port.in_waiting == len(port.from_device) > 0  # the power-on EVENT RESET
        port.reset_input_buffer()
        assert port.in_waiting == 0
        assert port.write(HELLO) == len(HELLO) and bytes(port.to_device) == HELLO
        reply = port.read(port.in_waiting)
        assert [(f.type, f.ack) for f in frames(reply)] == [(MT.HELLO_REPLY, 1)]
        assert port.read(10) == b""  # timeout 0: what is there
        port.close()
        with pytest.raises(PortNotOpenError):
            port.read(1)
        assert device.frames_received == 1


def test_the_device_outlives_its_port():
    clock = FakeClock()
    device = VirtualGimbal(DeviceConfig(clock="lockstep"), now=clock())
    with registered(device, clock) as url:
        for _ in range(2):  # a second session finds the gimbal where the first left it
            link = GimbalLink(url, clock=clock)
            link.open()
            try:
                link.handshake()
                link.configure(p.Configuration(10_000, 0, 24.0, -100, 100, -100, 100))
                link.enable()
                link.exchange(1.0, 0.0)
                link.disable()
            finally:
                link.close()
        assert device.exchanges == 2 and device.ticks == 2


def test_a_read_with_a_timeout_advances_the_fake_clock_to_what_is_due():
    clock = FakeClock(10.0)
    device = VirtualGimbal(DeviceConfig(clock="lockstep"), now=clock())
    with registered(device, clock) as url:
        link = GimbalLink(url, clock=clock)
        link.open()
        link.handshake()
        link.configure(p.Configuration(10_000, 50_000, 24.0, -100, 100, -100, 100))
        link.enable()
        link.exchange(0.0, 0.0)
        port = link.serial
        port.timeout = 2.0
        started = time.monotonic()
        data = port.read(100)  # wakes when the watchdog trips, then up to the timeout
        assert [p.EVENT.unpack(f.payload)[1] for f in frames(data)] == [p.Event.WATCHDOG]
        assert clock() == pytest.approx(12.0)
        port.timeout = None  # blocking, but nothing more can come: returns
        assert port.read(1) == b"" and clock() == pytest.approx(12.0)
        assert time.monotonic() - started < 1.0  # no wall-clock waiting
        link.close()


def test_the_link_times_out_on_the_fake_clock():
    clock = FakeClock()
    device = VirtualGimbal(DeviceConfig(clock="lockstep", faults=FaultPlan(
        {FaultKind.DROP: (1,)})), now=clock())
    with registered(device, clock) as url:
        link = GimbalLink(url, timeout=0.05, retries=1, clock=clock)
        link.open()
        link.handshake()
        link.configure(p.Configuration(10_000, 0, 24.0, -100, 100, -100, 100))
        link.enable()
        before = clock()
        with pytest.raises(LinkError) as info:
            link.exchange(1.0, 1.0)
        assert info.value.reason is LinkFailure.TIMEOUT
        assert clock() - before == pytest.approx(2 * 0.05, abs=1e-3)
        link.close()


def test_unknown_name_and_bad_url_are_port_errors(tmp_path):
    link = GimbalLink("virtual://nobody-here")
    with pytest.raises(LinkError, match="no virtual device registered") as info:
        link.open()
    assert info.value.reason is LinkFailure.PORT
    bad = tmp_path / "device.toml"
    bad.write_text("[device]\nperiod = -1\n")
    with pytest.raises(LinkError, match=r"device\.period") as info:
        GimbalLink(f"virtual://{bad}").open()
    assert info.value.reason is LinkFailure.PORT
    with pytest.raises(ValueError, match="taken"):
        with registered(VirtualGimbal(DeviceConfig()), name="twice"):
            virtual_port.register(VirtualGimbal(DeviceConfig()), name="twice")


def test_a_settings_file_url_boots_its_device(tmp_path):
    path = tmp_path / "device.toml"
    path.write_text("[device]\nclock = \"lockstep\"\nfirmware_version = 7\ndevice_id = 42\n")
    link = GimbalLink(f"virtual://{path}")
    link.open()
    try:
        info = link.handshake()
    finally:
        link.close()
    assert (info.firmware, info.device_id) == (7, 42)


def test_the_link_registers_the_scheme_itself():
    """A process that imports only the link opens ``virtual://`` (the default device)."""
    code = ("from hardware.link import GimbalLink\n"
            "link = GimbalLink('virtual://')\nlink.open()\n"
            "print(link.handshake().counts_per_rev)\nlink.close()\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, check=True)
    assert out.stdout.strip() == "131072"


@pytest.mark.slow
def test_the_hardware_fmu_runs_in_process_over_a_settings_file_url(fmu_dir, tmp_path):
    """flare_final_mil through GimbalHardware over ``virtual:///PATH`` (no emulator
    process, the device in lockstep): equal to the model-in-the-loop run whose plants
    quantise like the encoder (as tests/hardware/test_hardware.py's swap equivalence)."""
    import numpy as np

    from cosim.master import run
    from cosim.scenario import load_scenario
    from models.params import load_builtin
    from orchestration.loop import SOFT_LIMITS

    flare = ROOT / "scenarios" / "flare_final_mil.toml"
    counts = int(load_builtin("inner").value("sensors.encoder_counts"))
    quantum = radians_per_count(counts)
    path = tmp_path / "device.toml"
    path.write_text('[device]\nclock = "lockstep"\nwatchdog = 0.0\n[gimbals.inner]\n'
                    'initial_position = 4.805\n[gimbals.outer]\ninitial_position = 2.08\n')
    hil = run(load_scenario(flare, hardware=f"virtual://{path}",
                            hardware_parameters={**SOFT_LIMITS, "realtime": False}))
    mil = run(load_scenario(flare, [f"inner_plant.encoder_counts={counts}",
                                    f"outer_plant.encoder_counts={counts}"]))
    assert hil.completed and mil.completed, hil.error
    for axis in ("inner", "outer"):
        a, b = mil.column(f"{axis}_plant.position"), hil.column(f"hardware.{axis}.position")
        assert np.ptp(a) > 0.1 and np.max(np.abs(a - b)) <= quantum * (1 + 1e-9), axis
