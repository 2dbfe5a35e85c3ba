"""The compiled plant: the C plants of fmus/c/plants, the one compiled implementation of
the plant equations of models/, called from Python.

models/'s Python plants are the readable reference; the tests hold the C code to them
(tests/fmus/test_c_plants.py). The pythonfmu plant FMUs (fmus/plant.py) and the calibration's
fitting simulator (calibration/simulate.py) step the C code through this module, so the
model a calibration fits is the code every plant FMU runs.

**Why ctypes.** The C plants are compiled into one plain shared library per platform
(``gimbal_plant.so`` for linux64, ``gimbal_plant.dll`` for win64), which ctypes, part of
every CPython, loads in whatever interpreter a host runs a pythonfmu FMU in. cffi's ABI
mode would load the same library through a package every host's Python would then need;
its API mode builds an extension module per Python version and ABI, which an FMU that runs
inside the host's interpreter cannot choose in advance. What a ctypes call costs is paid
once per communication step (``plant_step_outputs``: the step and its four outputs in one
call) or once per batch of whole runs (``plant_run_sets``, the calibration).

**Where the library is.** Inside an FMU it is ``binaries/<platform>/`` beside the FMU's own
binaries (the FMU's resources/ hold this module): :func:`fmu_library`. In the repository it
is ``build/plant/<platform>/``, built by build.py (``make fmus``, ``build.py --kind plant``)
with a stamp of the sources it was built from; a library older than its sources is refused
with the command that rebuilds it (:func:`library_path`).

The parameter-file keys the C plants read, and where each goes in the C ``PlantParams``
(fmus/c/plants/plant.h), are :data:`FIELDS`; fmus/c_plant_params.py generates the C side of
that table (``plant_params_set``) from it.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.effects import Effects
from models.errors import ModelsError
from models.params import ParameterSet
from models.plant import DEFAULT_MAX_STEP
from models.shared_work import run_shared

AXIS_CODES = {"inner": 0, "outer": 1}           # PLANT_AXIS_*
LOAD_MODEL_CODES = {"thesis": 0, "coulomb": 1}  # PLANT_LOAD_*
KIND_CODES = {"linear": 0, "simplified": 1, "nonlinear": 2}  # PLANT_LINEAR, ...


@dataclass(frozen=True)
class Field:
    """A parameter-file key and where it goes in ``PlantParams``.

    ``shape``: "scalar", "array" (a list, with its count in ``n_<field>``), "poly" (a
    coefficient list with its domain, a ``PlantPoly``). ``effect``: the PLANT_EFFECT_*
    bit a key of an effect switches on.
    """

    key: str
    field: str
    shape: str = "scalar"
    capacity: int = 0
    effect: str = ""


EDGES = 16  # PLANT_MAX_EDGES of plant.h
FIELDS: tuple[Field, ...] = (
    Field("drive.voltage_limit", "voltage_limit"),
    Field("input.filter_hz", "filter_hz"),
    Field("input.dead_zone", "dead_zone"),
    Field("travel.lower", "lower"),
    Field("travel.upper", "upper"),
    *(Field(f"motor.{m}", m) for m in ("R", "L", "K", "J", "B")),
    Field("limit_stop.stiffness", "stop_stiffness"),
    Field("limit_stop.damping", "stop_damping"),
    Field("nonlinear.t0.positive_voltage", "t0_positive"),
    Field("nonlinear.t0.negative_voltage", "t0_negative"),
    Field("nonlinear.t0.zero_voltage_rate_edges", "t0_edges", "array", EDGES),
    Field("nonlinear.t0.zero_voltage_values", "t0_values", "array", EDGES + 1),
    Field("nonlinear.t1.positive", "t1_positive", "poly", 8),
    Field("nonlinear.t1.negative", "t1_negative", "poly", 8),
    Field("nonlinear.rate_threshold", "rate_threshold"),
    Field("nonlinear.hold_torque", "hold_torque"),
    Field("nonlinear.t1", "outer_t1"),
    Field("nonlinear.t3", "outer_t3"),
    Field("nonlinear.t7", "outer_t7"),
    Field("nonlinear.schedule.rising_voltage_rate", "rising_rate"),
    Field("nonlinear.schedule.rising_row", "rising_row", "array", 4),
    Field("nonlinear.schedule.falling_voltage_rate", "falling_rate"),
    Field("nonlinear.schedule.falling_row", "falling_row", "array", 4),
    Field("nonlinear.bands.upper_edges", "band_edges", "array", EDGES - 1),
    Field("nonlinear.bands.rows", "band_rows", "array", 4 * EDGES),
    Field("simplified.gain_positive", "gain_positive", "poly", 8),
    Field("simplified.gain_negative", "gain_negative", "poly", 8),
    Field("simplified.lowpass_hz", "simplified_lowpass_hz"),
    Field("linear.gain", "linear_gain"),
    Field("linear.lowpass_hz", "linear_lowpass_hz"),
    Field("friction.coulomb", "coulomb"),
    Field("effects.harness_spring.stiffness", "spring_stiffness", effect="HARNESS_SPRING"),
    Field("effects.harness_spring.rest_position", "spring_rest", effect="HARNESS_SPRING"),
    Field("effects.torque_bias.torque", "bias_torque", effect="TORQUE_BIAS"),
    Field("effects.stribeck_friction.torque", "stribeck_torque", effect="STRIBECK_FRICTION"),
    Field("effects.stribeck_friction.velocity", "stribeck_velocity",
          effect="STRIBECK_FRICTION"),
    Field("effects.input_delay.delay", "input_delay", effect="INPUT_DELAY"),
    Field("effects.current_offset.offset", "current_offset", effect="CURRENT_OFFSET"),
    *(Field(f"effects.cogging.{k}", f"cogging_{k}", effect="COGGING")
      for k in ("amplitude", "cycles", "phase")),
    *(Field(f"effects.vibration.{k}", f"vibration_{k}", effect="VIBRATION")
      for k in ("amplitude", "frequency", "phase")),
)
#: the FMU's max_step (not in a parameter file): its default is the Python plants'
MAX_STEP_KEY = "max_step"
#: values plant_run_sets writes per sample (PLANT_RUN_OUTPUTS of plant.h): position (rad),
#: rate (rad/s), the input filter's output u_f (V) and the voltage reaching the filter (V)
RUN_OUTPUTS = ("position", "rate", "u_f", "filter_input")

#: the library's file name per FMI platform
LIBRARY_NAMES = {"linux64": "gimbal_plant.so", "win64": "gimbal_plant.dll"}
ROOT = Path(__file__).resolve().parents[1]
#: where build.py puts the library in the repository (one folder per platform)
BUILD_DIR = ROOT / "build" / "plant"
#: the stamp beside a library in BUILD_DIR: the digest of what it was built from
STAMP = "sources.sha256"
#: what the library is built from, relative to the repository root (a folder: all its
#: files): the C sources, the generator of their parameter tables and what it reads
BUILT_FROM = ("fmus/c/plants", "fmus/c_plant_params.py", "fmus/plant_library.py",
              "models/compiled.py", "models/integrator.py", "models/plant.py",
              "models/effects.py", "models/data/inner.toml", "models/data/outer.toml")


class CompiledPlantError(ModelsError, RuntimeError):
    """The compiled plant library cannot be found or loaded: the message says which file
    and how to build it."""


def platform() -> str:
    """The FMI platform name of this process (``linux64`` or ``win64``)."""
    bits = struct.calcsize("P") * 8
    if bits == 64 and sys.platform.startswith("linux"):
        return "linux64"
    if bits == 64 and sys.platform == "win32":
        return "win64"
    raise CompiledPlantError(f"no compiled plant for {sys.platform} ({bits}-bit): it is built "
                             f"for {', '.join(LIBRARY_NAMES)} (docs/fmu_hosts.md)")


def source_digest(root: Path = ROOT) -> str:
    """Hash of every file of :data:`BUILT_FROM` under ``root`` (build.py writes it into the
    library's stamp)."""
    h = hashlib.sha256()
    for name in BUILT_FROM:
        path = root / name
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for file in files:
            h.update(str(file.relative_to(root)).encode())
            h.update(file.read_bytes())
    return h.hexdigest()


def fmu_library(resources: str | Path | None) -> Path | None:
    """The library an FMU whose resources folder is ``resources`` carries for this platform
    (``binaries/<platform>/`` beside it), or None when it has none."""
    if not resources:
        return None
    path = Path(resources).resolve().parent / "binaries" / platform() / \
        LIBRARY_NAMES[platform()]
    return path if path.is_file() else None


def library_path() -> Path:
    """The library this module loads by default: inside an FMU (this file under its
    resources/) the FMU's own; in the repository the one in :data:`BUILD_DIR`, which must
    be as new as its sources.

    Raises
    ------
    CompiledPlantError
        When it is missing or older than its sources (the message says how to build it).
    """
    if ROOT.name == "resources":
        path = fmu_library(ROOT)
        if path is None:
            raise CompiledPlantError(f"this FMU carries no compiled plant for {platform()} "
                                     f"(binaries/{platform()}/{LIBRARY_NAMES[platform()]})")
        return path
    folder = BUILD_DIR / platform()
    path = folder / LIBRARY_NAMES[platform()]
    rebuild = "run `make fmus` (or `.venv/bin/python build.py --kind plant`)"
    if not path.is_file():
        raise CompiledPlantError(f"the compiled plant {path} is missing: {rebuild}")
    stamp = folder / STAMP
    if not stamp.is_file() or stamp.read_text().strip() != source_digest():
        raise CompiledPlantError(f"the compiled plant {path} is older than its sources "
                                 f"({', '.join(BUILT_FROM[:2])}, ...): {rebuild}")
    return path


#: the library's functions: name, result type, argument types
_P, _D, _I = ctypes.c_void_p, ctypes.c_double, ctypes.c_int
PROTOTYPES = (
    ("plant_init", _I, (_P, _I, _P)), ("plant_reset", _I, (_P, _D)),
    ("plant_step", _I, (_P, _D, _D)), ("plant_step_outputs", _I, (_P, _P, _D, _D)),
    ("plant_error", ctypes.c_char_p, (_P,)),
    ("plant_sizeof", ctypes.c_size_t, ()), ("plant_params_sizeof", ctypes.c_size_t, ()),
    ("plant_position", _D, (_P,)), ("plant_rate", _D, (_P,)), ("plant_current", _D, (_P,)),
    ("plant_applied_voltage", _D, (_P,)), ("plant_commanded_voltage", _D, (_P,)),
    ("plant_state_size", _I, (_P,)), ("plant_get_state", _I, (_P, _P, _I)),
    ("plant_set_state", _I, (_P, _P, _I)), ("plant_encoder_quantize", _D, (_D, _I)),
    ("plant_params_set", _I, (_P, ctypes.c_char_p, _P, _I)),
    ("plant_params_offset", ctypes.c_long, (ctypes.c_char_p,)),
    ("plant_params_set_meta", None, (_P, _I, _I)), ("plant_params_thesis", _P, (_I,)),
    ("plant_run_sets", _I, (_P, _I, _P, _I, _I, _I, _D, _P, _P, _P, _P)),
)


#: the libraries loaded, by the digest of their bytes (see :func:`load`)
_LOADED: dict[str, ctypes.CDLL] = {}


def load(path: Path | None = None) -> ctypes.CDLL:
    """The library at ``path`` (default :func:`library_path`), its functions typed.

    A library is loaded once per content: a host extracts an FMU anew for every run (the
    project's master does), and a library, once loaded, stays in the process (ctypes never
    unloads one), so the same bytes from another folder reuse the first (whose mapping
    outlives its deleted file).
    """
    if path is None:
        return _default()
    path = Path(path)
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise CompiledPlantError(f"the compiled plant {path} cannot be read: {exc}") from None
    lib = _LOADED.get(digest)
    if lib is not None:
        return lib
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        raise CompiledPlantError(f"the compiled plant {path} cannot be loaded: {exc}") from None
    for name, result, arguments in PROTOTYPES:
        function = getattr(lib, name)
        function.restype, function.argtypes = result, list(arguments)
    _LOADED[digest] = lib
    return lib


@functools.cache
def _default() -> ctypes.CDLL:
    return load(library_path())  # found and checked once per process


@functools.cache
def _held_step(lib: ctypes.CDLL):
    """``lib``'s plant_step_outputs called with the GIL held (the same mapping through
    ctypes.PyDLL): a CDLL call releases and retakes the GIL, which costs a good part of a
    plant's step, and one communication step of the plant is too short for another thread
    to gain from the release (a pythonfmu host holds the GIL around the FMU's call anyway)."""
    function = ctypes.PyDLL(lib._name, handle=lib._handle).plant_step_outputs
    function.restype, function.argtypes = ctypes.c_int, [_P, _P, _D, _D]
    return function


def _flatten(value) -> list[float]:
    if isinstance(value, list):
        return [v for item in value for v in _flatten(item)]
    return [float(value)]


def check(params: ParameterSet) -> None:
    """What the C plant cannot tell from its fields but the Python plants refuse: an effect
    with a parameter missing or unknown, an unknown ``load_torque`` (ParameterFileError or
    ValueError, naming the file)."""
    Effects.of(params)
    name = params.meta.get("load_torque", "thesis")
    if name not in LOAD_MODEL_CODES:
        raise ValueError(f"{params.origin}: load_torque = {name!r}; expected one of "
                         f"{', '.join(LOAD_MODEL_CODES)}")


def fill(lib: ctypes.CDLL, buffer, params: ParameterSet, max_step: float = DEFAULT_MAX_STEP
         ) -> None:
    """Fill the zeroed ``PlantParams`` at ``buffer`` from ``params`` through the library's
    plant_params_set (every key of :data:`FIELDS` the file has, polynomial domains too).

    Raises
    ------
    ValueError
        A list longer than its C field holds (naming the file and key).
    """
    lib.plant_params_set_meta(buffer, AXIS_CODES[params.meta["axis"]],
                              LOAD_MODEL_CODES[params.meta.get("load_torque", "thesis")])

    def put(key: str, values: list[float]) -> None:
        array = (ctypes.c_double * len(values))(*values)
        rc = lib.plant_params_set(buffer, key.encode(), array, len(values))
        if rc != 0:
            raise ValueError(f"{params.origin}: {key} has {len(values)} values, which the C "
                             f"plants cannot hold (fmus/c/plants/plant.h; code {rc})")

    put(MAX_STEP_KEY, [float(max_step)])
    for f in FIELDS:
        if f.key in params:
            p = params[f.key]
            put(f.key, _flatten(p.value))
            if f.shape == "poly":
                put(f"{f.key}.domain", list(p.domain))


def parameters(params: ParameterSet, max_step: float = DEFAULT_MAX_STEP,
               lib: ctypes.CDLL | None = None):
    """A ``PlantParams`` (a ctypes buffer) of ``params`` (checked with :func:`check`)."""
    lib = load() if lib is None else lib
    check(params)
    buffer = ctypes.create_string_buffer(lib.plant_params_sizeof())
    fill(lib, buffer, params, max_step)
    return buffer


class CompiledPlant:
    """A gimbal plant stepped by the C code, with the interface of :class:`models.Plant`
    that the plant FMUs use: ``reset``, ``step``, the outputs, ``get_state`` and
    ``set_state``.

    Parameters
    ----------
    params : ParameterSet
        The gimbal's parameter file (the thesis file or a calibrated one).
    kind : {"nonlinear", "simplified", "linear"}
        Which model.
    max_step : float
        Largest internal step (s).
    library : Path, optional
        The library to use (an FMU's own, :func:`fmu_library`); default :func:`load`'s.

    Raises
    ------
    ValueError
        Parameters no gimbal can have (the C plant's reason, after the file's name).
    """

    def __init__(self, params: ParameterSet, kind: str, max_step: float = DEFAULT_MAX_STEP,
                 library: Path | None = None):
        if kind not in KIND_CODES:
            raise ValueError(f"unknown plant kind {kind!r}; expected one of "
                             f"{', '.join(KIND_CODES)}")
        if not max_step > 0:
            raise ValueError(f"max_step must be positive, got {max_step!r}")
        self.lib = lib = load(library)
        self.params, self.kind = params, kind
        self.axis = params.meta.get("axis", "")
        self._params = parameters(params, max_step, lib)
        self._plant = ctypes.create_string_buffer(lib.plant_sizeof())
        #: the outputs after the last step: position, rate, current, applied voltage
        self.out = (ctypes.c_double * 4)()
        #: ``step_code(voltage, dt)``: :meth:`step` in one call, which returns the C plant's
        #: code (0, or a failure that :meth:`error` explains) and leaves the outputs in
        #: :attr:`out` (the plant FMUs' every step; plain addresses, which ctypes passes
        #: faster than it converts a buffer)
        self.step_code = functools.partial(_held_step(lib), ctypes.addressof(self._plant),
                                           ctypes.addressof(self.out))
        if lib.plant_init(self._plant, KIND_CODES[kind], self._params) != 0:
            raise ValueError(f"{params.origin}: {self.error()}")
        self._refresh()

    def error(self) -> str:
        """Why the last call failed (the C plant's message)."""
        return self.lib.plant_error(self._plant).decode()

    def _refresh(self) -> None:
        lib, plant, out = self.lib, self._plant, self.out
        out[0], out[1] = lib.plant_position(plant), lib.plant_rate(plant)
        out[2], out[3] = lib.plant_current(plant), lib.plant_applied_voltage(plant)

    def reset(self, position: float) -> None:
        """Put the plant at rest at ``position`` (rad), as :meth:`models.Plant.reset`."""
        if self.lib.plant_reset(self._plant, float(position)) != 0:
            raise ValueError(f"{self.error()} of the {self.axis} gimbal")
        self._refresh()

    def step(self, voltage: float, dt: float) -> None:
        """Advance by ``dt`` seconds with ``voltage`` (V) held, as :meth:`models.Plant.step`."""
        if self.step_code(voltage, dt) != 0:
            raise ValueError(self.error())

    @property
    def position(self) -> float:
        """Gimbal position (rad)."""
        return self.out[0]

    @property
    def rate(self) -> float:
        """Gimbal rate (rad/s)."""
        return self.out[1]

    @property
    def current(self) -> float:
        """Armature current (A), with the current_offset effect."""
        return self.out[2]

    @property
    def applied_voltage(self) -> float:
        """Voltage after the input filter and the dead zone (V)."""
        return self.out[3]

    @property
    def outputs(self) -> list[float]:
        """Position, rate, current and applied voltage after the last step."""
        return self.out[:]

    @property
    def commanded_voltage(self) -> float:
        """Commanded voltage of the last step after the clamp (V)."""
        return self.lib.plant_commanded_voltage(self._plant)

    def get_state(self) -> tuple[float, ...]:
        """The flat state, the layout of :meth:`models.Plant.get_state`."""
        n = self.lib.plant_state_size(self._plant)
        buffer = (ctypes.c_double * n)()
        self.lib.plant_get_state(self._plant, buffer, n)
        return tuple(buffer)

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state of :meth:`get_state` (or of the Python plant's)."""
        buffer = (ctypes.c_double * len(state))(*state)
        if self.lib.plant_set_state(self._plant, buffer, len(state)) != 0:
            raise ValueError(self.error())
        self._refresh()


class ParameterSets:
    """``count`` copies of one ``PlantParams``, whose scalar fields are then set per copy
    from arrays (the calibration's parameter sets).

    Parameters
    ----------
    template : bytes
        The ``PlantParams`` every copy starts from (:func:`template`).
    count : int
        Number of copies.
    """

    def __init__(self, template: bytes, count: int):
        self.lib = lib = load()
        self.size = lib.plant_params_sizeof()
        if len(template) != self.size:
            raise ValueError(f"a PlantParams has {self.size} bytes, the template {len(template)}")
        self.count = count
        self.buffer = ctypes.create_string_buffer(template * count, self.size * count)
        self._doubles = np.frombuffer(self.buffer, dtype=np.float64).reshape(
            count, self.size // 8)

    def set(self, key: str, values) -> None:
        """Set the scalar ``key`` of every copy (``values``: one per copy, or one for all)."""
        self._doubles[:, _offset(self.lib, key) // 8] = values

    def row(self, s: int) -> bytes:
        """The bytes of parameter set ``s`` (what its trajectories are a function of)."""
        return self._doubles[s].tobytes()

    def subset(self, rows: Sequence[int]) -> ParameterSets:
        """A new ParameterSets of the sets ``rows``, in that order."""
        sub = ParameterSets(self.row(rows[0]), len(rows))
        sub._doubles[:] = self._doubles[list(rows)]
        return sub


@functools.cache
def _offset(lib: ctypes.CDLL, key: str) -> int:
    offset = lib.plant_params_offset(key.encode())
    if offset < 0 or offset % 8:
        raise KeyError(f"{key}: not a scalar parameter of the C plants")
    return offset


def template(base: ParameterSet, switched_on: Sequence[str] = (),
             max_step: float = DEFAULT_MAX_STEP) -> bytes:
    """The ``PlantParams`` of ``base`` (checked with :func:`check`) with the effects of the
    keys ``switched_on`` on (their values 0 until set), as bytes for
    :class:`ParameterSets`."""
    lib = load()
    one = parameters(base, max_step, lib)
    zero = (ctypes.c_double * 1)(0.0)
    for key in switched_on:
        if lib.plant_params_set(one, key.encode(), zero, 1) != 0:
            raise KeyError(f"{key}: not a parameter of the C plants")
    return one.raw


def run_sets(kind: str, sets: ParameterSets, voltage: np.ndarray, start: np.ndarray,
             dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Every parameter set of ``sets`` on every run, each trajectory one call of the C
    plants, shared among the threads of models.shared_work (the same bits as one thread).

    Parameters
    ----------
    kind : {"nonlinear", "simplified", "linear"}
        Which model.
    sets : ParameterSets
        S parameter sets.
    voltage : ndarray, shape (runs, samples)
        Each run's commanded voltage (V), row k held from sample k to k + 1.
    start : ndarray, shape (runs,)
        Each run's start position (rad), at rest.
    dt : float
        Sample period (s).

    Returns
    -------
    outputs : ndarray, shape (S, runs, samples, 4)
        At each sample the values of :data:`RUN_OUTPUTS` (NaN for a failed trajectory).
    status : ndarray of int, shape (S, runs)
        0, or the C plant's error code for a trajectory it refused.
    """
    lib = sets.lib
    voltage = np.ascontiguousarray(voltage, dtype=np.float64)
    start = np.ascontiguousarray(start, dtype=np.float64)
    runs, samples = voltage.shape
    out = np.empty((sets.count, runs, samples, len(RUN_OUTPUTS)))
    status = np.empty((sets.count, runs), dtype=np.intc)
    code, dt = KIND_CODES[kind], float(dt)
    params, size = ctypes.addressof(sets.buffer), sets.size
    u, x0 = voltage.ctypes.data, start.ctypes.data

    def scratch():
        """A thread's own plant, one trajectory's outputs and its status."""
        return (ctypes.create_string_buffer(lib.plant_sizeof()),
                np.empty((samples, len(RUN_OUTPUTS))), ctypes.c_int())

    def trajectory(t: int, work):  # trajectory t: set s on run r, in out's order
        plant, rows, rc = work
        s, r = divmod(t, runs)
        lib.plant_run_sets(plant, code, params + s * size, 1, 1, samples, dt,
                           u + r * samples * voltage.itemsize, x0 + r * start.itemsize,
                           rows.ctypes.data, ctypes.addressof(rc))
        # the closure holds sets, voltage and start for a helper still on a piece the
        # calling thread also did (models.shared_work): their memory outlives the call
        return rows, rc.value, (sets, voltage, start)

    def publish(t: int, result) -> None:
        rows, rc, _ = result
        out[divmod(t, runs)] = rows
        status[divmod(t, runs)] = rc

    run_shared(sets.count * runs, trajectory, publish, scratch)
    return out, status


__all__ = ["FIELDS", "CompiledPlant", "CompiledPlantError", "ParameterSets", "load",
           "run_sets", "source_digest", "template"]
