"""The monitor's pages in a real browser (tests/support/browser.py: playwright driving Debian's
chromium): `gimbal run --pace --monitor` watched while it runs, reloaded, watched twice,
closed; `gimbal view` of a run, a sweep and a calibration folder.

The live runs are paced model-in-the-loop runs of the demo lasting longer than a browser
takes to start on a loaded machine. They run with --max-overruns 100000: whether a loaded
machine keeps real time is the real-time tests' concern (tests/hardware/test_late_replies.py), not
the page's; bench/monitor.py compares the overruns with and without a browser.
"""

from __future__ import annotations

import itertools
import json
import signal
import time
import urllib.request
from pathlib import Path

import pytest

from cli.main import main
from tests.support.browser import chromium, gimbal, open_page, rest_of, stop, url_of
from tests.support.cli import FLARE
from tests.support.scenarios import long_flare

pytestmark = pytest.mark.slow

#: the live runs' length (s of scenario, paced): long enough to watch on a loaded machine,
#: where a page takes 10-20 s to load
LIVE_S = 30.0
#: the run the pages interact with (reload, close): a page's commands may wait tens of
#: seconds on a loaded machine
INTERACTIVE_S = 90.0
#: the page's updates a second while the run steps at 100 Hz (the issue's floor)
MIN_UPDATES_PER_S = 10.0


@pytest.fixture(scope="module")
def browser():
    with chromium() as b:
        yield b


def wait(page, expression: str) -> None:
    """Until ``expression`` holds in the page, polled every 100 ms (playwright's default,
    requestAnimationFrame, hardly fires in a headless page on a loaded machine)."""
    page.wait_for_function(expression, polling=100)


def status(url: str) -> dict:
    with urllib.request.urlopen(url + "api/status", timeout=30) as response:
        return json.loads(response.read())


def live_run(tmp_path: Path, seconds: float, linger: float = 120.0):
    """A paced demo run of ``seconds`` with the monitor; (process, url, out)."""
    out = tmp_path / "out"
    run = gimbal("run", str(long_flare(tmp_path, seconds)), "--pace", "--max-overruns",
                 "100000", "--monitor", "0", "--linger", str(linger), "--out", str(out))
    return run, url_of(run, r"monitor: (http://\S+/)"), out


def shown_numbers(page) -> dict:
    """The numbers the page shows (their data-value attributes: the exact values)."""
    return page.evaluate("""() => {
        const v = (sel) => [...document.querySelectorAll(sel)].map((e) => e.dataset.value);
        return {
          mrms: Object.fromEntries([...document.querySelectorAll('[id^="max-mrms-"]')]
                  .map((e) => [e.id.slice(9), e.dataset.value])),
          mrms_text: Object.fromEntries([...document.querySelectorAll('[id^="max-mrms-"]')]
                  .map((e) => [e.id.slice(9), e.textContent])),
          overruns: document.getElementById('overruns').dataset.value,
          criteria: v('#criteria .value'),
          verdict: document.getElementById('verdict').textContent,
          state: document.getElementById('state').textContent,
        };
    }""")


def trace_lengths(page) -> list[int]:
    """Points drawn per chart of the run (uPlot's data, x column)."""
    return page.evaluate("""() => [...document.querySelectorAll('#plot-run .chart')]
        .map((c) => c.uplot.data[0].length)""")


def running_log(page) -> list[list]:
    """The page's log of messages received while the run was running (run.js)."""
    return [e for e in page.evaluate("window.monitor.log") if e[4] == "running"]


