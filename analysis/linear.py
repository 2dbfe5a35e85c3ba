"""Linear analysis of the thesis's linear designs, Sect. 4.2: margins and step responses.

The open loop of one gimbal is ``L(s) = G(s)`` (the linear plant (4.1)/(4.4) alone) or
``L(s) = C(s) G(s)`` with the design controller (inner P = 2.4 V/rad (4.2), outer lead-lag
(4.5)). Both G and C are taken from ``models`` and ``controllers``; no number of the
thesis is typed into this module except the reference figures in :data:`THESIS_FIGURES`,
which the CLI prints beside our values and the tests compare against.

Conventions: frequencies in rad/s, gain margin in dB (``-20 log10 |L(j w_pc)|``, positive
when the loop tolerates more gain), phase margin in degrees (``180 + arg L(j w_gc)``,
wrapped into (-180, 180]), times in s, overshoot in % of the final value. The step
metrics are those of Matlab's ``stepinfo``, which the thesis used: 10-90 % rise time and
2 % settling time, both relative to the final (DC) value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import optimize, signal

from controllers import make_controller
from models import make_plant

LOOP_CONTROLLERS = ("none", "linear")

ANALYSIS_KEYS = ("gain_margin_db", "gain_margin_freq_rad_s", "phase_margin_deg",
                 "phase_margin_freq_rad_s", "rise_time_s", "settling_time_s", "overshoot_pct")
STEP_KEYS = ("rise_time_s", "settling_time_s", "overshoot_pct")

GRID_POINTS_PER_DECADE = 400   # log grid that brackets the crossings (refined by brentq)
GRID_MARGIN_DECADES = 3.0      # grid extends this far beyond the loop's corner frequencies
STEP_SAMPLES = 100_001         # samples of the step response over its horizon
STEP_HORIZON_TIME_CONSTANTS = 20.0  # horizon in units of the slowest closed-loop time constant
RISE_LOW, RISE_HIGH = 0.10, 0.90    # rise time between 10 % and 90 % of the final value
SETTLING_BAND = 0.02                # settling band, +-2 % of the final value


@dataclass(frozen=True)
class ThesisFigure:
    """One figure the thesis reports for a linear design.

    Attributes
    ----------
    text : str
        The value as printed, in the unit of the :data:`ANALYSIS_KEYS` entry it belongs to
        (kept as text so that its printed precision is known).
    figure : str
        Where it is printed (figure number).
    read_from : str
        How the thesis obtained it: ``"bode"`` (Matlab ``margin`` on the Bode plot, printed
        to three digits) or ``"step plot"`` (read off a step-response plot, Matlab's
        step characteristics).
    """

    text: str
    figure: str
    read_from: str

    @property
    def value(self) -> float:
        """The printed value as a number."""
        return float(self.text)

    @property
    def rounding(self) -> float:
        """Half a unit in the last printed digit: the largest error of correct rounding."""
        decimals = len(self.text.partition(".")[2])
        return 0.5 * 10.0 ** -decimals


# The thesis's reference figures, (axis, controller) -> key -> figure. The only place they
# are written: the CLI and the tests read them from here.
THESIS_FIGURES: dict[tuple[str, str], dict[str, ThesisFigure]] = {
    ("inner", "none"): {
        "gain_margin_db": ThesisFigure("33.1", "Fig. 4.1", "bode"),
        "gain_margin_freq_rad_s": ThesisFigure("59.6", "Fig. 4.1", "bode"),
        "phase_margin_deg": ThesisFigure("81.7", "Fig. 4.1", "bode"),
        "phase_margin_freq_rad_s": ThesisFigure("3.37", "Fig. 4.1", "bode"),
    },
    ("inner", "linear"): {
        "rise_time_s": ThesisFigure("0.182", "Fig. 4.3", "step plot"),
    },
    ("outer", "none"): {
        "gain_margin_db": ThesisFigure("40.9", "Fig. 4.8", "bode"),
        "gain_margin_freq_rad_s": ThesisFigure("15.4", "Fig. 4.8", "bode"),
        "phase_margin_deg": ThesisFigure("80.5", "Fig. 4.8", "bode"),
        "phase_margin_freq_rad_s": ThesisFigure("0.596", "Fig. 4.8", "bode"),
    },
    ("outer", "linear"): {
        "rise_time_s": ThesisFigure("0.268", "Fig. 4.10", "step plot"),
        "settling_time_s": ThesisFigure("0.656", "Fig. 4.10", "step plot"),
    },
}


class StabilityMargins(NamedTuple):
    """Gain and phase margins of an open loop.

    Attributes
    ----------
    gain_margin_db : float
        Gain margin (dB); ``math.inf`` when the phase never crosses -180 deg.
    phase_crossover_rad_s : float or None
        Frequency (rad/s) where the phase is -180 deg (mod 360); None without a crossing.
    phase_margin_deg : float
        Phase margin (deg); ``math.inf`` when ``|L|`` never crosses 1.
    gain_crossover_rad_s : float or None
        Frequency (rad/s) where ``|L| = 1``; None without a crossing.
    """

    gain_margin_db: float
    phase_crossover_rad_s: float | None
    phase_margin_deg: float
    gain_crossover_rad_s: float | None


class StepMetrics(NamedTuple):
    """Characteristics of a unit step response (Matlab ``stepinfo`` definitions).

    Attributes
    ----------
    rise_time_s : float
        Time (s) from 10 % to 90 % of the final value (first crossings).
    settling_time_s : float
        Last time (s) the response is outside +-2 % of the final value.
    overshoot_pct : float
        Peak above the final value, in % of the final value (0 when it never exceeds it).
    """

    rise_time_s: float
    settling_time_s: float
    overshoot_pct: float


# --- loops -------------------------------------------------------------------------------

def loop_transfer_function(axis: str, controller: str) -> signal.TransferFunction:
    """Open loop ``L(s)`` of one gimbal's linear design.

    Parameters
    ----------
    axis : {"inner", "outer"}
        Which gimbal.
    controller : {"none", "linear"}
        ``"none"``: the linear plant alone, ``L = G`` (rad/V), (4.1)/(4.4).
        ``"linear"``: ``L = C G`` (rad/rad) with the design controller, inner P (4.2),
        outer lead-lag (4.5).

    Returns
    -------
    scipy.signal.TransferFunction
        Continuous-time ``L(s)``.
    """
    if controller not in LOOP_CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; expected one of "
                         f"{', '.join(LOOP_CONTROLLERS)}")
    num, den = make_plant(axis, "linear").transfer_function()
    if controller == "linear":
        c_num, c_den = make_controller(axis, "linear", target="design").continuous
        num, den = np.polymul(c_num, num), np.polymul(c_den, den)
    return signal.TransferFunction(num, den)


def closed_loop(loop: signal.TransferFunction) -> signal.TransferFunction:
    """Unity negative feedback of ``loop``: ``T = L / (1 + L)``.

    Parameters
    ----------
    loop : scipy.signal.TransferFunction
        Continuous-time open loop ``L(s)``.

    Returns
    -------
    scipy.signal.TransferFunction
        Set point to output, ``num_L / (den_L + num_L)``.
    """
    return signal.TransferFunction(loop.num, np.polyadd(loop.den, loop.num))


# --- margins -----------------------------------------------------------------------------

def _as_polynomials(system: signal.TransferFunction | tuple[Sequence[float], Sequence[float]]
                    ) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(system, signal.TransferFunction):
        if system.dt is not None:
            raise ValueError("stability_margins needs a continuous-time transfer function")
        num, den = system.num, system.den
    else:
        num, den = system
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if num.size == 0 or den.size == 0:
        raise ValueError("numerator and denominator must not be zero")
    return num, den


def _response(num: np.ndarray, den: np.ndarray, w: float | np.ndarray) -> np.ndarray:
    """Exact frequency response ``L(j w)`` from the polynomials."""
    s = 1j * np.asarray(w, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


def _frequency_grid(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """Log grid (rad/s) spanning every corner of L and its asymptotic unit-gain crossings.

    The corners are the non-zero root magnitudes; the asymptotes ``|L| ~ c w^k`` at low and
    high frequency add the frequencies where they reach 1 (a pure gain or integrator loop
    has no corner but may still cross). The grid extends GRID_MARGIN_DECADES beyond them.
    """
    roots = np.concatenate([np.roots(num), np.roots(den)])
    scales = [abs(r) for r in roots if abs(r) > 0.0]
    # low frequency: leading non-zero coefficients from the s^0 end
    n_lo, d_lo = np.trim_zeros(num, "b"), np.trim_zeros(den, "b")
    k_lo = (num.size - n_lo.size) - (den.size - d_lo.size)
    k_hi = (num.size - 1) - (den.size - 1)
    for k, c in ((k_lo, n_lo[-1] / d_lo[-1]), (k_hi, num[0] / den[0])):
        if k != 0:
            scales.append(abs(c) ** (-1.0 / k))
    if not scales:
        scales = [1.0]
    lo = math.log10(min(scales)) - GRID_MARGIN_DECADES
    hi = math.log10(max(scales)) + GRID_MARGIN_DECADES
    return np.logspace(lo, hi, math.ceil((hi - lo) * GRID_POINTS_PER_DECADE) + 1)


def _sign_changes(values: np.ndarray) -> np.ndarray:
    """Indices i with values[i] and values[i + 1] of opposite sign (or values[i] == 0)."""
    return np.flatnonzero((values[:-1] == 0.0) | (values[:-1] * values[1:] < 0.0))


def _refine(func, w: np.ndarray, indices: np.ndarray) -> list[float]:
    """Roots of ``func`` in each bracket ``[w[i], w[i + 1]]`` by brentq."""
    roots = []
    for i in indices:
        a, b = float(w[i]), float(w[i + 1])
        fa = func(a)
        roots.append(a if fa == 0.0 else optimize.brentq(func, a, b, xtol=1e-14, rtol=1e-14))
    return roots


def _wrap_deg(angle: float) -> float:
    """Wrap an angle (deg) into (-180, 180]."""
    wrapped = math.fmod(angle + 180.0, 360.0)
    return (wrapped + 360.0 if wrapped <= 0.0 else wrapped) - 180.0


def phase_crossovers(num: np.ndarray, den: np.ndarray, w: np.ndarray) -> list[float]:
    """Frequencies (rad/s) where the phase of ``L(j w)`` is -180 deg (mod 360).

    The grid response comes from :func:`scipy.signal.freqresp`; its phase is unwrapped
    along the grid (it starts at -90 deg per integrator), and every level -180 + 360 k it
    passes is bracketed. In a bracket ``arg(-L)`` is continuous and zero at the crossing,
    so brentq refines the crossing on the exact response.
    """
    _, h = signal.freqresp(signal.TransferFunction(num, den), w)
    phase = np.degrees(np.unwrap(np.angle(h)))
    crossings: list[float] = []
    k_min = math.ceil((phase.min() + 180.0) / 360.0)
    k_max = math.floor((phase.max() + 180.0) / 360.0)
    for k in range(k_min, k_max + 1):
        level = -180.0 + 360.0 * k
        crossings += _refine(lambda x: float(np.angle(-_response(num, den, x))), w,
                             _sign_changes(phase - level))
    return sorted(crossings)


def gain_crossovers(num: np.ndarray, den: np.ndarray, w: np.ndarray) -> list[float]:
    """Frequencies (rad/s) where ``|L(j w)| = 1``, bracketed on ``w`` and refined by brentq."""
    _, h = signal.freqresp(signal.TransferFunction(num, den), w)
    with np.errstate(divide="ignore"):
        log_gain = np.log10(np.abs(h))
    return _refine(lambda x: float(np.log10(abs(_response(num, den, x)))), w,
                   _sign_changes(log_gain))


def stability_margins(
        system: signal.TransferFunction | tuple[Sequence[float], Sequence[float]]
) -> StabilityMargins:
    """Gain and phase margins of a continuous-time open loop ``L(s)``.

    Parameters
    ----------
    system : scipy.signal.TransferFunction or (num, den)
        The open loop; polynomials in s, highest power first.

    Returns
    -------
    StabilityMargins
        Gain margin (dB) ``-20 log10 |L(j w_pc)|`` at the phase crossover ``w_pc``
        (rad/s), phase margin (deg) ``180 + arg L(j w_gc)`` wrapped into (-180, 180] at the
        gain crossover ``w_gc`` (rad/s). With several crossings the one that gives the
        margin of smallest magnitude is reported (the binding one, as Matlab's
        ``margin``); without a crossing the margin is ``math.inf`` and its frequency None.

    Notes
    -----
    Crossings are searched on a log grid (GRID_POINTS_PER_DECADE points per decade,
    GRID_MARGIN_DECADES beyond the loop's corner frequencies) and refined by brentq on the
    exact response. Roots on the imaginary axis other than the origin are not supported.
    """
    num, den = _as_polynomials(system)
    w = _frequency_grid(num, den)
    gm, w_pc = math.inf, None
    for x in phase_crossovers(num, den, w):
        margin = -20.0 * math.log10(abs(_response(num, den, x)))
        if abs(margin) < abs(gm):
            gm, w_pc = margin, x
    pm, w_gc = math.inf, None
    for x in gain_crossovers(num, den, w):
        margin = _wrap_deg(180.0 + math.degrees(float(np.angle(_response(num, den, x)))))
        if abs(margin) < abs(pm):
            pm, w_gc = margin, x
    return StabilityMargins(gm, w_pc, pm, w_gc)


# --- step response -----------------------------------------------------------------------

def _step_horizon(system: signal.TransferFunction) -> float:
    """Step horizon (s): STEP_HORIZON_TIME_CONSTANTS slowest time constants; stable only."""
    poles = np.roots(np.trim_zeros(np.asarray(system.den, dtype=float), "f"))
    if poles.size == 0:
        raise ValueError("a static gain has no step dynamics")
    decay = -poles.real
    if np.any(decay <= 0.0):
        raise ValueError(f"closed loop is not asymptotically stable (poles {poles})")
    return STEP_HORIZON_TIME_CONSTANTS / float(decay.min())


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level``, linearly interpolated between samples."""
    above = np.flatnonzero(y >= level)
    if above.size == 0:
        raise ValueError(f"step response never reaches {level:g}")
    i = int(above[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))


def _settling_time(t: np.ndarray, y: np.ndarray, final: float) -> float:
    """Last time ``|y - final|`` exceeds the band, interpolated; ValueError if at the end."""
    excess = np.abs(y - final) - SETTLING_BAND * abs(final)
    outside = np.flatnonzero(excess > 0.0)
    if outside.size == 0:
        return float(t[0])
    i = int(outside[-1])
    if i == t.size - 1:
        raise ValueError("step response has not settled within the horizon")
    return float(t[i] + excess[i] * (t[i + 1] - t[i]) / (excess[i] - excess[i + 1]))


def step_metrics(closed_loop_tf: signal.TransferFunction) -> StepMetrics:
    """Rise time, settling time and overshoot of a stable system's unit step response.

    Parameters
    ----------
    closed_loop_tf : scipy.signal.TransferFunction
        Continuous-time, asymptotically stable, non-zero DC gain (e.g. :func:`closed_loop`).

    Returns
    -------
    StepMetrics
        10-90 % rise time (s), 2 % settling time (s) and overshoot (% of the final value),
        all relative to the exact final value ``num(0)/den(0)``.

    Notes
    -----
    The response comes from :func:`scipy.signal.step` (exact for a step input) on
    STEP_SAMPLES uniform samples over STEP_HORIZON_TIME_CONSTANTS slowest closed-loop time
    constants; crossing times are interpolated linearly between samples and the peak is
    the largest sample. For the thesis loops the spacing is 1.5e-5 s (inner) and 5.5e-5 s
    (outer); ten times fewer samples change the results by less than 1e-6 s and 1e-5 %,
    far below the thesis's three digits. A response still outside the band at the end of
    the horizon raises ValueError (it cannot happen for the horizon used here).
    """
    if closed_loop_tf.dt is not None:
        raise ValueError("step_metrics needs a continuous-time transfer function")
    num = np.asarray(closed_loop_tf.num, dtype=float)
    den = np.asarray(closed_loop_tf.den, dtype=float)
    if den[-1] == 0.0 or num[-1] == 0.0:
        raise ValueError("step metrics need a non-zero, finite final value")
    final = num[-1] / den[-1]
    t = np.linspace(0.0, _step_horizon(closed_loop_tf), STEP_SAMPLES)
    _, y = signal.step(closed_loop_tf, T=t)
    y = y * math.copysign(1.0, final)  # metrics of a negative-gain system: mirror it
    final = abs(final)
    rise = _first_crossing(t, y, RISE_HIGH * final) - _first_crossing(t, y, RISE_LOW * final)
    overshoot = max(0.0, (float(y.max()) - final) / final * 100.0)
    return StepMetrics(float(rise), _settling_time(t, y, final), float(overshoot))


# --- the analysis --------------------------------------------------------------------------

def analyze(axis: str, controller: str) -> dict[str, float | None]:
    """Margins of ``L`` and, with a controller, the closed-loop step metrics.

    Parameters
    ----------
    axis : {"inner", "outer"}
        Which gimbal.
    controller : {"none", "linear"}
        See :func:`loop_transfer_function`.

    Returns
    -------
    dict
        Exactly :data:`ANALYSIS_KEYS`: ``gain_margin_db`` (dB), ``gain_margin_freq_rad_s``
        (rad/s), ``phase_margin_deg`` (deg), ``phase_margin_freq_rad_s`` (rad/s) from
        :func:`stability_margins`; ``rise_time_s``, ``settling_time_s`` (s) and
        ``overshoot_pct`` (%) of the unity-feedback step response with ``"linear"``, None
        with ``"none"`` (the bare plant has an integrator; the thesis reports no step of
        it). A margin without a crossing is ``math.inf`` with a None frequency.
    """
    loop = loop_transfer_function(axis, controller)
    margins = stability_margins(loop)
    result: dict[str, float | None] = {
        "gain_margin_db": margins.gain_margin_db,
        "gain_margin_freq_rad_s": margins.phase_crossover_rad_s,
        "phase_margin_deg": margins.phase_margin_deg,
        "phase_margin_freq_rad_s": margins.gain_crossover_rad_s,
    }
    if controller == "none":
        result.update(dict.fromkeys(STEP_KEYS))
    else:
        result.update(step_metrics(closed_loop(loop))._asdict())
    return result


__all__ = ["ANALYSIS_KEYS", "LOOP_CONTROLLERS", "STEP_KEYS", "THESIS_FIGURES",
           "StabilityMargins", "StepMetrics", "ThesisFigure", "analyze", "closed_loop",
           "gain_crossovers", "loop_transfer_function", "phase_crossovers",
           "stability_margins", "step_metrics"]
