"""Physics and sensors of the independent gimbal test rig.

One gimbal of the two-gimbal flare motion simulator, written from the thesis's equations and
sharing no code with the project under test:

* input: the commanded voltage is held over each sample (zero-order hold), optionally
  delayed by a transport delay ``d`` (0 V before the run), clamped to +-24 V (Sect. 2.2);
* input low-pass (3.13)/(3.24): ``du_f/dt = 2 pi f_c (u_in - u_f)``;
* dead zone (3.14)/(3.25): ``u_a = u_f`` if ``|u_f| > dz`` else 0 (it passes ``u_f`` itself);
* armature (3.1c): ``L di/dt = u_a - R i - K omega``;
* mechanics (3.1d): ``J domega/dt = K i - B omega - T_friction + T_extra - T_stop``,
  ``dtheta/dt = omega``;
* end stops (the rig's choice): beyond the travel a spring of 50 N.m/rad and a damper of
  ``2 sqrt(50 J)`` N.m.s/rad, acting only beyond the ends;
* friction with a true rest state: sliding friction ``(Fc(theta) + Fs exp(-(omega/ws)^2))
  sign(omega)``, break-away torque ``Fc(theta) + Fs``; at rest (omega exactly 0) the gimbal
  stays at rest while ``|T_net| <= Fc + Fs``, ``T_net = K i + T_extra(theta, 0, t) -
  T_stop(theta, 0)``.

Integrator
----------
The filtered voltage is solved exactly (it is a first-order lag of a piecewise-constant
input), so the times at which it crosses the dead zone are known in closed form. Time is cut
at every input change and every dead-zone crossing; in between, (i, omega, theta) are
integrated by the classical fourth-order Runge-Kutta method at a fixed step of at most
``DEFAULT_STEP`` = 20 us. The electrical time constant L/R is 66 to 170 us over the drawn
parameters, so ``h R / L <= 0.3``: well inside RK4's stability region (2.8), with a relative
error of 2e-5 per step on the fast electrical transient, which itself dies out within a few
steps. Against solve_ivp (rtol 1e-10) the position agrees to 1e-9 rad on step tests with
stick-slip (tests/calibration/test_independent_rig.py).

Stick-slip is exact event handling. While sliding in direction ``s`` the friction sign is
held at ``s`` for the whole step; when a step ends with ``s omega <= 0`` the zero crossing is
located inside the step by solving ``omega_RK4(tau) = 0`` for the step length ``tau``
(Illinois regula falsi on the RK4 one-step map, to 1e-13 s), the state is taken at that
instant with ``omega = 0`` exactly, and the gimbal sticks there if ``|T_net| <= Fc + Fs``,
else it slides on in the direction of ``T_net``. While stuck only the current evolves
(``L di/dt = u_a - R i``), ``theta`` is never touched (it stays constant to the bit) and
``omega`` is exactly 0; when ``|T_net|`` exceeds the break-away torque at the end of a step
the break-away instant is located the same way and the gimbal starts sliding in the direction
of ``T_net``. Two tolerances, far below anything measurable: the holding torque is the
break-away torque plus 1e-11 N.m, and a slide whose rate has decayed below 1e-10 rad/s inside
that band is captured at rest (an overdamped approach to a sliding equilibrium, such as against
an end stop, reaches omega = 0 only asymptotically). Entering the end-stop region is not
located (the data sets never reach it).

The sensors (Sect. 2.2) are a 16-bit-per-revolution encoder with white position noise, an
alpha-beta filter on the encoder readings for the rate, and a current sensor with an offset,
white noise and 1 mA rounding, sampled every 10 ms.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numba
import numpy as np

__all__ = [
    "DEFAULT_STEP",
    "INNER",
    "OUTER",
    "PERIOD",
    "STOP_STIFFNESS",
    "VOLTAGE_LIMIT",
    "Measurement",
    "Plant",
    "Run",
    "Sensors",
    "Trajectory",
    "alpha_beta",
    "breakaway_torque",
    "draw_plant",
    "measure",
    "nominal",
    "settle",
    "simulate",
    "simulate_run",
    "static_torque",
]

PERIOD = 0.01
"""Sample period of the rig's microprocessor (s), Sect. 2.2."""

DEFAULT_STEP = 20e-6
"""Largest integration step (s)."""

VOLTAGE_LIMIT = 24.0
"""The driver gives -24 V to +24 V (Sect. 2.2)."""

STOP_STIFFNESS = 50.0
"""End-stop spring (N.m/rad), the rig's choice."""


# --------------------------------------------------------------------------------------------
# parameters


