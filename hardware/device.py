"""The virtual gimbal: the rig's microprocessor emulated, without I/O (docs/protocol.md).

:class:`VirtualGimbal` is the protocol engine and the physics of the device behind the
serial link. It owns no port, thread or clock: the process around it (hardware/emulator.py)
feeds it the bytes from the PC with :meth:`VirtualGimbal.receive` and the time with
:meth:`VirtualGimbal.advance`, and sends back the bytes they return. Time is any monotonic
clock in seconds, passed in, so the tests drive it with a fake clock.

Two clocks:

``realtime``
    The firmware's control loop: the physics advances on the absolute schedule
    ``t_k = t_boot + k * period`` (one plant step of ``period`` per tick, the drive
    voltages held), whatever the PC does.
``lockstep``
    Each new SETPOINT steps the physics exactly one period before its TELEMETRY; time
    stands still in between (the device clock is the simulated time). The watchdog still
    runs on the wall time passed in.

Each gimbal is a ``models.make_plant(axis, "nonlinear", params)`` with the encoder and the
current sensor of its parameter file (models/sensors.py) and the alpha-beta rate filter of
the microprocessor.
"""

from __future__ import annotations

import math
import random
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hardware import protocol as p
from models import drive, make_plant
from models.effects import Effects, with_effects
from models.params import ParameterFileError, ParameterSet, load, load_builtin
from models.plant import Plant
from models.sensors import AlphaBetaFilter, sensors_of

AXES = ("inner", "outer")
CLOCKS = ("realtime", "lockstep")
GIMBAL_INDEX = {"inner": 0, "outer": 1}
NO_GIMBAL = 0xFF
U16_MAX = 0xFFFF
U32_MAX = 0xFFFFFFFF

#: shortest control period the device accepts (µs), from the file or from CONFIGURE: the
#: emulator has to run one plant step per period in real time
MIN_PERIOD_US = 100
#: largest voltage limit CONFIGURE may set (V), docs/protocol.md: the drive's
MAX_VOLTAGE_LIMIT = drive.VOLTAGE_LIMIT
#: consecutive over-range current samples that trip OVERCURRENT ("longer than one period")
OVERCURRENT_SAMPLES = 2
#: realtime: when the device is more than this behind its schedule (s), e.g. after the
#: process was suspended, the missed ticks are skipped instead of being run all at once
MAX_CATCH_UP = 1.0
#: fault injection ``garbage_before``: bytes sent before the reply (a 0x00 in the middle, so
#: the PC's decoder sees two bad candidates and resynchronises on the reply's delimiter)
GARBAGE = bytes([0x5A, 0x13, 0x00, 0xC3, 0x7E])

DEVICE_KEYS = ("clock", "period", "watchdog", "firmware_version", "device_id", "seed")
GIMBAL_KEYS = ("parameter_file", "initial_position", "effects", "position_noise",
               "current_noise")
FAULT_LISTS = ("garbage_before", "flip_bit", "truncate", "drop", "repeat_seq", "stale_ack")
FAULT_KEYS = (*FAULT_LISTS, "reset_at")
TABLES = ("device", "gimbals", "faults")


class DeviceConfigError(ValueError):
    """A device configuration that cannot be used; the message names the file and key."""


# -- configuration -------------------------------------------------------------------------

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
class FaultPlan:
    """Faults to inject, by SETPOINT exchange number (1-based, new ``seq`` only).

    Attributes
    ----------
    garbage_before : tuple of int
        Send :data:`GARBAGE` (it contains a 0x00) before the reply.
    flip_bit : tuple of int
        Flip the lowest bit of the first payload byte after the CRC was computed.
    truncate : tuple of int
        Send only the first half of the reply frame, then a 0x00.
    drop : tuple of int
        Ignore the SETPOINT entirely (no reply, no effect), and its retransmission too.
    reset_at : int
        Reboot before handling this exchange (0: never).
    repeat_seq : tuple of int
        Reply with the previous device ``seq`` again.
    stale_ack : tuple of int
        Reply with ``ack`` = the ``seq`` of the previous PC frame.
    """

    garbage_before: tuple[int, ...] = ()
    flip_bit: tuple[int, ...] = ()
    truncate: tuple[int, ...] = ()
    drop: tuple[int, ...] = ()
    reset_at: int = 0
    repeat_seq: tuple[int, ...] = ()
    stale_ack: tuple[int, ...] = ()

    def at(self, kind: str, exchange: int) -> bool:
        """Whether fault ``kind`` (a list key) is planned for ``exchange``."""
        return exchange in getattr(self, kind)


