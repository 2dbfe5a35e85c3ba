"""The catalogue of data sets (cases) and writing them to disk.

A case is one gimbal, one effect (or none) at one size, and one seed; the seed draws the base
parameters (each within +-20 % of the thesis's value), the effect's free parameters, the
experiment and the sensor noise. Cases are named ``<axis>-<effect>-<size>-s<seed>`` for the
six calibration candidates (``outer-harness_spring-medium-s1``) and ``<axis>-<effect>-s<seed>``
without a size (``inner-none-s0``, ``outer-vibration-s2``).

Random streams (all ``numpy.random.default_rng`` seeded with a list of integers): the base
parameters ``[seed, axis]``, the effect's parameters ``[seed, axis, 1, effect, size]``, the
experiment ``[seed, axis, 2]`` and the noise ``[seed, axis, 3]``, so the cases of one axis and
seed share their base parameters and, as far as the design allows, their experiment and noise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .experiment import DesignedRun, barely_feasible, design_runs
from .physics import Measurement, Plant, Sensors, draw_plant, measure, nominal

__all__ = [
    "AXES",
    "CANDIDATES",
    "CURRENT_NOISE",
    "EFFECT_SIZES",
    "MAIN_PARAMETER",
    "OUTSIDE",
    "OUTSIDE_SIZES",
    "POSITION_NOISE",
    "SIZES",
    "SIZE_OVERRIDES",
    "Case",
    "CaseData",
    "all_cases",
    "build_case",
    "case_named",
    "case_plant",
    "effect_size",
    "make_case",
    "write_case",
    "write_csv",
]

AXES = ("inner", "outer")
CANDIDATES = (
    "harness_spring",
    "torque_bias",
    "stribeck_friction",
    "input_delay",
    "current_offset",
    "cogging",
)
"""The six effects the calibration may name."""
OUTSIDE = ("backlash", "position_friction", "vibration")
"""Effects outside the calibration's list: it must not name them, it should say that
structure is left."""
SIZES = ("small", "medium", "large")

EFFECT_SIZES: dict[str, dict[str, float]] = {
    "harness_spring": {"small": 0.01, "medium": 0.03, "large": 0.08},  # stiffness N.m/rad
    "torque_bias": {"small": 0.0005, "medium": 0.0015, "large": 0.004},  # torque N.m, +-
    "stribeck_friction": {"small": 0.001, "medium": 0.0025, "large": 0.005},  # torque N.m
    "input_delay": {"small": 0.005, "medium": 0.015, "large": 0.03},  # delay s
    "current_offset": {"small": 0.003, "medium": 0.01, "large": 0.03},  # offset A, +-
    "cogging": {"small": 0.0005, "medium": 0.0015, "large": 0.004},  # amplitude N.m
}
"""The main parameter of each candidate at each size (the smallest near the noise floor)."""

SIZE_OVERRIDES: dict[tuple[str, str], dict[str, float]] = {
    # A constant torque of 4 mN.m is at or above the Coulomb friction of most drawn gimbals
    # (3.2 .. 4.8 mN.m inner, 4 .. 6 mN.m outer): such a gimbal cannot rest anywhere inside the
    # travel. The large bias is 3/4 of the smallest Coulomb friction a draw can give instead.
    ("inner", "torque_bias"): {"large": 0.0024},
    ("outer", "torque_bias"): {"large": 0.003},
}
"""Per-gimbal exceptions to :data:`EFFECT_SIZES`."""


def effect_size(axis: str, effect: str, size: str) -> float:
    """The main parameter of ``effect`` at ``size`` on ``axis`` (SI units)."""
    return SIZE_OVERRIDES.get((axis, effect), {}).get(size, EFFECT_SIZES[effect][size])


OUTSIDE_SIZES: dict[str, float] = {
    "backlash": 0.002,  # total width of the play (rad)
    "position_friction": 0.5,  # relative modulation of the Coulomb level
    "vibration": 0.001,  # torque amplitude (N.m)
}

STRIBECK_VELOCITY = (0.05, 0.1)  # rad/s, drawn
COGGING_CYCLES = (30, 80)  # per revolution, drawn (inclusive)
VIBRATION_HZ = (3.0, 7.0)  # Hz, drawn
SPRING_REST = 0.3  # the spring's rest position is drawn in the travel's middle 1 - 2 * 0.3

POSITION_NOISE = 10e-6
"""RMS position noise (rad)."""
CURRENT_NOISE = 3e-3
"""RMS current noise (A)."""

MAIN_PARAMETER = {
    "harness_spring": "stiffness",
    "torque_bias": "torque",
    "stribeck_friction": "torque",
    "input_delay": "delay",
    "current_offset": "offset",
    "cogging": "amplitude",
    "backlash": "width",
    "position_friction": "amplitude",
    "vibration": "amplitude",
}
"""The parameter that sizes each effect."""

_AXIS_ID = {"inner": 1, "outer": 2}
_EFFECT_ID = {name: k + 1 for k, name in enumerate(CANDIDATES + OUTSIDE)}
_SIZE_ID = {None: 0, "small": 1, "medium": 2, "large": 3}


@dataclass(frozen=True)
class Case:
    """One data set of the catalogue.

    Attributes
    ----------
    name : str
        Stable, readable name, e.g. ``outer-harness_spring-medium-s1``.
    axis : str
        ``"inner"`` or ``"outer"``.
    effect : str or None
        The effect switched on, None for none.
    parameters : Mapping
        The effect's parameters (SI units), e.g. ``{"stiffness": 0.03, "rest_position": 2.0}``.
    size : str or None
        ``"small"``, ``"medium"``, ``"large"`` for a candidate effect, else None.
    seed : int
        Seed of the base parameters, the effect's drawn parameters, the experiment and noise.
    listed : bool
        Whether the effect is one of the six calibration candidates.
    """

    name: str
    axis: str
    effect: str | None
    parameters: Mapping[str, float] = field(hash=False)
    size: str | None
    seed: int
    listed: bool

    @property
    def main_parameter(self) -> str | None:
        """Name of the parameter that sizes the effect."""
        return MAIN_PARAMETER.get(self.effect) if self.effect else None

    @property
    def main_value(self) -> float | None:
        """Its value."""
        name = self.main_parameter
        return None if name is None else float(self.parameters[name])


def _case_name(axis: str, effect: str | None, size: str | None, seed: int) -> str:
    parts = [axis, effect or "none"] + ([size] if size else []) + [f"s{seed}"]
    return "-".join(parts)


def _draw_effect(
    axis: str, effect: str | None, size: str | None, rng: np.random.Generator
) -> dict[str, float]:
    plant = nominal(axis)
    if effect is None:
        if size is not None:
            raise ValueError(f"no effect has no size, got {size!r}")
        return {}
    if effect in CANDIDATES:
        if size not in SIZES:
            raise ValueError(f"{effect} needs a size ({', '.join(SIZES)}), got {size!r}")
        value = effect_size(axis, effect, size)
    elif effect in OUTSIDE:
        if size is not None:
            raise ValueError(f"{effect} has no size, got {size!r}")
        value = OUTSIDE_SIZES[effect]
    else:
        raise ValueError(f"unknown effect {effect!r}")
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    if effect == "harness_spring":
        lo = plant.lower + SPRING_REST * plant.span
        hi = plant.upper - SPRING_REST * plant.span
        return {"stiffness": value, "rest_position": float(rng.uniform(lo, hi))}
    if effect == "torque_bias":
        return {"torque": sign * value}
    if effect == "stribeck_friction":
        return {"torque": value, "velocity": float(rng.uniform(*STRIBECK_VELOCITY))}
    if effect == "input_delay":
        return {"delay": value}
    if effect == "current_offset":
        return {"offset": sign * value}
    if effect == "cogging":
        cycles = int(rng.integers(COGGING_CYCLES[0], COGGING_CYCLES[1] + 1))
        return {
            "amplitude": value,
            "cycles": float(cycles),
            "phase": float(rng.uniform(0.0, 2.0 * math.pi)),
        }
    if effect == "backlash":
        return {"width": value}
    if effect == "position_friction":
        return {"amplitude": value}
    # vibration
    return {"amplitude": value, "frequency": float(rng.uniform(*VIBRATION_HZ))}


def make_case(
    axis: str,
    effect: str | None = None,
    size: str | None = None,
    seed: int = 0,
    parameters: Mapping[str, float] | None = None,
) -> Case:
    """A case of the catalogue, or one with other effect parameters.

    Parameters
    ----------
    axis : str
        ``"inner"`` or ``"outer"``.
    effect : str, optional
        One of :data:`CANDIDATES` (needs ``size``) or :data:`OUTSIDE`, or None.
    size : str, optional
        ``"small"``, ``"medium"`` or ``"large"`` for a candidate.
    seed : int
        The case's seed.
    parameters : Mapping, optional
        The effect's parameters; drawn as in the catalogue when omitted (a case with other
        values keeps the catalogue's name: give it another seed or rename it with
        ``dataclasses.replace``).
    """
    nominal(axis)  # checks the axis
    rng = np.random.default_rng(
        [seed, _AXIS_ID[axis], 1, _EFFECT_ID.get(effect, 0), _SIZE_ID.get(size, 0)]
    )
    drawn = _draw_effect(axis, effect, size, rng)
    params = dict(parameters) if parameters is not None else drawn
    return Case(
        name=_case_name(axis, effect, size, seed),
        axis=axis,
        effect=effect,
        parameters=params,
        size=size,
        seed=int(seed),
        listed=effect in CANDIDATES,
    )


def all_cases(seeds: Iterable[int] = (0, 1, 2)) -> list[Case]:
    """The full catalogue.

    For each seed and gimbal: each of the six candidate effects at the three sizes, no
    effect, and the three outside effects (22 cases per gimbal and seed).
    """
    cases = []
    for seed in seeds:
        for axis in AXES:
            for effect in CANDIDATES:
                for size in SIZES:
                    cases.append(make_case(axis, effect, size, seed))
            cases.append(make_case(axis, None, None, seed))
            for effect in OUTSIDE:
                cases.append(make_case(axis, effect, None, seed))
    return cases


#: one case of each kind, the calibration's checks on data it did not make
#: (tests/calibration/test_calibration_independent.py) and the numba results recorded for
#: them (bench/calibration.py --record): every candidate at its middle size on the outer
#: gimbal, and on the inner for the torques; the large and small sizes of the ones the rig
#: makes hardest; nothing in the data, and effects outside the list
CALIBRATION_CASES = (
    *(f"outer-{e}-medium-s1" for e in ("harness_spring", "torque_bias", "stribeck_friction",
                                       "input_delay", "current_offset", "cogging")),
    "inner-harness_spring-medium-s2", "inner-torque_bias-medium-s2",
    "inner-stribeck_friction-large-s1", "inner-cogging-large-s2",
    "outer-none-s2", "inner-none-s1", "outer-vibration-s1", "inner-position_friction-s0",
    "outer-backlash-s2",
)


def case_named(name: str) -> Case:
    """The catalogue's case of that name (any seed), e.g. ``outer-cogging-large-s3``."""
    parts = name.split("-")
    try:
        axis, effect = parts[0], parts[1]
        if not parts[-1].startswith("s"):
            raise ValueError
        seed = int(parts[-1][1:])
        size = parts[2] if len(parts) == 4 else None
        if len(parts) not in (3, 4):
            raise ValueError
        case = make_case(axis, None if effect == "none" else effect, size, seed)
    except (ValueError, IndexError, KeyError) as exc:
        raise ValueError(f"not a case name: {name!r}") from exc
    if case.name != name:
        raise ValueError(f"not a case name: {name!r}")
    return case