@dataclass(frozen=True)
class Plant:
    """True physical parameters of one gimbal (SI units).

    Parameters
    ----------
    J : float
        Inertia (kg m^2).
    B : float
        Viscous friction (N.m.s/rad).
    R : float
        Armature resistance (ohm).
    L : float
        Armature inductance (H).
    K : float
        Torque / back-EMF constant (N.m/A = V.s/rad).
    filter_hz : float
        Cut-off of the input low-pass (Hz), (3.13)/(3.24).
    dead_zone : float
        Dead zone of the drive (V), (3.14)/(3.25); ``u_a = u_f`` if ``|u_f| > dead_zone``.
    coulomb : float
        Coulomb friction Fc (N.m).
    lower, upper : float
        Travel (rad); the end stops act beyond it.
    stribeck_torque : float
        Stribeck excess Fs (N.m); the break-away torque is ``coulomb + stribeck_torque``.
    stribeck_velocity : float
        Stribeck velocity ws (rad/s).
    spring_stiffness : float
        Harness spring k (N.m/rad): ``T_extra = -k (theta - spring_rest)``.
    spring_rest : float
        Rest position theta0 of the harness spring (rad).
    bias : float
        Constant torque (N.m).
    cogging_amplitude : float
        Cogging amplitude A (N.m): ``T_extra = A sin(n theta + phi)``.
    cogging_cycles : float
        Cogging cycles n per revolution.
    cogging_phase : float
        Cogging phase phi (rad).
    delay : float
        Transport delay of the voltage (s).
    position_friction : float
        Relative modulation a of the Coulomb level with position:
        ``Fc (1 + a sin(2 pi (theta - lower) / (upper - lower)))`` (not a calibration
        candidate).
    vibration_amplitude : float
        Amplitude of a torque periodic in time, ``A sin(2 pi f t + phase)`` (N.m) (not a
        calibration candidate); the phase is given per run.
    vibration_hz : float
        Its frequency f (Hz).
    backlash : float
        Total width b of a play between the gimbal and the encoder (rad) (not a calibration
        candidate): the encoder shaft follows ``theta`` only when the play is taken up
        (backlash operator, the play centred at the start of a simulation).
    stop_stiffness : float
        End-stop spring (N.m/rad); its damper is ``2 sqrt(stop_stiffness J)``.
    """

    J: float
    B: float
    R: float
    L: float
    K: float
    filter_hz: float
    dead_zone: float
    coulomb: float
    lower: float
    upper: float
    stribeck_torque: float = 0.0
    stribeck_velocity: float = 0.1
    spring_stiffness: float = 0.0
    spring_rest: float = 0.0
    bias: float = 0.0
    cogging_amplitude: float = 0.0
    cogging_cycles: float = 0.0
    cogging_phase: float = 0.0
    delay: float = 0.0
    position_friction: float = 0.0
    vibration_amplitude: float = 0.0
    vibration_hz: float = 0.0
    backlash: float = 0.0
    stop_stiffness: float = STOP_STIFFNESS

    @property
    def breakaway(self) -> float:
        """Break-away torque at the nominal Coulomb level, ``Fc + Fs`` (N.m)."""
        return self.coulomb + self.stribeck_torque

    @property
    def span(self) -> float:
        """Length of the travel (rad)."""
        return self.upper - self.lower

    def replace(self, **changes: float) -> Plant:
        """A copy with some parameters changed."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """Every parameter by name."""
        return asdict(self)


# Nominal values of the thesis. Inner (horizontal) gimbal: travel Sect. 2.4.2; R Sect. 3.3.1
# (data sheet 0.611 ohm adjusted to 1.2 ohm); L Sect. 3.3.1 (data sheet 0.119 mH); K Sect. 3.1.1
# (K_i = K_b = 25.9 mN.m/A); J, B Sect. 3.3.1 (J_m, B_m); input filter 20 Hz (3.13); dead zone
# 0.22 V (3.14). The Coulomb friction is not in the thesis: it is the rig's choice.
INNER = Plant(
    J=0.004375,
    B=0.003,
    R=1.2,
    L=0.119e-3,
    K=0.0259,
    filter_hz=20.0,
    dead_zone=0.22,
    coulomb=0.004,
    lower=4.805,
    upper=5.135,
)
"""Nominal inner (horizontal) gimbal."""

# Outer (vertical) gimbal: travel Sect. 2.4.2; R, L, J, B Sect. 3.4.1; K Sect. 3.1.1; filter
# 10 Hz (3.24); dead zone 0.14 V (3.25). Coulomb friction: the rig's choice.
OUTER = Plant(
    J=0.021,
    B=0.025,
    R=1.0504,
    L=0.119e-3,
    K=0.0259,
    filter_hz=10.0,
    dead_zone=0.14,
    coulomb=0.005,
    lower=1.855,
    upper=2.08,
)
"""Nominal outer (vertical) gimbal."""

DRAWN = ("J", "B", "R", "L", "K", "filter_hz", "dead_zone", "coulomb")
"""The base parameters a data set draws within +-20 % of nominal."""


def nominal(axis: str) -> Plant:
    """The nominal plant of ``axis`` (``"inner"`` or ``"outer"``)."""
    if axis == "inner":
        return INNER
    if axis == "outer":
        return OUTER
    raise ValueError(f"unknown axis {axis!r} (inner or outer)")


def draw_plant(axis: str, rng: np.random.Generator, spread: float = 0.2) -> Plant:
    """Draw each base parameter uniformly within ``+-spread`` of its nominal value.

    Parameters
    ----------
    axis : str
        ``"inner"`` or ``"outer"``.
    rng : numpy.random.Generator
        The generator the values are drawn from (seeded by the caller).
    spread : float
        Relative half-width of the uniform distribution (default 0.2, i.e. +-20 %).

    Returns
    -------
    Plant
        The nominal plant with J, B, R, L, K, filter_hz, dead_zone and coulomb drawn.
    """
    base = nominal(axis)
    values = {name: getattr(base, name) * rng.uniform(1 - spread, 1 + spread) for name in DRAWN}
    return base.replace(**values)


@dataclass(frozen=True)
class Sensors:
    """The rig's measurement chain (Sect. 2.2).

    Parameters
    ----------
    period : float
        Sample period (s).
    encoder_bits : int
        Encoder resolution in bits per revolution; one count is ``2 pi / 2**bits`` rad.
    position_noise : float
        RMS of the white Gaussian position noise added before the encoder's rounding (rad).
    current_noise : float
        RMS of the white Gaussian current noise (A).
    current_lsb : float
        Rounding step of the current reading (A).
    current_offset : float
        Offset of the current sensor (A): it reads ``i + current_offset``.
    alpha, beta : float
        Gains of the alpha-beta filter that estimates the rate from the encoder readings.
    """

    period: float = PERIOD
    encoder_bits: int = 16
    position_noise: float = 10e-6
    current_noise: float = 3e-3
    current_lsb: float = 1e-3
    current_offset: float = 0.0
    alpha: float = 0.4
    beta: float = 0.06

    @property
    def lsb(self) -> float:
        """One encoder count (rad)."""
        return 2.0 * math.pi / 2**self.encoder_bits

    def as_dict(self) -> dict[str, float]:
        """Every setting by name, plus the encoder's count in rad as ``encoder_lsb``."""
        d = asdict(self)
        d["encoder_lsb"] = self.lsb
        return d


