"""The Filippov slide on a rate edge of the load torque (models/nonlinear.py, issue 24),
checked against what the physics demands, independently of the integrator.

The case: 24 V for 120 ms from 2.0 rad drives the outer gimbal into its upper end stop;
at 0 V the stop's spring pushes it back out. At the rate edge -0.005 rad/s the load torque
(3.27) jumps from t2 = 0.018 N.m (below) to the hold band's 0.001 N.m (above), and the
spring's push lies between them: both sides point into the edge, so the gimbal slides on
it, with the load's equivalent torque the value that keeps the rate there, until that
torque, falling with the spring as the gimbal creeps out, reaches the hold band's 0.001
N.m; it then leaves into the hold band and comes to rest.
"""

from __future__ import annotations

import numpy as np
import pytest

from models import load_builtin, make_plant
from tests.support import plant_reference as ref

P = load_builtin("outer")
EDGE = -P.value("nonlinear.rate_threshold")      # -0.005 rad/s
HOLD = P.value("nonlinear.hold_torque")          # 0.001 N.m, the band above the edge
T2 = P.value("nonlinear.bands.rows")[0][0]       # 0.018 N.m, the band below
K, R, B = (P.value(f"motor.{n}") for n in ("K", "R", "B"))
STIFFNESS, DAMPING = P.value("limit_stop.stiffness"), P.value("limit_stop.damping")
UPPER = P.value("travel.upper")
DT = 0.001  # s: one internal step per sample


def creep(off_ms: int = 700):
    """The case sampled every millisecond: time (s), state rows, and per sample the edge
    slid on (NaN when free) and the equivalent torque (NaN when free)."""
    plant = make_plant("outer", "nonlinear")
    plant.reset(2.0)
    volts = [24.0] * 120 + [0.0] * off_ms
    rows, edge, teq = [], [], []
    for v in volts:
        plant.step(v, DT)
        rows.append(list(plant.x))
        on = plant.sliding_edge
        edge.append(np.nan if on is None else on)
        teq.append(np.nan if on is None else plant.equivalent_torque())
    return plant, DT * np.arange(1, len(volts) + 1), np.array(rows), np.array(edge), \
        np.array(teq)


def hand_equivalent_torque(theta, current):
    """The load torque that keeps the rate on the edge, from (3.1d) with domega/dt = 0:
    the end stop's spring and damper (3.11), the viscous torque and the motor torque at the
    edge rate, T_eq = K_s (theta - upper) + c omega_e + B omega_e - K i."""
    return STIFFNESS * (theta - UPPER) + (DAMPING + B) * EDGE - K * current


def test_the_gimbal_slides_on_the_edge_as_filippov_demands():
    _, t, x, edge, teq = creep()
    on = np.flatnonzero(~np.isnan(edge))
    assert on.size > 40, "no slide"
    assert np.all(np.diff(on) == 1), "one slide, not chattering in and out"
    first, last = on[0], on[-1]
    # on the edge: the rate exactly the edge's, the position falling linearly at that rate
    assert np.all(edge[on] == EDGE)
    assert np.all(x[on, 2] == EDGE)
    np.testing.assert_allclose(x[on, 3] - x[first, 3], EDGE * (t[on] - t[first]), atol=1e-12)
    # the equivalent torque lies strictly between the two one-sided torques and is the one
    # the spring and the motor current demand
    assert np.all((HOLD < teq[on]) & (teq[on] < T2))
    np.testing.assert_allclose(teq[on], hand_equivalent_torque(x[on, 3], x[on, 1]),
                               rtol=0, atol=1e-12)
    # the slide began where the gimbal, decelerating in the band below, reached the edge
    assert x[first - 1, 2] < EDGE
    # afterwards: out of the slide into the hold band (-0.005 < omega <= 0), the rate
    # decaying monotonically to rest, never sliding again
    after = x[last + 1:, 2]
    assert np.all((EDGE < after) & (after <= 0.0))
    assert np.all(np.diff(after) >= 0.0)
    assert abs(after[-1]) < 1e-6 and np.isnan(edge[last + 1:]).all()
    assert UPPER - 1e-6 < x[-1, 3] < UPPER + 1e-6  # at rest where the spring lets go