def _base_plant(axis: str, seed: int) -> Plant:
    rng = np.random.default_rng([seed, _AXIS_ID[axis]])
    for _ in range(1000):
        plant = draw_plant(axis, rng)
        if barely_feasible(plant):
            return plant
    raise RuntimeError("no feasible parameter draw")  # pragma: no cover


def case_plant(case: Case) -> tuple[Plant, Sensors]:
    """The true plant and sensors of a case (base parameters drawn from its seed)."""
    plant = _base_plant(case.axis, case.seed)
    sensors = Sensors(position_noise=POSITION_NOISE, current_noise=CURRENT_NOISE)
    p = case.parameters
    match case.effect:
        case None:
            pass
        case "harness_spring":
            plant = plant.replace(spring_stiffness=p["stiffness"], spring_rest=p["rest_position"])
        case "torque_bias":
            plant = plant.replace(bias=p["torque"])
        case "stribeck_friction":
            plant = plant.replace(stribeck_torque=p["torque"], stribeck_velocity=p["velocity"])
        case "input_delay":
            plant = plant.replace(delay=p["delay"])
        case "current_offset":
            sensors = Sensors(
                position_noise=POSITION_NOISE,
                current_noise=CURRENT_NOISE,
                current_offset=p["offset"],
            )
        case "cogging":
            plant = plant.replace(
                cogging_amplitude=p["amplitude"],
                cogging_cycles=p["cycles"],
                cogging_phase=p["phase"],
            )
        case "backlash":
            plant = plant.replace(backlash=p["width"])
        case "position_friction":
            plant = plant.replace(position_friction=p["amplitude"])
        case "vibration":
            plant = plant.replace(vibration_amplitude=p["amplitude"], vibration_hz=p["frequency"])
        case _:
            raise ValueError(f"unknown effect {case.effect!r}")
    return plant, sensors