# --------------------------------------------------------------------------------------------
# the numba kernel

# parameter vector
_J, _B, _R, _L, _K, _A, _DZ, _FC, _LO, _UP = range(10)
_FS, _WS, _KSP, _TH0, _BIAS, _CGA, _CGN, _CGP, _PFA, _VBA, _VBW, _VBP, _BL, _KST, _CST = range(
    10, 25
)
_NP = 25

# state vector
_UF, _I, _W, _TH, _STUCK, _DIR, _SHAFT, _SINCE, _TMIN, _TMAX = range(10)
_NS = 10

_TWO_PI = 2.0 * math.pi


@numba.njit(cache=True)
def _coulomb(p, th):
    fc = p[_FC]
    if p[_PFA] != 0.0:
        fc *= 1.0 + p[_PFA] * math.sin(_TWO_PI * (th - p[_LO]) / (p[_UP] - p[_LO]))
    return fc


@numba.njit(cache=True)
def _breakaway(p, th):
    return _coulomb(p, th) + p[_FS]


# Numerical tolerances of the rest state: a gimbal sticks (and stays stuck) while |T_net| is at
# most the break-away torque plus _TQ_TOL; a slide whose rate has decayed below _W_EPS while
# |T_net| is within that band is captured at rest (an overdamped approach to a sliding
# equilibrium, e.g. against an end stop, reaches omega = 0 only asymptotically).
_TQ_TOL = 1e-11  # N.m
_W_EPS = 1e-10  # rad/s


@numba.njit(cache=True)
def _hold(p, th):
    return _coulomb(p, th) + p[_FS] + _TQ_TOL


@numba.njit(cache=True)
def _extra(p, th, t):
    tq = p[_BIAS]
    if p[_KSP] != 0.0:
        tq -= p[_KSP] * (th - p[_TH0])
    if p[_CGA] != 0.0:
        tq += p[_CGA] * math.sin(p[_CGN] * th + p[_CGP])
    if p[_VBA] != 0.0:
        tq += p[_VBA] * math.sin(p[_VBW] * t + p[_VBP])
    return tq


@numba.njit(cache=True)
def _stop(p, th, w):
    if th > p[_UP]:
        return p[_KST] * (th - p[_UP]) + p[_CST] * w
    if th < p[_LO]:
        return p[_KST] * (th - p[_LO]) + p[_CST] * w
    return 0.0


@numba.njit(cache=True)
def _net(p, t, i, th):
    """Every torque but friction at omega = 0."""
    return p[_K] * i + _extra(p, th, t) - _stop(p, th, 0.0)


@numba.njit(cache=True)
def _ua(t, seg):
    # seg = (passing, u_in, u_f at time seg[3], seg[3], 2 pi f_c): the exact filter output
    # passes the dead zone or not over the whole smooth piece
    if seg[0] == 0.0:
        return 0.0
    return seg[1] + (seg[2] - seg[1]) * math.exp(-seg[4] * (t - seg[3]))