@dataclass(frozen=True)
class DeviceConfig:
    """Settings of the virtual gimbal (``[device]``, ``[gimbals.*]``, ``[faults]``).

    Attributes
    ----------
    clock : {"realtime", "lockstep"}
        How the physics advances (see the module notes).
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
        On a value out of range, naming ``origin`` and the key.
    """

    clock: str = "realtime"
    period: float = 0.01
    watchdog: float = 0.1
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
            raise DeviceConfigError(f"{self.origin}: " + "; ".join(problems))

    def gimbal(self, axis: str) -> GimbalConfig:
        """The settings of gimbal ``axis`` ("inner" or "outer")."""
        return getattr(self, axis)

    @property
    def period_us(self) -> int:
        """Default control period (µs)."""
        return round(self.period * 1e6)

    @property
    def watchdog_us(self) -> int:
        """Default watchdog timeout (µs)."""
        return round(self.watchdog * 1e6)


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
    for key, top in (("firmware_version", U16_MAX), ("device_id", U32_MAX),
                     ("seed", U32_MAX)):
        value = getattr(c, key)
        if not (_is_integer(value) and 0 <= value <= top):
            problems.append(f"key 'device.{key}' is {value!r}; expected an integer "
                            f"from 0 to {top}")
    for axis in AXES:
        problems += _gimbal_problems(f"gimbals.{axis}", c.gimbal(axis))
    for key in FAULT_LISTS:
        value = getattr(c.faults, key)
        if not (isinstance(value, tuple | list) and all(_is_integer(n) and n >= 1
                                                        for n in value)):
            problems.append(f"key 'faults.{key}' is {value!r}; expected a list of exchange "
                            f"numbers >= 1")
    if not (_is_integer(c.faults.reset_at) and c.faults.reset_at >= 0):
        problems.append(f"key 'faults.reset_at' is {c.faults.reset_at!r}; expected an exchange "
                        f"number >= 1, or 0 for never")
    return problems


def _gimbal_problems(prefix: str, g: GimbalConfig) -> list[str]:
    problems = []
    if g.initial_position is not None and not _is_number(g.initial_position):
        problems.append(f"key '{prefix}.initial_position' is {g.initial_position!r}; "
                        f"expected a position in rad")
    for key in ("position_noise", "current_noise"):
        value = getattr(g, key)
        if not (_is_number(value) and value >= 0):
            problems.append(f"key '{prefix}.{key}' is {value!r}; expected a standard "
                            f"deviation >= 0")
    if not (isinstance(g.effects, Mapping) and all(isinstance(v, Mapping)
                                                   for v in g.effects.values())):
        problems.append(f"key '{prefix}.effects' is {g.effects!r}; expected a table of "
                        f"effect tables, e.g. [{prefix}.effects.torque_bias] torque = 0.01")
    return problems


def _table(origin: str, node: Any, key: str) -> dict[str, Any]:
    if node is None:
        return {}
    if not isinstance(node, Mapping):
        raise DeviceConfigError(f"{origin}: key '{key}' must be a table, got {node!r}")
    return dict(node)


