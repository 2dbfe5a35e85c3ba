"""End to end: ``gimbal run scenarios/flare_final_mil.toml --hardware URL`` (the operator
view, the move to the start, the default overrun budget) against the firmware's posix build
and its emulated boards mps2-an385 and netduinoplus2, each started as ``gimbal emulate
--firmware PORT`` starts it, twice in a row from where the gimbals rest: after power-up
mid-travel, then where the first run left them.

Each run completes, its exit code is its criteria's, its outer gimbal passes its criterion
within 0.3 mrad of the model-in-the-loop run's max mRMS, and its metrics.json has the same
fields (the link's round trip, the step timing, the approach) as a run against the virtual
gimbal. The inner gimbal's criterion (2 mrad) is reported, not required: the emulated
boards move the first voltage boundaries by up to about 2 ms and stall now and then (tens
of overruns in a run), beyond the rig timings the shipped tuning holds (the second command
up to 1 ms late, every one up to 1 ms: docs/tuning.md); against mps2-an385 11 of 12 runs
by hand met it (docs/performance.md).

Bound: a run must complete when a core was free for it and the hypervisor took no CPU
time from the machine meanwhile (tests/support/cpu_hog.py); otherwise it may have stopped safely
instead. A shared 2-core machine may stall a process for tens of milliseconds, so the link's
reply timeout and the device watchdog are generous here (0.2 s and 0.5 s, as in
tests/hardware/test_hardware.py's real-time run; the defaults' failure paths are the fault tests').
The posix build's runs keep the default overrun budget (hardware/realtime.py; the
emulated boards' runs count their overruns instead, ``EMULATED``) because the device
processes are favoured as a rig's own microprocessor would be (niceness -20 for the posix
build, as for the virtual gimbal; QEMU at the lowest real-time priority, since its UART
hands each byte between two of its threads) and the run asks for niceness -20; a SETPOINT
and SAMPLE step takes a few ms of its 10 ms (docs/performance.md, "The gimbal firmware").
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli.main import main
from firmware.ports import RUNNABLE
from orchestration.emulator_process import EmulatorProcess
from orchestration.firmware_process import FirmwareProcess
from tests.support.cpu_hog import MachineState, assert_kept_real_time_or_stopped_safely

ROOT = Path(__file__).resolve().parents[2]
FLARE = ROOT / "scenarios" / "flare_final_mil.toml"
TOLERANCE = 0.3e-3  # rad: the outer max mRMS against model-in-the-loop (issue 20)
GENEROUS = ("--set", "hardware.watchdog=0.5", "--set", "hardware.timeout=0.2")
#: the emulated boards: QEMU's UART models take 3-5 ms per round trip (docs/performance.md),
#: which leaves under 1 ms of the period, and QEMU's threads compete with the run's for the
#: 2 cores (QEMU has been seen to answer nothing for 0.4 s on a quiet machine): their runs
#: count the overruns without stopping on them and wait up to 1 s for a reply, so that what
#: is judged is the firmware, not QEMU's timing (the posix build keeps the defaults'
#: overrun budget)
EMULATED = ("--max-overruns", "100000", "--set", "hardware.watchdog=2.0",
            "--set", "hardware.timeout=1.0")


def run_flare(out: Path, hardware: str | None = None, *extra: str) -> tuple[int, dict]:
    args = ["run", str(FLARE), "--out", str(out), *extra]
    if hardware is not None:
        args += ["--hardware", hardware]
    code = main(args)
    return code, json.loads((out / "metrics.json").read_text())


def key_paths(value, prefix: str = "") -> set[str]:
    """Every key of a metrics.json, as dotted paths (lists not entered)."""
    if not isinstance(value, dict):
        return set()
    out = set()
    for key, item in value.items():
        path = f"{prefix}{key}"
        out.add(path)
        out |= key_paths(item, path + ".")
    return out


@pytest.fixture(scope="module")
def references(fmu_dir, tmp_path_factory) -> dict:
    """The model-in-the-loop run, and the fields of a paced run against a plain virtual
    gimbal (its values do not matter here, so it may have stopped on an overrun)."""
    tmp = tmp_path_factory.mktemp("references")
    code, mil = run_flare(tmp / "mil")
    assert code == 0, mil["criteria"]
    (tmp / "device.toml").write_text("")
    with EmulatorProcess(tmp / "device.toml", tmp / "device.log") as device:
        _, virtual = run_flare(tmp / "virtual", device.url, *GENEROUS)
    assert virtual["steps_completed"] > 0, (virtual["status"], virtual["error"])
    return {"mil": mil, "virtual": virtual}


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("port", RUNNABLE)
def test_the_flare_scenario_against_the_firmware_twice(firmware_dir, references, tmp_path,
                                                       port):
    mil = references["mil"]["max_mrms"]["outer"]
    budget = "timing.overrun_budget"  # a dict of the budget, or "strict" (EMULATED)
    fields = {f for f in key_paths(references["virtual"]) if not f.startswith(budget + ".")}
    settings = GENEROUS if port == "posix" else EMULATED
    with (tmp_path / "firmware.log").open("w") as log, FirmwareProcess(port, log=log) as device:
        for k in (1, 2):
            machine = MachineState.now()
            code, m = run_flare(tmp_path / f"run{k}", device.url, *settings)
            if not assert_kept_real_time_or_stopped_safely(m, machine, str((k, m["error"]))):
                return  # the machine did not give the run its core: stopped safely
            assert m["error"] is None, (k, m["error"])
            assert code == (0 if m["passed"] else 1), (k, code, m["criteria"])
            judged = {c["gimbal"]: c["pass"] for c in m["criteria"]}
            assert set(judged) == {"inner", "outer"} and judged["outer"], m["criteria"]
            assert abs(m["max_mrms"]["outer"] - mil) <= TOLERANCE, (k, m["max_mrms"], mil)
            assert {f for f in key_paths(m) if not f.startswith(budget + ".")} == fields
            assert m["timing"]["round_trip"]["p99_s"] is not None
