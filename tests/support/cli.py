"""The command line run in-process as a test runs it, and the scenario paths many tests
share: the demo (scenarios/flare_final_mil.toml) and its thesis-tuned copy."""

from __future__ import annotations

import signal
from pathlib import Path

from cli.main import main

ROOT = Path(__file__).resolve().parents[2]
FLARE = ROOT / "scenarios" / "flare_final_mil.toml"
#: the demo's loop with the thesis tuning: no file paths relative to it, so it can be copied
THESIS_TUNING = ROOT / "scenarios" / "flare_final_thesis_tuning.toml"
#: how every refusal on the command line begins (cli/main.py)
PREFIX = "gimbal: error: "


def gimbal(capsys, *argv: str) -> tuple[int, str, str]:
    """Run ``gimbal argv`` in-process: (exit code, stdout, stderr); argparse's own usage
    errors (SystemExit) count as their exit code."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out
    return code, out, err


def refused(capsys, *argv) -> str:
    """``gimbal argv``: exit code 2, no traceback; returns standard error."""
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert "Traceback" not in captured.err + captured.out
    return captured.err


def default_sigint() -> None:
    """A child process's ``preexec_fn``: SIGINT at its default, as Ctrl-C gives it, even when
    the tests run with it ignored (a background job of a shell without job control ignores
    it for the whole tree, and a Python started so never installs its KeyboardInterrupt
    handler). For tests that end a child with SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
