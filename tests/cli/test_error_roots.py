"""One exception root per package, and the command line's mapping of an uncaught project
error to one line and exit 2 (bad input) or 1 (a failure), never a traceback."""

from __future__ import annotations

import ast
import builtins
from pathlib import Path

import pytest

import cli.analyze
from cli.main import EXIT_FAILED, EXIT_USAGE, exit_code_of, main
from cosim.errors import ScenarioError, StepFailedError
from fmus.build import BuildError
from hardware.approach import ApproachError
from hardware.device_config import DeviceConfigError
from hardware.errors import HardwareError
from hardware.link import LinkError, LinkFailure
from hardware.realtime import PacingError
from models.params import ParameterFileError
from monitor.address import AddressError
from orchestration.errors import OrchestrationError
from orchestration.loop import LoopError

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("measures", "models", "controllers", "hardware", "fmus", "cosim", "firmware",
            "calibration", "analysis", "orchestration", "monitor", "cli")
BUILTIN_EXCEPTIONS = {name for name, value in vars(builtins).items()
                      if isinstance(value, type) and issubclass(value, BaseException)}


def roots(package: str) -> list[str]:
    """The exception classes of ``package`` that derive from built-in exceptions only."""
    found = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef) and node.bases and all(
                    isinstance(b, ast.Name) and b.id in BUILTIN_EXCEPTIONS for b in node.bases):
                found.append(f"{path.relative_to(ROOT)}:{node.name}")
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_each_package_has_one_exception_root(package):
    assert len(roots(package)) <= 1, roots(package)


def test_the_hardware_errors_share_their_root():
    for error in (LinkError, DeviceConfigError, ApproachError, PacingError):
        assert issubclass(error, HardwareError)


@pytest.mark.parametrize(("error", "code"), [
    (LinkError(LinkFailure.TIMEOUT, "no reply"), EXIT_FAILED),
    (PacingError("late"), EXIT_FAILED),
    (StepFailedError("plant", "failed", 0.1), EXIT_FAILED),
    (LoopError("stage"), EXIT_FAILED),
    (OrchestrationError("child"), EXIT_FAILED),
    (BuildError("no source"), EXIT_FAILED),
    (DeviceConfigError("rig.toml: bad"), EXIT_USAGE),
    (ScenarioError("s.toml: bad"), EXIT_USAGE),
    (ParameterFileError("p.toml: bad"), EXIT_USAGE),
    (AddressError("bad address"), EXIT_USAGE),
    (KeyError("a bug"), None),
])
def test_exit_code_of_an_uncaught_error(error, code):
    assert exit_code_of(error) == code


@pytest.mark.parametrize(("error", "code"), [
    (LinkError(LinkFailure.TIMEOUT, "no reply to SETPOINT"), EXIT_FAILED),
    (DeviceConfigError("rig.toml, [device] clock: expected lockstep or realtime"), EXIT_USAGE),
])
def test_the_command_line_reports_an_uncaught_error_in_one_line(monkeypatch, capsys, error,
                                                                code):
    def failing(args):
        raise error

    monkeypatch.setattr(cli.analyze, "run", failing)
    assert main(["analyze", "--axis", "inner"]) == code
    err = capsys.readouterr().err
    assert err == f"gimbal: error: {error}\n"


def test_a_bug_still_shows_its_traceback(monkeypatch):
    def failing(args):
        raise KeyError("a bug")

    monkeypatch.setattr(cli.analyze, "run", failing)
    with pytest.raises(KeyError):
        main(["analyze", "--axis", "inner"])
