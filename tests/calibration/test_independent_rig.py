"""Tests of the independent test rig (tests/support/independent_rig) against independent references.

The references are scipy.integrate.solve_ivp solutions of the same equations written out here
again (the filter as a state, the friction phases restarted at terminal events), closed-form
sensor facts, and the catalogue's own design rules checked on the written data.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tests.support.independent_rig import (
    CANDIDATES,
    INNER,
    OUTER,
    OUTSIDE,
    Plant,
    Sensors,
    all_cases,
    alpha_beta,
    breakaway_torque,
    build_case,
    case_named,
    make_case,
    settle,
    simulate,
    simulate_run,
    static_torque,
    write_case,
)
from tests.support.independent_rig.cases import HEADER

LSB = 2.0 * math.pi / 65536
T = 0.01

# --------------------------------------------------------------------------------------------
# references


def _linear_reference(pl: Plant, voltage: np.ndarray, theta0: float, delay: float = 0.0):
    """Linear model (no friction, no dead zone) by solve_ivp, restarted at every input change."""
    a = 2.0 * math.pi * pl.filter_hz
    n = len(voltage)
    breaks = sorted({k * T for k in range(n + 1)} | {k * T + delay for k in range(n)})
    breaks = [b for b in breaks if b <= n * T]

    def u_at(t):  # the voltage reaching the filter just after t
        k = math.floor((t - delay) / T + 1e-9)
        return float(voltage[k]) if 0 <= k < n else 0.0

    y = np.array([0.0, 0.0, 0.0, theta0])
    out = {0.0: y.copy()}
    for ta, tb in itertools.pairwise(breaks):
        u = u_at(ta)

        def rhs(t, z, u=u):
            return [
                a * (u - z[0]),
                (z[0] - pl.R * z[1] - pl.K * z[2]) / pl.L,
                (pl.K * z[1] - pl.B * z[2]) / pl.J,
                z[2],
            ]

        sol = solve_ivp(rhs, (ta, tb), y, method="DOP853", rtol=1e-10, atol=1e-13)
        y = sol.y[:, -1].copy()
        out[round(tb, 9)] = y.copy()
    return np.array([out[round(k * T, 9)] for k in range(n)])


def _stick_slip_reference(pl: Plant, voltage: np.ndarray, theta0: float, extra=None):
    """Dead zone, Coulomb (+ Stribeck) friction with a rest state and a torque extra(theta, t),
    by solve_ivp restarted at every input change and at terminal events: break-away (stuck),
    omega = 0 (sliding) and the filtered voltage crossing the dead zone.

    Returns the states (u_f, i, omega, theta) at the samples and the number of stick and
    reversal events."""
    a = 2.0 * math.pi * pl.filter_hz
    fb = pl.coulomb + pl.stribeck_torque
    ext = extra or (lambda th, t: 0.0)
    y = np.array([0.0, 0.0, 0.0, theta0])
    stuck, s = True, 1.0
    passing = False
    out = []
    counts = {"break": 0, "stick": 0, "reverse": 0}
    for k, u in enumerate(voltage):
        t, tend = k * T, (k + 1) * T
        out.append(y.copy())
        while t < tend:

            def ua(uf, passing=passing):
                return uf if passing else 0.0

            if stuck:

                def rhs(tt, z, ua=ua, u=u):
                    return [a * (u - z[0]), (ua(z[0]) - pl.R * z[1]) / pl.L, 0.0, 0.0]

                def ev(tt, z):
                    return abs(pl.K * z[1] + ext(z[3], tt)) - fb

                ev.direction = 1
            else:

                def rhs(tt, z, ua=ua, u=u, s=s):
                    fr = pl.coulomb
                    if pl.stribeck_torque:
                        fr += pl.stribeck_torque * math.exp(-((z[2] / pl.stribeck_velocity) ** 2))
                    torque = pl.K * z[1] - pl.B * z[2] - s * fr + ext(z[3], tt)
                    return [
                        a * (u - z[0]),
                        (ua(z[0]) - pl.R * z[1] - pl.K * z[2]) / pl.L,
                        torque / pl.J,
                        z[2],
                    ]

                def ev(tt, z, s=s):
                    return s * z[2]

                ev.direction = -1
            ev.terminal = True

            def dz_event(tt, z):
                return abs(z[0]) - pl.dead_zone

            dz_event.terminal = True
            dz_event.direction = -1 if passing else 1
            sol = solve_ivp(
                rhs, (t, tend), y, method="DOP853", rtol=1e-10, atol=1e-13, events=[ev, dz_event]
            )
            t, y = sol.t[-1], sol.y[:, -1].copy()
            if sol.status == 0:
                break
            if len(sol.t_events[0]):
                if stuck:
                    stuck = False
                    s = math.copysign(1.0, pl.K * y[1] + ext(y[3], t))
                    counts["break"] += 1
                else:
                    y[2] = 0.0
                    tnet = pl.K * y[1] + ext(y[3], t)
                    if abs(tnet) <= fb:
                        stuck = True
                        counts["stick"] += 1
                    else:
                        s = math.copysign(1.0, tnet)
                        counts["reverse"] += 1
            else:
                passing = not passing
    return np.array(out), counts


WIDE = {"lower": -100.0, "upper": 100.0}  # no end stop in reach of the references


def _steps(n, *pieces):
    u = np.zeros(n)
    for k0, k1, v in pieces:
        u[k0:k1] = v
    return u


# --------------------------------------------------------------------------------------------
# the integrator


@pytest.mark.parametrize("delay", [0.0, 0.0153])
def test_linear_model_matches_solve_ivp(delay):
    pl = INNER.replace(coulomb=0.0, dead_zone=0.0, delay=delay, **WIDE)
    rng = np.random.default_rng(5)
    u = _steps(120, (10, 30, 0.6), (30, 45, -0.9), (60, 75, 0.35))
    u[80:100] = rng.uniform(-1.0, 1.0, 20)
    traj = simulate(pl, u, 4.9, settle_first=False)
    ref = _linear_reference(pl, u, 4.9, delay)
    assert np.max(np.abs(traj.theta - ref[:, 3])) < 1e-6
    assert np.max(np.abs(traj.omega - ref[:, 2])) < 1e-6
    assert np.max(np.abs(traj.current - ref[:, 1])) < 1e-6
    assert np.max(np.abs(traj.filtered_voltage - ref[:, 0])) < 1e-9
    assert np.ptp(traj.theta) > 0.05  # it did move


def _break_voltage(pl: Plant, ratio: float) -> float:
    """The voltage whose stall torque K u / R is ``ratio`` times the break-away torque."""
    return ratio * pl.breakaway * pl.R / pl.K


def test_below_breakaway_the_gimbal_stays_exactly_at_rest():
    pl = INNER.replace(coulomb=0.008)  # so that the voltage clears the dead zone
    u0 = _break_voltage(pl, 0.95)
    assert u0 > 1.2 * pl.dead_zone
    start = 4.9712345678
    traj = simulate(pl, _steps(150, (20, 120, u0)), start)
    assert np.all(traj.theta == start)  # to the bit
    assert np.all(traj.omega == 0.0)
    assert np.all(traj.stuck)
    assert traj.theta_min == traj.theta_max == start
    # the torque did reach 95 % of the break-away torque
    assert pl.K * traj.current.max() == pytest.approx(0.95 * pl.breakaway, rel=1e-3)


def test_above_breakaway_it_moves_and_a_decelerating_slide_sticks_for_good():
    pl = INNER.replace(coulomb=0.008)
    u0 = _break_voltage(pl, 1.1)
    start = 4.9712345678
    traj = simulate(pl, _steps(200, (20, 60, u0)), start)
    assert traj.theta.max() > start + 10 * LSB
    moving = np.flatnonzero(traj.omega != 0.0)
    assert moving.size and moving[-1] < 120  # it stopped after the step ...
    after = slice(moving[-1] + 1, None)
    assert np.all(traj.stuck[after])  # ... and stays stuck:
    assert np.all(traj.omega[after] == 0.0)
    assert np.all(traj.theta[after] == traj.theta[moving[-1] + 1])


@pytest.mark.parametrize(
    ("name", "plant", "extra"),
    [
        ("coulomb", INNER.replace(**WIDE), None),
        (
            "stribeck",
            OUTER.replace(stribeck_torque=0.003, stribeck_velocity=0.05, **WIDE),
            None,
        ),
        (
            "spring+bias+cogging",
            OUTER.replace(
                spring_stiffness=0.05,
                spring_rest=1.99,
                bias=0.001,
                cogging_amplitude=0.002,
                cogging_cycles=50.0,
                cogging_phase=0.3,
                **WIDE,
            ),
            lambda th, t: -0.05 * (th - 1.99) + 0.001 + 0.002 * math.sin(50.0 * th + 0.3),
        ),
    ],
)
def test_stick_slip_run_matches_solve_ivp_with_events(name, plant, extra):
    start = 4.97 if plant.J == INNER.J else 1.97
    # a step, a reversal straight from sliding, a stick, a barely-breaking step, rest
    u = _steps(200, (10, 30, 0.6), (30, 45, -0.8), (45, 70, 0.0), (70, 90, 0.3), (130, 150, -0.4))
    traj = simulate(plant, u, start, settle_first=False)
    ref, counts = _stick_slip_reference(plant, u, start, extra)
    assert counts["stick"] >= 2 and counts["break"] >= 2, counts
    assert counts["reverse"] >= 1 or name != "coulomb", counts
    err = np.max(np.abs(traj.theta - ref[:, 3]))
    assert err < 2e-6, f"{name}: {err:.3g} rad"
    assert np.max(np.abs(traj.current - ref[:, 1])) < 1e-5
    # where the reference is at rest, so is the rig, exactly
    rest = ref[:, 2] == 0.0
    assert np.mean(traj.omega[rest] == 0.0) > 0.95


def test_settling_leaves_a_spring_held_by_friction():
    pl = OUTER.replace(spring_stiffness=0.08, spring_rest=1.96)
    position, duration = settle(pl, 2.05)
    assert duration > 0.2  # it moved first
    assert abs(static_torque(pl, position)) <= breakaway_torque(pl, position)
    assert abs(position - 1.96) <= pl.breakaway / 0.08 + 1e-12
    traj = simulate(pl, np.zeros(50), 2.05)
    assert traj.start_position == position
    assert np.all(traj.theta == position) and np.all(traj.omega == 0.0)


def test_a_torque_beyond_friction_comes_to_rest_against_the_end_stop():
    pl = INNER.replace(bias=0.01)
    position, _ = settle(pl, 5.0, max_time=20.0)
    excess = position - pl.upper
    assert (0.01 - pl.breakaway) / 50.0 - 1e-9 <= excess <= (0.01 + pl.breakaway) / 50.0 + 1e-9


# --------------------------------------------------------------------------------------------
# sensors


def test_sensor_quantisation_steps():
    pl = INNER
    u = _steps(200, (20, 40, 0.7), (100, 120, -0.7))
    run = simulate_run(pl, u, 4.95, seed=3)
    m = run.measurement
    counts = m.position / LSB
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6
    steps = np.diff(np.unique(np.round(counts)))
    assert steps.min() == 1.0  # one count is the step
    milli = m.current * 1000.0
    assert np.max(np.abs(milli - np.round(milli))) < 1e-9
    assert np.min(np.diff(np.unique(np.round(milli)))) == 1.0
    # without noise, exactly the rounded truth
    quiet = Sensors(position_noise=0.0, current_noise=0.0)
    m0 = simulate_run(pl, u, 4.95, sensors=quiet).measurement
    assert np.array_equal(m0.position, np.round(run.trajectory.theta / LSB) * LSB)
    assert np.array_equal(m0.current, np.round(run.trajectory.current * 1000.0) / 1000.0)


def test_current_offset_and_noise_levels():
    sensors = Sensors(position_noise=1e-3, current_noise=0.02, current_offset=0.0137)
    run = simulate_run(INNER, np.zeros(4000), 4.95, sensors=sensors, seed=11)
    m = run.measurement
    assert np.mean(m.current) == pytest.approx(0.0137, abs=1e-3)
    assert np.std(m.current) == pytest.approx(0.02, rel=0.05)
    assert np.std(m.position - 4.95) == pytest.approx(1e-3, rel=0.05)
    quiet = Sensors(position_noise=0.0, current_noise=0.0, current_offset=-0.0137)
    m0 = simulate_run(INNER, np.zeros(20), 4.95, sensors=quiet).measurement
    assert np.all(m0.current == -0.014)


def test_alpha_beta_converges_to_a_ramp():
    rate = 0.37
    y = 5.0 + rate * T * np.arange(400)
    v = alpha_beta(y, T, 0.4, 0.06)
    assert v[0] == 0.0
    assert abs(v[-1] - rate) < 1e-9
    assert np.all(np.abs(v[300:] - rate) < 1e-8)
    # quantised ramp: the estimate averages the counts
    vq = alpha_beta(np.round(y / LSB) * LSB, T, 0.4, 0.06)
    assert abs(np.mean(vq[200:]) - rate) < 1e-4


# --------------------------------------------------------------------------------------------
# the catalogue


def test_catalogue_structure():
    cases = all_cases()
    names = [c.name for c in cases]
    assert len(cases) == 3 * 2 * (6 * 3 + 1 + 3)
    assert len(set(names)) == len(names)
    assert {"outer-harness_spring-medium-s1", "inner-none-s0", "outer-vibration-s2"} <= set(names)
    for c in cases:
        assert case_named(c.name) == c
        assert c.listed == (c.effect in CANDIDATES)
        if c.effect in CANDIDATES:
            assert c.size in ("small", "medium", "large")
            assert c.main_parameter in c.parameters
        else:
            assert c.size is None
            assert c.effect is None or c.effect in OUTSIDE
    for axis in ("inner", "outer"):
        for effect in CANDIDATES:
            sizes = [
                abs(make_case(axis, effect, s, 0).main_value) for s in ("small", "medium", "large")
            ]
            assert sizes == sorted(sizes) and sizes[0] < sizes[2]
    spring = [c for c in cases if c.effect == "harness_spring"]
    for c in spring:
        pl = INNER if c.axis == "inner" else OUTER
        assert pl.lower < c.parameters["rest_position"] < pl.upper
    bias_signs = {np.sign(c.parameters["torque"]) for c in cases if c.effect == "torque_bias"}
    assert bias_signs == {-1.0, 1.0}
    with pytest.raises(ValueError):
        case_named("inner-none-large-s0")
    with pytest.raises(ValueError):
        case_named("middle-none-s0")


def test_same_case_gives_identical_bytes(tmp_path):
    case = case_named("outer-cogging-medium-s0")
    a = write_case(case, tmp_path / "a")
    b = write_case(case, tmp_path / "b")
    files = sorted(p.name for p in a.iterdir())
    assert files == [f"run_{k:02d}.csv" for k in range(10)] + ["truth.json"]
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes()
    text = (a / "run_00.csv").read_text().splitlines()
    assert text[0] == HEADER
    first = text[1].split(",")
    assert first[0] == "0.0" and float(text[2].split(",")[0]) == 0.01
    truth = json.loads((a / "truth.json").read_text())
    assert truth["effect"] == "cogging" and truth["main_parameter"] == "amplitude"
    assert truth["main_value"] == 0.0015 and truth["listed"] is True
    assert set(truth["parameters"]) == {
        "J",
        "B",
        "R",
        "L",
        "K",
        "filter_hz",
        "dead_zone",
        "coulomb",
    }
    assert len(truth["runs"]) == 10
    other = write_case(case_named("outer-cogging-medium-s1"), tmp_path / "c")
    assert (other / "run_00.csv").read_bytes() != (a / "run_00.csv").read_bytes()


# The expensive checks run on the seed-0 cases with each effect at its largest size, no effect
# and the outside effects, both gimbals (20 of the 132 cases;
# `python -m tests.support.independent_rig` applies the same design rules to every case when
# it writes them).
CHECKED = [c.name for c in all_cases(seeds=(0,)) if c.size in (None, "large")]

_BUILT: dict = {}


def _built(name):
    if name not in _BUILT:
        _BUILT[name] = build_case(case_named(name))
    return _BUILT[name]


@pytest.mark.parametrize("name", CHECKED)
def test_runs_stay_inside_the_travel_start_at_rest_and_two_barely_break_away(name):
    data = _built(name)
    pl = data.plant
    truth = data.truth()
    assert len(data.runs) == 10
    barely = 0
    for run, m, rt in zip(data.runs, data.measurements, truth["runs"], strict=True):
        tr = run.trajectory
        assert 2.0 - 1e-9 <= run.test.duration <= 3.0 + 1e-9
        # 10 mrad inside the travel: the truth at the integration step's resolution, the data
        assert pl.lower + 0.01 < tr.theta_min and tr.theta_max < pl.upper - 0.01
        assert pl.lower + 0.01 < m.position.min() and m.position.max() < pl.upper - 0.01
        # at rest at the start, and quiet during the initial 0.2 s at 0 V
        assert tr.omega[0] == 0.0 and tr.stuck[0]
        assert abs(m.rate[0]) < 1e-3
        rest = m.time < 0.2 - 1e-9
        assert np.ptp(m.position[rest]) <= 2 * LSB + 1e-12
        assert np.max(np.abs(m.rate[rest])) < 5e-3
        # the amplitudes stay in the experiment's range, the signs vary
        assert 0.2 <= run.test.amplitude <= 0.85
        if rt["barely"]:
            barely += 1
            ratio = rt["stall_torque"] / rt["breakaway_torque"]
            assert 1.1 <= ratio <= 1.4
            assert rt["amplitude"] > truth["parameters"]["dead_zone"]
            k2 = rt["second_step_sample"]
            moved = np.max(np.abs(m.position[:k2] - m.position[0]))
            assert 3 * LSB < moved < 10e-3
            if data.case.effect is None:
                assert np.max(np.abs(m.position - m.position[0])) < 10e-3
    assert barely >= 2
    assert {r.test.first_sign for r in data.runs} == {-1, 1}
    amps = [r.test.amplitude for r in data.runs if not r.barely]
    assert max(amps) - min(amps) > 0.3