def _reject_unknown(origin: str, prefix: str, table: Mapping[str, Any],
                    allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        names = ", ".join(f"'{prefix}{k}'" for k in unknown)
        raise DeviceConfigError(f"{origin}: unknown key {names} (allowed in this table: "
                                f"{', '.join(allowed)})")


def _parse_gimbal(origin: str, base: Path, axis: str, table: dict[str, Any]) -> GimbalConfig:
    prefix = f"gimbals.{axis}."
    _reject_unknown(origin, prefix, table, GIMBAL_KEYS)
    file = table.get("parameter_file", "")
    if not isinstance(file, str):
        raise DeviceConfigError(f"{origin}: key '{prefix}parameter_file' is {file!r}; expected "
                                f"a path (\"\" for the built-in thesis file)")
    path = None if file == "" else (base / file if not Path(file).is_absolute() else Path(file))
    return GimbalConfig(parameter_file=path, initial_position=table.get("initial_position"),
                        effects=table.get("effects", {}),
                        position_noise=table.get("position_noise", 0.0),
                        current_noise=table.get("current_noise", 0.0))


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
        Naming ``origin`` and the key at fault.
    """
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DeviceConfigError(f"{origin}: not valid TOML ({exc})") from None
    _reject_unknown(origin, "", tree, TABLES)
    device = _table(origin, tree.get("device"), "device")
    _reject_unknown(origin, "device.", device, DEVICE_KEYS)
    gimbals = _table(origin, tree.get("gimbals"), "gimbals")
    _reject_unknown(origin, "gimbals.", gimbals, AXES)
    faults = _table(origin, tree.get("faults"), "faults")
    _reject_unknown(origin, "faults.", faults, FAULT_KEYS)
    base = Path(".") if base is None else base
    fault_values = {k: tuple(v) if isinstance(v, list) else v for k, v in faults.items()}
    config = DeviceConfig(
        **device,
        **{axis: _parse_gimbal(origin, base, axis,
                               _table(origin, gimbals.get(axis), f"gimbals.{axis}"))
           for axis in AXES},
        faults=FaultPlan(**fault_values),
        origin=origin)
    gimbal_parameters(config)
    return config


def load_device_config(path: str | Path) -> DeviceConfig:
    """Load device settings from a TOML file (every key optional).

    Relative ``parameter_file`` paths are relative to the settings file.

    Raises
    ------
    DeviceConfigError
        When the file cannot be read or a key is unknown or has a bad value.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        message = f"{path}: cannot read device settings ({exc.strerror})"
        raise DeviceConfigError(message) from None
    return parse_device_config(text, str(path), path.parent)


def gimbal_parameters(config: DeviceConfig) -> dict[str, ParameterSet]:
    """Load and check the parameter file of each gimbal.

    Returns
    -------
    dict of str to ParameterSet
        By axis.

    Raises
    ------
    DeviceConfigError
        When a file cannot be loaded, is for the other axis, lacks the sensor parameters,
        or the initial position is outside the travel; or when the two gimbals' encoders or
        current sensors differ (HELLO_REPLY carries one of each).
    """
    sets = {axis: _load_gimbal(config, axis) for axis in AXES}
    for name in ("sensors.encoder_counts", "sensors.current_lsb"):
        values = {axis: sets[axis].value(name) for axis in AXES}
        if values["inner"] != values["outer"]:
            raise DeviceConfigError(
                f"{config.origin}: the gimbals' parameter files differ in {name} "
                f"({values['inner']} and {values['outer']}); the protocol's HELLO_REPLY "
                f"carries one value for both")
    return sets


SENSOR_PARAMETERS = ("sensors.encoder_counts", "sensors.current_lsb",
                     "sensors.rate_filter_alpha", "sensors.rate_filter_beta",
                     "sensors.limit_switch_margin", "drive.current_sensor_limit")


def _load_gimbal(config: DeviceConfig, axis: str) -> ParameterSet:
    g = config.gimbal(axis)
    key = f"gimbals.{axis}.parameter_file"
    try:
        params = load_builtin(axis) if g.parameter_file is None else load(g.parameter_file)
    except ParameterFileError as exc:
        raise DeviceConfigError(f"{config.origin}: key '{key}': {exc}") from None
    if g.effects:
        try:
            params = with_effects(params, {k: dict(v) for k, v in g.effects.items()},
                                  f"{config.origin} [gimbals.{axis}.effects]")
            Effects.of(params)
        except ParameterFileError as exc:
            raise DeviceConfigError(f"{config.origin}: key 'gimbals.{axis}.effects': "
                                    f"{exc}") from None
    if params.meta.get("axis") != axis:
        raise DeviceConfigError(f"{config.origin}: key '{key}': {params.origin} is for the "
                                f"{params.meta.get('axis', 'unknown')!s} gimbal, not {axis}")
    missing = [n for n in SENSOR_PARAMETERS if n not in params]
    if missing:
        raise DeviceConfigError(f"{config.origin}: key '{key}': {params.origin} lacks "
                                f"{', '.join(missing)}")
    lower, upper = params.value("travel.lower"), params.value("travel.upper")
    position = g.initial_position
    margin = Plant.START_MARGIN
    if position is not None and not lower - margin <= position <= upper + margin:
        raise DeviceConfigError(
            f"{config.origin}: key 'gimbals.{axis}.initial_position' is {position!r} rad, "
            f"outside the travel [{lower}, {upper}] rad of {params.origin}")
    return params


# -- one gimbal ----------------------------------------------------------------------------

class Gimbal:
    """One gimbal of the device: plant, sensors, rate filter and the latest sample.

    Parameters
    ----------
    axis : {"inner", "outer"}
        Which gimbal.
    params : ParameterSet
        Its parameter file.
    position : float
        Position at power-on (rad).
    period : float
        Sample period of the rate filter (s).
    """

    def __init__(self, axis: str, params: ParameterSet, position: float, period: float,
                 noise: GimbalConfig | None = None, seed: int = 0):
        self.axis = axis
        self.index = GIMBAL_INDEX[axis]
        self.plant = make_plant(axis, "nonlinear", params)
        self.plant.reset(position)
        self.encoder, self.sensor = sensors_of(params)
        self.lower, self.upper = self.plant.lower, self.plant.upper
        self.margin = params.value("sensors.limit_switch_margin")
        self.voltage_limit = self.plant.voltage_limit  # V, the drive's own range
        self.filter = AlphaBetaFilter(params.value("sensors.rate_filter_alpha"),
                                      params.value("sensors.rate_filter_beta"), period)
        self.filter.reset(self.encoder.quantize(position))
        noise = noise or GimbalConfig()
        self.position_noise, self.current_noise = noise.position_noise, noise.current_noise
        self.noise = random.Random(seed * len(AXES) + self.index)  # one stream per gimbal
        self.setpoint = 0.0       # V, clamped set-point held by the drive
        self.switch_seen = False  # limit switch state at the last check
        self.over_samples = 0     # consecutive samples with the current beyond the sensor
        self.counts = self.encoder.counts(position)
        self.rate = 0.0
        self.current_counts = self.sensor.counts(self.plant.current)

    @property
    def measured_position(self) -> float:
        """Encoder position of the latest sample (rad)."""
        return self.encoder.position(self.counts)

    def set_period(self, period: float) -> None:
        """Change the rate filter's sample period (s), keeping its estimate."""
        old = self.filter
        self.filter = AlphaBetaFilter(old.alpha, old.beta, period)
        self.filter.x, self.filter.v = old.x, old.v

    def step(self, voltage: float, period: float) -> None:
        """Advance the plant by ``period`` (s) with ``voltage`` (V) held."""
        self.plant.step(voltage, period)

    def sample(self, dt: float | None = None) -> None:
        """Read the encoder and the current sensor; update the rate filter (``dt``: seconds
        since the previous sample, default the period)."""
        position, current = self.plant.position, self.plant.current
        if self.position_noise:
            position += self.noise.gauss(0.0, self.position_noise)
        if self.current_noise:
            current += self.noise.gauss(0.0, self.current_noise)
        self.counts = self.encoder.counts(position)
        self.rate = self.filter.update(self.encoder.position(self.counts), dt)
        self.current_counts = self.sensor.counts(current)

    def switch_pressed(self) -> bool:
        """Whether the true position is beyond a limit switch."""
        position = self.plant.position
        return position < self.lower - self.margin or position > self.upper + self.margin

    def over_current(self) -> bool:
        """Whether the current is beyond the sensor's range."""
        return self.sensor.saturated(self.plant.current)

    def gate(self, voltage: float, lower: float, upper: float) -> float:
        """``voltage`` (V), or 0 when the gimbal is beyond a soft limit (rad) and the
        voltage would drive it further out (judged on the encoder position)."""
        position = self.measured_position
        if (position > upper and voltage > 0.0) or (position < lower and voltage < 0.0):
            return 0.0
        return voltage

    def telemetry(self, applied: float) -> p.GimbalTelemetry:
        """This gimbal's part of a TELEMETRY message."""
        return p.GimbalTelemetry(self.counts, self.rate, self.current_counts, applied)


def clamp(voltage: float, limit: float) -> float:
    """Clamp to +-``limit`` (V); a non-finite set-point is applied as 0 V (fail safe)."""
    if not math.isfinite(voltage):
        return 0.0
    return drive.clamp(voltage, limit)


# -- the device ----------------------------------------------------------------------------

class VirtualGimbal:
    """The gimbal microprocessor, emulated: protocol state machine and physics.

    Parameters
    ----------
    config : DeviceConfig
        Settings (clock, default period and watchdog, gimbals, faults to inject).
    now : float
        Power-on time on the caller's monotonic clock (s).

    Attributes
    ----------
    frames_received : int
        Valid frames received since power-on.
    bad_frames : int
        Candidates dropped (COBS, length or CRC), since power-on.
    frames_sent, retransmissions, exchanges, ticks : int
        Frames sent, SETPOINT retransmissions answered, new SETPOINT exchanges (the fault
        plan's numbering), physics steps, all since power-on.
    log : list of (float, str)
        What happened, with the device time (s since boot); see :meth:`drain_log`.
    gimbals : dict of str to Gimbal
        The two gimbals by axis.
    """

    def __init__(self, config: DeviceConfig, now: float = 0.0):
        self.config = config
        self.realtime = config.clock == "realtime"
        params = gimbal_parameters(config)
        self.gimbals = {axis: Gimbal(axis, params[axis], self._start(config, axis, params[axis]),
                                     config.period_us / 1e6, config.gimbal(axis), config.seed)
                        for axis in AXES}
        inner = self.gimbals["inner"]
        self.counts_per_rev = inner.encoder.counts_per_rev
        self.amps_per_count = inner.sensor.lsb
        self.frames_received = 0
        self.bad_frames = 0
        self.frames_sent = 0
        self.retransmissions = 0
        self.exchanges = 0
        self.ticks = 0
        self.log: list[tuple[float, str]] = []
        self._decoder = p.FrameDecoder()
        self._out = bytearray()
        self._handlers: dict[int, Callable[[p.Frame, int | None, float], None]] = {
            p.MessageType.HELLO: self._on_hello,
            p.MessageType.CONFIGURE: self._on_configure,
            p.MessageType.ENABLE: self._on_enable,
            p.MessageType.DISABLE: self._on_disable,
            p.MessageType.ESTOP: self._on_estop,
            p.MessageType.CLEAR_FAULT: self._on_clear_fault,
            p.MessageType.SETPOINT: self._on_setpoint,
            p.MessageType.SAMPLE: self._on_sample,
        }
        self._boot(now)

    @staticmethod
    def _start(config: DeviceConfig, axis: str, params: ParameterSet) -> float:
        position = config.gimbal(axis).initial_position
        if position is None:
            return 0.5 * (params.value("travel.lower") + params.value("travel.upper"))
        return float(position)

    # -- boot -----------------------------------------------------------------------------
    def _boot(self, now: float) -> None:
        """Power-on or reset: firmware state to defaults, the gimbals stay where they are."""
        c = self.config
        self.period_us = c.period_us
        self.watchdog_us = c.watchdog_us
        self.voltage_limit = MAX_VOLTAGE_LIMIT
        self.soft_limits = {axis: (-math.inf, math.inf) for axis in AXES}
        self.configured = False
        self.enabled = False
        self.faults: list[p.Fault] = []
        self.events_sent = 0
        self._seq = 0
        self._last_rx: int | None = None
        self._forget_pc_seq()
        self._boot_wall = now
        self._anchor_wall, self._anchor_us, self._k = now, 0, 0
        self._physics_wall = now   # realtime: wall time the plants are integrated to
        self._sim_us = 0
        self.sample_us = 0
        self._last_setpoint_wall = now
        for g in self.gimbals.values():
            g.setpoint = 0.0
            g.switch_seen = False
            g.over_samples = 0
            g.set_period(self.period)
        self._note(0, f"boot: firmware {c.firmware_version}, device id {c.device_id}, clock "
                      f"{c.clock}, period {self.period_us} us, watchdog {self.watchdog_us} us")
        self._event(p.Event.RESET, NO_GIMBAL, 0.0, 0)
        self._check_sample(0)

    def _forget_pc_seq(self) -> None:
        self._last_setpoint_seq: int | None = None
        self._last_telemetry = b""
        self._dropped = False

    # -- clocks ---------------------------------------------------------------------------
    @property
    def period(self) -> float:
        """Control period (s)."""
        return self.period_us / 1e6

    def device_us(self, now: float) -> int:
        """Device time at wall time ``now`` (µs since boot, not wrapped): the wall clock in
        realtime mode, the simulated time in lockstep mode."""
        if self.realtime:
            return round((now - self._boot_wall) * 1e6)
        return self._sim_us

    def time(self, now: float) -> float:
        """Device time at wall time ``now`` (s since boot)."""
        return self.device_us(now) / 1e6

    def _next_tick_wall(self) -> float:
        return self._anchor_wall + (self._k + 1) * self.period

    def _watchdog_deadline(self) -> float | None:
        if not (self.enabled and self.watchdog_us > 0):
            return None
        return self._last_setpoint_wall + self.watchdog_us / 1e6

    def next_deadline(self) -> float | None:
        """Wall time (s) of the next thing the device must do by itself (a realtime tick
        or the watchdog), or None: when to call :meth:`advance` next."""
        times = [t for t in (self._watchdog_deadline(),
                             self._next_tick_wall() if self.realtime else None)
                 if t is not None]
        return min(times) if times else None

    # -- public entry points ----------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> bytes:
        """Handle bytes from the PC at wall time ``now`` (s).

        The device first catches up with its schedule (ticks and watchdog due by ``now``),
        then handles every complete frame in ``data``.

        Returns
        -------
        bytes
            What the device sends: events and replies, in order.
        """
        self._catch_up(now)
        for item in self._decoder.feed(data):
            if isinstance(item, p.DecodeError):
                self.bad_frames += 1
                self._note(self.device_us(now), f"bad frame dropped ({item})")
            else:
                self.frames_received += 1
                self._handle(item, now)
        return self._flush()

    def advance(self, now: float) -> bytes:
        """Run what is due by wall time ``now`` (s): realtime ticks and the watchdog.

        Returns
        -------
        bytes
            EVENT frames (and the power-on EVENT RESET on the first call).
        """
        self._catch_up(now)
        return self._flush()

    def drain_log(self) -> list[tuple[float, str]]:
        """Return and forget the log entries: (device time in s, text)."""
        entries, self.log = self.log, []
        return entries

    def _flush(self) -> bytes:
        out = bytes(self._out)
        self._out.clear()
        return out

    # -- schedule -------------------------------------------------------------------------
    def _catch_up(self, now: float) -> None:
        if self.realtime:
            self._skip_if_far_behind(now)
        while True:
            watchdog = self._watchdog_deadline()
            tick = self._next_tick_wall() if self.realtime else math.inf
            if watchdog is not None and watchdog <= now and watchdog <= tick:
                self._trip_watchdog(watchdog)
            elif tick <= now:
                self._k += 1
                self._tick(self._anchor_us + self._k * self.period_us)
            else:
                return

    def _skip_if_far_behind(self, now: float) -> None:
        lag = now - self._next_tick_wall()
        if lag > MAX_CATCH_UP:
            skipped = int(lag / self.period)
            self._k += skipped
            self._note(self.device_us(now), f"overrun: {skipped} ticks skipped (the process "
                                            f"was {lag:.3f} s behind its schedule)")

    def _tick(self, t_us: int) -> None:
        """One control period: step both plants with the drive voltages, then sample.

        In realtime mode the plants are integrated up to the tick's wall time (the time
        since the last sample, which a set-point may have taken in between)."""
        if self.realtime:
            self._sample_at(self._anchor_wall + self._k * self.period, t_us)
            return
        voltages = {axis: self._drive_voltage(g) for axis, g in self.gimbals.items()}
        for axis, g in self.gimbals.items():
            g.step(voltages[axis], self.period)
        for g in self.gimbals.values():
            g.sample()
        self.ticks += 1
        self.sample_us = t_us
        self._check_sample(t_us)

    def _sample_at(self, wall: float, t_us: int) -> None:
        """Realtime: integrate the plants to wall time ``wall`` with the drive voltages
        held, sample, check the protections."""
        dt = wall - self._physics_wall
        if dt <= 0.0:
            return
        voltages = {axis: self._drive_voltage(g) for axis, g in self.gimbals.items()}
        for axis, g in self.gimbals.items():
            g.step(voltages[axis], dt)
        for g in self.gimbals.values():
            g.sample(dt)
        self._physics_wall = wall
        self.ticks += 1
        self.sample_us = t_us
        self._check_sample(t_us)

    def _sample_on_setpoint(self, now: float) -> None:
        """Realtime: a set-point is the control interrupt. The plants are integrated to its
        arrival and sampled there, so the reply carries a fresh measurement and the new
        voltage acts from now on (a sample up to a period old, and a voltage waiting for
        the next tick, would add a period of delay to every loop). The free-running tick
        restarts 1.5 periods later: it only runs when set-points stop coming."""
        self._sample_at(now, self.device_us(now))
        self._anchor_wall = now + 0.5 * self.period
        self._anchor_us = self.device_us(now) + self.period_us // 2
        self._k = 0

    def _drive_voltage(self, g: Gimbal) -> float:
        """What the drive of ``g`` outputs now (V): its set-point through the drive state
        and the soft limits."""
        if not self.enabled:
            return 0.0
        return g.gate(g.setpoint, *self.soft_limits[g.axis])

    # -- protections ----------------------------------------------------------------------
    def _check_sample(self, t_us: int) -> None:
        """Limit switches and over-current after a sample taken at device time ``t_us``."""
        for g in self.gimbals.values():
            pressed = g.switch_pressed()
            if pressed and not g.switch_seen:
                self._event(p.Event.LIMIT_SWITCH, g.index, g.measured_position, t_us)
                self._latch(p.Fault.LIMIT_SWITCH, t_us)
            g.switch_seen = pressed
            g.over_samples = g.over_samples + 1 if g.over_current() else 0
            if g.over_samples == OVERCURRENT_SAMPLES:
                self._event(p.Event.OVERCURRENT, g.index, g.sensor.current(g.current_counts),
                            t_us)
                self._latch(p.Fault.OVERCURRENT, t_us)

    def _trip_watchdog(self, at_wall: float) -> None:
        t_us = self.device_us(at_wall)
        last = self.device_us(self._last_setpoint_wall)
        self._note(t_us, f"watchdog: no set-point since device time {last / 1e6:.6f} s "
                         f"({(t_us - last) / 1e3:.1f} ms, timeout {self.watchdog_us / 1e3:g} ms)")
        self._event(p.Event.WATCHDOG, NO_GIMBAL, 0.0, t_us)
        self._latch(p.Fault.WATCHDOG, t_us)

    def _latch(self, fault: p.Fault, t_us: int) -> None:
        if fault not in self.faults:
            self.faults.append(fault)
        self._drives_off()
        self._note(t_us, f"fault {fault.name} latched, drives off")

    def _drives_off(self) -> None:
        self.enabled = False
        for g in self.gimbals.values():
            g.setpoint = 0.0

    def _cause_gone(self, fault: p.Fault) -> bool:
        if fault == p.Fault.LIMIT_SWITCH:
            return not any(g.switch_pressed() for g in self.gimbals.values())
        if fault == p.Fault.OVERCURRENT:
            return not any(g.over_current() for g in self.gimbals.values())
        return True

    # -- status ---------------------------------------------------------------------------
    @property
    def status(self) -> int:
        """Status bits (docs/protocol.md, ``protocol.Status``)."""
        s = p.Status(0)
        flags = (
            (self.configured, p.Status.CONFIGURED), (self.enabled, p.Status.ENABLED),
            (bool(self.faults), p.Status.FAULT), (p.Fault.ESTOP in self.faults, p.Status.ESTOP),
            (p.Fault.WATCHDOG in self.faults, p.Status.WATCHDOG),
            (self.gimbals["inner"].switch_seen, p.Status.LIMIT_INNER),
            (self.gimbals["outer"].switch_seen, p.Status.LIMIT_OUTER),
            (p.Fault.OVERCURRENT in self.faults, p.Status.OVERCURRENT),
        )
        for on, bit in flags:
            if on:
                s |= bit
        return int(s)

    @property
    def fault(self) -> int:
        """Fault code: the first fault latched and not yet cleared (0: none)."""
        return int(self.faults[0]) if self.faults else int(p.Fault.NONE)

    # -- sending --------------------------------------------------------------------------
    def _frame(self, type_: int, payload: bytes, ack: int, repeat_seq: bool = False) -> bytes:
        """Encode a frame with the next device seq (or the previous one again)."""
        if repeat_seq:
            seq = (self._seq - 1) & U16_MAX
        else:
            seq, self._seq = self._seq, (self._seq + 1) & U16_MAX
        self.frames_sent += 1
        return p.encode_frame(type_, seq, ack, payload)

    def _event(self, code: p.Event, gimbal: int, value: float, t_us: int) -> None:
        payload = p.EVENT.pack(t_us & U32_MAX, code, gimbal, value)
        self._out += self._frame(p.MessageType.EVENT, payload, self._last_rx or 0)
        self.events_sent += 1
        where = "" if gimbal == NO_GIMBAL else f" {AXES[gimbal]}"
        detail = {p.Event.LIMIT_SWITCH: f" at {value:.5f} rad",
                  p.Event.OVERCURRENT: f" {value:+.3f} A"}.get(code, "")
        self._note(t_us, f"EVENT {code.name}{where}{detail}")

    def _reply(self, frame: p.Frame, type_: int, payload: bytes) -> None:
        self._out += self._frame(type_, payload, frame.seq)

    def _ack(self, frame: p.Frame, result: p.ErrorCode) -> None:
        self._reply(frame, p.MessageType.ACK, p.ACK.pack(frame.type, result, self.status))

    def _error(self, frame: p.Frame, code: p.ErrorCode, now: float) -> None:
        self._reply(frame, p.MessageType.ERROR, p.ERROR.pack(code, frame.type))
        self._note(self.device_us(now), f"ERROR {code.name} for frame type 0x{frame.type:02x} "
                                        f"(seq {frame.seq}, {len(frame.payload)} payload bytes)")

    def _note(self, t_us: int, text: str) -> None:
        self.log.append((t_us / 1e6, text))

    # -- frame handling -------------------------------------------------------------------
    def _handle(self, frame: p.Frame, now: float) -> None:
        prior, self._last_rx = self._last_rx, frame.seq
        handler = self._handlers.get(frame.type)
        if handler is None:
            self._error(frame, p.ErrorCode.UNKNOWN_TYPE, now)
        elif p.check_length(frame) != p.ErrorCode.OK:
            self._error(frame, p.ErrorCode.BAD_LENGTH, now)
        else:
            handler(frame, prior, now)

    def _on_hello(self, frame: p.Frame, prior: int | None, now: float) -> None:
        version, nonce = p.HELLO.unpack(frame.payload)
        if version != p.PROTOCOL_VERSION:
            self._error(frame, p.ErrorCode.VERSION, now)
            return
        self._forget_pc_seq()
        c = self.config
        self._reply(frame, p.MessageType.HELLO_REPLY, p.HELLO_REPLY.pack(
            p.PROTOCOL_VERSION, nonce, c.firmware_version, self.counts_per_rev,
            self.amps_per_count, c.device_id))
        self._note(self.device_us(now), f"HELLO version {version}, nonce 0x{nonce:08x}")

    def _on_configure(self, frame: p.Frame, prior: int | None, now: float) -> None:
        cfg = p.Configuration.unpack(frame.payload)
        problem = "enabled (DISABLE first)" if self.enabled else configuration_problem(cfg)
        t_us = self.device_us(now)
        if problem:
            self._note(t_us, f"CONFIGURE refused: {problem}")
            self._ack(frame, p.ErrorCode.BAD_VALUE)
            return
        self._set_period(cfg.period_us, now)
        self.watchdog_us = cfg.watchdog_us
        self.voltage_limit = cfg.voltage_limit
        self.soft_limits = {"inner": (cfg.inner_lower, cfg.inner_upper),
                            "outer": (cfg.outer_lower, cfg.outer_upper)}
        self.configured = True
        self._note(t_us, f"CONFIGURE period {cfg.period_us} us, watchdog {cfg.watchdog_us} us, "
                         f"limit {cfg.voltage_limit:g} V, soft limits inner "
                         f"[{cfg.inner_lower:.4f}, {cfg.inner_upper:.4f}] outer "
                         f"[{cfg.outer_lower:.4f}, {cfg.outer_upper:.4f}] rad")
        self._ack(frame, p.ErrorCode.OK)

    def _set_period(self, period_us: int, now: float) -> None:
        """New control period; the realtime schedule restarts from the last tick."""
        if period_us == self.period_us:
            return
        self._anchor_wall = self._anchor_wall + self._k * self.period
        self._anchor_us = self._anchor_us + self._k * self.period_us
        self._k = 0
        self.period_us = period_us
        for g in self.gimbals.values():
            g.set_period(self.period)

    def _on_enable(self, frame: p.Frame, prior: int | None, now: float) -> None:
        if not self.configured:
            result = p.ErrorCode.NOT_CONFIGURED
        elif self.faults:
            result = p.ErrorCode.FAULT_LATCHED
        else:
            result = p.ErrorCode.OK
            self.enabled = True
            for g in self.gimbals.values():
                g.setpoint = 0.0
            self._last_setpoint_wall = now
        self._note(self.device_us(now), f"ENABLE {result.name}")
        self._ack(frame, result)

    def _on_disable(self, frame: p.Frame, prior: int | None, now: float) -> None:
        self._drives_off()
        self._note(self.device_us(now), "DISABLE")
        self._ack(frame, p.ErrorCode.OK)

    def _on_estop(self, frame: p.Frame, prior: int | None, now: float) -> None:
        t_us = self.device_us(now)
        self._event(p.Event.ESTOP, NO_GIMBAL, 0.0, t_us)
        self._latch(p.Fault.ESTOP, t_us)
        self._ack(frame, p.ErrorCode.OK)

    def _on_clear_fault(self, frame: p.Frame, prior: int | None, now: float) -> None:
        t_us = self.device_us(now)
        remaining = [f for f in self.faults if not self._cause_gone(f)]
        cleared = [f for f in self.faults if f not in remaining]
        self.faults = remaining
        if cleared:
            self._event(p.Event.FAULT_CLEARED, NO_GIMBAL, 0.0, t_us)
        self._note(t_us, "CLEAR_FAULT: cleared " + (", ".join(f.name for f in cleared) or "none")
                   + ("; still latched " + ", ".join(f.name for f in remaining)
                      if remaining else ""))
        self._ack(frame, p.ErrorCode.FAULT_LATCHED if remaining else p.ErrorCode.OK)

    def _on_setpoint(self, frame: p.Frame, prior: int | None, now: float) -> None:
        if frame.seq == self._last_setpoint_seq:
            self._retransmission(now)
            return
        self.exchanges += 1
        n = self.exchanges
        plan = self.config.faults
        if n == plan.reset_at:
            self._note(self.device_us(now), f"fault injection: reset before exchange {n}")
            self._boot(now)
            prior, self._last_rx = None, frame.seq
        self._last_setpoint_seq = frame.seq
        self._dropped = plan.at("drop", n)
        if self._dropped:
            self._note(self.device_us(now), f"fault injection: exchange {n} dropped")
            return
        self._last_setpoint_wall = now
        if self.realtime:
            self._sample_on_setpoint(now)
        inner, outer = p.SETPOINT.unpack(frame.payload)
        for g, voltage in ((self.gimbals["inner"], inner), (self.gimbals["outer"], outer)):
            limit = min(self.voltage_limit, g.voltage_limit)
            g.setpoint = clamp(voltage, limit) if self.enabled else 0.0
        applied = {axis: self._drive_voltage(g) for axis, g in self.gimbals.items()}
        if not self.realtime:
            self._sim_us += self.period_us
            self._tick(self._sim_us)
        self._send_telemetry(frame, prior, applied, n)

    def _on_sample(self, frame: p.Frame, prior: int | None, now: float) -> None:
        """SAMPLE: a fresh TELEMETRY without changing the set-points (realtime: integrated
        to the arrival; lockstep: the current sample, no step). Does not feed the watchdog."""
        if frame.seq == self._last_setpoint_seq:
            self._retransmission(now, feeds_watchdog=False)
            return
        self._last_setpoint_seq = frame.seq
        self._dropped = False
        if self.realtime:
            self._sample_on_setpoint(now)
        applied = {axis: self._drive_voltage(g) for axis, g in self.gimbals.items()}
        self._send_telemetry(frame, prior, applied, 0)

    def _retransmission(self, now: float, feeds_watchdog: bool = True) -> None:
        self.retransmissions += 1
        if self._dropped:
            self._note(self.device_us(now), "fault injection: retransmission dropped too")
            return
        if feeds_watchdog:
            self._last_setpoint_wall = now
        self._out += self._last_telemetry

    def _send_telemetry(self, frame: p.Frame, prior: int | None, applied: dict[str, float],
                        n: int) -> None:
        plan = self.config.faults
        telemetry = p.Telemetry(
            self.sample_us, self.status, self.fault, self.events_sent,
            self.gimbals["inner"].telemetry(applied["inner"]),
            self.gimbals["outer"].telemetry(applied["outer"]))
        ack = frame.seq
        if plan.at("stale_ack", n):
            ack = prior if prior is not None else (frame.seq - 1) & U16_MAX
        wire = self._frame(p.MessageType.TELEMETRY, telemetry.pack(), ack,
                           repeat_seq=plan.at("repeat_seq", n))
        self._last_telemetry = wire
        self._out += self._corrupt(wire, n)

    def _corrupt(self, wire: bytes, n: int) -> bytes:
        """The reply as it goes on the wire: the link faults planned for exchange ``n``."""
        plan = self.config.faults
        injected = [k for k in ("flip_bit", "truncate", "garbage_before", "repeat_seq",
                                "stale_ack") if plan.at(k, n)]
        if injected:
            self._note(self.sample_us, f"fault injection: exchange {n} {', '.join(injected)}")
        if plan.at("flip_bit", n):
            body = bytearray(p.cobs_decode(wire[1:-1]))
            body[p.HEADER.size] ^= 0x01
            wire = bytes([p.DELIMITER]) + p.cobs_encode(bytes(body)) + bytes([p.DELIMITER])
        if plan.at("truncate", n):
            wire = wire[:len(wire) // 2] + bytes([p.DELIMITER])
        if plan.at("garbage_before", n):
            wire = GARBAGE + wire
        return wire


def configuration_problem(cfg: p.Configuration) -> str:
    """Why a CONFIGURE cannot be accepted, or "" when it can."""
    if cfg.period_us < MIN_PERIOD_US:
        return f"period {cfg.period_us} us is below {MIN_PERIOD_US} us"
    if not (math.isfinite(cfg.voltage_limit) and 0.0 <= cfg.voltage_limit <= MAX_VOLTAGE_LIMIT):
        return f"voltage limit {cfg.voltage_limit!r} V is outside 0 to {MAX_VOLTAGE_LIMIT:g} V"
    for axis, lower, upper in (("inner", cfg.inner_lower, cfg.inner_upper),
                               ("outer", cfg.outer_lower, cfg.outer_upper)):
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            return (f"{axis} soft limits [{lower!r}, {upper!r}] rad are not finite with "
                    f"lower < upper")
    return ""
