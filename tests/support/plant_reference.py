"""Independent reference for the plant tests: the thesis equations written out again as a
plain right-hand side and integrated by scipy's solve_ivp at tight tolerance, with the
dead-zone gate located by solve_ivp's event finder (not by the closed form the plants use).

Only the thesis *equations* are shared with the code under test; the numbers come from the
same parameter files.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from models.params import ParameterSet


def _poly(coefficients, u):
    return float(np.polyval(coefficients, u))


def inner_load_torque(p: ParameterSet, u_a: float, omega: float) -> float:
    """(3.16)-(3.19), with the domain rule: t1(u) u held at the edge of the fitted range."""
    if u_a == 0.0:
        edges = p.value("nonlinear.t0.zero_voltage_rate_edges")
        values = p.value("nonlinear.t0.zero_voltage_values")
        band = sum(1 for e in edges if omega >= e)
        return values[band] * omega**2
    name = "positive" if u_a > 0 else "negative"
    lo, hi = p[f"nonlinear.t1.{name}"].domain
    u = min(max(u_a, lo), hi)
    t0 = p.value(f"nonlinear.t0.{name}_voltage")
    return t0 * omega**2 + _poly(p.value(f"nonlinear.t1.{name}"), u) * u


def outer_load_torque_low_band(p: ParameterSet, u_a: float, omega: float) -> float:
    """(3.27) with the lowest voltage band of (3.29) (|u_a| <= 0.2 V, where the rows of
    (3.28) equal the band row, so the schedule's memory never matters)."""
    t2, t4, t5, t6 = p.value("nonlinear.bands.rows")[0]
    thr = p.value("nonlinear.rate_threshold")
    if u_a != 0.0:
        return t5 if omega < 0.0 else t6 * omega
    if omega <= -thr:
        return p.value("nonlinear.t1") * omega + t2
    if omega >= thr:
        return (p.value("nonlinear.t3") * omega + p.value("nonlinear.t7")) * omega + t4
    return -p.value("nonlinear.hold_torque") / thr * omega


def stop_torque(p: ParameterSet, theta: float, omega: float) -> float:
    """(3.11) in restoring form plus the reconstructed damper."""
    lo, hi = p.value("travel.lower"), p.value("travel.upper")
    k, c = p.value("limit_stop.stiffness"), p.value("limit_stop.damping")
    if theta < lo:
        return k * (theta - lo) + c * omega
    if theta > hi:
        return k * (theta - hi) + c * omega
    return 0.0


def nonlinear_rhs(p: ParameterSet, load, extra=None):
    """(3.1)-(3.3) with the input filter and T_LG acting with the motor torque; ``extra``,
    if given, is a further torque ``extra(theta, omega)`` (N.m) acting like the motor's."""
    R, L, K = p.value("motor.R"), p.value("motor.L"), p.value("motor.K")
    J, B = p.value("motor.J"), p.value("motor.B")
    a = 2 * math.pi * p.value("input.filter_hz")

    def rhs(t, y, u_i, gate):
        u_f, i, omega, theta = y
        u_a = u_f if gate else 0.0
        torque = load(p, u_a, omega) - stop_torque(p, theta, omega)
        if extra is not None:
            torque += extra(theta, omega)
        return [a * (u_i - u_f), (u_a - R * i - K * omega) / L,
                (K * i - B * omega + torque) / J, omega]

    return rhs


def simplified_rhs(p: ParameterSet):
    """(3.21)/(3.22) and (3.31)/(3.32), gain held at the edge of its fitted range."""
    a = 2 * math.pi * p.value("input.filter_hz")
    c = 2 * math.pi * p.value("simplified.lowpass_hz")

    def gain(u):
        name = "gain_positive" if u > 0 else "gain_negative"
        lo, hi = p[f"simplified.{name}"].domain
        return _poly(p.value(f"simplified.{name}"), min(max(u, lo), hi))

    def rhs(t, y, u_i, gate):
        u_f, w, _ = y
        gamma = gain(u_f) * u_f if gate else 0.0
        return [a * (u_i - u_f), c * (gamma - w), w]

    return rhs


def integrate(rhs, x0, voltages, dt: float, dead_zone: float, rtol=1e-10, atol=1e-12):
    """Integrate ``rhs`` over piecewise-constant ``voltages`` (one per ``dt``); returns the
    state at the end of each interval. The gate (|u_f| > dead_zone) is switched at events."""
    x = np.array(x0, dtype=float)
    gate = abs(x[0]) > dead_zone
    out = []
    for k, u in enumerate(voltages):
        t, t_end = k * dt, (k + 1) * dt
        while t < t_end - 1e-15:
            def event(t, y, u_i, g):
                return abs(y[0]) - dead_zone
            event.terminal = True
            event.direction = -1 if gate else 1
            sol = solve_ivp(rhs, (t, t_end), x, args=(u, gate), method="Radau", rtol=rtol,
                            atol=atol, events=event if dead_zone > 0 else None)
            if sol.status == 1:
                t, x, gate = sol.t_events[0][0], sol.y_events[0][0].copy(), not gate
            else:
                if sol.status != 0:
                    raise RuntimeError(f"reference integration failed: {sol.message}")
                t, x = t_end, sol.y[:, -1].copy()
        out.append(x.copy())
    return np.array(out)


def integrate_stick_slip(p: ParameterSet, x0, voltages, dt: float, coulomb: float,
                         stribeck: float = 0.0, velocity: float = 1.0, extra=None,
                         rtol=1e-10, atol=1e-12):
    """The calibration base model (DESIGN of models/friction.py) integrated phase by phase
    with solve_ivp: the dead-zone gate, the break-away (|every other torque at rest| reaches
    Fc + Fs) and the stop of a sliding gimbal (its rate reaching zero) are all located by
    solve_ivp's event finder, and each phase has its own right-hand side (stuck: the
    mechanics frozen). ``extra(theta, omega)`` is a further torque (N.m).

    Written from the friction law, not from the plant code: Karnopp's model with an exact
    rest state. Returns the state ``[u_f, i, omega, theta]`` at the end of each interval.
    """
    R, L, K = p.value("motor.R"), p.value("motor.L"), p.value("motor.K")
    J, B = p.value("motor.J"), p.value("motor.B")
    a = 2 * math.pi * p.value("input.filter_hz")
    dz = p.value("input.dead_zone")
    breakaway = coulomb + stribeck
    more = extra if extra is not None else (lambda th, w: 0.0)

    def at_rest(y, gate):
        return K * y[1] + more(y[3], 0.0) - stop_torque(p, y[3], 0.0)

    def rhs(t, y, u, gate, slip):
        u_f, i, omega, theta = y
        u_a = u_f if gate else 0.0
        if slip == 0:
            return [a * (u - u_f), (u_a - R * i) / L, 0.0, 0.0]
        sliding = coulomb + stribeck * math.exp(-(omega / velocity) ** 2)
        torque = K * i - B * omega - slip * sliding + more(theta, omega) - \
            stop_torque(p, theta, omega)
        return [a * (u - u_f), (u_a - R * i - K * omega) / L, torque / J, omega]

    x = np.array(x0, dtype=float)
    gate = abs(x[0]) > dz
    slip = 0 if abs(at_rest(x, gate)) <= breakaway and x[2] == 0.0 else \
        (1 if x[2] > 0 or (x[2] == 0 and at_rest(x, gate) > 0) else -1)
    out = []
    for k, u in enumerate(voltages):
        t, t_end = k * dt, (k + 1) * dt
        while t < t_end - 1e-15:
            def gate_event(t, y, u, g, s):
                return abs(y[0]) - dz
            gate_event.terminal = True
            gate_event.direction = -1 if gate else 1

            def friction_event(t, y, u, g, s):
                return abs(at_rest(y, g)) - breakaway if s == 0 else y[2]
            friction_event.terminal = True
            friction_event.direction = 1 if slip == 0 else -slip
            events = [friction_event] + ([gate_event] if dz > 0 else [])
            sol = solve_ivp(rhs, (t, t_end), x, args=(u, gate, slip), method="Radau",
                            rtol=rtol, atol=atol, events=events)
            if sol.status == 1:
                hit = [(te[0], j) for j, te in enumerate(sol.t_events) if te.size]
                t, j = min(hit)
                x = sol.y_events[j][0].copy()
                if j == 1:
                    gate = not gate
                elif slip == 0:
                    slip = 1 if at_rest(x, gate) > 0 else -1
                else:
                    x[2] = 0.0
                    torque = at_rest(x, gate)
                    slip = 0 if abs(torque) <= breakaway else (1 if torque > 0 else -1)
            else:
                if sol.status != 0:
                    raise RuntimeError(f"reference integration failed: {sol.message}")
                t, x = t_end, sol.y[:, -1].copy()
        out.append(x.copy())
    return np.array(out)


def integrate_edge_slide(p: ParameterSet, x0, voltages, dt: float, t2: float, t4: float,
                         rtol=1e-10, atol=1e-12):
    """The outer gimbal with no voltage, (3.27) and the end stops, integrated branch by
    branch with solve_ivp and Filippov's rule at the rate edges ``-+threshold``, written
    from the rule and not from the plant code.

    Each phase has the branch of (3.27) and the end stop's engagement fixed; solve_ivp's
    event finder locates the rate reaching an edge of the branch and the position reaching
    an end of the travel. At an edge, with ``T_o`` every torque but the load's at the edge
    rate (motor, viscous, end stop) and ``L-``, ``L+`` the load's one-sided values below
    and above it: if ``-L- < T_o < -L+`` both sides point into the edge and the gimbal
    slides on it, a phase of the reduced system (the rate fixed on the edge, the position
    advancing at it) that ends where ``T_o`` reaches ``-L-`` (it leaves downwards) or
    ``-L+`` (upwards); otherwise it crosses. ``t2``, ``t4``: the (3.27) constants of the
    branches below and above the hold band. The voltages must keep the dead-zone gate
    closed (``|u_f| < dead zone`` throughout). Returns the state ``[u_f, i, omega,
    theta]`` at the end of each interval, and the slides as ``(start, end, edge)`` times.
    """
    R, L, K = p.value("motor.R"), p.value("motor.L"), p.value("motor.K")
    J, B = p.value("motor.J"), p.value("motor.B")
    a = 2 * math.pi * p.value("input.filter_hz")
    thr = p.value("nonlinear.rate_threshold")
    hold = p.value("nonlinear.hold_torque") / thr
    t1, t3, t7 = (p.value(f"nonlinear.{n}") for n in ("t1", "t3", "t7"))
    lower, upper = p.value("travel.lower"), p.value("travel.upper")
    k, c = p.value("limit_stop.stiffness"), p.value("limit_stop.damping")
    edges = (-thr, thr)

    def load(branch, omega):
        if branch == 0:
            return t1 * omega + t2
        if branch == 2:
            return (t3 * omega + t7) * omega + t4
        return -hold * omega

    def stop(side, theta, omega):  # side: 0 below the travel, 1 inside, 2 above
        return 0.0 if side == 1 else k * (theta - (lower if side == 0 else upper)) + c * omega

    def others(y, side):  # T_o: every torque but the load's
        return K * y[1] - B * y[2] - stop(side, y[3], y[2])

    def rhs(t, y, u, branch, side, slide):
        dw = 0.0 if slide else (others(y, side) + load(branch, y[2])) / J
        return [a * (u - y[0]), (-R * y[1] - K * y[2]) / L, dw, y[2]]

    def event(fn, direction):
        def g(t, y, *args):
            return fn(y)
        g.terminal, g.direction = True, direction
        return g

    x = np.array(x0, dtype=float)
    branch = int(np.searchsorted(edges, x[2], side="right"))
    side = 0 if x[3] < lower else 2 if x[3] > upper else 1
    slide = None  # the index of the edge slid on
    out, slides = [], []
    for n, u in enumerate(voltages):
        t, t_end = n * dt, (n + 1) * dt
        while t < t_end - 1e-15:
            events = [event(lambda y: y[3] - lower, 1 if side == 0 else -1),
                      event(lambda y: y[3] - upper, -1 if side == 2 else 1)]
            if slide is None:
                if branch > 0:
                    events.append(event(lambda y, e=edges[branch - 1]: y[2] - e, -1))
                if branch < 2:
                    events.append(event(lambda y, e=edges[branch]: y[2] - e, 1))
            else:
                lo, hi = -load(slide, edges[slide]), -load(slide + 1, edges[slide])
                events += [event(lambda y, s=side, v=lo: others(y, s) - v, -1),
                           event(lambda y, s=side, v=hi: others(y, s) - v, 1)]
            sol = solve_ivp(rhs, (t, t_end), x, args=(u, branch, side, slide is not None),
                            method="Radau", rtol=rtol, atol=atol, events=events)
            if sol.status == 1:
                t, j = min((te[0], j) for j, te in enumerate(sol.t_events) if te.size)
                x = sol.y_events[j][0].copy()
                if j < 2:  # an end of the travel
                    x[3] = lower if j == 0 else upper
                    side = (1 if side == 0 else 0) if j == 0 else (1 if side == 2 else 2)
                    if slide is not None:
                        lo, hi = -load(slide, edges[slide]), -load(slide + 1, edges[slide])
                        torque = others(x, side)
                        if not lo < torque < hi:
                            slides[-1][1] = t
                            branch, slide = (slide + 1 if torque >= hi else slide), None
                elif slide is None:  # an edge reached: slide on it, or cross it
                    e = branch - 1 if j == 2 and branch > 0 else branch
                    x[2] = edges[e]
                    lo, hi = -load(e, edges[e]), -load(e + 1, edges[e])
                    if lo < others(x, side) < hi:
                        slide = e
                        slides.append([t, None, edges[e]])
                    else:
                        branch = e + 1 if branch == e else e
                else:  # the slide ends: the gimbal leaves to the side T_o pushes it
                    slides[-1][1] = t
                    branch, slide = (slide if j == 2 else slide + 1), None
            else:
                if sol.status != 0:
                    raise RuntimeError(f"reference integration failed: {sol.message}")
                t, x = t_end, sol.y[:, -1].copy()
        out.append(x.copy())
    return np.array(out), [tuple(s) for s in slides]
