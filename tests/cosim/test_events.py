"""Scenario events and signal-level faults (cosim/events.py, cosim/event_engine.py,
cosim/signal_faults.py): every bad input listed at load with file, event and key; each fault
kind checked on the recorded output and input against its definition computed here; the
timing of at, when and for; set, log and stop; the same faults on pythonfmu and C FMUs."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from cli.main import main
from cosim.events import FiredEvent
from cosim.master import run
from cosim.scenario import ScenarioError, load_scenario
from measures.accuracy import moving_rms
from tests.support.scenarios import DRIVE, FREEZE, LOOP, TUNED, fault, write


def problems_of(path: Path, **kwargs) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, **kwargs)
    return info.value.problems


def columns(result, *names):
    return [result.column(n) for n in names]


# -- the loader ------------------------------------------------------------------------------

@pytest.mark.parametrize(("events", "expected"), [
    (fault("inner_plant.rate -> inner_controller.position", kind="stuck"),
     "events[0].fault.connection: no connection 'inner_plant.rate -> "
     "inner_controller.position' in the scenario"),
    ("[[events]]\nat = 2.0\nlog = 'late'\n", "events[0].at: 2 s is outside the run (0 to 1.6 s)"),
    ("[[events]]\nat = -0.1\nlog = 'early'\n", "events[0].at: -0.1 s is outside the run"),
    (fault(FREEZE, kind="stuck", until=3.0), "events[0].fault.until: 3 s is outside the run"),
    (fault(FREEZE, kind="stuck", at=1.5, duration=0.3),
     "events[0].fault.duration: the fault would end at 1.8 s, after the run (1.6 s)"),
    ("[[events]]\nwhen = 'inner_plant.current > 1.0'\nlog = 'x'\n",
     "events[0].when: 'inner_plant.current > 1.0': inner_plant.current is neither recorded nor "
     "connected"),
    ("[[events]]\nwhen = 'inner_plant.position >> 5'\nlog = 'x'\n",
     "events[0].when: expected '<operand> <op> <number>'"),
    ("[[events]]\nwhen = 'inner_plant.position > five'\nlog = 'x'\n",
     "events[0].when: 'inner_plant.position > five': 'five' is not a number"),
    ("[[events]]\nwhen = 'inner_plant.positon > 5.0'\nlog = 'x'\n",
     "events[0].when: inner_plant has no variable 'positon'"),
    ("[[events]]\nwhen = 'mrms.outer > 5.0'\nlog = 'x'\n",
     "events[0].when: 'mrms.outer > 5.0': unknown gimbal 'outer' (known: inner)"),
    ("[[events]]\nat = 0.5\nset = { 'inner_controller.tuning' = 'linear' }\n",
     "events[0].set.\"inner_controller.tuning\": inner_controller.tuning is a fixed parameter, "
     "which cannot change during a run; an event may set tunable parameters (kP, kD"),
    ("[[events]]\nat = 0.5\nset = { 'inner_controller.kQ' = 1.0 }\n",
     "events[0].set.\"inner_controller.kQ\": inner_controller has no variable 'kQ'"),
    ("[[events]]\nat = 0.5\nset = { 'inner_controller.position' = 1.0 }\n",
     "inner_controller.position is a connected input"),
    ("[[events]]\nat = 0.5\nset = { 'inner_plant.position' = 1.0 }\n",
     "inner_plant.position is an output"),
    ("[[events]]\nat = 0.5\nset = { 'inner_controller.kP' = 'high' }\n",
     "expected a Real value, got 'high'"),
    ("[[events]]\nat = 0.5\nwhen = 'inner_plant.position > 5'\nlog = 'x'\n",
     "events[0]: expected exactly one of 'at' or 'when', got at and when"),
    ("[[events]]\nlog = 'x'\n", "events[0]: expected exactly one of 'at' or 'when'"),
    ("[[events]]\nat = 0.5\n", "events[0]: expected at least one action: set, log, fault, stop"),
    ("[[events]]\nat = 0.5\nfor = 0.1\nlog = 'x'\n",
     "events[0].for: applies only to a 'when' event"),
    ("[[events]]\nat = 0.5\nlog = 'x'\nrepeat = 3\n", "events[0].repeat: unknown key"),
    (fault(FREEZE, kind="frozen"), "events[0].fault.kind: expected one of stuck, offset, gain"),
    (fault(FREEZE, kind="noise", sd=1e-4), "events[0].fault.seed: missing: noise needs seed"),
    (fault(FREEZE, kind="noise", sd=-1e-4, seed=1),
     "events[0].fault.sd: expected a positive number, got -0.0001"),
    (fault(FREEZE, kind="delay", samples=0), "events[0].fault.samples: expected an integer >= 1"),
    (fault(FREEZE, kind="saturate", low=1.0, high=-1.0),
     "events[0].fault.high: expected high above low (1)"),
    (fault(FREEZE, kind="stuck", duration=0.1, until=1.0),
     "events[0].fault: expected 'duration' or 'until', not both"),
    (fault(FREEZE, kind="offset", value=1.0, amount=2.0), "events[0].fault.amount: unknown key"),
    ('[[events]]\nat = 0.5\nfault = { kind = "link_dropout", duration = 0.1 }\n',
     "events[0].fault: link_dropout acts on the hardware link: run with --hardware URL"),
    ("events = 3\n", "events: expected an array of tables: [[events]]"),
])
def test_each_bad_event_gets_a_clear_message(fmu_dir, tmp_path, events, expected):
    problems = problems_of(write(tmp_path, events))
    assert any(expected in p for p in problems), problems
    assert all(p.startswith(f"{tmp_path / 's.toml'}: ") for p in problems)


@pytest.mark.parametrize(("criterion", "expected"), [
    ("max(inner_plant.current) < 1.0", "inner_plant.current is not recorded"),
    ("max_abs(inner_plant.position, 1.0:2.0) < 6", "scenario.criteria[1] (window): 2 s is "
                                                   "outside the run"),
    ("max(inner_plant.position, 1.0:0.5) < 6", "window 1.0:0.5 is empty"),
    ("recovery.inner < 0.5", "recovery is measured from the end of the last fault, and no "
                             "event starts one"),
    ("recovery.outer < 0.5", "unknown gimbal 'outer'"),
    ('event("watchdog")', "is about the device's faults: run with --hardware URL"),
    ('event("meltdown")', "unknown device fault or event 'meltdown' (expected one of estop, "
                          "fault_cleared, limit_switch"),
    ("maximum(inner_plant.position) < 6", "expected one of the forms"),
])
def test_each_bad_criterion_gets_a_clear_message(fmu_dir, tmp_path, criterion, expected):
    text = LOOP.replace('criteria = ["max_mrms.inner < 1.0"]',
                        f"criteria = ['max_mrms.inner < 1.0', '{criterion}']")
    problems = problems_of(write(tmp_path, text=text))
    assert any(expected in p for p in problems), problems


def test_every_problem_of_the_events_is_listed_at_once(fmu_dir, tmp_path):
    events = (fault("a.b -> c.d", kind="stuck") + "[[events]]\nat = 9.0\nlog = 'x'\n"
              + "[[events]]\nwhen = 'inner_plant.current > 1'\nstop = 'x'\n")
    problems = problems_of(write(tmp_path, events))
    keys = [p.split(": ")[1] for p in problems]
    assert keys == ["events[0].fault.connection", "events[1].at", "events[2].when"], problems


def test_the_cli_refuses_bad_events_with_exit_2_and_one_message(fmu_dir, tmp_path, capsys):
    path = write(tmp_path, fault("inner_plant.rate -> inner_controller.position", kind="stuck"))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gimbal: error: 1 problem(s) in the scenario:")
    assert f"{path}: events[0].fault.connection: no connection" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()


# -- faults: the input receives f(output), checked on the recording --------------------------

def run_with(tmp_path, events: str, text: str = LOOP, **kwargs):
    result = run(load_scenario(write(tmp_path, events, text)), **kwargs)
    assert result.completed, result.error
    return result


def test_stuck_holds_the_value_of_the_faults_start_while_the_plant_moves(fmu_dir, tmp_path):
    """The issue's case: stuck on inner_plant.position -> inner_controller.position from
    1.0 s for 0.3 s: the input recorded is constant over [1.0, 1.3) at the output's value
    of 1.0 s, while the output moves; before and after, the input is the output."""
    result = run_with(tmp_path, fault(FREEZE, kind="stuck", duration=0.3, at=1.0))
    t, x, u = columns(result, "time", "inner_plant.position", "inner_controller.position")
    during = (t >= 1.0 - 1e-9) & (t < 1.3 - 1e-9)
    assert during.sum() == 30
    assert np.all(u[during] == x[t == 1.0][0])
    assert np.ptp(x[during]) > 0.03  # the gimbal moves (open loop along the path: the guard)
    assert np.array_equal(u[~during], x[~during])
    assert [f.start for f in result.faults] == [1.0] and result.faults[0].end == 1.3


@pytest.mark.parametrize(("spec", "expected"), [
    ({"kind": "offset", "value": 2e-3}, lambda x: x + 2e-3),
    ({"kind": "gain", "value": 0.97}, lambda x: 0.97 * x),
    ({"kind": "quantise", "step": 0.01}, lambda x: 0.01 * np.round(x / 0.01)),
    ({"kind": "delay", "samples": 3}, None),
    ({"kind": "noise", "sd": 1e-4, "seed": 7}, None),
])
def test_each_fault_kind_gives_the_input_its_definition(fmu_dir, tmp_path, spec, expected):
    """Over [0.5, 1.0) the recorded input is the fault of the recorded output, computed
    here from the definitions: x + value, value * x, the nearest multiple of step, the
    output ``samples`` points earlier, x plus the draws of numpy's generator of that seed."""
    result = run_with(tmp_path, fault(FREEZE, duration=0.5, **spec))
    t, x, u = columns(result, "time", "inner_plant.position", "inner_controller.position")
    during = np.flatnonzero((t >= 0.5 - 1e-9) & (t < 1.0 - 1e-9))
    assert during.size == 50
    if spec["kind"] == "delay":
        want = x[during - 3]
    elif spec["kind"] == "noise":
        want = x[during] + np.random.default_rng(7).normal(0.0, 1e-4, during.size)
    else:
        want = expected(x[during])
    assert np.array_equal(u[during], want)
    outside = np.setdiff1d(np.arange(t.size), during)
    assert np.array_equal(u[outside], x[outside])


