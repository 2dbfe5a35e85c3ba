"""Settings of the virtual gimbal (docs/hardware.md): the ``[device]``, ``[gimbals.*]`` and
``[faults]`` tables of a TOML file, their checks and the gimbals' parameter files.

Every check runs before anything is refused: a file with several mistakes raises one
:class:`DeviceConfigError` that lists them all, each line naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hardware import link_defaults
from hardware.errors import HardwareError
from hardware.faults import EXCHANGE_FAULTS, FAULT_KEYS, RESET_AT, FaultKind, FaultPlan
from models import AXES
from models.effects import Effects, with_effects
from models.params import ParameterFileError, ParameterSet, load, load_builtin
from models.plant import Plant

CLOCKS = ("realtime", "lockstep")
U16_MAX = 0xFFFF
U32_MAX = 0xFFFFFFFF
#: shortest control period the device accepts (µs), from the file or from CONFIGURE: the
#: emulator has to run one plant step per period in real time
MIN_PERIOD_US = 100

DEVICE_KEYS = ("clock", "period", "watchdog", "firmware_version", "device_id", "seed")
GIMBAL_KEYS = ("parameter_file", "initial_position", "effects", "position_noise",
               "current_noise")
TABLES = ("device", "gimbals", "faults")
#: what the device reads from a gimbal's parameter file besides the plant's parameters
SENSOR_PARAMETERS = ("sensors.encoder_counts", "sensors.current_lsb",
                     "sensors.rate_filter_alpha", "sensors.rate_filter_beta",
                     "sensors.limit_switch_margin", "drive.current_sensor_limit")
#: parameters HELLO_REPLY carries once for both gimbals: their files must agree
SHARED_PARAMETERS = ("sensors.encoder_counts", "sensors.current_lsb")


class DeviceConfigError(HardwareError, ValueError):
    """Device settings that cannot be used.

    Parameters
    ----------
    problems : str or iterable of str
        Every problem found, each naming the file and the key; the message is one per line.

    Attributes
    ----------
    problems : list of str
        The problems.
    """

    def __init__(self, problems: str | Iterable[str]):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


@dataclass(frozen=True)
class GimbalConfig:
    """One gimbal of the virtual device.

    Attributes
    ----------
    parameter_file : Path or None
        Gimbal parameter file (models/params.py format); None: the built-in thesis file.
    initial_position : float or None
        Position at power-on (rad); None: the middle of the travel.
    effects : mapping
        Physical effects the PC-side models do not know, ``{name: {parameter: value}}``
        (names and parameters of models/effects.py), added on top of the parameter file's.
    position_noise : float
        Standard deviation of white noise on the position the encoder reads (rad, before
        its quantisation: vibration of the mount); 0: none.
    current_noise : float
        Standard deviation of white noise on the current sensor's reading (A); 0: none.
    """

    parameter_file: Path | None = None
    initial_position: float | None = None
    effects: Mapping[str, Any] = field(default_factory=dict)
    position_noise: float = 0.0
    current_noise: float = 0.0


@dataclass(frozen=True)
class DeviceConfig:
    """Settings of the virtual gimbal (``[device]``, ``[gimbals.*]``, ``[faults]``).

    Attributes
    ----------
    clock : {"realtime", "lockstep"}
        How the physics advances (hardware/device.py).
    period : float
        Control period until CONFIGURE sets one (s).
    watchdog : float
        Watchdog timeout until CONFIGURE sets one (s); 0: off.
    firmware_version : int
        Reported in HELLO_REPLY (u16).
    device_id : int
        Reported in HELLO_REPLY (u32).
    seed : int
        Seed of the sensor noise (the same seed gives the same noise).
    inner, outer : GimbalConfig
        The two gimbals.
    faults : FaultPlan
        Fault injection for tests.
    origin : str
        Where the settings came from (a path), used in messages.

    Raises
    ------
    DeviceConfigError
        Listing every value out of range, each naming ``origin`` and the key.
    """

    clock: str = "realtime"
    period: float = link_defaults.PERIOD
    watchdog: float = link_defaults.WATCHDOG
    firmware_version: int = 1
    device_id: int = 1
    seed: int = 0
    inner: GimbalConfig = field(default_factory=GimbalConfig)
    outer: GimbalConfig = field(default_factory=GimbalConfig)
    faults: FaultPlan = field(default_factory=FaultPlan)
    origin: str = "device settings"

    def __post_init__(self):
        problems = _config_problems(self)
        if problems:
            raise DeviceConfigError(f"{self.origin}: {problem}" for problem in problems)

    def gimbal(self, axis: str) -> GimbalConfig:
        """The settings of gimbal ``axis`` ("inner" or "outer")."""
        return {"inner": self.inner, "outer": self.outer}[axis]

    @property
    def period_us(self) -> int:
        """Default control period (µs)."""
        return round(self.period * 1e6)

    @property
    def watchdog_us(self) -> int:
        """Default watchdog timeout (µs)."""
        return round(self.watchdog * 1e6)


# -- value checks ----------------------------------------------------------------------------

def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _is_integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _config_problems(c: DeviceConfig) -> list[str]:
    problems = []
    if c.clock not in CLOCKS:
        problems.append(f"key 'device.clock' is {c.clock!r}; expected one of {', '.join(CLOCKS)}")
    if not (_is_number(c.period) and MIN_PERIOD_US <= round(c.period * 1e6) <= U32_MAX):
        problems.append(f"key 'device.period' is {c.period!r}; expected seconds from "
                        f"{MIN_PERIOD_US * 1e-6:g} to {U32_MAX * 1e-6:g}")
    if not (_is_number(c.watchdog) and 0 <= round(c.watchdog * 1e6) <= U32_MAX):
        problems.append(f"key 'device.watchdog' is {c.watchdog!r}; expected seconds >= 0 "
                        f"(0: off) up to {U32_MAX * 1e-6:g}")
    for key, value, top in (("firmware_version", c.firmware_version, U16_MAX),
                            ("device_id", c.device_id, U32_MAX), ("seed", c.seed, U32_MAX)):
        if not (_is_integer(value) and 0 <= value <= top):
            problems.append(f"key 'device.{key}' is {value!r}; expected an integer "
                            f"from 0 to {top}")
    for axis in AXES:
        problems += _gimbal_problems(f"gimbals.{axis}", c.gimbal(axis))
    return problems + _fault_problems(c.faults)


def _gimbal_problems(prefix: str, g: GimbalConfig) -> list[str]:
    problems = []
    if g.initial_position is not None and not _is_number(g.initial_position):
        problems.append(f"key '{prefix}.initial_position' is {g.initial_position!r}; "
                        f"expected a position in rad")
    for key, value in (("position_noise", g.position_noise),
                       ("current_noise", g.current_noise)):
        if not (_is_number(value) and value >= 0):
            problems.append(f"key '{prefix}.{key}' is {value!r}; expected a standard "
                            f"deviation >= 0")
    if not _effects_are_tables(g.effects):
        problems.append(f"key '{prefix}.effects' is {g.effects!r}; expected a table of "
                        f"effect tables, e.g. [{prefix}.effects.torque_bias] torque = 0.01")
    return problems


def _effects_are_tables(effects: Any) -> bool:
    return isinstance(effects, Mapping) and all(isinstance(v, Mapping) for v in effects.values())


def _fault_problems(plan: FaultPlan) -> list[str]:
    problems = []
    kinds = {k.value for k in EXCHANGE_FAULTS}
    for kind, value in plan.exchanges.items():
        if kind not in kinds:
            problems.append(f"key 'faults.{kind}' is not a fault; expected one of "
                            f"{', '.join(sorted(kinds))}")
        elif not (isinstance(value, tuple | list) and all(_is_integer(n) and n >= 1
                                                          for n in value)):
            problems.append(f"key 'faults.{FaultKind(kind).value}' is {value!r}; expected a "
                            f"list of exchange numbers >= 1")
    if not (_is_integer(plan.reset_at) and plan.reset_at >= 0):
        problems.append(f"key 'faults.{RESET_AT}' is {plan.reset_at!r}; expected an exchange "
                        f"number >= 1, or 0 for never")
    if not _are_delays(plan.delays):
        problems.append(f"key 'faults.{FaultKind.DELAY_REPLY.value}' is {plan.delays!r}; "
                        f"expected a list of [exchange number >= 1, ms >= 0] pairs, e.g. "
                        f"[[40, 60.0]]")
    return problems


def _are_delays(value: Any) -> bool:
    """Whether ``value`` is a list of (exchange number >= 1, milliseconds >= 0) pairs."""
    return isinstance(value, tuple | list) and all(
        isinstance(pair, tuple | list) and len(pair) == 2 and _is_integer(pair[0])
        and pair[0] >= 1 and _is_number(pair[1]) and pair[1] >= 0 for pair in value)


# -- parsing ---------------------------------------------------------------------------------

def _table(problems: list[str], origin: str, node: Any, key: str) -> dict[str, Any]:
    """``node`` as a table ({} when missing or not a table: then a problem is noted)."""
    if node is None:
        return {}
    if not isinstance(node, Mapping):
        problems.append(f"{origin}: key '{key}' must be a table, got {node!r}")
        return {}
    return dict(node)


def _known(problems: list[str], origin: str, prefix: str, table: Mapping[str, Any],
           allowed: tuple[str, ...]) -> dict[str, Any]:
    """The entries of ``table`` with an allowed key; the others are noted as problems."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        names = ", ".join(f"'{prefix}{k}'" for k in unknown)
        problems.append(f"{origin}: unknown key {names} (allowed in this table: "
                        f"{', '.join(allowed)})")
    return {k: v for k, v in table.items() if k in allowed}