@numba.njit(cache=True)
def _f_slide(p, seg, t, i, w, th, s):
    di = (_ua(t, seg) - p[_R] * i - p[_K] * w) / p[_L]
    fr = _coulomb(p, th)
    if p[_FS] != 0.0:
        x = w / p[_WS]
        fr += p[_FS] * math.exp(-x * x)
    dw = (p[_K] * i - p[_B] * w - s * fr + _extra(p, th, t) - _stop(p, th, w)) / p[_J]
    return di, dw, w


@numba.njit(cache=True)
def _rk4_slide(p, seg, t, i, w, th, h, s):
    h2 = 0.5 * h
    a1, b1, c1 = _f_slide(p, seg, t, i, w, th, s)
    a2, b2, c2 = _f_slide(p, seg, t + h2, i + h2 * a1, w + h2 * b1, th + h2 * c1, s)
    a3, b3, c3 = _f_slide(p, seg, t + h2, i + h2 * a2, w + h2 * b2, th + h2 * c2, s)
    a4, b4, c4 = _f_slide(p, seg, t + h, i + h * a3, w + h * b3, th + h * c3, s)
    h6 = h / 6.0
    return (
        _flush(i + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)),
        w + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
        th + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
    )


@numba.njit(cache=True)
def _flush(x):
    # a current decaying at 0 V reaches subnormal numbers, whose arithmetic is ~100 times
    # slower; below 1e-200 A it is 0 for every purpose
    return 0.0 if abs(x) < 1e-200 else x


@numba.njit(cache=True)
def _f_stuck(p, seg, t, i):
    return (_ua(t, seg) - p[_R] * i) / p[_L]


@numba.njit(cache=True)
def _rk4_stuck(p, seg, t, i, h):
    h2 = 0.5 * h
    a1 = _f_stuck(p, seg, t, i)
    a2 = _f_stuck(p, seg, t + h2, i + h2 * a1)
    a3 = _f_stuck(p, seg, t + h2, i + h2 * a2)
    a4 = _f_stuck(p, seg, t + h, i + h * a3)
    return _flush(i + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))


_TAU_TOL = 1e-13  # s
_MAX_ITER = 200


@numba.njit(cache=True)
def _locate_zero(p, seg, t, i, w, th, h, s, g_hi):
    """Step length tau in (0, h] at which the RK4 map's omega reaches 0 (sliding in s)."""
    lo = 0.0
    g_lo = s * w
    hi = h
    side = 0
    for _ in range(_MAX_ITER):
        if hi - lo <= _TAU_TOL:
            break
        tau = 0.5 * (lo + hi)
        if g_hi != g_lo:
            tau = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        if not (lo < tau < hi):
            tau = 0.5 * (lo + hi)
        _, wt, _ = _rk4_slide(p, seg, t, i, w, th, tau, s)
        g = s * wt
        if g > 0.0:
            lo = tau
            g_lo = g
            if side == 1:
                g_hi *= 0.5
            side = 1
        else:
            hi = tau
            g_hi = g
            if side == -1:
                g_lo *= 0.5
            side = -1
            if g == 0.0:
                break
    return hi


@numba.njit(cache=True)
def _locate_break(p, seg, t, i, th, h, sigma, fb):
    """Step length tau in (0, h] at which sigma T_net reaches the break-away torque (stuck)."""
    lo = 0.0
    g_lo = sigma * _net(p, t, i, th) - fb
    hi = h
    g_hi = sigma * _net(p, t + h, _rk4_stuck(p, seg, t, i, h), th) - fb
    side = 0
    for _ in range(_MAX_ITER):
        if hi - lo <= _TAU_TOL:
            break
        tau = 0.5 * (lo + hi)
        if g_hi != g_lo:
            tau = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        if not (lo < tau < hi):
            tau = 0.5 * (lo + hi)
        g = sigma * _net(p, t + tau, _rk4_stuck(p, seg, t, i, tau), th) - fb
        if g <= 0.0:
            lo = tau
            g_lo = g
            if side == 1:
                g_hi *= 0.5
            side = 1
        else:
            hi = tau
            g_hi = g
            if side == -1:
                g_lo *= 0.5
            side = -1
    return hi


@numba.njit(cache=True)
def _after_slide(p, st, th):
    st[_TH] = th
    if th < st[_TMIN]:
        st[_TMIN] = th
    if th > st[_TMAX]:
        st[_TMAX] = th
    half = 0.5 * p[_BL]
    if th - st[_SHAFT] > half:
        st[_SHAFT] = th - half
    elif th - st[_SHAFT] < -half:
        st[_SHAFT] = th + half


