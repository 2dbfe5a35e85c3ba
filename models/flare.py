"""The flare (thesis Ch. 2): its flight with drag and burning mass, and its gimbal set points.

Physics, (2.1)-(2.4): a burning MTV-118 flare of area ``A(t)`` and mass ``m(t)`` flies in the
vertical plane of the aircraft under gravity and quadratic drag,

    m d2(x, y)/dt2 = m (0, -g) - lambda(t) |v| v,    lambda(t) = 0.5 rho(y) C_d A(t),

with the air density ``rho`` of the troposphere model (2.3) taken at the flare's current
height. :func:`simulate_flare` integrates this ODE accurately; it does not reproduce the
thesis's printed Euler scheme (2.5), whose velocity update is dimensionally wrong (see the
comment in :func:`simulate_flare`).

Set points, (2.7)-(2.10) and Sect. 2.4.2: the thesis fitted polynomials in time to the
flight, (2.7) in metres, and scaled them into gimbal angles, (2.9) for the inner
(horizontal) and (2.10) for the outer (vertical) gimbal. Those printed polynomials are the
canonical set points (:func:`thesis_world_path`, :func:`thesis_setpoints`, the default of
:class:`FlareSetpoint`); :func:`fit_setpoint_polynomials` repeats the thesis's fitting step
for any simulated ejection.

Every number comes from ``models/data/flare.toml`` (and the travel ranges from
``inner.toml``/``outer.toml``), which names its thesis source.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial
from scipy.integrate import solve_ivp

from measures.accuracy import rms_error
from models.functions import horner
from models.params import ParameterSet, load_builtin

# Integration of the flight ODE (2.4). DOP853 at these tolerances reproduces the analytic
# no-drag projectile to well below 1e-8 m and the gravity-free drag solution
# x = ln(1 + k v0 t)/k to below 1e-7 m (tests/models/test_flare.py).
SOLVER_METHOD = "DOP853"
SOLVER_RTOL = 1e-10
SOLVER_ATOL = 1e-10

# Allowed slack (in sample counts) when ``duration`` is meant to be a multiple of the sample
# time but is not exactly one in binary floating point (e.g. 2.5 / 0.01).
_GRID_SLACK = 1e-9

ArrayLike = Any  # float or numpy array of float (or anything numpy.asarray accepts)


@lru_cache(maxsize=1)
def _thesis_params() -> ParameterSet:
    return load_builtin("flare")


def _params_or_default(params: ParameterSet | None) -> ParameterSet:
    return _thesis_params() if params is None else params


def _as_float_or_array(value: ArrayLike) -> float | np.ndarray:
    """A Python float for a scalar (fast arithmetic), else a float numpy array."""
    if isinstance(value, int | float):
        return float(value)
    array = np.asarray(value, dtype=float)
    return float(array) if array.ndim == 0 else array


def _describe(value: float | np.ndarray) -> str:
    """A short description of a scalar or an array argument, for error messages."""
    if isinstance(value, float):
        return repr(value)
    if value.size == 0:
        return "[]"
    return f"array with range [{float(np.min(value))}, {float(np.max(value))}]"


def _evaluate_polynomial(coefficients: Sequence[float], t: ArrayLike) -> float | np.ndarray:
    """Evaluate a polynomial (highest power first): Horner on floats, numpy on arrays."""
    t = _as_float_or_array(t)
    if isinstance(t, float):
        return horner(coefficients, t)
    return np.polyval(np.asarray(coefficients, dtype=float), t)


# --------------------------------------------------------------------------------------
# Atmosphere and burn profile, (2.1)-(2.3)
# --------------------------------------------------------------------------------------

def troposphere_ceiling(constants: Mapping[str, float] | None = None) -> float:
    """Height where the troposphere model (2.3) breaks down, ``T0 / L`` (m).

    Parameters
    ----------
    constants : mapping of str to float, optional
        ``ParameterSet.section("constants")`` of a flare parameter file; the thesis
        Table 2.2 by default.

    Returns
    -------
    float
        The height (m) at which the modelled temperature ``T0 - L h`` reaches 0 K
        (about 44 km); the model is valid strictly below it.
    """
    c = _thesis_params().section("constants") if constants is None else constants
    return c["sea_level_temperature"] / c["lapse_rate"]


def air_density(height: ArrayLike, constants: Mapping[str, float] | None = None
                ) -> float | np.ndarray:
    """Air density of the troposphere model (2.3) (kg/m^3).

    ``rho(h) = M / (R (T0 - L h)) * P0 * (1 - L h / T0)^(g M / (R L))``.

    Parameters
    ----------
    height : float or array_like
        Height above sea level (m); below :func:`troposphere_ceiling` (about 44 km).
        Negative heights (below sea level) are allowed: the formula holds there.
    constants : mapping of str to float, optional
        ``ParameterSet.section("constants")`` of a flare parameter file (keys ``g``,
        ``molar_mass_air``, ``gas_constant``, ``sea_level_temperature``, ``lapse_rate``,
        ``sea_level_pressure``); the thesis Table 2.2 by default.

    Returns
    -------
    float or numpy.ndarray
        Density (kg/m^3), a float for a scalar height.

    Raises
    ------
    ValueError
        If a height is at or above the troposphere model's ceiling, or not finite.
    """
    c = _thesis_params().section("constants") if constants is None else constants
    h = _as_float_or_array(height)
    T0, L = c["sea_level_temperature"], c["lapse_rate"]
    temperature = T0 - L * h
    if not np.all(temperature > 0.0):
        raise ValueError(
            f"height {_describe(h)} m is outside the troposphere model (2.3): it needs "
            f"T0 - L*height > 0, i.e. height < {T0 / L:.0f} m and finite")
    M, R, g = c["molar_mass_air"], c["gas_constant"], c["g"]
    exponent = g * M / (R * L)
    return M / (R * temperature) * c["sea_level_pressure"] * (1.0 - L * h / T0) ** exponent


def _burn_fraction(t: ArrayLike, burnout_time: float) -> float | np.ndarray:
    """``(1 - t/t_b)^2``, the shape of (2.1), for ``0 <= t <= t_b``."""
    t = _as_float_or_array(t)
    if not np.all((t >= 0.0) & (t <= burnout_time)):
        raise ValueError(
            f"t {_describe(t)} s is outside the burn profile (2.1), valid for 0 <= t <= "
            f"burnout_time = {burnout_time} s")
    remaining = 1.0 - t / burnout_time
    return remaining * remaining


def flare_area(t: ArrayLike, flare: Mapping[str, float] | None = None) -> float | np.ndarray:
    """Physical area of the burning flare, (2.1a): ``A(t) = A0 (1 - t/t_b)^2`` (m^2).

    Parameters
    ----------
    t : float or array_like
        Time since ejection (s), ``0 <= t <= burnout_time``.
    flare : mapping of str to float, optional
        ``ParameterSet.section("flare")`` (keys ``initial_area`` (m^2), ``initial_mass``
        (kg), ``burnout_time`` (s)); the thesis values by default.

    Returns
    -------
    float or numpy.ndarray
        Area (m^2).

    Raises
    ------
    ValueError
        If ``t`` is outside ``[0, burnout_time]``.
    """
    f = _thesis_params().section("flare") if flare is None else flare
    return f["initial_area"] * _burn_fraction(t, f["burnout_time"])


def flare_mass(t: ArrayLike, flare: Mapping[str, float] | None = None) -> float | np.ndarray:
    """Mass of the burning flare, (2.1b): ``m(t) = m0 (1 - t/t_b)^2`` (kg).

    Parameters
    ----------
    t : float or array_like
        Time since ejection (s), ``0 <= t <= burnout_time``.
    flare : mapping of str to float, optional
        ``ParameterSet.section("flare")``; the thesis values by default.

    Returns
    -------
    float or numpy.ndarray
        Mass (kg).

    Raises
    ------
    ValueError
        If ``t`` is outside ``[0, burnout_time]``.
    """
    f = _thesis_params().section("flare") if flare is None else flare
    return f["initial_mass"] * _burn_fraction(t, f["burnout_time"])


def linear_density(t: ArrayLike, height: ArrayLike,
                   constants: Mapping[str, float] | None = None,
                   flare: Mapping[str, float] | None = None) -> float | np.ndarray:
    """Drag "linear density" ``lambda = 0.5 rho(h) C_d A(t)`` of (2.2)/(2.6a) (kg/m).

    The drag force is ``lambda |v|^2`` (N), opposite to the velocity.

    Parameters
    ----------
    t : float or array_like
        Time since ejection (s), ``0 <= t <= burnout_time``.
    height : float or array_like
        Height of the flare (m).
    constants : mapping of str to float, optional
        ``ParameterSet.section("constants")``; Table 2.2 by default.
    flare : mapping of str to float, optional
        ``ParameterSet.section("flare")``; the thesis values by default.

    Returns
    -------
    float or numpy.ndarray
        ``lambda`` (kg/m).
    """
    c = _thesis_params().section("constants") if constants is None else constants
    return 0.5 * air_density(height, c) * c["drag_coefficient"] * flare_area(t, flare)


# --------------------------------------------------------------------------------------
# Flight, (2.4)
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class FlareTrajectory:
    """A flare flight sampled on a uniform time grid (read-only arrays).

    Attributes
    ----------
    t : numpy.ndarray
        Sample times since ejection (s), ``t[n] = n * sample_time``.
    x : numpy.ndarray
        Horizontal position (m), 0 at the ejection point, positive forward.
    y : numpy.ndarray
        Height (m); ``y[0]`` is the ejection height.
    vx : numpy.ndarray
        Horizontal velocity (m/s).
    vy : numpy.ndarray
        Vertical velocity (m/s), positive upward.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray

    def __post_init__(self) -> None:
        n = None
        for name in ("t", "x", "y", "vx", "vy"):
            array = np.array(getattr(self, name), dtype=float)
            if array.ndim != 1 or (n is not None and array.size != n):
                raise ValueError(
                    f"FlareTrajectory.{name} must be a 1-D array as long as t "
                    f"(got shape {array.shape})")
            n = array.size
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if n == 0 or not np.all(np.diff(self.t) > 0.0):
            raise ValueError("FlareTrajectory.t must be non-empty and strictly increasing")

    @property
    def speed(self) -> np.ndarray:
        """Speed ``|v|`` at each sample (m/s)."""
        return np.hypot(self.vx, self.vy)

    @property
    def ejection_height(self) -> float:
        """Height at ejection, ``y[0]`` (m)."""
        return float(self.y[0])


