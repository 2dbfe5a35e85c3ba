"""Parameters of the C plants (fmus/c/plants/) from the parameter files.

One table, :data:`FIELDS` (models/compiled.py, the binding that fills it at run time), maps
each parameter-file key the plants read to its field of the C ``PlantParams``
(fmus/c/plants/plant.h). From it and the TOML files
(``models/data/<axis>.toml``, read through :mod:`models.params`) :func:`generate` writes

* ``plant_params_data.h``: the built-in parameters of each axis as C initialisers (the
  thesis parameters, or for one axis a calibrated file's: build.py --calibrated), every
  value with its parameter-file key in a comment, and the event search's constants of
  models/integrator.py, and
* ``plant_params.c``: ``plant_params_set`` (a parameter by its key, what an FMU's
  fmi2SetReal of a model parameter needs), ``plant_params_offset`` (where a scalar
  parameter is, for a binding that writes many parameter sets at once) and
  ``plant_params_thesis``.

:func:`fill` (models/compiled.py) fills a ``PlantParams`` from any
:class:`~models.params.ParameterSet` at run time through ``plant_params_set``.

``python -m fmus.c_plant_params DIR`` writes the two files into DIR.
"""

from __future__ import annotations

import sys
from pathlib import Path

from models import integrator
from models.compiled import (  # the key -> field table lives with the binding that fills it
    AXIS_CODES,
    EDGES,
    FIELDS,
    KIND_CODES,
    LOAD_MODEL_CODES,
    MAX_STEP_KEY,
    Field,
    fill,
)
from models.effects import EFFECTS
from models.params import ParameterSet, load_builtin
from models.plant import DEFAULT_MAX_STEP, Plant

#: the C sources of the plants
SOURCE_DIR = Path(__file__).parent / "c" / "plants"
#: hand-written C files of the plants (the generated plant_params.c comes on top): what a C
#: FMU and any other C host of the plants compile
SOURCES = ("plant_common.c", "plant_filtered.c", "plant_nonlinear.c", "plant_load.c",
           "plant_friction.c")
#: the C files of the compiled plant library (models/compiled.py): the plants and the calls
#: for a binding (plant_run.c)
LIBRARY_SOURCES = (*SOURCES, "plant_run.c")
__all__ = ["AXIS_CODES", "EDGES", "FIELDS", "KIND_CODES", "LIBRARY_SOURCES", "LOAD_MODEL_CODES",
           "MAX_STEP_KEY", "SOURCES", "SOURCE_DIR", "Field", "fill", "generate", "header_text",
           "setter_text"]


def _check_table() -> None:
    keys = {f"effects.{e}.{k}" for e, spec in EFFECTS.items() for k in spec}
    have = {f.key for f in FIELDS if f.key.startswith("effects.")}
    if keys != have:
        raise RuntimeError(f"models/compiled.py FIELDS lacks the effect keys "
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
    out = ["/* Generated by fmus/c_plant_params.py: do not edit. */", "#include <stddef.h>",
           "#include <string.h>", "",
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
            "long plant_params_offset(const char *key)", "{",
            f'    if (!strcmp(key, "{MAX_STEP_KEY}")) '
            "return (long)offsetof(PlantParams, max_step);"]
    for f in FIELDS:
        if f.shape == "scalar":
            out.append(f'    if (!strcmp(key, "{f.key}")) return (long)offsetof(PlantParams, '
                       f"{f.field});")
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


if __name__ == "__main__":
    for path in generate(Path(sys.argv[1] if len(sys.argv) > 1 else ".")):
        print(path)
