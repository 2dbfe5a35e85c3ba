"""A real browser for the tests and the screenshots of the monitor's pages: playwright
driving Debian's chromium (/usr/bin/chromium; playwright cannot download its own browser
here, and `make test` installs chromium when it is missing)."""

from __future__ import annotations

import contextlib
import re
import subprocess
import sys
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
#: headless, no sandbox (root), nothing that reaches the network
LAUNCH_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run")
#: a page's first load on a loaded 2-core machine (ms)
LOAD_TIMEOUT_MS = 120_000
ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def chromium():
    """A launched chromium (playwright's Browser); fails when chromium is missing."""
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        raise RuntimeError(f"{CHROMIUM} is missing: `make test` installs Debian's chromium "
                           "(apt-get install chromium)")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=list(LAUNCH_ARGS))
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
    """``gimbal ARGS`` in a child process (standard output piped, text)."""
    return subprocess.Popen([sys.executable, "-m", "cli.main", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            **kwargs)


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
