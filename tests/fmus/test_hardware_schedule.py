"""The hardware FMU's real-time schedule (fmus/hardware.py ``advance``): the SETPOINT goes
``send_offset`` after the step's scheduled start and the SAMPLE ``sample_lead`` before its
end, both on the rig's absolute schedule, so that a step the host starts late (within the
offset) still hands the device its voltage a period after the last one.

Bound: ``time.sleep`` on Linux wakes within about 0.1 ms on a free core; the tests allow
0.5 ms (the real-time phase of make test runs alone)."""

from __future__ import annotations

import re
import time
from types import SimpleNamespace

import pytest

from fmus.hardware import HardwareSlave
from hardware.link_defaults import ANCHOR_SLACK, PERIOD, SAMPLE_LEAD

TOLERANCE = 0.5e-3  # s
#: the offset these tests set (s): well above the tolerance (the default is 0.5 ms)
SEND_OFFSET = 2e-3


def _telemetry(now: float) -> SimpleNamespace:
    """A reply's device time: the device clock here is the PC's (µs, wrapping as a u32)."""
    return SimpleNamespace(device_time_us=round(now * 1e6) & 0xFFFFFFFF)


class RecordingLink:
    """Stands in for hardware.link.GimbalLink: records when each exchange is made."""

    def __init__(self):
        self.setpoints: list[float] = []
        self.samples: list[float] = []

    def exchange(self, inner: float, outer: float):
        self.setpoints.append(time.perf_counter())
        return _telemetry(self.setpoints[-1])

    def sample(self):
        self.samples.append(time.perf_counter())
        return _telemetry(self.samples[-1])

    def disable(self, best_effort: bool = False):
        pass


def stepped(starts_late: list[float], **values) -> RecordingLink:
    """Step a hardware FMU's ``advance`` as a paced host would, step k starting
    ``starts_late[k]`` seconds after its scheduled time; the link's record."""
    link = RecordingLink()
    slave = SimpleNamespace(values={"period": PERIOD, "realtime": True,
                                    "sample_lead": SAMPLE_LEAD, "send_offset": SEND_OFFSET,
                                    "link_dropout": False, "inner.voltage": 0.0,
                                    "outer.voltage": 0.0, **values},
                            _anchor=None, _dropout=None, _device_clock=None, link=link,
                            telemetry=None)
    origin = time.perf_counter() + 0.005
    for k, late in enumerate(starts_late):
        scheduled = origin + k * PERIOD + late
        while time.perf_counter() < scheduled:
            pass
        HardwareSlave.advance(slave, k * PERIOD, PERIOD)
    return link


@pytest.mark.realtime
def test_a_step_started_late_within_the_offset_sends_its_setpoint_on_schedule():
    late = [0.0, 0.0, 0.6 * SEND_OFFSET, 0.0, 0.9 * SEND_OFFSET, 0.0]
    link = stepped(late)
    first = link.setpoints[0]
    for k, sent in enumerate(link.setpoints):
        assert sent - first == pytest.approx(k * PERIOD, abs=TOLERANCE), k
    for k, sampled in enumerate(link.samples):
        assert sampled - first == pytest.approx((k + 1) * PERIOD - SAMPLE_LEAD - SEND_OFFSET,
                                                abs=TOLERANCE), k


@pytest.mark.realtime
def test_a_step_later_than_the_offset_sends_at_once_and_the_schedule_stays():
    link = stepped([0.0, 2.0 * SEND_OFFSET, 0.0])
    first = link.setpoints[0]
    assert link.setpoints[1] - first == pytest.approx(PERIOD + SEND_OFFSET, abs=TOLERANCE)
    assert link.setpoints[2] - first == pytest.approx(2 * PERIOD, abs=TOLERANCE)


@pytest.mark.realtime
def test_a_first_step_held_up_beyond_the_slack_moves_the_schedule():
    """A first step that starts late by more than ANCHOR_SLACK (one-off costs) does not
    keep every later exchange late: the next on-time step moves the schedule."""
    link = stepped([3.0 * ANCHOR_SLACK, 0.0, 0.0])
    first = link.setpoints[0]
    assert link.setpoints[1] - first == pytest.approx(PERIOD - 3.0 * ANCHOR_SLACK,
                                                      abs=TOLERANCE)
    assert link.setpoints[2] - link.setpoints[1] == pytest.approx(PERIOD, abs=TOLERANCE)


def test_an_offset_that_leaves_no_room_for_the_sample_is_refused_before_connecting():
    """In initialisation, before the port is opened (the slave has no port to open)."""
    slave = SimpleNamespace(values={"period": PERIOD, "realtime": True,
                                    "sample_lead": SAMPLE_LEAD, "send_offset": 0.007},
                            SPEC=SimpleNamespace(name="GimbalHardware"))
    with pytest.raises(RuntimeError, match=re.escape(
            "GimbalHardware: send_offset 0.007 s: expected >= 0 and below period - "
            "sample_lead (0.006 s) (nothing was moved)")):
        HardwareSlave.create(slave)
