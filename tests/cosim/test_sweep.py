"""``gimbal sweep`` (cosim/sweep.py, cli/sweep.py): parsing, the design, failing samples,
identical rows whatever the number of Dask workers, and whether the workers read the files
by path or have them uploaded (faults: tests/cosim/test_sweep_faults.py)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

import cli.sweep
from cli.main import main
from cosim.scenario import load_scenario
from cosim.sweep import bundle, design, parse_vary, run_one, toml_text
from tests.support.sweep import DEMO, run_sweep, sweep_rows

ROOT = Path(__file__).resolve().parents[2]


def test_parse_vary_forms():
    v = parse_vary("plant.motor.J=0.01:0.03")
    assert (v.name, v.kind, v.values) == ("plant.motor.J", "uniform", (0.01, 0.03))
    assert parse_vary("plant.motor.B=normal:0.015:0.002").values == (0.015, 0.002)
    assert parse_vary("controller.tuning=linear,nonlinear").values == ("linear", "nonlinear")
    assert parse_vary("steps.amplitude=0.4,0.5").values == (0.4, 0.5)


def test_vary_file_paths_are_made_absolute_where_the_sweep_runs(tmp_path, monkeypatch):
    """A listed ``*_file`` value is a path relative to where ``gimbal sweep`` runs (as with
    --set), made absolute before it reaches a worker, whose directory may be another."""
    monkeypatch.chdir(tmp_path)
    v = parse_vary("inner_controller.tuning_file=a.toml,sub/b.toml")
    assert v.values == (str(tmp_path / "a.toml"), str(tmp_path / "sub" / "b.toml"))
    assert parse_vary("controller.tuning=a.toml").values == ("a.toml",)  # not a file


@pytest.mark.parametrize("bad", ["plant.motor.J", "motorJ=1:2", "plant.motor.J=2:1",
                                 "plant.motor.J=a:2", "plant.motor.J=normal:1:0",
                                 "plant.motor.J=normal:1", "plant.motor.J=1:2:3",
                                 "plant.motor.J=1,,2", "plant.motor.J="])
def test_parse_vary_rejects(bad):
    with pytest.raises(ValueError, match="--vary"):
        parse_vary(bad)


def test_latin_hypercube_reproducible_and_covers_each_range():
    vs = [parse_vary("a.x=0:1"), parse_vary("b.y=10:20")]
    first, again = design(vs, 20, seed=3), design(vs, 20, seed=3)
    assert first == again
    assert first != design(vs, 20, seed=4)
    for name, low, high in (("a.x", 0, 1), ("b.y", 10, 20)):
        # one point in each of the 20 equal strata of the range
        strata = sorted(int((p[name] - low) / (high - low) * 20) for p in first)
        assert strata == list(range(20))


def test_grid_times_hypercube():
    runs = design([parse_vary("c.t=a,b,c"), parse_vary("a.x=0:1")], 4, seed=0)
    assert len(runs) == 12
    assert [r["c.t"] for r in runs[::4]] == ["a", "b", "c"]
    assert [r["a.x"] for r in runs[:4]] == [r["a.x"] for r in runs[4:8]]  # same plants


def test_bad_value_is_a_row(fmu_dir):
    row = run_one(7, DEMO, {"plant.motor.J": -1.0}, seed=0)
    assert row["run"] == 7 and not row["passed"]
    # named as the sample's, without the path (the row has the scenario as given)
    assert row["status"].startswith("bad input: sample plant.motor.J: refused by the "
                                    "nonlinear model of the outer gimbal")
    row = run_one(8, DEMO, {"plant.motor.J": "abc"}, seed=0)
    assert row["status"].startswith("bad input")


@pytest.mark.parametrize("bad", [["--vary", "plant.motor.J=2:1"], ["--vary", "plant.nope=1:2"],
                                 ["--vary", "nobody.x=1:2"]])
def test_bad_vary_is_exit_2_before_any_run(tmp_path, capsys, bad):
    code = main(["sweep", DEMO, "--out", str(tmp_path / "o"), *bad])
    assert code == 2
    assert "--vary" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_same_rows_with_1_and_2_workers_and_a_failing_sample_is_a_row(fmu_dir, tmp_path):
    code1, one = run_sweep(tmp_path, "one", "--workers", "1")
    code2, two = run_sweep(tmp_path, "two", "--workers", "2")
    assert code1 == code2 == 1  # a negative motor.B fails
    assert (one / "sweep.csv").read_text() == (two / "sweep.csv").read_text()
    rows = sweep_rows(one)
    assert [r["run"] for r in rows] == ["0", "1", "2", "3"]
    good = [r for r in rows if float(r["plant.motor.B"]) >= 0]
    bad = [r for r in rows if float(r["plant.motor.B"]) < 0]
    assert good and bad
    assert all(r["status"] == "completed" and r["max_mrms.outer"] for r in good)
    assert all(r["passed"] == "false" and r["status"].startswith("bad input: ") and
               "motor.B" in r["status"] for r in bad)
    summary = json.loads((two / "summary.json").read_text())
    assert (summary["runs"], summary["passed"], summary["failed"]) == \
        (4, len(good), len(bad))
    assert summary["workers"] == 2 and summary["retried"] == 0
    assert set(summary["max_mrms_quantiles_rad"]["outer"]) == {"p5", "p50", "p95"}
    assert (two / "sweep.png").stat().st_size > 0


@contextlib.contextmanager
def _external_cluster(tmp_path, cwd):
    """A ``dask scheduler`` and one ``dask worker`` (one thread, working directory ``cwd``)
    on localhost, as subprocesses; yields the scheduler's address."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(file)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", "--nthreads",
                                       "1", "--no-dashboard", "--scheduler-file", str(file)],
                                      env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        address = None
        for _ in range(600):  # wait for the scheduler file and a worker, no time bound
            if file.exists() and file.read_text().strip():
                address = json.loads(file.read_text())["address"]
                from distributed import Client

                with Client(address) as client:
                    client.wait_for_workers(1)
                break
            procs[0].wait(timeout=0.1) if procs[0].poll() is not None else time.sleep(0.1)
        assert address is not None
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(timeout=60)