@dataclass(frozen=True)
class _Ejection:
    height: float
    angle_deg: float
    speed: float
    duration: float


def _resolve_ejection(params: ParameterSet, height: float | None, angle_deg: float | None,
                      speed: float | None, duration: float | None) -> _Ejection:
    """Fill defaults from ``[ejection]`` and reject values the model cannot fly."""
    ejection = _Ejection(
        height=params.value("ejection.height") if height is None else float(height),
        angle_deg=params.value("ejection.angle") if angle_deg is None else float(angle_deg),
        speed=params.value("ejection.speed") if speed is None else float(speed),
        duration=params.value("ejection.duration") if duration is None else float(duration),
    )
    burnout = params.value("flare.burnout_time")
    ceiling = troposphere_ceiling(params.section("constants"))
    if not 0.0 < ejection.duration < burnout:
        raise ValueError(
            f"duration must be > 0 s and < burnout_time = {burnout} s (the flare's mass "
            f"vanishes at burnout), got {ejection.duration}")
    if not 0.0 <= ejection.speed < math.inf:
        raise ValueError(f"speed must be finite and >= 0 m/s, got {ejection.speed}")
    if not 0.0 <= ejection.height < ceiling:
        raise ValueError(
            f"height must be >= 0 m and below the troposphere model's ceiling T0/L = "
            f"{ceiling:.0f} m, got {ejection.height}")
    if not math.isfinite(ejection.angle_deg):
        raise ValueError(f"angle_deg must be finite, got {ejection.angle_deg}")
    return ejection