def test_saturate_on_the_drive_connection_and_the_same_seed_the_same_run(fmu_dir, tmp_path):
    """A fault on a connection whose source steps first (the controller's voltage): the
    plant's input is clipped; the same noise seed gives the same run, another seed another."""
    result = run_with(tmp_path, fault(DRIVE, kind="saturate", low=-0.2, high=0.2, duration=0.5))
    t, v, u = columns(result, "time", "inner_controller.voltage", "inner_plant.voltage")
    during = (t >= 0.5 - 1e-9) & (t < 1.0 - 1e-9)
    assert np.abs(v[during]).max() > 0.2
    assert np.array_equal(u[during], np.clip(v[during], -0.2, 0.2))
    assert np.array_equal(u[~during], v[~during])
    runs = [run_with(tmp_path, fault(FREEZE, kind="noise", sd=1e-4, seed=s)).data
            for s in (3, 3, 4)]
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_nan_fault_stops_the_run_naming_the_component_and_the_input(fmu_dir, c_fmu_dir,
                                                                    tmp_path, algorithm):
    """The receiving FMU refuses the NaN (pythonfmu and C alike): the run stops at the
    fault's first point naming the component and the variable; the rows so far are kept."""
    for fmu_dir_used in (None, c_fmu_dir):
        text = LOOP if fmu_dir_used is None else LOOP.replace(
            'fmu = "InnerFinalController"', f'fmu = "{c_fmu_dir / "InnerFinalController.fmu"}"'
        ).replace('fmu = "InnerNonlinearPlant"', f'fmu = "{c_fmu_dir / "InnerNonlinearPlant.fmu"}"')
        for connection, component, variable in ((FREEZE, "inner_controller", "position"),
                                                (DRIVE, "inner_plant", "voltage")):
            path = write(tmp_path, fault(connection, kind="nan", duration=0.1), text)
            result = run(load_scenario(path), algorithm=algorithm)
            assert not result.completed and result.failed_component == component
            assert f"input {variable} = nan refused" in result.error, result.error
            assert result.failed_at == 0.5
            assert result.data[-1, 0] <= 0.5 and len(result.data) >= 50