def _parse_gimbal(problems: list[str], origin: str, base: Path, axis: str,
                  table: Mapping[str, Any]) -> GimbalConfig:
    prefix = f"gimbals.{axis}."
    table = _known(problems, origin, prefix, table, GIMBAL_KEYS)
    file = table.get("parameter_file", "")
    path = None
    if not isinstance(file, str):
        problems.append(f"{origin}: key '{prefix}parameter_file' is {file!r}; expected a "
                        f"path (\"\" for the built-in thesis file)")
    elif file != "":
        path = Path(file) if Path(file).is_absolute() else base / file
    return GimbalConfig(parameter_file=path, initial_position=table.get("initial_position"),
                        effects=table.get("effects", {}),
                        position_noise=table.get("position_noise", 0.0),
                        current_noise=table.get("current_noise", 0.0))


def _parse_faults(table: Mapping[str, Any]) -> FaultPlan:
    delay = FaultKind.DELAY_REPLY.value
    exchanges = {FaultKind(k): tuple(v) if isinstance(v, list) else v
                 for k, v in table.items() if k not in (RESET_AT, delay)}
    delays = table.get(delay, ())
    if isinstance(delays, list):  # checked by _fault_problems: kept as given when malformed
        delays = tuple(tuple(pair) if isinstance(pair, list) else pair for pair in delays)
    return FaultPlan(exchanges, table.get(RESET_AT, 0), delays)