def sample_times(duration: float, sample_time: float) -> np.ndarray:
    """The sample grid ``t[n] = n * sample_time`` for ``0 <= t[n] <= duration`` (s).

    Each time is computed as ``n * sample_time``, never by accumulating steps.

    Parameters
    ----------
    duration : float
        Length of the flight (s), > 0.
    sample_time : float
        Grid spacing (s), ``0 < sample_time <= duration``.

    Returns
    -------
    numpy.ndarray
        The times (s); the last one is ``duration`` when ``duration`` is a multiple of
        ``sample_time``.
    """
    if not 0.0 < sample_time < math.inf:
        raise ValueError(f"sample_time must be finite and > 0 s, got {sample_time}")
    if sample_time > duration:
        raise ValueError(
            f"sample_time ({sample_time} s) must not exceed duration ({duration} s)")
    count = math.floor(duration / sample_time + _GRID_SLACK)
    return np.minimum(np.arange(count + 1) * sample_time, duration)


def _flight_equations(params: ParameterSet, drag: bool):
    """Right-hand side of (2.4) for the state ``(x, y, vx, vy)`` (m, m, m/s, m/s)."""
    constants = params.section("constants")
    flare = params.section("flare")
    g = constants["g"]

    def drag_per_mass(t: float, height: float) -> float:
        # lambda(t) / m(t) (1/m); rho at the flare's current height, (2.6a) rho(h[k])
        if not drag:
            return 0.0
        return linear_density(t, height, constants, flare) / flare_mass(t, flare)

    def rhs(t: float, state: np.ndarray) -> tuple[float, float, float, float]:
        _, y, vx, vy = (float(s) for s in state)
        k = drag_per_mass(t, y)
        speed = math.hypot(vx, vy)
        return vx, vy, -k * speed * vx, -g - k * speed * vy

    return rhs


