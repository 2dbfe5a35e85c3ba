"""A real browser for the tests and the screenshots of the monitor's pages: playwright
driving Debian's chromium (/usr/bin/chromium; playwright cannot download its own browser
here, and `make test` installs chromium when it is missing)."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from tests.support.cli import default_sigint

CHROMIUM = Path("/usr/bin/chromium")
#: headless, no sandbox (root), nothing that reaches the network
LAUNCH_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run")
#: a page's first load on a loaded 2-core machine (ms)
LOAD_TIMEOUT_MS = 120_000
ROOT = Path(__file__).resolve().parents[2]
#: util-linux's setpriv, which starts chromium without the right to raise its priority
SETPRIV = "setpriv"


def _without_sys_nice(work: Path) -> Path:
    """A launcher that starts chromium without CAP_SYS_NICE, as an operator's browser runs.

    Chromium raises its display threads (main, IO, compositor) to niceness -8 when it may;
    running as root it may, which a desktop user's browser may not. Dropping the capability
    from the bounding set before the exec leaves it out of root's permitted set too, so
    those threads stay at the niceness chromium was started at."""
    setpriv = shutil.which(SETPRIV)
    if setpriv is None:
        raise RuntimeError(f"{SETPRIV} (util-linux) is missing: apt-get install util-linux")
    launcher = work / "chromium"
    launcher.write_text("#!/bin/sh\n"
                        f'exec {setpriv} --bounding-set=-sys_nice --inh-caps=-sys_nice -- '
                        f'{CHROMIUM} "$@"\n')
    launcher.chmod(0o755)
    return launcher


@contextlib.contextmanager
def chromium(privileged: bool = False):
    """A launched chromium (playwright's Browser); fails when chromium is missing.

    Parameters
    ----------
    privileged : bool
        Keep chromium's right to raise its own threads' priority (which it has when run as
        root). By default it is dropped, so that the browser runs as an operator's does
        (:func:`_without_sys_nice`) and cannot outrank a real-time run's threads."""
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        raise RuntimeError(f"{CHROMIUM} is missing: `make test` installs Debian's chromium "
                           "(apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="chromium_") as tmp, sync_playwright() as pw:
        drop = not privileged and os.geteuid() == 0
        executable = _without_sys_nice(Path(tmp)) if drop else CHROMIUM
        browser = pw.chromium.launch(executable_path=str(executable), args=list(LAUNCH_ARGS))
        try:
            yield browser
        finally:
            browser.close()


def open_page(browser, url: str, width: int = 1400, height: int = 1000):
    """A new page (its own context: its own cache and connections) showing ``url``."""
    context = browser.new_context(viewport={"width": width, "height": height})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.errors = errors
    page.set_default_timeout(LOAD_TIMEOUT_MS)
    page.goto(url, timeout=LOAD_TIMEOUT_MS)
    return page


def gimbal(*args: str, **kwargs) -> subprocess.Popen:
    """``gimbal ARGS`` in a child process (standard output piped, text; faulthandler on, so
    that :func:`rest_of` can show where a hung one is). Its SIGINT is the default even when
    the tests themselves run with it ignored (a suite started in the background of a
    script, where the shell ignores SIGINT for the whole tree): the tests end lingering
    runs with it, as Ctrl-C would."""
    env = {**os.environ, "PYTHONFAULTHANDLER": "1", **kwargs.pop("env", {})}
    kwargs.setdefault("preexec_fn", default_sigint)
    return subprocess.Popen([sys.executable, "-m", "cli.main", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, **kwargs)


def rest_of(process: subprocess.Popen, timeout: float) -> str:
    """What ``process`` (from :func:`gimbal`) prints until it ends; if it has not ended
    within ``timeout`` s, a failure with every thread's stack (SIGABRT: faulthandler)."""
    try:
        return process.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGABRT)
        try:
            rest = process.communicate(timeout=30)[0]
        except subprocess.TimeoutExpired:
            process.kill()
            rest = process.communicate()[0]
        raise AssertionError(f"still running after {timeout:g} s; its stacks:\n{rest[-8000:]}"
                             ) from None


def url_of(process: subprocess.Popen, pattern: str = r"(http://\S+/)") -> str:
    """The first URL ``process`` prints (the page's); the output so far if it prints none."""
    seen = []
    for line in process.stdout:
        seen.append(line)
        match = re.search(pattern, line)
        if match:
            return match.group(1)
    process.wait()
    raise AssertionError(f"printed no URL (exit code {process.returncode}):\n" + "".join(seen))


def stop(process: subprocess.Popen) -> str:
    """End ``process`` (if still running) and return the rest of its output."""
    if process.poll() is None:
        process.terminate()
    try:
        rest = process.communicate(timeout=60)[0]
    except subprocess.TimeoutExpired:
        process.kill()
        rest = process.communicate()[0]
    return rest or ""
