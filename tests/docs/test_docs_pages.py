"""The docs pages say what the code does (issue 25, item 7): their tables of figures are the
runs' figures, their examples run as written, their key lists are complete. (The option
lists are generated: tests/cli/test_cli_reference.py; docs/sweep.md's examples:
tests/docs/test_sweep_docs.py.)"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from cli.main import main
from cosim.master import run
from cosim.report import evaluate
from cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def text_of(page: str) -> str:
    return (DOCS / page).read_text(encoding="utf-8")


def block_after(text: str, marker: str, language: str) -> str:
    """The first ``language`` code block after ``marker``."""
    rest = text[text.index(marker):]
    return rest.split(f"```{language}\n", 1)[1].split("```", 1)[0]


def code_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced block."""
    return re.findall(r"^```(\w*)\n(.*?)^```", text, re.MULTILINE | re.DOTALL)


# -- docs/scenarios.md ---------------------------------------------------------------------

def algorithm_table() -> list[tuple[str, str, float, float, str]]:
    """(scenario file, algorithm, inner mrad, outer mrad, criteria cell) of each row of the
    table in docs/scenarios.md's "How it runs"."""
    text = text_of("scenarios.md")
    head = "| scenario | `--algorithm` | inner | outer | criteria |"
    lines = text[text.index(head):].splitlines()[2:]
    rows = []
    for line in lines:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        scenario = re.match(r"`([^`]+)`", cells[0]).group(1)
        algorithm = re.match(r"`([^`]+)`", cells[1]).group(1)
        rows.append((scenario, algorithm, float(cells[2].removesuffix(" mrad")),
                     float(cells[3].removesuffix(" mrad")), cells[4]))
    return rows


@pytest.mark.slow
def test_the_algorithm_table_is_what_the_runs_give(fmu_dir):
    """Each row rerun: max mRMS per gimbal as printed (3 decimals, mrad), the verdict and the
    scenario's criteria. Before issue 25 the demo's rows had the thesis tuning's figures
    (12.101 / 76.301 mrad) and one criterion."""
    rows = algorithm_table()
    assert {(s, a) for s, a, *_ in rows} == {
        (s, a) for s in ("flare_final_mil.toml", "flare_final_thesis_tuning.toml")
        for a in ("gauss-seidel", "jacobi")}
    for scenario_file, algorithm, inner, outer, criteria in rows:
        scenario = load_scenario(ROOT / "scenarios" / scenario_file)
        metrics = evaluate(run(scenario, algorithm=algorithm))
        for gimbal, documented in (("inner", inner), ("outer", outer)):
            assert abs(metrics["max_mrms"][gimbal] * 1e3 - documented) <= 5e-4 + 1e-9, \
                (scenario_file, algorithm, gimbal)
        verdict, _, listed = criteria.partition(": ")
        assert verdict == ("PASS" if metrics["passed"] else "FAIL")
        assert re.findall(r"`([^`]+)`", listed) == [c["criterion"]
                                                    for c in metrics["criteria"]]


def test_the_demos_criteria_are_described_as_they_are():
    text = " ".join(text_of("scenarios.md").split())
    assert "the demo's criterion is on the outer gimbal only" not in text
    assert "the demo's criteria judge both gimbals" in text
    demo = tomllib.loads((ROOT / "scenarios" / "flare_final_mil.toml").read_text())
    gimbals = {c.split()[0].partition(".")[2] for c in demo["scenario"]["criteria"]}
    assert gimbals == {"inner", "outer"}


def test_export_is_described_as_it_inlines_a_tuning_file():
    text = " ".join(text_of("scenarios.md").split())
    assert "A controller's `tuning_file` is exported as the gains it holds" in text


# -- docs/calibration.md -------------------------------------------------------------------

def test_the_loop_section_names_the_scenarios_the_loop_runs():
    from orchestration.loop import FLARE_SCENARIO, TUNED_FLARE_SCENARIO

    text = " ".join(text_of("calibration.md").split())
    step = text[text.index("powers the rig up at the flare scenario's start"):]
    step = step[:step.index("and writes `loop.md`")]
    thesis = step.index(f"`scenarios/{FLARE_SCENARIO.name}` (the thesis rig tuning)")
    tuned = step.index(f"`scenarios/{TUNED_FLARE_SCENARIO.name}`")
    assert thesis < tuned
    assert "with the thesis rig tuning" not in text.replace("(the thesis rig tuning)", "")


# -- docs/hardware.md ------------------------------------------------------------------------

def test_the_device_toml_example_has_every_key_and_loads(tmp_path):
    from hardware.device_config import DEVICE_KEYS, GIMBAL_KEYS, load_device_config
    from hardware.faults import FAULT_KEYS

    block = block_after(text_of("hardware.md"), "`device.toml` (every key optional):", "toml")
    tree = tomllib.loads(block)
    assert set(tree["device"]) == set(DEVICE_KEYS)
    documented = set(tree["gimbals"]["inner"]) | set(tree["gimbals"]["outer"])
    assert documented == set(GIMBAL_KEYS)
    assert set(tree["faults"]) == set(FAULT_KEYS)
    path = tmp_path / "device.toml"
    path.write_text(block)
    config = load_device_config(path)
    assert config.outer.effects["harness_spring"]["stiffness"] == 0.05


# -- docs/fmu_hosts.md -------------------------------------------------------------------------

def test_no_example_changes_into_one_machines_directory():
    for page in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        for language, body in code_blocks(page.read_text(encoding="utf-8")):
            if language not in ("sh", "python"):
                continue
            for line in body.splitlines():
                assert not re.search(r"\bcd\s+/", line), (page.name, line)
                assert "/work/" not in line and "/root/" not in line, (page.name, line)


@pytest.mark.slow
def test_the_c_host_session_runs_as_written(fmu_dir, tmp_path):
    """The example session from the repository root, in bash; the lines the page shows of
    its output are the output's, to 1e-9 rad (the page's ``...`` skips lines)."""
    text = text_of("fmu_hosts.md")
    session = block_after(text, "## Example session", "sh")
    shown = block_after(text[text.index(session):], "It prints", "").splitlines()
    result = subprocess.run(["bash", "-euo", "pipefail", "-c", session], cwd=ROOT,
                            capture_output=True, text=True, timeout=600,
                            env={**os.environ, "TMPDIR": str(tmp_path)})
    assert result.returncode == 0, result.stderr
    printed = dict(tuple(map(float, line.split())) for line in result.stdout.splitlines())
    assert len(printed) == 51  # t = 0 and 50 steps
    for line in shown:
        if line != "...":
            time, position = map(float, line.split())
            assert printed[time] == pytest.approx(position, abs=1e-9), line


@pytest.mark.slow
def test_the_libcosim_snippet_prints_only_its_rows(fmu_dir, tmp_path, monkeypatch):
    """The page's libcosim snippet on the exported demo: its 250 rows and nothing else
    (without the log level, FMI Library's debug lines came first)."""
    monkeypatch.chdir(tmp_path)
    assert main(["export", str(ROOT / "scenarios" / "flare_final_mil.toml"), "--out",
                 "out/ssp"]) == 0
    snippet = block_after(text_of("fmu_hosts.md"), "**libcosim.**", "python")
    result = subprocess.run([sys.executable, "-c", snippet], cwd=tmp_path,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 250, lines[:5]
    for n, line in enumerate(lines, start=1):
        time, position = map(float, shlex.split(line))
        assert time == pytest.approx(n * 0.01) and 4.0 < position < 6.0
    assert "debug" not in result.stderr