def test_faults_act_alike_on_pythonfmu_and_c_fmus(fmu_dir, c_fmu_dir, tmp_path):
    """The stuck fault on the C FMUs of the same loop: the input is held the same way."""
    text = LOOP.replace('fmu = "InnerFinalController"',
                        f'fmu = "{c_fmu_dir / "InnerFinalController.fmu"}"').replace(
        'fmu = "InnerNonlinearPlant"', f'fmu = "{c_fmu_dir / "InnerNonlinearPlant.fmu"}"')
    result = run(load_scenario(write(tmp_path, fault(FREEZE, kind="stuck", duration=0.3, at=1.0),
                                     text)))
    assert result.completed, result.error
    t, x, u = columns(result, "time", "inner_plant.position", "inner_controller.position")
    during = (t >= 1.0 - 1e-9) & (t < 1.3 - 1e-9)
    assert np.all(u[during] == x[t == 1.0][0]) and np.ptp(x[during]) > 0.03
    assert np.array_equal(u[~during], x[~during])


def test_a_run_without_events_is_unchanged_by_an_event_that_does_nothing(fmu_dir, tmp_path):
    """A gain of 1 from the start: the events path gives the lean loop's rows bit for bit."""
    lean = run(load_scenario(write(tmp_path)))
    same = run_with(tmp_path, fault(FREEZE, kind="gain", value=1.0, at=0.0))
    assert np.array_equal(lean.data, same.data)