def parse_device_config(text: str, origin: str, base: Path | None = None) -> DeviceConfig:
    """Parse device-settings TOML.

    Parameters
    ----------
    text : str
        The TOML text.
    origin : str
        Its name in messages (the file path).
    base : Path, optional
        Directory relative parameter-file paths are taken from (default: the current one).

    Returns
    -------
    DeviceConfig
        The settings, with the gimbal parameter files checked.

    Raises
    ------
    DeviceConfigError
        Listing every problem (unknown keys, bad values, unusable parameter files), each
        naming ``origin`` and the key at fault.
    """
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DeviceConfigError(f"{origin}: not valid TOML ({exc})") from None
    problems: list[str] = []
    tree = _known(problems, origin, "", tree, TABLES)
    device = _known(problems, origin, "device.",
                    _table(problems, origin, tree.get("device"), "device"), DEVICE_KEYS)
    gimbal_tables = _known(problems, origin, "gimbals.",
                           _table(problems, origin, tree.get("gimbals"), "gimbals"), AXES)
    faults = _known(problems, origin, "faults.",
                    _table(problems, origin, tree.get("faults"), "faults"), FAULT_KEYS)
    base = Path(".") if base is None else base
    gimbals = {axis: _parse_gimbal(problems, origin, base, axis,
                                   _table(problems, origin, gimbal_tables.get(axis),
                                          f"gimbals.{axis}"))
               for axis in AXES}
    config = None
    try:
        config = DeviceConfig(**device, **gimbals, faults=_parse_faults(faults), origin=origin)
    except DeviceConfigError as exc:
        problems += exc.problems
    problems += _parameter_sets(origin, gimbals)[1]
    if problems:
        raise DeviceConfigError(problems)
    return config


