"""The C plants (fmus/c/plants/) in Python: built with gcc into a shared library, loaded
with ctypes, and wrapped as a Plant-like object (step, reset, position, rate, current,
applied_voltage, get_state, set_state) so that the Python closed loop
(analysis.closed_loop.simulate_closed_loop) and the tests drive it like a models.Plant."""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import shutil
import subprocess
import tempfile
from pathlib import Path

from fmus import c_plant_params
from models.params import ParameterSet
from models.plant import DEFAULT_MAX_STEP

CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-Wall", "-Wextra",
          "-Werror")


def _digest() -> str:
    h = hashlib.sha256()
    for path in sorted(c_plant_params.SOURCE_DIR.iterdir()):
        h.update(path.name.encode() + path.read_bytes())
    h.update(c_plant_params.header_text().encode() + c_plant_params.setter_text().encode())
    h.update(" ".join(CFLAGS).encode())
    return h.hexdigest()[:16]


def build_library() -> Path:
    """Compile the plants (and the generated parameter files) into a shared library in the
    temporary directory, once per source version, under a file lock (pytest-xdist workers
    build it in parallel sessions)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("gcc not found on PATH: the C plant tests need a C compiler")
    root = Path(tempfile.gettempdir()) / "gimbal-c-plants"
    root.mkdir(exist_ok=True)
    out = root / _digest()
    lib = out / "libplants.so"
    with (root / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not lib.exists():
                generated = out / "generated"
                c_plant_params.generate(generated)
                sources = [str(c_plant_params.SOURCE_DIR / s) for s in c_plant_params.SOURCES]
                tmp = out / "libplants.so.tmp"
                result = subprocess.run(
                    [gcc, *CFLAGS, f"-I{c_plant_params.SOURCE_DIR}", f"-I{generated}",
                     *sources, str(generated / "plant_params.c"), "-o", str(tmp), "-lm"],
                    capture_output=True, text=True)
                if result.returncode != 0:
                    raise RuntimeError(f"gcc failed:\n{result.stderr}")
                tmp.rename(lib)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return lib


def load_library(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    p, d, i = ctypes.c_void_p, ctypes.c_double, ctypes.c_int
    for name, res, args in (
            ("plant_init", i, (p, i, p)), ("plant_reset", i, (p, d)),
            ("plant_step", i, (p, d, d)), ("plant_error", ctypes.c_char_p, (p,)),
            ("plant_sizeof", ctypes.c_size_t, ()), ("plant_params_sizeof", ctypes.c_size_t, ()),
            ("plant_position", d, (p,)), ("plant_rate", d, (p,)), ("plant_current", d, (p,)),
            ("plant_applied_voltage", d, (p,)), ("plant_commanded_voltage", d, (p,)),
            ("plant_state_size", i, (p,)), ("plant_get_state", i, (p, p, i)),
            ("plant_set_state", i, (p, p, i)), ("plant_encoder_quantize", d, (d, i)),
            ("plant_params_set", i, (p, ctypes.c_char_p, p, i)),
            ("plant_params_set_meta", None, (p, i, i)), ("plant_params_thesis", p, (i,))):
        f = getattr(lib, name)
        f.restype, f.argtypes = res, list(args)
    return lib


class CPlant:
    """A C plant with the interface of models.Plant that the tests and the closed loop
    use. ``params`` None: the generated thesis parameters (plant_params_thesis); else the
    file's, filled at run time (fmus.c_plant_params.fill)."""

    def __init__(self, lib: ctypes.CDLL, axis: str, kind: str,
                 params: ParameterSet | None = None, max_step: float = DEFAULT_MAX_STEP):
        self.lib, self.axis, self.kind = lib, axis, kind
        if params is None:
            pp = ctypes.create_string_buffer(lib.plant_params_sizeof())
            ctypes.memmove(pp, lib.plant_params_thesis(c_plant_params.AXIS_CODES[axis]),
                           lib.plant_params_sizeof())
            if max_step != DEFAULT_MAX_STEP:
                lib.plant_params_set(pp, b"max_step", (ctypes.c_double * 1)(max_step), 1)
        else:
            pp = ctypes.create_string_buffer(lib.plant_params_sizeof())
            c_plant_params.fill(lib, pp, params, max_step)
        self._params = pp
        self._plant = ctypes.create_string_buffer(lib.plant_sizeof())
        self._check(lib.plant_init(self._plant, c_plant_params.KIND_CODES[kind], pp))
        self.lower = params.value("travel.lower") if params is not None else None

    def _check(self, rc: int) -> None:
        if rc != 0:
            raise ValueError(self.lib.plant_error(self._plant).decode())

    def reset(self, position: float) -> None:
        self._check(self.lib.plant_reset(self._plant, float(position)))

    def step(self, voltage: float, dt: float) -> None:
        self._check(self.lib.plant_step(self._plant, float(voltage), float(dt)))

    @property
    def position(self) -> float:
        return self.lib.plant_position(self._plant)

    @property
    def rate(self) -> float:
        return self.lib.plant_rate(self._plant)

    @property
    def current(self) -> float:
        return self.lib.plant_current(self._plant)

    @property
    def applied_voltage(self) -> float:
        return self.lib.plant_applied_voltage(self._plant)

    @property
    def commanded_voltage(self) -> float:
        return self.lib.plant_commanded_voltage(self._plant)

    def get_state(self) -> tuple[float, ...]:
        n = self.lib.plant_state_size(self._plant)
        buf = (ctypes.c_double * n)()
        assert self.lib.plant_get_state(self._plant, buf, n) == n
        return tuple(buf)

    def set_state(self, state) -> None:
        buf = (ctypes.c_double * len(state))(*state)
        self._check(self.lib.plant_set_state(self._plant, buf, len(state)))