# -- set, log, when, for, stop ------------------------------------------------------------

def test_a_set_acts_from_its_point_and_the_same_value_changes_nothing(fmu_dir, tmp_path):
    """kP set at 1.0 s: the voltage equals the run without it up to 1.0 s exclusive and
    differs after; set to the tuning file's own kP, the run is the run without (the
    controller keeps the file's other gains: a mid-run set replaces that gain only)."""
    from controllers.tuning_file import read_tuning_file

    kp = read_tuning_file(TUNED / "inner.toml", "inner", "final")["kP"]
    lean = run(load_scenario(write(tmp_path)))
    same = run_with(tmp_path, f"[[events]]\nat = 1.0\nset = {{ 'inner_controller.kP' = {kp!r} }}\n")
    assert np.array_equal(lean.data, same.data)
    stepped = run_with(tmp_path, "[[events]]\nat = 1.0\nset = { 'inner_controller.kP' = 200.0 }\n")
    t = lean.column("time")
    v0, v1 = lean.column("inner_controller.voltage"), stepped.column("inner_controller.voltage")
    assert np.array_equal(v0[t < 1.0 - 1e-9], v1[t < 1.0 - 1e-9])
    assert v0[t == 1.0][0] != v1[t == 1.0][0]
    assert stepped.events == [FiredEvent(1.0, "events[0]", "set inner_controller.kP = 200.0")]


def test_when_with_for_fires_where_the_recorded_condition_has_held_that_long(fmu_dir,
                                                                           tmp_path):
    """The firing time, computed here from the recorded rows: the first point where the
    position has been above 4.9 rad at every point of the last 0.05 s."""
    events = ("[[events]]\nname = 'far'\nwhen = 'inner_plant.position > 4.9'\nfor = 0.05\n"
              "log = 'beyond 4.9 rad'\n")
    fired = []
    result = run_with(tmp_path, events, on_event=fired.append)
    t, x = columns(result, "time", "inner_plant.position")
    above = x > 4.9
    first = next(n for n in range(5, t.size) if above[n - 5:n + 1].all())
    assert fired == result.events
    assert [(e.time, e.event) for e in fired] == [(t[first], "far")] * 2
    assert fired[1].what == "log: beyond 4.9 rad"
    assert [r.text for r in result.log if r.component == "events"] == [
        f"t = {t[first]:.6g} s: far: {e.what}" for e in fired]