@dataclass(frozen=True)
class CaseData:
    """A case simulated and measured.

    Attributes
    ----------
    case : Case
    plant : Plant
        The true plant (base parameters and effect).
    sensors : Sensors
        The measurement chain (noise, offset).
    runs : list of DesignedRun
        The runs with their noise-free trajectories.
    measurements : list of Measurement
        What the rig records, one per run.
    """

    case: Case
    plant: Plant
    sensors: Sensors
    runs: list[DesignedRun]
    measurements: list[Measurement]

    def truth(self) -> dict[str, Any]:
        """Everything the data set was made from (what truth.json holds)."""
        c, pl, se = self.case, self.plant, self.sensors
        runs = []
        for k, r in enumerate(self.runs):
            t = r.trajectory
            runs.append(
                {
                    "file": f"run_{k:02d}.csv",
                    "amplitude": r.test.amplitude,
                    "first_sign": r.test.first_sign,
                    "start_position": t.start_position,
                    "drawn_position": r.drawn_position,
                    "t_rest": r.test.t_rest,
                    "t_on": r.test.t_on,
                    "t_off": r.test.t_off,
                    "duration": round(r.test.duration, 9),
                    "samples": r.test.n_samples,
                    "second_step_sample": r.test.second_step,
                    "barely": r.barely,
                    "stall_torque": r.stall_torque,
                    "breakaway_torque": r.breakaway,
                    "settle_time": t.settle_time,
                    "theta_min": t.theta_min,
                    "theta_max": t.theta_max,
                    "vibration_phase": t.vibration_phase if pl.vibration_amplitude else None,
                }
            )
        return {
            "name": c.name,
            "axis": c.axis,
            "effect": c.effect,
            "listed": c.listed,
            "size": c.size,
            "seed": c.seed,
            "effect_parameters": dict(c.parameters),
            "main_parameter": c.main_parameter,
            "main_value": c.main_value,
            "parameters": {
                "J": pl.J,
                "B": pl.B,
                "R": pl.R,
                "L": pl.L,
                "K": pl.K,
                "filter_hz": pl.filter_hz,
                "dead_zone": pl.dead_zone,
                "coulomb": pl.coulomb,
            },
            "breakaway_torque": pl.breakaway,
            "travel": {"lower": pl.lower, "upper": pl.upper},
            "stop_stiffness": pl.stop_stiffness,
            "noise": {
                "position": se.position_noise,
                "current": se.current_noise,
                "encoder_lsb": se.lsb,
                "current_lsb": se.current_lsb,
                "rate_filter": {"alpha": se.alpha, "beta": se.beta},
            },
            "current_offset": se.current_offset,
            "sample_period": se.period,
            "runs": runs,
        }