def simulate_flare(height: float | None = None, angle_deg: float | None = None,
                   speed: float | None = None, duration: float | None = None,
                   drag: bool = True, sample_time: float = 0.01,
                   params: ParameterSet | None = None) -> FlareTrajectory:
    """Fly a flare: integrate the 2-D dynamics (2.4) with drag (2.2) and burn profile (2.1).

    ``d2(x, y)/dt2 = (0, -g) - lambda(t)/m(t) |v| v`` with ``lambda = 0.5 rho(y) C_d A(t)``,
    the density taken at the flare's current height ``y``. The ground is not modelled.

    Parameters
    ----------
    height : float, optional
        Ejection height above sea level (m), ``0 <= height <`` the troposphere ceiling
        (about 44 km). Default ``[ejection].height`` (3000 m).
    angle_deg : float, optional
        Ejection angle to the horizontal (deg), positive upward. Default
        ``[ejection].angle`` (0 deg).
    speed : float, optional
        Ejection speed (m/s), >= 0. Default ``[ejection].speed`` (30.48 m/s).
    duration : float, optional
        Flight time to simulate (s), ``0 < duration < burnout_time`` (the mass vanishes at
        burnout). Default ``[ejection].duration`` (2.5 s).
    drag : bool
        False sets ``lambda = 0`` (the thesis's "without drag" case, Fig. 2.4).
    sample_time : float
        Output sample spacing (s), ``0 < sample_time <= duration``.
    params : ParameterSet, optional
        A flare parameter file; ``models/data/flare.toml`` by default.

    Returns
    -------
    FlareTrajectory
        Position (m) and velocity (m/s) at ``t = n * sample_time``, starting at
        ``(0, height)`` with velocity ``speed * (cos angle, sin angle)``.

    Raises
    ------
    ValueError
        For an argument outside the ranges above; the message names it.
    RuntimeError
        If the integrator fails.

    Notes
    -----
    The thesis discretises (2.4) with Euler steps (2.5) whose velocity update is printed
    as ``v[k+1] = v[k] + a[k] delta^2`` ((2.5c)/(2.5d)). That is dimensionally wrong
    (m/s = m/s + m/s^2 * s^2): ``a[k] delta`` is meant. We do not reproduce the printed
    scheme; we integrate the ODE (2.4) itself accurately (DOP853, tight tolerances) and
    sample it on the grid. The printed polynomials (2.7) therefore differ from this
    trajectory by a few metres (tests/models/test_flare.py measures it).
    """
    params = _params_or_default(params)
    ejection = _resolve_ejection(params, height, angle_deg, speed, duration)
    t = sample_times(ejection.duration, sample_time)
    angle = math.radians(ejection.angle_deg)
    initial_state = [0.0, ejection.height,
                     ejection.speed * math.cos(angle), ejection.speed * math.sin(angle)]
    solution = solve_ivp(_flight_equations(params, drag), (0.0, float(t[-1])), initial_state,
                         method=SOLVER_METHOD, t_eval=t, rtol=SOLVER_RTOL, atol=SOLVER_ATOL)
    if not solution.success:
        raise RuntimeError(f"flare integration failed: {solution.message}")
    x, y, vx, vy = solution.y
    return FlareTrajectory(t=t, x=x, y=y, vx=vx, vy=vy)


# --------------------------------------------------------------------------------------
# Thesis polynomials and the gimbal frame, (2.7), (2.9), (2.10), Sect. 2.4.2
# --------------------------------------------------------------------------------------

def thesis_world_path(t: ArrayLike, params: ParameterSet | None = None
                      ) -> tuple[float | np.ndarray, float | np.ndarray]:
    """The thesis flare path (2.7a)/(2.7b) in world coordinates.

    Parameters
    ----------
    t : float or array_like
        Time since ejection (s); the polynomials were fitted on 0 to 2.5 s.
    params : ParameterSet, optional
        A flare parameter file (``[polynomials].x_world``, ``y_world``).

    Returns
    -------
    x, y : float or numpy.ndarray
        Horizontal position and height (m).
    """
    params = _params_or_default(params)
    return (_evaluate_polynomial(params.value("polynomials.x_world"), t),
            _evaluate_polynomial(params.value("polynomials.y_world"), t))


def thesis_setpoints(t: ArrayLike, params: ParameterSet | None = None
                     ) -> tuple[float | np.ndarray, float | np.ndarray]:
    """The thesis gimbal set points (2.9) (inner) and (2.10) (outer), unclipped.

    Parameters
    ----------
    t : float or array_like
        Time since ejection (s).
    params : ParameterSet, optional
        A flare parameter file (``[polynomials].inner``, ``outer``).

    Returns
    -------
    inner, outer : float or numpy.ndarray
        Gimbal angles (rad). (2.9) leaves the inner travel after about 2.309 s; use
        :class:`FlareSetpoint` for set points clipped to the travel.
    """
    params = _params_or_default(params)
    return (_evaluate_polynomial(params.value("polynomials.inner"), t),
            _evaluate_polynomial(params.value("polynomials.outer"), t))