@pytest.mark.realtime
def test_the_page_loads_grows_while_the_run_runs_and_ends_with_metrics_json(browser, fmu_dir,
                                                                          tmp_path):
    """The page's own log is read after the run: on a loaded machine a test's commands to
    the page may wait many seconds while the page itself keeps up with the run."""
    run, url, out = live_run(tmp_path, LIVE_S)
    try:
        page = open_page(browser, url)
        assert page.text_content("#scenario") == "flare_final_mil"
        titles = page.evaluate("""() => [...document.querySelectorAll('#plot-run .u-title')]
            .map((e) => e.textContent)""")
        assert titles[:2] == ["inner: set point and position (rad)",
                              "outer: set point and position (rad)"]
        wait(page, "window.monitor.done === true")
        metrics = json.loads((out / "metrics.json").read_text())
        log = running_log(page)
        assert len(log) > 2 * MIN_UPDATES_PER_S, "the page watched less than 2 s of the run"
        # the traces grew message after message while the run ran, as the run's time did
        points = [e[1] for e in log]
        times = [e[3] for e in log]
        assert points == sorted(points) and points[-1] > points[0]
        assert times == sorted(times) and times[-1] > times[0]
        # updates per second of the run's steps: the floor holds per 100 steps of 10 ms; a
        # machine too loaded to step at 100 Hz stretches both alike (the wall rate is shown)
        grew = sum(1 for a, b in itertools.pairwise(points) if b > a)
        stepped = times[-1] - times[0]
        wall = (log[-1][0] - log[0][0]) / 1e3
        assert grew / stepped >= MIN_UPDATES_PER_S, \
            f"{grew / stepped:.1f} updates a second of the run ({grew / wall:.1f} of wall time)"
        # at the end: metrics.json's numbers, every row drawn on both gimbals' charts
        shown = shown_numbers(page)
        assert shown["state"] == "finished" and metrics["status"] == "completed"
        for g, value in metrics["max_mrms"].items():
            assert float(shown["mrms"][g]) == value
            assert shown["mrms_text"][g] == f"{value * 1e3:.3f} mrad"
        assert int(shown["overruns"]) == metrics["timing"]["overruns"]
        assert [float(v) for v in shown["criteria"]] == [c["value"] for c in metrics["criteria"]]
        assert shown["verdict"] == ("PASSED" if metrics["passed"] else
                                    f"NOT PASSED ({metrics['status']})")
        assert set(trace_lengths(page)) == {metrics["steps_completed"] + 1}
        assert not page.errors
    finally:
        stop(run)


def last_drawn(page, index: int) -> float:
    """The last time (s) run chart ``index`` has drawn (-1: the bottom one)."""
    return page.evaluate(f"""() => [...document.querySelectorAll('#plot-run .chart')]
        .at({index}).uplot.data[0].at(-1) ?? null""")


@pytest.mark.realtime
def test_a_chart_out_of_view_waits_and_is_drawn_up_to_date_as_it_comes_into_view(
        browser, fmu_dir, tmp_path):
    """While the run runs, the bottom chart (below the 1000 px viewport) is not redrawn
    while the top one is; scrolled into view it shows the run up to its latest rows."""
    run, url, _ = live_run(tmp_path, INTERACTIVE_S, linger=0)
    try:
        page = open_page(browser, url)
        wait(page, "window.monitor.points > 0")
        below = page.evaluate("""() => [...document.querySelectorAll('#plot-run .chart')]
            .at(-1).getBoundingClientRect().top""")
        assert below > 1000, f"the bottom chart is in view at the start ({below} px)"
        hidden = last_drawn(page, -1)
        top = last_drawn(page, 0)
        wait(page, f"""[...document.querySelectorAll('#plot-run .chart')][0]
            .uplot.data[0].at(-1) > {top} + 2""")
        assert last_drawn(page, -1) == hidden, "a chart out of view was redrawn"
        assert status(url)["state"] == "running", "the run ended before the page scrolled"
        page.evaluate("""() => [...document.querySelectorAll('#plot-run .chart')].at(-1)
            .scrollIntoView()""")
        wait(page, f"""[...document.querySelectorAll('#plot-run .chart')].at(-1)
            .uplot.data[0].at(-1) > {top} + 2""")
        assert not page.errors
    finally:
        stop(run)