def build_case(case: Case, *, n_runs: int = 10) -> CaseData:
    """Simulate and measure a case.

    Parameters
    ----------
    case : Case
        The case.
    n_runs : int
        Number of runs (default 10); ``min(2, n_runs // 2)`` of them barely break away.

    Returns
    -------
    CaseData
    """
    plant, sensors = case_plant(case)
    design_rng = np.random.default_rng([case.seed, _AXIS_ID[case.axis], 2])
    runs = design_runs(plant, case.axis, design_rng, n_runs=n_runs, n_barely=min(2, n_runs // 2))
    noise_rng = np.random.default_rng([case.seed, _AXIS_ID[case.axis], 3])
    measurements = [measure(r.trajectory, sensors, noise_rng) for r in runs]
    return CaseData(case, plant, sensors, runs, measurements)


HEADER = "time,voltage,position,rate,current"


def write_csv(measurement: Measurement, path: Path | str) -> Path:
    """Write one run as CSV: the header ``time,voltage,position,rate,current`` and one row per
    sample, values written with ``repr(float)``."""
    path = Path(path)
    lines = [HEADER]
    lines.extend(",".join(repr(v) for v in row) for row in measurement.rows())
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


def write_case(case: Case, directory: Path | str, *, n_runs: int = 10) -> Path:
    """Simulate a case and write it into ``directory`` (created if needed).

    Writes ``run_00.csv`` .. ``run_09.csv`` (see :func:`write_csv`) and ``truth.json``
    (:meth:`CaseData.truth`) directly into ``directory``.

    Returns
    -------
    Path
        ``directory``.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = build_case(case, n_runs=n_runs)
    for k, m in enumerate(data.measurements):
        write_csv(m, directory / f"run_{k:02d}.csv")
    text = json.dumps(data.truth(), indent=2, allow_nan=False)
    (directory / "truth.json").write_text(text + "\n", encoding="ascii")
    return directory