def world_to_gimbal(x: ArrayLike, y: ArrayLike, ejection_height: float,
                    params: ParameterSet | None = None
                    ) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Scale a world flare position into gimbal angles (Sect. 2.4.2).

    ``inner = inner_origin + scale * x``, ``outer = outer_origin + scale * (y - h0)``:
    forward travel increases the inner angle, a falling height decreases the outer angle.

    Parameters
    ----------
    x : float or array_like
        Horizontal position from the ejection point (m).
    y : float or array_like
        Height (m).
    ejection_height : float
        Height ``h0`` that maps to the outer origin (m).
    params : ParameterSet, optional
        A flare parameter file (``[gimbal_frame]``).

    Returns
    -------
    inner, outer : float or numpy.ndarray
        Gimbal angles (rad), not clipped to the travel.
    """
    params = _params_or_default(params)
    scale = params.value("gimbal_frame.scale")
    inner = params.value("gimbal_frame.inner_origin") + scale * _as_float_or_array(x)
    outer = params.value("gimbal_frame.outer_origin") + scale * (
        _as_float_or_array(y) - float(ejection_height))
    return inner, outer


def gimbal_to_world(inner: ArrayLike, outer: ArrayLike, ejection_height: float,
                    params: ParameterSet | None = None
                    ) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Inverse of :func:`world_to_gimbal`: gimbal angles back to a world position.

    Parameters
    ----------
    inner : float or array_like
        Inner gimbal angle (rad).
    outer : float or array_like
        Outer gimbal angle (rad).
    ejection_height : float
        Height that maps to the outer origin (m).
    params : ParameterSet, optional
        A flare parameter file (``[gimbal_frame]``).

    Returns
    -------
    x, y : float or numpy.ndarray
        Horizontal position from the ejection point and height (m).
    """
    params = _params_or_default(params)
    scale = params.value("gimbal_frame.scale")
    x = (_as_float_or_array(inner) - params.value("gimbal_frame.inner_origin")) / scale
    y = float(ejection_height) + (
        _as_float_or_array(outer) - params.value("gimbal_frame.outer_origin")) / scale
    return x, y


# --------------------------------------------------------------------------------------
# Fitting, (2.7)-(2.10)
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PolynomialFit:
    """Least-squares polynomials in time for the two axes of a flare flight.

    Attributes
    ----------
    horizontal : tuple of float
        Coefficients, highest power first, of ``x(t)`` (m) or the inner angle (rad).
    vertical : tuple of float
        Coefficients, highest power first, of ``y(t)`` (m) or the outer angle (rad).
    horizontal_rms : float
        RMS error (2.8) of the horizontal fit over the samples (in ``unit``).
    vertical_rms : float
        RMS error (2.8) of the vertical fit over the samples (in ``unit``).
    unit : str
        ``"m"`` for world paths, ``"rad"`` for gimbal set points.
    """

    horizontal: tuple[float, ...]
    vertical: tuple[float, ...]
    horizontal_rms: float
    vertical_rms: float
    unit: str

    def __call__(self, t: ArrayLike) -> tuple[float | np.ndarray, float | np.ndarray]:
        """Evaluate both polynomials at ``t`` (s); returns values in ``unit``."""
        return (_evaluate_polynomial(self.horizontal, t),
                _evaluate_polynomial(self.vertical, t))


def _fit_in_time(t: np.ndarray, values: np.ndarray, degree: int, name: str
                 ) -> tuple[tuple[float, ...], float]:
    """Least-squares polynomial of ``degree`` through ``(t, values)`` and its RMS error."""
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {degree!r}")
    if t.size <= degree:
        raise ValueError(
            f"{name} = {degree} needs more than {degree} samples, the trajectory has {t.size}")
    coefficients = Polynomial.fit(t, values, degree).convert().coef  # lowest power first
    padded = np.zeros(degree + 1)
    padded[:coefficients.size] = coefficients
    highest_first = tuple(float(c) for c in padded[::-1])
    return highest_first, rms_error(values, np.polyval(highest_first, t))


def fit_world_polynomials(trajectory: FlareTrajectory, degree_x: int = 2, degree_y: int = 3
                          ) -> PolynomialFit:
    """Fit polynomials in time to a flight in metres, the step that gave (2.7).

    Parameters
    ----------
    trajectory : FlareTrajectory
        The flight (m, s).
    degree_x : int
        Degree of the horizontal polynomial (2 in (2.7a)).
    degree_y : int
        Degree of the vertical polynomial (3 in (2.7b)).

    Returns
    -------
    PolynomialFit
        Coefficients (m/s^n, highest power first) and RMS errors (m); ``unit = "m"``.
    """
    horizontal, horizontal_rms = _fit_in_time(trajectory.t, trajectory.x, degree_x, "degree_x")
    vertical, vertical_rms = _fit_in_time(trajectory.t, trajectory.y, degree_y, "degree_y")
    return PolynomialFit(horizontal, vertical, horizontal_rms, vertical_rms, "m")