@pytest.mark.realtime
def test_a_reload_resumes_two_browsers_watch_and_closing_them_leaves_the_run_alone(
        browser, fmu_dir, tmp_path):
    """Two pages watch; one reloads mid-run and resumes from the run's start; then both are
    closed mid-run: the run completes on its schedule with the results of the same scenario
    run unpaced without a monitor."""
    # lingering: a page that loads late on a loaded machine still finds the server (and
    # the test then says the browsers came too late, rather than timing out)
    run, url, out = live_run(tmp_path, INTERACTIVE_S, linger=600)
    first, second = open_page(browser, url), open_page(browser, url)
    for page in (first, second):
        wait(page, "window.monitor.points > 0")
    state = status(url)
    assert state["state"] == "running", f"the browsers came too late to watch: {state}"
    first.reload()
    wait(first, "window.monitor.points > 0")
    drawn = first.evaluate("window.monitor.points")
    wait(first, f"window.monitor.points > {drawn}")
    wait(second, f"window.monitor.points > {second.evaluate('window.monitor.points')}")
    reloaded = first.evaluate("window.monitor.log")
    assert reloaded[0][2] == 0  # its first message holds the run from its first row
    times = first.evaluate("window.monitorTimes()")
    assert times == sorted(times) and len(set(times)) == len(times)  # no gap, no repeat
    assert times[0] == 0.0 and len(times) == round(times[-1] / 0.01) + 1
    assert not first.errors and not second.errors
    assert status(url)["state"] == "running", "the run ended before the browsers closed"
    first.context.close()
    second.context.close()
    deadline = time.monotonic() + 300
    while status(url)["state"] not in ("finished", "failed") and time.monotonic() < deadline:
        time.sleep(0.5)
    run.send_signal(signal.SIGINT)  # ends the linger; the exit code stays the run's
    rest = rest_of(run, 120)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed", rest
    # the exit code is the criteria's (past the flare's 2.5 s the inner set point rests on
    # the travel's end and its criterion may fail), as the unpaced run's below
    expected = 0 if metrics["passed"] else 1
    assert run.returncode == expected, rest
    assert metrics["steps_completed"] == round(INTERACTIVE_S / 0.01)
    # paced: the loop took the scenario's time (a loop the page held up would take longer;
    # the loaded machine's overruns are each at most a few periods, caught up after)
    assert metrics["wall_time_s"] < INTERACTIVE_S + 1.0
    plain = tmp_path / "plain"
    assert main(["run", str(tmp_path / "long.toml"), "--out", str(plain)]) == expected
    assert (plain / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


# ---------------------------------------------------------------------------- gimbal view

def view(folder: Path):
    process = gimbal("view", str(folder), "--port", "0")
    return process, url_of(process)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory, fmu_dir) -> Path:
    out = tmp_path_factory.mktemp("run")
    assert main(["run", str(FLARE), "--out", str(out)]) == 0
    return out


def test_view_of_a_run_shows_its_series_mrms_and_criteria(browser, run_folder):
    process, url = view(run_folder)
    try:
        page = open_page(browser, url)
        wait(page, "window.monitor.done === true")
        metrics = json.loads((run_folder / "metrics.json").read_text())
        rows = metrics["steps_completed"] + 1
        lengths = trace_lengths(page)
        assert len(lengths) >= 6 and set(lengths) == {rows}
        shown = shown_numbers(page)
        assert {g: float(v) for g, v in shown["mrms"].items()} == metrics["max_mrms"]
        assert [float(v) for v in shown["criteria"]] == [c["value"] for c in metrics["criteria"]]
        # the series drawn are results.csv's: the inner position at the last row
        csv_last = (run_folder / "results.csv").read_text().strip().splitlines()[-1].split(",")
        header = (run_folder / "results.csv").read_text().splitlines()[0].split(",")
        drawn = page.evaluate("""() => document.querySelector('#plot-run .chart')
            .uplot.data[2].at(-1)""")
        assert drawn == float(csv_last[header.index("inner_plant.position")])
        assert not page.errors
    finally:
        stop(process)


