"""Parameters of the C plants (fmus/c/plants/) from the parameter files.

One table, :data:`FIELDS`, maps each parameter-file key the plants read to its field of
the C ``PlantParams`` (fmus/c/plants/plant.h). From it and the TOML files
(``models/data/<axis>.toml``, read through :mod:`models.params`) :func:`generate` writes

* ``plant_params_data.h``: the built-in parameters of each axis as C initialisers (the
  thesis parameters, or for one axis a calibrated file's: build.py --calibrated), every
  value with its parameter-file key in a comment, and the event search's constants of
  models/integrator.py, and
* ``plant_params.c``: ``plant_params_set`` (a parameter by its key, what an FMU's
  fmi2SetReal of a model parameter needs) and ``plant_params_thesis``.

:func:`fill` fills a ``PlantParams`` from any :class:`~models.params.ParameterSet` at run
time through ``plant_params_set`` (tests/test_c_plants.py tests calibrated files with it).

``python -m fmus.c_plant_params DIR`` writes the two files into DIR.
"""

from __future__ import annotations

import ctypes
import sys
from dataclasses import dataclass
from pathlib import Path

from models import integrator
from models.effects import EFFECTS
from models.params import ParameterSet, load_builtin
from models.plant import DEFAULT_MAX_STEP, Plant

#: the C sources of the plants
SOURCE_DIR = Path(__file__).parent / "c" / "plants"
#: hand-written C files of the plants (the generated plant_params.c comes on top)
SOURCES = ("plant_common.c", "plant_filtered.c", "plant_nonlinear.c", "plant_load.c",
           "plant_friction.c")
AXIS_CODES = {"inner": 0, "outer": 1}      # PLANT_AXIS_*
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


def _check_table() -> None:
    keys = {f"effects.{e}.{k}" for e, spec in EFFECTS.items() for k in spec}
    have = {f.key for f in FIELDS if f.key.startswith("effects.")}
    if keys != have:
        raise RuntimeError(f"fmus/c_plant_params.py FIELDS lacks the effect keys "
                           f"{sorted(keys - have)} (models/effects.py has them)")


def _flatten(value) -> list[float]:
    if isinstance(value, list):
        return [v for item in value for v in _flatten(item)]
    return [float(value)]


def _c(value: float) -> str:
    text = repr(float(value))
    return text if any(c in text for c in ".en") else text + ".0"


def _fitting(f: Field, value, params: ParameterSet) -> list[float]:
    """The flat values of list parameter ``f``; ValueError when the C field cannot hold
    them (what plant_params_set refuses at run time)."""
    values = _flatten(value)
    if not 1 <= len(values) <= f.capacity:
        raise ValueError(f"{params.origin}: {f.key} has {len(values)} values; the C plants "
                         f"hold 1 to {f.capacity} (fmus/c/plants/plant.h)")
    return values


def _initialiser(axis: str, params: ParameterSet) -> str:
    meta_load = params.meta.get("load_torque", "thesis")
    lines = [f"    .axis = {AXIS_CODES[axis]},  /* axis = \"{axis}\" */",
             f"    .load_model = {LOAD_MODEL_CODES[meta_load]},  /* load_torque = "
             f"\"{meta_load}\" */",
             f"    .max_step = {_c(DEFAULT_MAX_STEP)},  /* models.plant.DEFAULT_MAX_STEP */"]
    effects = set()
    for f in FIELDS:
        if f.key not in params:
            continue
        p = params[f.key]
        if f.effect:
            effects.add(f.effect)
        if f.shape == "scalar":
            lines.append(f"    .{f.field} = {_c(p.value)},  /* {f.key} */")
        elif f.shape == "array":
            values = _fitting(f, p.value, params)
            lines.append(f"    .n_{f.field} = {len(values)},")
            lines.append(f"    .{f.field} = {{{', '.join(map(_c, values))}}},  /* {f.key} */")
        else:
            values = _fitting(f, p.value, params)
            low, high = p.domain
            lines.append(f"    .{f.field} = {{{len(values)}, {{{', '.join(map(_c, values))}}}, "
                         f"{_c(low)}, {_c(high)}}},  /* {f.key} with its domain */")
    bits = " | ".join(f"PLANT_EFFECT_{e}" for e in sorted(effects)) or "0"
    lines.append(f"    .effects = {bits},")
    return "\n".join(lines)


def built_in(baked: ParameterSet | None = None) -> dict[str, ParameterSet]:
    """The parameters of each axis that ``plant_params_data.h`` holds.

    Parameters
    ----------
    baked : ParameterSet, optional
        A calibrated parameter file: the parameters of its ``axis`` (default: the thesis
        parameters of both axes, models/data/<axis>.toml).

    Returns
    -------
    dict of str to ParameterSet
        By axis name.
    """
    out = {axis: load_builtin(axis) for axis in AXIS_CODES}
    if baked is not None:
        out[baked.meta["axis"]] = baked
    return out