def fit_setpoint_polynomials(trajectory: FlareTrajectory, degree_inner: int = 2,
                             degree_outer: int = 3, params: ParameterSet | None = None
                             ) -> PolynomialFit:
    """Gimbal set-point polynomials for a flight, the step that gave (2.9)/(2.10).

    The flight is scaled into gimbal angles (:func:`world_to_gimbal`, with the ejection
    height ``trajectory.y[0]`` at the outer origin) and one polynomial per gimbal is fitted
    in time by least squares.

    Parameters
    ----------
    trajectory : FlareTrajectory
        The flight (m, s).
    degree_inner : int
        Degree of the inner (horizontal) polynomial (2 in (2.9)).
    degree_outer : int
        Degree of the outer (vertical) polynomial (3 in (2.10)).
    params : ParameterSet, optional
        A flare parameter file (``[gimbal_frame]``).

    Returns
    -------
    PolynomialFit
        Coefficients (rad/s^n, highest power first; ``horizontal`` is the inner gimbal,
        ``vertical`` the outer) and RMS errors (rad); ``unit = "rad"``.
    """
    inner, outer = world_to_gimbal(trajectory.x, trajectory.y, trajectory.ejection_height,
                                   params)
    horizontal, horizontal_rms = _fit_in_time(trajectory.t, inner, degree_inner,
                                              "degree_inner")
    vertical, vertical_rms = _fit_in_time(trajectory.t, outer, degree_outer, "degree_outer")
    return PolynomialFit(horizontal, vertical, horizontal_rms, vertical_rms, "rad")


# --------------------------------------------------------------------------------------
# Set-point generator
# --------------------------------------------------------------------------------------

def _coefficient_tuple(coefficients: Sequence[float], name: str) -> tuple[float, ...]:
    values = tuple(float(c) for c in coefficients)
    if not values or not all(math.isfinite(c) for c in values):
        raise ValueError(f"{name} must be a non-empty list of finite numbers, got "
                         f"{list(coefficients)!r}")
    return values


def _travel_pair(travel: Sequence[float] | None, axis: str) -> tuple[float, float]:
    if travel is None:
        gimbal = load_builtin(axis)
        travel = (gimbal.value("travel.lower"), gimbal.value("travel.upper"))
    lower, upper = (float(v) for v in travel)
    if not lower < upper:
        raise ValueError(f"{axis}_travel must be [lower, upper] with lower < upper (rad), "
                         f"got {list(travel)!r}")
    return lower, upper


def _setpoint_range(travel: tuple[float, float], start: float, margin: float,
                    axis: str) -> tuple[float, float]:
    """Where a set point that starts at ``start`` (rad) may stand within ``travel``: ``margin``
    (rad) inside each end, except the end it starts on."""
    lower, upper = travel
    if not 0.0 <= margin < 0.5 * (upper - lower):
        raise ValueError(f"travel_margin must be >= 0 rad and less than half the {axis} "
                         f"travel ({upper - lower:g} rad), got {margin!r}")
    start = _clip(start, lower, upper)
    return min(lower + margin, start), max(upper - margin, start)


def _clip(value: float, lower: float, upper: float) -> float:
    return lower if value < lower else upper if value > upper else value


def _derivative(coefficients: tuple[float, ...]) -> tuple[float, ...]:
    """The derivative of a polynomial (highest power first)."""
    n = len(coefficients) - 1
    return tuple(c * (n - i) for i, c in enumerate(coefficients[:-1])) or (0.0,)


def _rate_within(coefficients: tuple[float, ...], derivative: tuple[float, ...],
                 travel: tuple[float, float], t: float) -> float:
    """The rate of a clipped polynomial set point at ``t`` (rad/s): 0 where it is held at
    an end of the travel (beyond it, or on it and moving out)."""
    value, rate = horner(coefficients, t), horner(derivative, t)
    lower, upper = travel
    if value > upper or value < lower or (value == upper and rate > 0.0) or \
            (value == lower and rate < 0.0):
        return 0.0
    return rate