@pytest.mark.slow
def test_external_scheduler_gives_the_same_rows(fmu_dir, tmp_path):
    with _external_cluster(tmp_path, ROOT) as address:
        code, ext = run_sweep(tmp_path, "ext", "--scheduler", address)
    _, local = run_sweep(tmp_path, "local", "--workers", "1")
    assert code == 1
    assert (ext / "sweep.csv").read_text() == (local / "sweep.csv").read_text()


def test_toml_text_round_trips():
    document = {"a": {"b": [1, 2.5, "x \"y\"\n"], "c.d": {"e": True}}, "f": float("inf"),
                "g": -0.0, "h": 1e-300}
    assert tomllib.loads(toml_text(document)) == document
    with pytest.raises(ValueError, match="cannot write"):
        toml_text(tomllib.loads("made = 2026-12-18"))


def test_bundle_holds_the_fmus_and_files_a_scenario_reads(fmu_dir, tmp_path):
    scenario = ROOT / "scenarios" / "flare_final_mil.toml"  # tuning_file parameters
    packed = bundle(scenario)
    assert bundle(scenario).key == packed.key  # the same files, the same key
    loaded = load_scenario(packed.write(tmp_path / "w"))
    original = load_scenario(scenario)
    for name, comp in loaded.components.items():
        assert comp.fmu.is_relative_to(tmp_path / "w")
        assert comp.fmu.read_bytes() == original.components[name].fmu.read_bytes()
        for var, value in comp.parameters.items():
            if var.endswith("_file"):
                assert Path(value).is_relative_to(tmp_path / "w")
                assert Path(value).read_bytes() == \
                    Path(original.components[name].parameters[var]).read_bytes()
    assert any(v.endswith("_file") for c in loaded.components.values() for v in c.parameters)
    assert loaded.name == original.name and loaded.connections == original.connections