def header_text(baked: ParameterSet | None = None) -> str:
    """``plant_params_data.h``: the parameters of both axes (:func:`built_in`)."""
    _check_table()
    params = built_in(baked)
    origins = ", ".join(p.origin for p in params.values())
    out = [f"/* Generated by fmus/c_plant_params.py from {origins}:".replace("*/", "* /"),
           " * do not edit. Each value names its parameter-file key. */",
           "#ifndef GIMBAL_PLANT_PARAMS_DATA_H", "#define GIMBAL_PLANT_PARAMS_DATA_H", "",
           '#include "plant.h"', "",
           "/* the event search and the start check of models/integrator.py, models/plant.py */",
           f"#define PLANT_EVENT_TOLERANCE {_c(integrator.EVENT_TOLERANCE)}  "
           "/* models.integrator.EVENT_TOLERANCE */",
           f"#define PLANT_MAX_REFINEMENTS {integrator.MAX_REFINEMENTS}  "
           "/* models.integrator.MAX_REFINEMENTS */",
           f"#define PLANT_MAX_EVENTS {integrator.MAX_EVENTS}  /* models.integrator.MAX_EVENTS */",
           f"#define PLANT_START_MARGIN {_c(Plant.START_MARGIN)}  "
           "/* models.plant.Plant.START_MARGIN */",
           ""]
    for axis, axis_params in params.items():
        out += [f"static const PlantParams PLANT_PARAMS_{axis.upper()} = {{",
                _initialiser(axis, axis_params), "};", ""]
    out.append("#endif")
    return "\n".join(out) + "\n"


def setter_text() -> str:
    """``plant_params.c``: plant_params_set and plant_params_thesis."""
    _check_table()
    out = ["/* Generated by fmus/c_plant_params.py: do not edit. */", "#include <string.h>", "",
           '#include "plant_params_data.h"', "",
           "static int set_scalar(double *field, const double *v, int n)",
           "{", "    if (n != 1) return -2;", "    *field = v[0];", "    return 0;", "}", "",
           "static int set_array(double *field, int *count, int capacity, const double *v, "
           "int n)",
           "{", "    if (n < 1 || n > capacity) return -2;",
           "    for (int i = 0; i < n; i++) field[i] = v[i];", "    *count = n;",
           "    return 0;", "}", "",
           "int plant_params_set(PlantParams *p, const char *key, const double *v, int n)",
           "{"]
    out.append(f'    if (!strcmp(key, "{MAX_STEP_KEY}")) return set_scalar(&p->max_step, v, n);')
    for f in FIELDS:
        if f.shape == "scalar":
            body = f"set_scalar(&p->{f.field}, v, n)"
            if f.effect:
                out.append(f'    if (!strcmp(key, "{f.key}")) {{ p->effects |= '
                           f"PLANT_EFFECT_{f.effect}; return {body}; }}")
                continue
        elif f.shape == "array":
            body = f"set_array(p->{f.field}, &p->n_{f.field}, {f.capacity}, v, n)"
        else:
            body = f"set_array(p->{f.field}.c, &p->{f.field}.n, {f.capacity}, v, n)"
            out.append(f'    if (!strcmp(key, "{f.key}.domain")) {{ if (n != 2) return -2; '
                       f"p->{f.field}.low = v[0]; p->{f.field}.high = v[1]; return 0; }}")
        out.append(f'    if (!strcmp(key, "{f.key}")) return {body};')
    out += ["    return -1;", "}", "",
            "const PlantParams *plant_params_thesis(int axis)", "{",
            "    return axis == PLANT_AXIS_INNER ? &PLANT_PARAMS_INNER :",
            "           axis == PLANT_AXIS_OUTER ? &PLANT_PARAMS_OUTER : NULL;", "}"]
    return "\n".join(out) + "\n"


def generate(out_dir: Path, baked: ParameterSet | None = None) -> list[Path]:
    """Write plant_params_data.h and plant_params.c into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        The directory (made if missing).
    baked : ParameterSet, optional
        A calibrated parameter file whose values replace the thesis parameters of its axis
        (:func:`built_in`).

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in (("plant_params_data.h", header_text(baked)),
                       ("plant_params.c", setter_text())):
        path = out_dir / name
        path.write_text(text)
        written.append(path)
    return written


def fill(lib: ctypes.CDLL, buffer, params: ParameterSet, max_step: float = DEFAULT_MAX_STEP
         ) -> None:
    """Fill the zeroed ``PlantParams`` at ``buffer`` from ``params`` through the library's
    plant_params_set (every key of :data:`FIELDS` the file has, polynomial domains too)."""
    lib.plant_params_set_meta(buffer, AXIS_CODES[params.meta["axis"]],
                              LOAD_MODEL_CODES[params.meta.get("load_torque", "thesis")])

    def put(key: str, values: list[float]) -> None:
        array = (ctypes.c_double * len(values))(*values)
        rc = lib.plant_params_set(buffer, key.encode(), array, len(values))
        if rc != 0:
            raise ValueError(f"{params.origin}: plant_params_set({key!r}) failed ({rc})")

    put(MAX_STEP_KEY, [float(max_step)])
    for f in FIELDS:
        if f.key in params:
            p = params[f.key]
            put(f.key, _flatten(p.value))
            if f.shape == "poly":
                put(f"{f.key}.domain", list(p.domain))


if __name__ == "__main__":
    for path in generate(Path(sys.argv[1] if len(sys.argv) > 1 else ".")):
        print(path)