@numba.njit(cache=True)
def _smooth(p, st, seg, ta, tb, hmax):
    """Integrate (i, omega, theta) from ta to tb, u_a smooth (seg) in between."""
    t = ta
    while True:
        r = tb - t
        if r <= 0.0:
            break
        n = math.ceil(r / hmax * (1.0 - 1e-12))
        last = n <= 1
        h = r if last else r / n
        i = st[_I]
        if st[_STUCK] != 0.0:
            th = st[_TH]
            tn0 = _net(p, t, i, th)
            if abs(tn0) > _hold(p, th):
                # already beyond break-away (a start against a strong spring, ...): slide
                st[_STUCK] = 0.0
                st[_DIR] = 1.0 if tn0 > 0.0 else -1.0
                st[_SINCE] = np.inf
                continue
            i1 = _rk4_stuck(p, seg, t, i, h)
            t1 = tb if last else t + h
            tn = _net(p, t1, i1, th)
            fb = _hold(p, th)
            if abs(tn) > fb:
                sigma = 1.0 if tn > 0.0 else -1.0
                tau = _locate_break(p, seg, t, i, th, h, sigma, fb)
                if tau >= h:
                    st[_I] = i1
                    t = t1
                else:
                    st[_I] = _rk4_stuck(p, seg, t, i, tau)
                    t = t + tau
                st[_STUCK] = 0.0
                st[_DIR] = sigma
                st[_SINCE] = np.inf
            else:
                st[_I] = i1
                t = t1
        else:
            w = st[_W]
            th = st[_TH]
            s = st[_DIR]
            i1, w1, th1 = _rk4_slide(p, seg, t, i, w, th, h, s)
            if s * w1 > 0.0:
                st[_I] = i1
                st[_W] = w1
                _after_slide(p, st, th1)
                t = tb if last else t + h
                if s * w1 < _W_EPS and abs(_net(p, t, i1, th1)) <= _hold(p, th1):
                    st[_W] = 0.0
                    st[_STUCK] = 1.0
                    st[_SINCE] = t
            elif w == 0.0:
                # the break-away did not carry: the net torque fell back below the
                # break-away torque within the step; stay stuck over this step.
                st[_I] = _rk4_stuck(p, seg, t, i, h)
                st[_W] = 0.0
                st[_STUCK] = 1.0
                t = tb if last else t + h
                st[_SINCE] = t
            else:
                tau = h if w1 == 0.0 else _locate_zero(p, seg, t, i, w, th, h, s, s * w1)
                if tau >= h:
                    i2, th2 = i1, th1
                    t = tb if last else t + h
                else:
                    i2, _, th2 = _rk4_slide(p, seg, t, i, w, th, tau, s)
                    t = t + tau
                st[_I] = i2
                st[_W] = 0.0
                _after_slide(p, st, th2)
                tn = _net(p, t, i2, th2)
                if abs(tn) <= _hold(p, th2):
                    st[_STUCK] = 1.0
                    st[_SINCE] = t
                else:
                    st[_DIR] = 1.0 if tn > 0.0 else -1.0


@numba.njit(cache=True)
def _advance(p, st, seg, ta, tb, u, hmax):
    """Integrate from ta to tb with a constant voltage u reaching the filter."""
    a = p[_A]
    dz = p[_DZ]
    uf0 = st[_UF]
    # times at which the filtered voltage crosses +dz or -dz (u_f is monotone in between)
    c1 = np.inf
    c2 = np.inf
    for lev in (dz, -dz):
        if (uf0 - lev) * (u - lev) < 0.0:
            tc = ta + math.log((uf0 - u) / (lev - u)) / a
            if ta < tc < tb:
                if tc < c1:
                    c2 = c1
                    c1 = tc
                else:
                    c2 = tc
    s0 = ta
    for k in range(3):
        s1 = c1 if k == 0 else (c2 if k == 1 else tb)
        if s1 > tb:
            s1 = tb
        if s1 <= s0:
            continue
        ufs = u + (uf0 - u) * math.exp(-a * (s0 - ta))
        mid = u + (uf0 - u) * math.exp(-a * (0.5 * (s0 + s1) - ta))
        seg[0] = 1.0 if abs(mid) > dz else 0.0
        seg[1] = u
        seg[2] = ufs
        seg[3] = s0
        seg[4] = a
        _smooth(p, st, seg, s0, s1, hmax)
        s0 = s1
    st[_UF] = _flush(u + (uf0 - u) * math.exp(-a * (tb - ta)))


@numba.njit(cache=True)
def _simulate(p, st, t0, period, n, sw_t, sw_v, u0, hmax, rec):
    """Simulate n sample periods from t0, recording at t0 + k period (k < n).

    rec columns: theta, omega, current, shaft, u_f, stuck.
    """
    seg = np.zeros(5)
    j = 0
    u = u0
    nsw = sw_t.shape[0]
    while j < nsw and sw_t[j] <= t0:
        u = sw_v[j]
        j += 1
    for k in range(n):
        tk = t0 + k * period
        rec[k, 0] = st[_TH]
        rec[k, 1] = st[_W]
        rec[k, 2] = st[_I]
        rec[k, 3] = st[_SHAFT]
        rec[k, 4] = st[_UF]
        rec[k, 5] = st[_STUCK]
        tend = t0 + (k + 1) * period
        t = tk
        while j < nsw and sw_t[j] < tend:
            tb = sw_t[j]
            if tb > t:
                _advance(p, st, seg, t, tb, u, hmax)
                t = tb
            u = sw_v[j]
            j += 1
        _advance(p, st, seg, t, tend, u, hmax)


# --------------------------------------------------------------------------------------------
# Python interface