class FlareSetpoint:
    """Position set points for both gimbals along a flare flight.

    ``__call__(t)`` evaluates one polynomial per gimbal at ``min(max(t, 0), duration)``
    (before ejection the set point is the start, after burnout it holds the last value)
    and clips it to the gimbal's travel, ``travel_margin`` inside each end it runs into (a
    soft limit), so that a set point never drives a gimbal into its end stop (the thesis's
    (2.9) leaves the inner travel at t = 2.309 s); one that starts on an end (the thesis's
    do) starts there.

    Parameters
    ----------
    inner_coefficients : sequence of float, optional
        Inner-gimbal polynomial (rad/s^n, highest power first); default (2.9).
    outer_coefficients : sequence of float, optional
        Outer-gimbal polynomial (rad/s^n, highest power first); default (2.10).
    duration : float, optional
        Time after which the set point holds (s), > 0; default ``[ejection].duration``.
    inner_travel : (float, float), optional
        Inner travel ``[lower, upper]`` (rad); default ``travel`` of ``inner.toml``.
    outer_travel : (float, float), optional
        Outer travel ``[lower, upper]`` (rad); default ``travel`` of ``outer.toml``.
    travel_margin : float, optional
        How far inside an end of the travel the set point stands (rad), >= 0; default
        ``[setpoint].travel_margin`` (0 if the file has none: the travel's end).
    params : ParameterSet, optional
        The flare parameter file the defaults come from; ``flare.toml`` by default.

    Notes
    -----
    It runs every 10 ms inside an FMU: everything is precomputed and a scalar ``t`` is
    evaluated by Horner's rule on Python floats.
    """

    __slots__ = ("_duration", "_final", "_inner", "_inner_acceleration", "_inner_range",
                 "_inner_rate", "_inner_travel", "_outer", "_outer_acceleration",
                 "_outer_range", "_outer_rate", "_outer_travel", "_travel_margin")

    def __init__(self, inner_coefficients: Sequence[float] | None = None,
                 outer_coefficients: Sequence[float] | None = None,
                 duration: float | None = None,
                 inner_travel: Sequence[float] | None = None,
                 outer_travel: Sequence[float] | None = None,
                 travel_margin: float | None = None,
                 params: ParameterSet | None = None):
        params = _params_or_default(params)
        if travel_margin is None:
            travel_margin = params.value("setpoint.travel_margin") \
                if "setpoint.travel_margin" in params else 0.0
        if inner_coefficients is None:
            inner_coefficients = params.value("polynomials.inner")
        if outer_coefficients is None:
            outer_coefficients = params.value("polynomials.outer")
        if duration is None:
            duration = params.value("ejection.duration")
        self._inner = _coefficient_tuple(inner_coefficients, "inner_coefficients")
        self._outer = _coefficient_tuple(outer_coefficients, "outer_coefficients")
        self._duration = float(duration)
        if not 0.0 < self._duration < math.inf:
            raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
        self._inner_travel = _travel_pair(inner_travel, "inner")
        self._outer_travel = _travel_pair(outer_travel, "outer")
        self._travel_margin = float(travel_margin)
        self._inner_range = _setpoint_range(self._inner_travel, self._inner[-1],
                                            self._travel_margin, "inner")
        self._outer_range = _setpoint_range(self._outer_travel, self._outer[-1],
                                            self._travel_margin, "outer")
        self._final = self._clipped(self._duration)
        self._inner_rate = _derivative(self._inner)
        self._outer_rate = _derivative(self._outer)
        self._inner_acceleration = _derivative(self._inner_rate)
        self._outer_acceleration = _derivative(self._outer_rate)

    @classmethod
    def from_ejection(cls, height: float | None = None, angle_deg: float | None = None,
                      speed: float | None = None, duration: float | None = None,
                      drag: bool = True, sample_time: float = 0.01,
                      params: ParameterSet | None = None) -> FlareSetpoint:
        """Set points for another ejection: simulate the flare, fit, build the generator.

        Parameters
        ----------
        height : float, optional
            Ejection height (m); default ``[ejection].height``.
        angle_deg : float, optional
            Ejection angle (deg), positive upward; default ``[ejection].angle``.
        speed : float, optional
            Ejection speed (m/s); default ``[ejection].speed``.
        duration : float, optional
            Flight time fitted, after which the set point holds (s), below the burnout
            time; default ``[ejection].duration``.
        drag : bool
            False flies without drag.
        sample_time : float
            Sample spacing of the simulated flight the polynomials are fitted to (s).
        params : ParameterSet, optional
            A flare parameter file; ``flare.toml`` by default.

        Returns
        -------
        FlareSetpoint
            Quadratic inner and cubic outer polynomials (the thesis's degrees) fitted to
            the simulated flight, holding after ``duration``, default travels.
        """
        params = _params_or_default(params)
        ejection = _resolve_ejection(params, height, angle_deg, speed, duration)
        trajectory = simulate_flare(ejection.height, ejection.angle_deg, ejection.speed,
                                    ejection.duration, drag, sample_time, params)
        fit = fit_setpoint_polynomials(trajectory, params=params)
        return cls(fit.horizontal, fit.vertical, ejection.duration, params=params)

    @property
    def inner_coefficients(self) -> tuple[float, ...]:
        """Inner-gimbal polynomial (rad/s^n, highest power first)."""
        return self._inner

    @property
    def outer_coefficients(self) -> tuple[float, ...]:
        """Outer-gimbal polynomial (rad/s^n, highest power first)."""
        return self._outer

    @property
    def duration(self) -> float:
        """Time after which the set point holds its last value (s)."""
        return self._duration

    @property
    def inner_travel(self) -> tuple[float, float]:
        """Inner travel ``(lower, upper)`` (rad)."""
        return self._inner_travel

    @property
    def outer_travel(self) -> tuple[float, float]:
        """Outer travel ``(lower, upper)`` (rad)."""
        return self._outer_travel

    @property
    def travel_margin(self) -> float:
        """How far inside an end of the travel the set point stands (rad)."""
        return self._travel_margin

    @property
    def inner_range(self) -> tuple[float, float]:
        """Where the inner set point may stand ``(lower, upper)`` (rad): the travel,
        :attr:`travel_margin` inside each end but the one it starts on."""
        return self._inner_range

    @property
    def outer_range(self) -> tuple[float, float]:
        """Where the outer set point may stand ``(lower, upper)`` (rad), as
        :attr:`inner_range`."""
        return self._outer_range

    def _clipped(self, t: float) -> tuple[float, float]:
        return (_clip(horner(self._inner, t), *self._inner_range),
                _clip(horner(self._outer, t), *self._outer_range))

    def __call__(self, t: ArrayLike) -> tuple[float | np.ndarray, float | np.ndarray]:
        """Set points at time ``t``.

        Parameters
        ----------
        t : float or array_like
            Time since ejection (s).

        Returns
        -------
        inner, outer : float or numpy.ndarray
            Gimbal angles (rad), within the travels.

        Raises
        ------
        ValueError
            If ``t`` is NaN.
        """
        if isinstance(t, int | float):
            if t >= self._duration:
                return self._final
            if t > 0.0:
                return self._clipped(float(t))
            if t <= 0.0:
                return self._clipped(0.0)
            raise ValueError(f"t must be a number of seconds, got {t!r}")
        times = np.asarray(t, dtype=float)
        if np.isnan(times).any():
            raise ValueError("t must not contain NaN")
        held = np.clip(times, 0.0, self._duration)
        inner = np.clip(np.polyval(self._inner, held), *self._inner_range)
        outer = np.clip(np.polyval(self._outer, held), *self._outer_range)
        return inner, outer

    def rate(self, t: float) -> tuple[float, float]:
        """Rates of the set points at time ``t`` (rad/s): the exact derivative of
        :meth:`__call__`, from the derivative of each polynomial.

        The set point moves on ``[0, duration)``: the rate there is the polynomial's
        derivative (at ``t = 0`` the right-hand one, the flare leaving the aircraft), and 0
        where the set point is held at an end of the travel; before ejection and from
        ``duration`` on the set point holds, and the rate is 0.

        Parameters
        ----------
        t : float
            Time since ejection (s).

        Returns
        -------
        inner, outer : float
            Set-point rates (rad/s).
        """
        t = float(t)
        if not 0.0 <= t < self._duration:
            if math.isnan(t):
                raise ValueError(f"t must be a number of seconds, got {t!r}")
            return 0.0, 0.0
        return (_rate_within(self._inner, self._inner_rate, self._inner_range, t),
                _rate_within(self._outer, self._outer_rate, self._outer_range, t))

    def acceleration(self, t: float) -> tuple[float, float]:
        """Accelerations of the set points at time ``t`` (rad/s^2): the second derivative
        of each polynomial where the set point moves (:meth:`rate` is not 0), else 0.

        The rate's jumps (from rest to the flare's rate at ``t = 0``, to 0 where the set
        point reaches an end of the travel and at ``duration``) are not in it: they are
        steps of :meth:`rate`, which a sampled feed-forward sees as such
        (controllers.laws.Extension).

        Parameters
        ----------
        t : float
            Time since ejection (s).

        Returns
        -------
        inner, outer : float
            Set-point accelerations (rad/s^2).
        """
        _, _, inner_acceleration, outer_acceleration = self.rate_and_acceleration(t)
        return inner_acceleration, outer_acceleration

    def rate_and_acceleration(self, t: float) -> tuple[float, float, float, float]:
        """:meth:`rate` and :meth:`acceleration` at time ``t`` (s since ejection) in one
        call, the rates computed once (the set-point FMU's preview, every step).

        Returns
        -------
        inner_rate, outer_rate, inner_acceleration, outer_acceleration : float
            Set-point rates (rad/s) and accelerations (rad/s^2).
        """
        inner_rate, outer_rate = self.rate(t)
        t = float(t)
        return (inner_rate, outer_rate,
                horner(self._inner_acceleration, t) if inner_rate != 0.0 else 0.0,
                horner(self._outer_acceleration, t) if outer_rate != 0.0 else 0.0)

    def __repr__(self) -> str:
        return (f"FlareSetpoint(inner_coefficients={list(self._inner)}, "
                f"outer_coefficients={list(self._outer)}, duration={self._duration}, "
                f"inner_travel={list(self._inner_travel)}, "
                f"outer_travel={list(self._outer_travel)}, "
                f"travel_margin={self._travel_margin})")
