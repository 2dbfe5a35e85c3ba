"""Parameter files: every number carries unit and source; errors name file and key;
the writer round-trips."""

from __future__ import annotations

import pytest

from controllers import load_controller_params
from models.params import ParameterFileError, load, load_builtin, parse

BUILTIN = ["inner", "outer", "flare"]


def all_sets():
    return [load_builtin(n) for n in BUILTIN] + [load_controller_params(a)
                                                   for a in ("inner", "outer")]


@pytest.mark.parametrize("params", all_sets(), ids=lambda p: p.origin)
def test_every_parameter_has_a_unit_and_a_thesis_source(params):
    assert len(params) > 5
    for p in params.values():
        assert p.unit.strip() or p.name.endswith("rate"), p.name
        assert p.source.strip(), p.name
        # a source names an equation, table, figure or section of the thesis
        assert any(tag in p.source for tag in ("(", "Table", "Sect.", "Fig.", "Ch.")), p.name


def test_reconstructions_are_marked_with_a_reason():
    marked = {p.name for s in all_sets() for p in s.values() if p.reconstructed}
    # the garbled or missing values docs/design.md lists, at least
    for name in ("nonlinear.t1.negative", "nonlinear.t1", "nonlinear.t3", "nonlinear.t7",
                 "nonlinear.bands.upper_edges", "gain_scheduling.gimbal.kP",
                 "limit_stop.stiffness"):
        assert name in marked, name
    for s in all_sets():
        for p in s.values():
            if p.reconstructed:
                assert len(p.reconstructed) > 20, p.name


@pytest.mark.parametrize("params", all_sets(), ids=lambda p: p.origin)
def test_to_toml_round_trips(params):
    again = parse(params.to_toml(), "round trip")
    assert again.meta == params.meta
    assert dict(again) == {k: v for k, v in params.items()}


def test_with_values_replaces_and_records_the_source():
    p = load_builtin("inner").with_values({"motor.J": 0.005}, "calibration run 1")
    assert p.value("motor.J") == 0.005
    assert p["motor.J"].source == "calibration run 1"
    assert load_builtin("inner").value("motor.J") == 0.004375  # the original is untouched


@pytest.mark.parametrize(("text", "match"), [
    ('[motor]\nR = { value = 1.2, unit = "ohm" }\n', "motor.R' lacks source"),
    ('[motor]\nR = { value = "high", unit = "ohm", source = "x" }\n', "expected a number"),
    ('[motor]\nR = { value = 1.2, unit = "ohm", source = "x", colour = "red" }\n',
     "unknown field"),
    ('[motor]\nR = 1.2\n', "expected a parameter table"),
    ('[motor\nR = 1\n', "not valid TOML"),
    ('[p]\nq = { value = [1, 2], unit = "V", source = "x", domain = [2, 1] }\n', "low < high"),
    ('[p]\nq = { value = nan, unit = "V", source = "x" }\n', "expected a number"),
])
def test_bad_files_name_the_file_and_key(text, match):
    with pytest.raises(ParameterFileError, match=match) as info:
        parse(text, "bad.toml")
    assert str(info.value).startswith("bad.toml: ")


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ParameterFileError, match="cannot read parameter file"):
        load(tmp_path / "nope.toml")


def test_with_values_rejects_unknown_names_and_wrong_shapes():
    p = load_builtin("inner")
    with pytest.raises(KeyError, match=r"no parameter 'motor\.X'"):
        p.with_values({"motor.X": 1.0}, "x")
    with pytest.raises(ParameterFileError, match="expects a list"):
        p.with_values({"nonlinear.t1.positive": 1.0}, "x")