def _vector(plant: Plant, vibration_phase: float) -> np.ndarray:
    p = np.zeros(_NP)
    p[_J] = plant.J
    p[_B] = plant.B
    p[_R] = plant.R
    p[_L] = plant.L
    p[_K] = plant.K
    p[_A] = 2.0 * math.pi * plant.filter_hz
    p[_DZ] = plant.dead_zone
    p[_FC] = plant.coulomb
    p[_LO] = plant.lower
    p[_UP] = plant.upper
    p[_FS] = plant.stribeck_torque
    p[_WS] = plant.stribeck_velocity
    p[_KSP] = plant.spring_stiffness
    p[_TH0] = plant.spring_rest
    p[_BIAS] = plant.bias
    p[_CGA] = plant.cogging_amplitude
    p[_CGN] = plant.cogging_cycles
    p[_CGP] = plant.cogging_phase
    p[_PFA] = plant.position_friction
    p[_VBA] = plant.vibration_amplitude
    p[_VBW] = 2.0 * math.pi * plant.vibration_hz
    p[_VBP] = vibration_phase
    p[_BL] = plant.backlash
    p[_KST] = plant.stop_stiffness
    p[_CST] = 2.0 * math.sqrt(plant.stop_stiffness * plant.J)
    return p


def _rest_state(position: float) -> np.ndarray:
    st = np.zeros(_NS)
    st[_TH] = position
    st[_STUCK] = 1.0
    st[_DIR] = 1.0
    st[_SHAFT] = position
    st[_SINCE] = 0.0
    st[_TMIN] = position
    st[_TMAX] = position
    return st


def _sample_times(n: int, period: float) -> np.ndarray:
    """``k period`` for k < n, as correctly rounded decimals when 1 / period is whole."""
    per_second = round(1.0 / period)
    if abs(per_second * period - 1.0) < 1e-12:
        return np.arange(n) / per_second
    return np.arange(n) * period


def breakaway_torque(plant: Plant, theta: float) -> float:
    """Break-away torque ``Fc(theta) + Fs`` at position ``theta`` (N.m)."""
    return float(_breakaway(_vector(plant, 0.0), float(theta)))


def static_torque(plant: Plant, theta: float) -> float:
    """Every torque but friction and the motor's on a gimbal at rest at ``theta`` (N.m).

    The harness spring, the bias, cogging and the end stops (not the vibration, which varies
    in time). Moving in direction ``s`` from rest needs a motor torque ``s K i`` above
    ``breakaway_torque - s static_torque``.
    """
    p = _vector(plant.replace(vibration_amplitude=0.0), 0.0)
    return float(_net(p, 0.0, 0.0, float(theta)))


@dataclass(frozen=True)
class Trajectory:
    """A noise-free simulated run, sampled at the recording instants.

    Attributes
    ----------
    time : ndarray
        Sample instants from the start of the recording (s).
    voltage : ndarray
        Commanded voltage held from ``time[k]`` to ``time[k+1]`` (V).
    theta, omega, current : ndarray
        True position (rad), rate (rad/s) and armature current (A) at ``time[k]``.
    shaft : ndarray
        Position the encoder's shaft is at (rad): ``theta`` unless the plant has backlash.
    filtered_voltage : ndarray
        The input low-pass's output u_f (V).
    stuck : ndarray of bool
        Whether the gimbal is at rest (friction holding it) at ``time[k]``.
    drawn_position : float
        Where the gimbal was put at rest before the pre-roll (rad).
    settle_time : float
        Length of the unrecorded pre-roll at 0 V (s); 0 without pre-roll.
    theta_min, theta_max : float
        Extremes of theta over the recording (and the extra last sample period), at the
        integration step's resolution (rad).
    preroll_min, preroll_max : float
        Extremes of theta over the pre-roll (rad).
    vibration_phase : float
        Phase of the vibration torque at the start of the recording (rad).
    """

    time: np.ndarray
    voltage: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    current: np.ndarray
    shaft: np.ndarray
    filtered_voltage: np.ndarray
    stuck: np.ndarray
    drawn_position: float
    settle_time: float
    theta_min: float
    theta_max: float
    preroll_min: float
    preroll_max: float
    vibration_phase: float = 0.0

    @property
    def start_position(self) -> float:
        """True position at the start of the recording (rad)."""
        return float(self.theta[0])


def _settle(
    plant: Plant,
    position: float,
    vibration_phase: float,
    rest_time: float,
    max_time: float,
    step: float,
) -> tuple[np.ndarray, float]:
    p = _vector(plant, vibration_phase)
    st = _rest_state(float(position))
    chunk = 10
    rec = np.empty((chunk, 6))
    empty = np.empty(0)
    t = 0.0
    while True:
        _simulate(p, st, t, PERIOD, chunk, empty, empty, 0.0, step, rec)
        t = round(t + chunk * PERIOD, 9)
        if st[_STUCK] != 0.0 and t - st[_SINCE] >= rest_time - 1e-12:
            return st, t
        if t >= max_time:
            raise RuntimeError(f"the gimbal did not come to rest within {max_time} s")