def test_a_stop_on_the_mrms_ends_the_run_there_and_fails_it(fmu_dir, tmp_path, capsys):
    """stop when max_mrms.inner > 1.2 mrad: the run ends at the first point where the mRMS
    (4.3) of the recorded rows exceeds it, with the reason; exit code 1; events.csv."""
    events = "[[events]]\nwhen = 'max_mrms.inner > 1.2e-3'\nstop = 'inner gimbal lost it'\n"
    path = write(tmp_path, events)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 1
    with (out / "results.csv").open() as f:
        rows = np.array([[float(v) for v in r] for r in list(csv.reader(f))[1:]])
    mrms = moving_rms(rows[1:, 1] - rows[1:, 2], 50)
    assert mrms[-1] > 1.2e-3 and np.all(mrms[:-1] <= 1.2e-3)
    with (out / "events.csv").open() as f:
        events_csv = list(csv.reader(f))
    t_stop = rows[-1, 0]
    assert events_csv[0] == ["time", "event", "what"]
    assert [float(events_csv[-1][0]), events_csv[-1][1]] == [t_stop, "events[0]"]
    assert events_csv[-1][2] == "stop: inner gimbal lost it"
    err = capsys.readouterr().err
    assert f"stopped by events[0] at t = {t_stop:.6g} s: inner gimbal lost it" in err


def test_set_of_an_unconnected_input_is_recorded(fmu_dir, tmp_path):
    """A set point given as a start value and stepped by an event: the recorded input shows
    it, and the gimbal follows."""
    text = LOOP.replace('"setpoint.inner -> inner_controller.setpoint",\n', "").replace(
        'parameters = { initial_position = 4.805 }', 'parameters = { initial_position = 4.9 }'
    ).replace(f'parameters = {{ tuning_file = "{TUNED / "inner.toml"}" }}',
              f'parameters = {{ tuning_file = "{TUNED / "inner.toml"}" }}\n'
              'start = { setpoint = 4.9 }').replace(
        'setpoint = "setpoint.inner"', 'setpoint = "inner_controller.setpoint"').replace(
        'record = ["setpoint.inner",', 'record = ["inner_controller.setpoint",')
    step = "[[events]]\nat = 0.5\nset = { 'inner_controller.setpoint' = 4.95 }\n"
    result = run_with(tmp_path, step, text=text)
    t, sp, x = columns(result, "time", "inner_controller.setpoint", "inner_plant.position")
    assert np.all(sp[t < 0.5 - 1e-9] == 4.9) and np.all(sp[t >= 0.5 - 1e-9] == 4.95)
    assert abs(x[-1] - 4.95) < 5e-3 < abs(x[t == 0.5][0] - 4.95)




def test_an_fmu_that_accepts_a_nan_stops_the_run_too(fmu_dir, tmp_path):
    """A third-party FMU (tests/support/scenarios.py's Failer, failing only at t = 10 s) takes the
    NaN of a nan fault without complaint: the master stops the run at the fault's first
    point, naming the component and the input."""
    from pythonfmu.builder import FmuBuilder

    from tests.support.scenarios import FAILER

    script = tmp_path / "Failer.py"
    script.write_text(FAILER)
    FmuBuilder.build_FMU(script, dest=tmp_path, needsExecutionTool=False)
    text = LOOP.replace(f'    "{DRIVE}",\n', f'    "{DRIVE}",\n'
                        '    "inner_plant.position -> failer.u",\n') + \
        '\n[components.failer]\nfmu = "Failer.fmu"\nparameters = { fail_at = 10.0 }\n'
    result = run(load_scenario(write(tmp_path, fault("inner_plant.position -> failer.u",
                                                      kind="nan", duration=0.1), text)))
    assert not result.completed and result.failed_component == "failer"
    assert result.error.startswith("failer: accepted input u = nan at t = 0.5 s (a fault of "
                                   "kind nan): an FMU must refuse a non-finite input (status "
                                   "fmi2Error)")
    assert result.failed_at == 0.5


def test_every_declared_fault_kind_is_applied_by_the_master():
    """Each kind of cosim/signal_faults.py's FAULT_KINDS that acts on a connection has its
    action (the parameters of its documented example), and the link's kind has none."""
    import tomllib

    from cosim.signal_faults import FAULT_KINDS, ActiveFault

    for kind in FAULT_KINDS.values():
        params = tomllib.loads(f"f = {kind.example}")["f"]
        active = ActiveFault(kind.name, {p.name: params[p.name] for p in kind.parameters})
        if kind.on_link:
            with pytest.raises(ValueError, match="does not act on a connection"):
                active.apply(1.0)
            continue
        active.start()
        if active.observes:
            active.observe(1.0)
        assert isinstance(active.apply(1.0), float), kind.name
