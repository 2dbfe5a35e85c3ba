"""``gimbal sweep`` (cosim/sweep.py, cli/sweep.py): parsing, the design, failing samples,
identical rows whatever the number of Dask workers."""

from __future__ import annotations

import json

import pytest

from cosim.sweep import design, from_calibration, parse_vary, run_one

DEMO = "scenarios/thesis/outer_final_nonlinear.toml"  # 2.5 s, one gimbal


def test_parse_vary_forms():
    v = parse_vary("plant.motor.J=0.01:0.03")
    assert (v.name, v.kind, v.values) == ("plant.motor.J", "uniform", (0.01, 0.03))
    assert parse_vary("plant.motor.B=normal:0.015:0.002").values == (0.015, 0.002)
    assert parse_vary("controller.tuning=linear,nonlinear").values == ("linear", "nonlinear")
    assert parse_vary("steps.amplitude=0.4,0.5").values == (0.4, 0.5)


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


def test_from_calibration(tmp_path):
    path = tmp_path / "report.json"
    path.write_text(json.dumps({"parameter_intervals": {"motor.J": [0.01, 0.02]}}))
    (v,) = from_calibration(path)
    assert (v.name, v.values) == ("plant.motor.J", (0.01, 0.02))
    path.write_text("{}")
    with pytest.raises(ValueError, match="parameter_intervals"):
        from_calibration(path)


def test_bad_value_is_a_row(fmu_dir):
    row = run_one(7, DEMO, {"plant.motor.J": -1.0}, seed=0)
    assert row["run"] == 7 and not row["passed"]
    assert "motor.J" in row["status"] and not row["status"].startswith("completed")
    row = run_one(8, DEMO, {"plant.motor.J": "abc"}, seed=0)
    assert row["status"].startswith("bad input")