def settle(
    plant: Plant,
    position: float,
    *,
    vibration_phase: float = 0.0,
    rest_time: float = 0.1,
    max_time: float = 60.0,
    step: float = DEFAULT_STEP,
) -> tuple[float, float]:
    """Pre-roll at 0 V from rest at ``position`` until omega has been 0 for ``rest_time``.

    Parameters
    ----------
    plant : Plant
        The gimbal.
    position : float
        Where the gimbal is put at rest, current 0 A and filter 0 V, at t = 0 (rad).
    vibration_phase : float
        Phase of the vibration torque at t = 0 of the pre-roll (rad).
    rest_time : float
        How long omega must have been exactly 0 (s); the pre-roll runs in whole multiples
        of 0.1 s.
    max_time : float
        Give up after this long (s).
    step : float
        Largest integration step (s).

    Returns
    -------
    position : float
        Where the gimbal rests at the end of the pre-roll (rad).
    duration : float
        Length of the pre-roll (s).

    Raises
    ------
    RuntimeError
        When the gimbal has not come to rest within ``max_time``.
    """
    st, t = _settle(plant, position, vibration_phase, rest_time, max_time, step)
    return float(st[_TH]), t


def simulate(
    plant: Plant,
    voltage: np.ndarray,
    start_position: float,
    *,
    period: float = PERIOD,
    settle_first: bool = True,
    vibration_phase: float = 0.0,
    step: float = DEFAULT_STEP,
    rest_time: float = 0.1,
    max_settle: float = 60.0,
) -> Trajectory:
    """Simulate one run without sensor noise.

    Parameters
    ----------
    plant : Plant
        The gimbal's true parameters (SI units).
    voltage : array_like
        Commanded voltage per sample (V); ``voltage[k]`` is held from ``k period`` to
        ``(k+1) period`` (zero-order hold), delayed by ``plant.delay`` (0 V before the run)
        and clamped to +-24 V before it reaches the input filter.
    start_position : float
        Where the gimbal is put at rest (rad). With ``settle_first`` a pre-roll at 0 V
        (not recorded) runs until omega has been 0 for ``rest_time``; the recording starts
        where it ends (a spring, cogging or the stops may have moved the gimbal).
    period : float
        Sample period (s).
    settle_first : bool
        Run the pre-roll (default). Without it the recording starts at rest at
        ``start_position`` with 0 A and the filter at 0 V.
    vibration_phase : float
        Phase of the vibration torque (rad) at the start of the simulation (the pre-roll's
        start with ``settle_first``); :attr:`Trajectory.vibration_phase` gives it at the
        start of the recording.
    step : float
        Largest integration step (s).
    rest_time, max_settle : float
        See :func:`settle` (s).

    Returns
    -------
    Trajectory
        Samples at ``k period``, k = 0 .. len(voltage) - 1.
    """
    u = np.clip(np.asarray(voltage, dtype=float), -VOLTAGE_LIMIT, VOLTAGE_LIMIT)
    n = u.shape[0]
    p = _vector(plant, vibration_phase)
    position = float(start_position)
    if settle_first:
        st, t0 = _settle(plant, position, vibration_phase, rest_time, max_settle, step)
        pre_min, pre_max = float(st[_TMIN]), float(st[_TMAX])
        st[_TMIN] = st[_TH]
        st[_TMAX] = st[_TH]
    else:
        st, t0 = _rest_state(position), 0.0
        pre_min = pre_max = position
    sw_t = t0 + np.arange(n) * period + plant.delay
    rec = np.empty((n, 6))
    _simulate(p, st, t0, period, n, sw_t, u, 0.0, step, rec)
    phase = (vibration_phase + 2.0 * math.pi * plant.vibration_hz * t0) % (2.0 * math.pi)
    return Trajectory(
        time=_sample_times(n, period),
        voltage=np.asarray(voltage, dtype=float).copy(),
        theta=rec[:, 0].copy(),
        omega=rec[:, 1].copy(),
        current=rec[:, 2].copy(),
        shaft=rec[:, 3].copy(),
        filtered_voltage=rec[:, 4].copy(),
        stuck=rec[:, 5] != 0.0,
        drawn_position=position,
        settle_time=float(t0),
        theta_min=float(st[_TMIN]),
        theta_max=float(st[_TMAX]),
        preroll_min=pre_min,
        preroll_max=pre_max,
        vibration_phase=float(phase),
    )


# --------------------------------------------------------------------------------------------
# sensors


@numba.njit(cache=True)
def _alpha_beta(y, period, alpha, beta, out):
    x = y[0]
    v = 0.0
    out[0] = 0.0
    for k in range(1, y.shape[0]):
        xp = x + period * v
        r = y[k] - xp
        x = xp + alpha * r
        v = v + beta / period * r
        out[k] = v