@pytest.fixture(scope="module")
def sweep_folder(tmp_path_factory, fmu_dir) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    main(["sweep", str(FLARE), "--out", str(out), "--vary",
          "inner_plant.initial_position=4.805:4.812", "--samples", "6", "--workers", "1",
          "--seed", "3"])
    assert (out / "sweep.csv").exists()
    return out


def test_view_of_a_sweep_shows_the_distribution_scatter_and_a_filterable_table(browser,
                                                                             sweep_folder):
    process, url = view(sweep_folder)
    try:
        page = open_page(browser, url)
        wait(page, "window.viewReady === true")
        summary = json.loads((sweep_folder / "summary.json").read_text())
        lines = (sweep_folder / "sweep.csv").read_text().strip().splitlines()
        header, rows = lines[0].split(","), [r.split(",") for r in lines[1:]]
        # the histograms count every run that has a max mRMS
        counts = page.evaluate("""() => [...document.querySelectorAll('#sweep-hist .chart')]
            .map((c) => c.uplot.data[1].reduce((a, b) => a + b, 0))""")
        with_mrms = sum(1 for r in rows if r[header.index("max_mrms.inner")])
        assert counts == [with_mrms, with_mrms]
        points = page.evaluate("""() => document.querySelector(
            '[id="scatter-inner_plant.initial_position"]').uplot.data[0].length""")
        assert points == len(rows)
        assert page.text_content("#sweep-runs") == f"{summary['runs']} of {summary['planned']}"
        assert page.get_attribute("#rows-shown", "data-count") == str(len(rows))
        page.fill("#filter", "inner_plant.initial_position>4.808")
        wanted = sum(1 for r in rows if float(r[header.index("inner_plant.initial_position")])
                     > 4.808)
        assert page.get_attribute("#rows-shown", "data-count") == str(wanted)
        visible = page.evaluate("""() => [...document.querySelectorAll('#sweep-table tr')]
            .slice(1).filter((r) => !r.classList.contains('hidden')).length""")
        assert visible == wanted
        assert page.evaluate("document.querySelector('img.figure').naturalWidth") > 0
        assert not page.errors
    finally:
        stop(process)


@pytest.fixture(scope="module")
def calibration_folder(tmp_path_factory) -> Path:
    from calibration.report import write_report
    from tests.support.calibration import calibrated

    out = tmp_path_factory.mktemp("calibration")
    write_report(calibrated("outer", "cogging", 1), out, "tests")
    return out


def test_view_of_a_calibration_shows_residuals_candidates_parameters_and_figures(
        browser, calibration_folder):
    process, url = view(calibration_folder)
    try:
        page = open_page(browser, url)
        wait(page, "window.viewReady === true")
        report = json.loads((calibration_folder / "report.json").read_text())
        assert page.text_content("#cal-effect") == report["effect"]
        assert page.text_content("#cal-fit-after") == f"{report['fit_after']:.2f} %"
        names = page.evaluate("""() => [...document.querySelectorAll('#candidates-table tr')]
            .slice(1).map((r) => r.children[1].textContent)""")
        assert names == [c["name"] for c in report["candidates"]]
        params = page.evaluate("""() => [...document.querySelectorAll('#parameters-table tr')]
            .slice(1).map((r) => r.children[0].textContent)""")
        assert params == list(report["parameters"])
        shown = page.evaluate("""() => [...document.querySelectorAll('img.figure')]
            .map((i) => [i.alt, i.naturalWidth])""")
        assert sorted(name for name, _ in shown) == sorted(
            p.name for p in calibration_folder.glob("*.png"))
        assert all(width > 0 for _, width in shown)
        assert not page.errors
    finally:
        stop(process)