def load_device_config(path: str | Path) -> DeviceConfig:
    """Load device settings from a TOML file (every key optional).

    Relative ``parameter_file`` paths are relative to the settings file.

    Raises
    ------
    DeviceConfigError
        When the file cannot be read, or listing every unknown key and bad value.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        message = f"{path}: cannot read device settings ({exc.strerror})"
        raise DeviceConfigError(message) from None
    return parse_device_config(text, str(path), path.parent)


# -- the gimbals' parameter files --------------------------------------------------------------

def gimbal_parameters(config: DeviceConfig) -> dict[str, ParameterSet]:
    """Load and check the parameter file of each gimbal.

    Returns
    -------
    dict of str to ParameterSet
        By axis.

    Raises
    ------
    DeviceConfigError
        Listing every file that cannot be loaded, is for the other axis, lacks the sensor
        parameters, or whose travel does not hold the initial position; and whether the two
        gimbals' encoders or current sensors differ (HELLO_REPLY carries one of each).
    """
    sets, problems = _parameter_sets(config.origin, {axis: config.gimbal(axis)
                                                     for axis in AXES})
    if problems:
        raise DeviceConfigError(problems)
    return sets


def _parameter_sets(origin: str, gimbals: Mapping[str, GimbalConfig]
                    ) -> tuple[dict[str, ParameterSet], list[str]]:
    """The parameter set of each gimbal that loads, and every problem found."""
    sets, problems = {}, []
    for axis in AXES:
        params, problem = _load_gimbal(origin, axis, gimbals[axis])
        if problem:
            problems.append(f"{origin}: {problem}")
        else:
            sets[axis] = params
    if len(sets) == len(AXES):
        for name in SHARED_PARAMETERS:
            values = {axis: sets[axis].value(name) for axis in AXES}
            if values["inner"] != values["outer"]:
                problems.append(
                    f"{origin}: the gimbals' parameter files differ in {name} "
                    f"({values['inner']} and {values['outer']}); the protocol's HELLO_REPLY "
                    f"carries one value for both")
    return sets, problems


def _load_gimbal(origin: str, axis: str, g: GimbalConfig) -> tuple[ParameterSet | None, str]:
    """The parameter set of gimbal ``axis``, or None and why not (a value the value checks
    refuse already is not judged here)."""
    key = f"gimbals.{axis}.parameter_file"
    try:
        params = load_builtin(axis) if g.parameter_file is None else load(g.parameter_file)
    except ParameterFileError as exc:
        return None, f"key '{key}': {exc}"
    if g.effects and _effects_are_tables(g.effects):
        try:
            params = with_effects(params, {k: dict(v) for k, v in g.effects.items()},
                                  f"{origin} [gimbals.{axis}.effects]")
            Effects.of(params)
        except ParameterFileError as exc:
            return None, f"key 'gimbals.{axis}.effects': {exc}"
    if params.meta.get("axis") != axis:
        return None, (f"key '{key}': {params.origin} is for the "
                      f"{params.meta.get('axis', 'unknown')!s} gimbal, not {axis}")
    missing = [n for n in SENSOR_PARAMETERS if n not in params]
    if missing:
        return None, f"key '{key}': {params.origin} lacks {', '.join(missing)}"
    lower, upper = params.value("travel.lower"), params.value("travel.upper")
    position = g.initial_position
    margin = Plant.START_MARGIN
    if _is_number(position) and not lower - margin <= position <= upper + margin:
        return None, (f"key 'gimbals.{axis}.initial_position' is {position!r} rad, "
                      f"outside the travel [{lower}, {upper}] rad of {params.origin}")
    return params, ""
