"""JUnit XML reports of runs, for CI (``--junit FILE`` of ``gimbal run``, ``gimbal test``
and ``gimbal sweep``): ``<testsuites>`` with one ``<testsuite>`` per scenario (a sweep: one
for the sweep), the format Jenkins, GitLab and GitHub's test reporters read.

A scenario's suite has one testcase per criterion, failed with the value and the bound, and
a testcase ``run`` with an error when the run stopped early unexpectedly; a scenario not
run (``gimbal test`` without ``--hardware`` for a hardware-only scenario) has one skipped
testcase.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.etree.ElementTree import Element, ElementTree, SubElement, indent


def _number(value) -> str:
    return "n/a" if value is None or (isinstance(value, float) and not math.isfinite(value)) \
        else f"{value:.6g}"


def _suite(name: str, file: str, cases: list[Element], time_s: float) -> Element:
    suite = Element("testsuite", name=name, file=file, time=f"{time_s:.3f}")
    kinds = {k: sum(1 for c in cases if c.find(k) is not None)
             for k in ("failure", "error", "skipped")}
    suite.set("tests", str(len(cases)))
    suite.set("failures", str(kinds["failure"]))
    suite.set("errors", str(kinds["error"]))
    suite.set("skipped", str(kinds["skipped"]))
    suite.extend(cases)
    return suite


def criterion_message(c: dict) -> str:
    """Why criterion ``c`` (an entry of metrics.json ``criteria``) failed."""
    if c["value"] is None:
        note = f": {c['note']}" if c.get("note") else ""
        return f"no value{note} (bound {c['op']} {_number(c['limit'])})"
    return f"value {_number(c['value'])}, bound {c['op']} {_number(c['limit'])}"


def scenario_suite(metrics: dict) -> Element:
    """The testsuite of one run, from its metrics.json content."""
    name = metrics["scenario"]
    cases = []
    stopped = metrics["status"] != "completed" and not metrics.get("stop_expected")
    for c in metrics["criteria"]:
        case = Element("testcase", classname=name, name=c["criterion"], time="0")
        if not c["pass"]:
            message = criterion_message(c)
            if stopped:
                message += f"; the run stopped: {metrics['error']}"
            SubElement(case, "failure", message=message, type="criterion").text = message
        cases.append(case)
    if stopped:
        case = Element("testcase", classname=name, name="run", time=f"{metrics['wall_time_s']:.3f}")
        SubElement(case, "error", message=str(metrics["error"]), type=metrics["status"]).text = \
            f"{metrics['status']} after {metrics['steps_completed']} of " \
            f"{metrics['steps_planned']} steps: {metrics['error']}"
        cases.append(case)
    suite = _suite(name, metrics["scenario_file"], cases, metrics["wall_time_s"] or 0.0)
    if metrics.get("events"):
        SubElement(suite, "system-out").text = "\n".join(
            f"t = {e['time_s']:.6g} s: {e['event']}: {e['what']}" for e in metrics["events"])
    return suite


def skipped_suite(name: str, file: str, reason: str) -> Element:
    """The testsuite of a scenario that was not run, and why."""
    case = Element("testcase", classname=name, name="run", time="0")
    SubElement(case, "skipped", message=reason).text = reason
    return _suite(name, file, [case], 0.0)


def sweep_suite(name: str, rows: list[dict], wall_time_s: float) -> Element:
    """The testsuite of a sweep: one testcase per run (cosim/sweep.py's rows)."""
    cases = []
    for row in sorted(rows, key=lambda r: r["run"]):
        sample = ", ".join(f"{k}={v!r}" for k, v in row["sample"].items())
        case = Element("testcase", classname=Path(row["scenario"]).stem,
                       name=f"run {row['run']}" + (f" ({sample})" if sample else ""), time="0")
        if not row["passed"]:
            failing = [f"{c['criterion']}: {criterion_message(c)}"
                       for c in row.get("criteria", []) if not c["pass"]]
            status = row.get("status", "")
            message = "; ".join(failing) or status
            if failing and status != "completed":
                message += f" ({status})"
            kind = "failure" if status == "completed" else "error"
            SubElement(case, kind, message=message, type=status.split(":")[0]).text = message
        cases.append(case)
    return _suite(name, "", cases, wall_time_s)


def write_junit(path: Path, suites: list[Element]) -> Path:
    """``<testsuites>`` holding ``suites``, written to ``path`` (UTF-8; its directory is
    created, the command line having checked that it may be: the output directory)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    root = Element("testsuites")
    root.extend(suites)
    for k in ("tests", "failures", "errors", "skipped"):
        root.set(k, str(sum(int(s.get(k, 0)) for s in suites)))
    indent(root)
    ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path
