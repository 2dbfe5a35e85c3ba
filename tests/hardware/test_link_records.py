"""The link's typed records and its defaults written once (hardware/link.py,
hardware/link_defaults.py): the failure codes stay the strings messages and JSON showed,
and the link, the hardware FMU's parameters and the device settings share the defaults."""

from __future__ import annotations

import inspect
import json

import pytest

from fmus.catalog import hardware_entry
from hardware import link_defaults
from hardware.device_config import DeviceConfig
from hardware.faults import FAULT_KEYS, FaultKind, FaultPlan
from hardware.link import GimbalLink, LinkError, LinkFailure

CODES = ("timeout", "crc", "stale", "repeated", "gap", "fault", "reset", "disabled", "port",
         "protocol")


def test_link_failures_are_the_documented_codes():
    assert [f.value for f in LinkFailure] == list(CODES)
    error = LinkError(LinkFailure.TIMEOUT, "no reply")
    assert error.reason is LinkFailure.TIMEOUT and error.reason == "timeout"
    assert f"{error.reason}" == "timeout" and json.dumps({"reason": error.reason}) == \
        '{"reason": "timeout"}'
    assert str(error) == "no reply"


def test_the_link_uses_the_shared_defaults():
    defaults = {name: p.default for name, p in
                inspect.signature(GimbalLink).parameters.items() if name not in ("port", "clock")}
    assert defaults == {"baudrate": link_defaults.BAUDRATE, "timeout": link_defaults.TIMEOUT,
                        "retries": link_defaults.RETRIES,
                        "max_bad_frames": link_defaults.MAX_BAD_FRAMES}


def test_the_hardware_fmu_and_the_device_use_the_shared_defaults():
    starts = {v.name: v.start for v in hardware_entry().spec.variables}
    for name in ("baudrate", "period", "watchdog", "timeout", "retries", "max_bad_frames"):
        assert starts[name] == getattr(link_defaults, name.upper()), name
    device = DeviceConfig()
    assert (device.period, device.watchdog) == (link_defaults.PERIOD, link_defaults.WATCHDOG)


def test_fault_plan_is_looked_up_by_kind():
    plan = FaultPlan({FaultKind.DROP: (2, 5)}, reset_at=3)
    assert plan.at(FaultKind.DROP, 5) and not plan.at(FaultKind.DROP, 3)
    assert not plan.at(FaultKind.TRUNCATE, 2) and plan.of(FaultKind.TRUNCATE) == ()
    assert set(FAULT_KEYS) == {k.value for k in FaultKind} | {"reset_at"}


@pytest.mark.parametrize("kind", list(FaultKind))
def test_every_fault_kind_is_a_settings_key(kind):
    assert FaultKind(kind.value) is kind and kind.value in FAULT_KEYS