def test_the_slide_ends_where_the_equivalent_torque_reaches_the_hold_band():
    """The instant the slide ends, computed by hand: the position where T_eq, falling with
    the spring, reaches 0.001 N.m, with the armature current settled at -K omega_e / R (0 V,
    the rate fixed); the plant, stepped from a saved state to just before and just after
    that instant, slides before and not after."""
    _, _, x, edge, _ = creep()
    on = np.flatnonzero(~np.isnan(edge))
    last = on[-1]
    current = -K * EDGE / R
    np.testing.assert_allclose(x[last, 1], current, rtol=1e-9)
    theta_end = UPPER + (HOLD - (DAMPING + B) * EDGE + K * current) / STIFFNESS
    assert hand_equivalent_torque(theta_end, current) == pytest.approx(HOLD, abs=1e-13)
    remaining = (x[last, 3] - theta_end) / -EDGE  # s of slide left after the last sample
    assert 0.0 < remaining < DT
    probe = make_plant("outer", "nonlinear")
    probe.reset(2.0)
    for _ in range(120):
        probe.step(24.0, DT)
    for _ in range(last - 119):
        probe.step(0.0, DT)
    saved = probe.get_state()
    assert probe.sliding_edge == EDGE and probe.x == list(x[last])
    for offset, sliding in ((-1e-6, True), (1e-6, False)):
        probe.set_state(saved)
        probe.step(0.0, remaining + offset)
        assert (probe.sliding_edge is not None) is sliding, offset
    # just past the end the gimbal has left upwards, into the hold band
    assert EDGE < probe.rate < EDGE + 1e-6


def test_a_state_saved_mid_slide_runs_on_identically():
    plant = creep(180)[0]
    assert plant.sliding_edge == EDGE
    saved = plant.get_state()
    assert saved[plant.state_names.index("slide.edge")] == 0.0  # the edge -0.005 rad/s

    def rest(p):
        rows = []
        for _ in range(200):
            p.step(0.0, DT)
            rows.append(p.get_state())
        return rows

    first = rest(plant)
    other = make_plant("outer", "nonlinear")
    other.set_state(saved)
    assert other.sliding_edge == EDGE
    assert rest(other) == first


def test_the_slide_equals_solve_ivp_with_filippov_events():
    """Against tests/support/plant_reference.py's branch-by-branch solve_ivp with the
    sliding rule (the edge and the equivalent torque located by solve_ivp's event finder),
    from the plant's state at 250 ms (0 V, the dead-zone gate long closed, the schedule
    (3.28) back at its lowest band)."""
    plant = make_plant("outer", "nonlinear")
    plant.reset(2.0)
    for v in [24.0] * 12 + [0.0] * 13:
        plant.step(v, 0.01)
    assert abs(plant.x[0]) < plant.dead_zone and plant.load.t2 == T2
    volts = [0.0] * 60
    want, slides = ref.integrate_edge_slide(P, plant.x, volts, 0.01, plant.load.t2,
                                            plant.load.t4)
    got, sliding = [], []
    for v in volts:
        plant.step(v, 0.01)
        got.append(list(plant.x))
        sliding.append(plant.sliding_edge is not None)
    got = np.array(got)
    assert len(slides) == 1 and slides[0][2] == EDGE
    start, end, _ = slides[0]
    times = 0.01 * np.arange(1, len(volts) + 1)
    # the same samples on the edge, the same trajectory
    np.testing.assert_array_equal(sliding, (times >= start) & (times < end))
    # the position to 1e-6 rad; the rate to the 1 ms step's error in the damped stop
    # before the slide (3e-6 rad/s), on the edge exactly
    assert np.max(np.abs(got[:, 3] - want[:, 3])) < 1e-6
    assert np.max(np.abs(got[:, 2] - want[:, 2])) < 1e-5
    np.testing.assert_array_equal(got[sliding, 2], want[sliding, 2])


def test_the_gimbal_rests_in_the_stop_on_the_rate_edge_at_zero_under_voltage():
    """With voltage the outer load (3.27) jumps at rate 0 from t5 (below) to t6 omega = 0
    (above); in the voltage band 0.2-0.4 V of (3.29) t5 = +0.001 N.m, so a gimbal driven
    into its upper end stop by 0.3 V comes to rest on that edge: the rate exactly 0, the
    position held, the load's equivalent torque the one that balances the motor and the
    spring, strictly between 0 and t5."""
    plant = make_plant("outer", "nonlinear")
    plant.reset(2.0)
    for _ in range(300):
        plant.step(0.3, 0.01)
    t5 = plant.load.t5
    assert t5 == P.value("nonlinear.bands.rows")[1][2] > 0.0
    assert plant.sliding_edge == 0.0
    positions = []
    for _ in range(50):
        plant.step(0.3, 0.01)
        assert plant.rate == 0.0 and plant.sliding_edge == 0.0
        positions.append(plant.position)
    assert max(positions) - min(positions) < 1e-12 and positions[0] > UPPER
    teq = plant.equivalent_torque()
    # by hand: dω/dt = 0 at ω = 0 with the spring (3.11) and the motor current
    assert teq == pytest.approx(STIFFNESS * (plant.position - UPPER) - K * plant.x[1],
                                abs=1e-12)
    assert 0.0 < teq < t5
