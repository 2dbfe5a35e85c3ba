"""The virtual gimbal as the hardware tests meet it: ``gimbal emulate`` in its own process
on a pseudo-terminal (:class:`Emulator`), a scenario against it (:func:`hil`), ``gimbal run
--hardware`` against it (:func:`run_cli`), and what a completed or a safely failed run
must show."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from cli.main import main
from cosim.scenario import load_scenario
from hardware.link_defaults import LOCKSTEP
from orchestration.emulator_process import EmulatorProcess
from orchestration.loop import SOFT_LIMITS
from tests.support.cli import FLARE

START = "[gimbals.inner]\ninitial_position = 4.805\n[gimbals.outer]\ninitial_position = 2.08\n"
# soft limits wide open, so the device treats a gimbal resting on its end stop as the model
# does (the soft-limit gate is a device protection the models do not have)
WIDE = SOFT_LIMITS


class Emulator(EmulatorProcess):
    """`gimbal emulate` in a subprocess with the settings text ``config``; the device log
    (its stderr) goes to a file."""

    def __init__(self, tmp_path: Path, config: str):
        path = tmp_path / "device.toml"
        path.write_text(config)
        super().__init__(path, tmp_path / "device.log")
        self.start()
        assert self.url.startswith("/dev/"), self.url

    @property
    def path(self) -> str:
        return self.url

    def log(self) -> str:
        return self.log_path.read_text()


@contextlib.contextmanager
def emulator(tmp_path: Path, clock: str = "lockstep", extra: str = "", gimbals: str = START):
    device = Emulator(tmp_path, f'[device]\nclock = "{clock}"\nwatchdog = 0.0\n{extra}\n'
                                f'{gimbals}')
    try:
        yield device
    finally:
        device.stop()


def hil(path: str, scenario: Path = FLARE, realtime: bool = False, **extra):
    """The scenario against the device at ``path``; a lockstep one (not ``realtime``) with
    the lockstep reply timeout and watchdog, as ``gimbal run --no-pace`` gives them."""
    lockstep = {} if realtime else LOCKSTEP
    return load_scenario(scenario, hardware=path,
                         hardware_parameters={**WIDE, "realtime": realtime, **lockstep,
                                              **extra})



def run_cli(tmp_path: Path, device: Emulator, *args: str, scenario: Path = FLARE):
    out = tmp_path / "out"
    code = main(["run", str(scenario), "--hardware", device.path, "--no-pace", "--out",
                 str(out), *(f"--set=hardware.{k}={v}" for k, v in WIDE.items()), *args])
    metrics = json.loads((out / "metrics.json").read_text())
    rows = (out / "results.csv").read_text().splitlines()
    return code, metrics, rows


def assert_completed(code: int, metrics: dict) -> None:
    """The run completed, and its exit code says whether its criteria passed (the demo's
    inner criterion, 2.0 mrad, is not met on the rig with the shipped tuning: the
    documented run in tests/hardware/test_approach.py checks it, docs/tuning.md)."""
    assert metrics["status"] == "completed", metrics["error"]
    assert code == (0 if metrics["passed"] else 1), (code, metrics["criteria"])
    assert [c["pass"] for c in metrics["criteria"]
            if c["criterion"].startswith("max_mrms.outer")] == [True]


def assert_failed_safely(code, metrics, rows, device: Emulator, words: str, steps: int = 0):
    assert code == 1
    assert metrics["status"] == "failed"
    assert words in metrics["error"], metrics["error"]
    assert metrics["failed_component"] == "hardware"
    assert len(rows) - 1 >= steps  # the rows recorded before the fault, kept on disk
    log = device.log()
    assert "DISABLE" in log.split(words.split()[0])[-1] or "DISABLE" in log