def alpha_beta(
    readings: np.ndarray, period: float = PERIOD, alpha: float = 0.4, beta: float = 0.06
) -> np.ndarray:
    """Rate estimate of an alpha-beta filter on position readings.

    Parameters
    ----------
    readings : array_like
        Position readings (rad), one per sample.
    period : float
        Sample period (s).
    alpha, beta : float
        Filter gains (dimensionless): ``x = x_p + alpha r``, ``v = v + beta r / period`` with
        ``x_p = x + period v`` and ``r = reading - x_p``.

    Returns
    -------
    ndarray
        The rate estimate after each reading (rad/s); the filter starts at rest at the first
        reading, so the first value is 0.
    """
    y = np.asarray(readings, dtype=float)
    out = np.empty_like(y)
    if y.size:
        _alpha_beta(y, float(period), float(alpha), float(beta), out)
    return out


@dataclass(frozen=True)
class Measurement:
    """What the rig's microprocessor records for one run.

    Attributes
    ----------
    time : ndarray
        Sample instants (s), from 0.
    voltage : ndarray
        Commanded voltage held from ``time[k]`` to ``time[k+1]`` (V).
    position : ndarray
        Encoder reading (rad): a whole number of counts times one count.
    rate : ndarray
        Alpha-beta estimate of the rate from the encoder readings (rad/s).
    current : ndarray
        Current reading (A), a whole number of ``current_lsb``.
    """

    time: np.ndarray
    voltage: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    current: np.ndarray

    def rows(self) -> list[tuple[float, float, float, float, float]]:
        """The samples as (time, voltage, position, rate, current) tuples of Python floats."""
        cols = (self.time, self.voltage, self.position, self.rate, self.current)
        return list(zip(*(c.tolist() for c in cols), strict=True))


def measure(traj: Trajectory, sensors: Sensors, rng: np.random.Generator) -> Measurement:
    """Sample a trajectory through the rig's sensors.

    Parameters
    ----------
    traj : Trajectory
        Noise-free run.
    sensors : Sensors
        The measurement chain (noise levels, resolutions, offset, filter gains).
    rng : numpy.random.Generator
        Source of the noise (the position noise is drawn first, then the current noise).

    Returns
    -------
    Measurement
        ``position = round((shaft + n_p) / lsb) lsb``, ``rate = alpha_beta(position)``,
        ``current = round((i + offset + n_i) / current_lsb) current_lsb``.
    """
    n = traj.time.shape[0]
    lsb = sensors.lsb
    n_pos = rng.normal(0.0, sensors.position_noise, n) if sensors.position_noise > 0 else 0.0
    n_cur = rng.normal(0.0, sensors.current_noise, n) if sensors.current_noise > 0 else 0.0
    counts = np.round((traj.shaft + n_pos) / lsb)
    position = counts * lsb + 0.0  # + 0.0: no negative zeros in the files
    rate = alpha_beta(position, sensors.period, sensors.alpha, sensors.beta) + 0.0
    per_amp = round(1.0 / sensors.current_lsb)
    cur_counts = np.round((traj.current + sensors.current_offset + n_cur) / sensors.current_lsb)
    if abs(per_amp * sensors.current_lsb - 1.0) < 1e-12:
        current = cur_counts / per_amp  # a correctly rounded decimal: 0.007, not 0.007000001
    else:
        current = cur_counts * sensors.current_lsb
    return Measurement(
        time=traj.time.copy(),
        voltage=traj.voltage + 0.0,
        position=position,
        rate=rate,
        current=current + 0.0,
    )


@dataclass(frozen=True)
class Run:
    """A simulated, measured run: what the rig records and the truth behind it."""

    measurement: Measurement
    trajectory: Trajectory
    plant: Plant
    sensors: Sensors = field(default_factory=Sensors)


def simulate_run(
    plant: Plant,
    voltage: np.ndarray,
    start_position: float,
    *,
    sensors: Sensors | None = None,
    seed: int | np.random.Generator = 0,
    settle_first: bool = True,
    vibration_phase: float = 0.0,
    step: float = DEFAULT_STEP,
) -> Run:
    """Simulate one run of the rig and measure it.

    Parameters
    ----------
    plant : Plant
        The gimbal (SI units); see :func:`nominal` and :func:`draw_plant`.
    voltage : array_like
        Commanded voltage per 10 ms sample (V), ``voltage[k]`` held from ``t_k`` to
        ``t_{k+1}``.
    start_position : float
        Where the gimbal is put at rest before the pre-roll (rad).
    sensors : Sensors, optional
        The measurement chain; default :class:`Sensors` (10 urad, 3 mA noise, no offset).
    seed : int or numpy.random.Generator
        Seed of (or the generator for) the sensor noise.
    settle_first : bool
        Pre-roll at 0 V until the gimbal has been at rest for 0.1 s (default).
    vibration_phase : float
        Phase of the vibration torque at the start of the simulation (rad).
    step : float
        Largest integration step (s).

    Returns
    -------
    Run
        ``run.measurement`` holds the CSV columns, ``run.trajectory`` the truth.
    """
    sensors = sensors or Sensors()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    traj = simulate(
        plant,
        voltage,
        start_position,
        period=sensors.period,
        settle_first=settle_first,
        vibration_phase=vibration_phase,
        step=step,
    )
    return Run(measure(traj, sensors, rng), traj, plant, sensors)