@pytest.mark.slow
def test_upload_to_a_worker_elsewhere_gives_the_rows_by_path(fmu_dir, tmp_path, monkeypatch):
    """The scenario and its FMUs in a directory of their own, renamed away once the sweep
    has packed them (before its client connects): the worker, in another working
    directory, can only run them from the upload."""
    own = tmp_path / "own"
    (own / "fmus").mkdir(parents=True)
    text = (ROOT / DEMO).read_text()
    for name in ("FlareSetpoint", "OuterFinalController", "OuterNonlinearPlant"):
        shutil.copy(fmu_dir / f"{name}.fmu", own / "fmus")
        text = text.replace(f'fmu = "{name}"', f'fmu = "fmus/{name}.fmu"')
    scenario = own / "demo.toml"
    scenario.write_text(text)
    _, by_path = run_sweep(tmp_path, "by_path", "--workers", "1", scenario=scenario)
    start_client = cli.sweep.start_client

    def hide_then_start(args):
        own.rename(tmp_path / "hidden")
        return start_client(args)

    monkeypatch.setattr(cli.sweep, "start_client", hide_then_start)
    (tmp_path / "elsewhere").mkdir()
    with _external_cluster(tmp_path, tmp_path / "elsewhere") as address:
        code, uploaded = run_sweep(tmp_path, "uploaded", "--scheduler", address, "--upload",
                                scenario=scenario)
    assert not own.exists()
    assert code == 1
    assert any(r["status"] == "completed" for r in sweep_rows(by_path))
    assert (uploaded / "sweep.csv").read_text() == (by_path / "sweep.csv").read_text()



@pytest.mark.slow
def test_several_scenarios_run_as_one_batch(fmu_dir, tmp_path):
    """Three thesis scenarios (both gimbals) on the same list of samples: one row per
    scenario and sample, sorted by run, each with its own gimbal's max mRMS, which is what
    the scenario gives run on its own with that value (cosim.master.run + evaluate in this
    process, without Dask)."""
    from cosim.master import run
    from cosim.report import evaluate

    scenarios = ["scenarios/thesis/outer_final_nonlinear.toml",
                 "scenarios/thesis/inner_final_nonlinear.toml",
                 "scenarios/thesis/outer_linear_nonlinear.toml"]
    out = tmp_path / "batch"
    code = main(["sweep", *scenarios, "--out", str(out), "--vary", "plant.motor.B=0.009,0.012",
                 "--workers", "1"])
    assert code in (0, 1)
    rows = sweep_rows(out)
    assert [r["run"] for r in rows] == [str(i) for i in range(6)]
    assert sorted((r["scenario"], r["plant.motor.B"]) for r in rows) == sorted(
        (s, b) for s in scenarios for b in ("0.009", "0.012"))
    for row in rows:
        gimbal = "inner" if "inner_" in row["scenario"] else "outer"
        other = "outer" if gimbal == "inner" else "inner"
        assert row["status"] == "completed"
        assert row[f"max_mrms.{other}"] == ""  # the scenario has no such gimbal
        alone = evaluate(run(load_scenario(
            ROOT / row["scenario"], settings={"plant": {"motor.B": float(row["plant.motor.B"])}})))
        assert float(row[f"max_mrms.{gimbal}"]) == pytest.approx(alone["max_mrms"][gimbal],
                                                                 rel=1e-12)
    by_b = {b: next(float(r["max_mrms.outer"]) for r in rows if r["plant.motor.B"] == b and
                r["scenario"] == scenarios[0]) for b in ("0.009", "0.012")}
    assert by_b["0.009"] != by_b["0.012"]  # the varied value reaches the plant
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6
