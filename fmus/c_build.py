"""Standalone C FMUs (build/fmus-c/): the FMUs of the set without Python, for real-time
HILS targets and any FMI 2.0 host.

Each C FMU has the name, variables, value references, causality, variability, units,
start values and DefaultExperiment of the pythonfmu FMU of that name: its model
description is the one the pythonfmu FMU's slave class writes (:func:`model_description`,
the same code path as the pythonfmu build), with the C binary's identity. Its binary is
the FMI 2.0 layer written once (fmus/c/fmi2_layer.c, interface fmus/c/model.h) and the
model's C file (fmus/c/models/, fmus/c/plants/), compiled with two generated files:

* ``model_config.h``: the value references (``VR_<NAME>``) and the model's constants and
  tables, generated from the catalog and the TOML parameter files (:func:`parameter_header`);
* ``<Model>_variables.c``: the variable table (names, types, causality, variability, start
  values), the identifier, the GUID and the fixed communication step.

All of them ship in the FMU's ``sources/`` (listed under ``<SourceFiles>``, with the FMI 2.0
headers fmpy ships) so that a user can rebuild the binary (docs/fmu_hosts.md).

What the C FMUs do not do: FlareSetpoint's ``physical = true`` (the flare simulated and
fitted with scipy), the controllers' ``tuning_file`` and the plants' ``parameter_file``
(TOML files read at initialisation) fail initialisation with the reason. The plants' sources
also hold the parameter tables fmus/c_plant_params.py generates (``plant_params.c``,
``plant_params_data.h``); a calibrated plant (build.py --calibrated, :func:`build_entry` of
fmus.catalog.calibrated_entry) has its parameter file's values there instead of the thesis
ones.
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
import subprocess
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, tostring

from fmus.catalog import RUNTIME, Entry, entries
from fmus.errors import FmuError
from fmus.variables import FmuSpec
from models.params import ParameterSet, load_builtin

ROOT = Path(__file__).resolve().parents[1]
C_DIR = ROOT / "fmus" / "c"
#: the FMI 2.0 layer, in every C FMU
LAYER = ("fmi2_layer.c", "model.h")
#: the FMI 2.0 headers (fmpy ships them), in every C FMU's sources/
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: gcc's flags (docs/fmu_hosts.md gives the line without the warnings): ISO C99, no
#: contraction into fused multiply-adds (the operations as the Python reference does them)
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden")
WARNINGS = ("-Wall", "-Wextra", "-Werror")
#: replaces the pythonfmu FMUs' runtime requirement in the model description's description
C_RUNTIME = ("Standalone C FMU (C99, sources included): needs only libc and libm; "
             "docs/fmu_hosts.md")
GENERATION_TOOL = "gimbal fmus/c_build.py (C99)"
#: the GUID namespace: a C FMU's GUID is a function of its model description
GUID_NAMESPACE = uuid.UUID("6f1c2a4e-0b1d-4c55-9a57-6d8e1f0c2b14")
STAMP = ".sources.sha256"


class CBuildError(FmuError):
    """A C FMU that cannot be built: the message says which and why (build.py turns it into
    its BuildError)."""


@dataclass(frozen=True)
class CModel:
    """The C implementation of one FMU of the catalog.

    Attributes
    ----------
    sources : tuple of str
        Its C files and headers, relative to fmus/c (besides the layer).
    config : callable
        ``config(entry) -> str``: the model's part of model_config.h (constants and tables,
        generated from the catalog and the parameter files).
    generated, generate : tuple of str, callable
        Further generated sources (their names) and the function that writes them:
        ``generate(entry, directory)``.
    """

    sources: tuple[str, ...]
    config: Callable[[Entry], str]
    #: files a generator writes into sources/ (``generate(entry, directory)``), e.g. the
    #: plants' parameter tables (fmus/c_plant_params.py)
    generated: tuple[str, ...] = ()
    generate: Callable[[Entry, Path], object] | None = None

    def missing(self) -> list[str]:
        """Sources that are not there (the model is not written in C yet)."""
        return [s for s in self.sources if not (C_DIR / s).is_file()]


# -- generated C text --------------------------------------------------------------------

def c_name(name: str) -> str:
    """A variable or parameter name as a C identifier part: upper case, other characters
    as ``_`` (``motor.R`` -> ``MOTOR_R``)."""
    return re.sub(r"[^0-9A-Za-z]", "_", name).upper()


def c_double(value: float) -> str:
    """A C literal of exactly this double (Python's repr round-trips)."""
    value = float(value)
    if not math.isfinite(value):
        raise CBuildError(f"cannot write the non-finite number {value!r} into C")
    text = repr(value)
    return f"({text})" if text.startswith("-") else text


def c_string(text: str) -> str:
    """A C string literal."""
    out = ['"']
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= ord(ch) < 127:
            out.append(ch)
        else:
            out.extend(f"\\{b:03o}" for b in ch.encode("utf-8"))
    out.append('"')
    return "".join(out)


def c_array(values) -> str:
    return "{" + ", ".join(c_double(v) for v in values) + "}"


def parameter_header(params: ParameterSet, prefix: str, keys=None) -> str:
    """C constants of a parameter file: ``#define <PREFIX>_<KEY> value`` for a number,
    ``static const double <PREFIX>_<KEY>[]`` with ``_N`` for a list (``[_ROWS][_COLS]`` for
    a table), ``_DOMAIN_LOW``/``_DOMAIN_HIGH`` for a fitted polynomial's domain.

    Parameters
    ----------
    params : ParameterSet
        The parameter file.
    prefix : str
        Prefix of every C name.
    keys : iterable of str, optional
        Only these keys (default: all).
    """
    lines = []
    for key in keys if keys is not None else params:
        p = params[key]
        name = f"{prefix}_{c_name(key)}"
        value = p.value
        note = f"{p.unit}; {p.source}".replace("*/", "* /").replace("/*", "/ *")
        comment = f"/* {note} */"
        if isinstance(value, bool) or isinstance(value, str):
            continue
        if isinstance(value, int | float):
            lines.append(f"#define {name} {c_double(value)} {comment}")
        elif value and all(isinstance(v, list) for v in value):
            cols = len(value[0])
            if any(len(row) != cols for row in value):
                raise CBuildError(f"{key}: a table with rows of different lengths")
            lines.append(f"#define {name}_ROWS {len(value)}")
            lines.append(f"#define {name}_COLS {cols}")
            rows = ", ".join(c_array(row) for row in value)
            lines.append(f"static const double {name}[{len(value)}][{cols}] = {{{rows}}}; "
                         f"{comment}")
        else:
            lines.append(f"#define {name}_N {len(value)}")
            lines.append(f"static const double {name}[{len(value)}] = {c_array(value)}; "
                         f"{comment}")
        if p.domain is not None:
            lines.append(f"#define {name}_DOMAIN_LOW {c_double(p.domain[0])}")
            lines.append(f"#define {name}_DOMAIN_HIGH {c_double(p.domain[1])}")
    return "\n".join(lines) + "\n"


def vr_header(spec: FmuSpec) -> str:
    """``<Model>_vr.h``: the value reference of every variable (its index in the spec, the
    order pythonfmu registers them in)."""
    lines = [f"/* {spec.name}: value references, generated by fmus/c_build.py from "
             "fmus/catalog.py; do not edit */", f"#ifndef {c_name(spec.name)}_VR_H",
             f"#define {c_name(spec.name)}_VR_H"]
    for vr, var in enumerate(spec.variables):
        lines.append(f"#define VR_{c_name(var.name)} {vr} /* {var.causality} {var.type} "
                     f"{var.name} */")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def variables_source(spec: FmuSpec, guid: str) -> str:
    """``<Model>_variables.c``: the variable table of fmus/c/model.h."""
    types = {"Real": "TYPE_REAL", "Integer": "TYPE_INTEGER", "Boolean": "TYPE_BOOLEAN",
             "String": "TYPE_STRING"}
    rows = []
    for var in spec.variables:
        start = 0.0 if var.start is None or var.type == "String" else float(var.start)
        string = c_string(var.start) if var.type == "String" else "NULL"
        rows.append(f"    {{{c_string(var.name)}, {types[var.type]}, "
                    f"CAUSALITY_{var.causality.upper()}, "
                    f"VARIABILITY_{var.variability.upper()}, {c_double(start)}, {string}}},")
    return "\n".join([
        f"/* {spec.name}: the variable table, generated by fmus/c_build.py from "
        "fmus/catalog.py; do not edit */",
        "#include <stddef.h>",
        "",
        '#include "model.h"',
        "",
        f"const char MODEL_IDENTIFIER[] = {c_string(spec.name)};",
        f"const char MODEL_GUID[] = {c_string(guid)};",
        f"const double MODEL_FIXED_STEP = {c_double(spec.fixed_step or 0.0)};",
        f"const size_t MODEL_N_VARIABLES = {len(spec.variables)};",
        "const Variable MODEL_VARIABLES[] = {",
        *rows,
        "};",
        "",
    ])


def model_config(entry: Entry, model: CModel) -> str:
    """``model_config.h``: the value references and the model's constants."""
    guard = "GIMBAL_MODEL_CONFIG_H"
    return "\n".join([
        f"/* {entry.name}: the model's configuration, generated by fmus/c_build.py from "
        "fmus/catalog.py and the parameter files; do not edit */",
        f"#ifndef {guard}", f"#define {guard}", "",
        f'#include "{entry.name}_vr.h"', "",
        model.config(entry).rstrip(), "", "#endif", ""])


# -- the models' configurations ------------------------------------------------------------

def _no_config(entry: Entry) -> str:
    return ""


def _setpoint_config(entry: Entry) -> str:
    from models.flare import FlareSetpoint

    flare = load_builtin("flare")
    lines = [parameter_header(flare, "FLARE", ["polynomials.inner", "polynomials.outer"])]
    setpoint = FlareSetpoint()
    for axis, (lower, upper) in (("inner", setpoint.inner_range),
                                 ("outer", setpoint.outer_range)):
        lines += [f"/* where the {axis} set point may stand (rad): its travel, the soft limit "
                  "inside the ends it runs into (models.flare.FlareSetpoint) */",
                  f"#define {axis.upper()}_RANGE_LOWER {c_double(lower)}",
                  f"#define {axis.upper()}_RANGE_UPPER {c_double(upper)}"]
    return "\n".join(lines)


STRATEGY_CODES = {"linear": 1, "gain_scheduling": 2, "final": 3}


def _controller_config(entry: Entry) -> str:
    from controllers import (
        TARGETS,
        load_controller_params,
        make_controller,
        stale_step,
        tuned_values,
    )
    from controllers.laws import (
        FRICTION_RATE_SCALE,
        INTEGRAL_LIMIT,
        REST_FEEDBACK_SCALE,
        REST_HORIZON,
        STALE_ERROR_SAMPLES,
        STALE_HOLD_LIMIT,
    )
    from controllers.tuning_file import THESIS_GAINS
    from models.drive import VOLTAGE_LIMIT

    axis, strategy = entry.attributes["AXIS"], entry.attributes["STRATEGY"]
    gains = entry.attributes["GAINS"]
    thesis = THESIS_GAINS[strategy]
    if tuple(gains[:len(thesis)]) != thesis:
        raise CBuildError(f"{entry.name}: gains {gains} do not start with {thesis}")
    params = load_controller_params(axis)
    tunings = list(TARGETS) + (["design"] if strategy == "linear" else [])
    table = []
    for target in tunings:
        if target == "design":
            values = {"gain": params.value("linear.design_gain")}
        else:
            values = tuned_values(axis, strategy, target, params)
        table.append([values[g] for g in thesis])
    lines = [
        "#define STRATEGY_LINEAR 1", "#define STRATEGY_GAIN_SCHEDULING 2",
        "#define STRATEGY_FINAL 3",
        f"#define CONTROLLER_STRATEGY {STRATEGY_CODES[strategy]} /* {strategy} */",
        f"#define CONTROLLER_AXIS_OUTER {int(axis == 'outer')} /* {axis} */",
        f"#define DRIVE_VOLTAGE_LIMIT {c_double(VOLTAGE_LIMIT)} /* V, models/drive.py */",
        f"#define CONTROLLER_INTEGRAL_LIMIT {c_double(INTEGRAL_LIMIT)} "
        "/* V, controllers/laws.py */",
        f"#define CONTROLLER_FRICTION_RATE_SCALE {c_double(FRICTION_RATE_SCALE)} "
        "/* rad/s, controllers/laws.py */",
        f"#define CONTROLLER_REST_HORIZON {c_double(REST_HORIZON)} /* s, controllers/laws.py */",
        f"#define CONTROLLER_REST_FEEDBACK_SCALE {c_double(REST_FEEDBACK_SCALE)} "
        "/* V, controllers/laws.py */",
        f"#define CONTROLLER_STALE_STEP {c_double(stale_step(axis))} "
        "/* rad, controllers.stale_step */",
        f"#define CONTROLLER_STALE_HOLD_LIMIT {STALE_HOLD_LIMIT} "
        "/* samples, controllers/laws.py */",
        f"#define CONTROLLER_STALE_ERROR_SAMPLES {c_double(float(STALE_ERROR_SAMPLES))} "
        "/* samples, controllers/laws.py */",
        f"#define CONTROLLER_PI {c_double(math.pi)}",
        "", "/* the gains: the thesis's, then the extension's (index into the gains) */",
        f"#define CONTROLLER_N_GAINS {len(gains)}",
        f"#define CONTROLLER_N_THESIS_GAINS {len(thesis)}",
        *(f"#define GAIN_{c_name(g)} {k}" for k, g in enumerate(gains)),
        "static const fmi2ValueReference CONTROLLER_GAIN_VRS[CONTROLLER_N_GAINS] = {"
        + ", ".join(f"VR_{c_name(g)}" for g in gains) + "};",
        "", "/* the `tuning` tables (controllers.tuned_values, TUNING_FOR_TARGET) */",
        f"#define CONTROLLER_N_TUNINGS {len(tunings)}",
        "static const char *const CONTROLLER_TUNINGS[CONTROLLER_N_TUNINGS] = {"
        + ", ".join(c_string(t) for t in tunings) + "};",
        "static const char CONTROLLER_TUNINGS_TEXT[] = "
        + c_string(", ".join(TARGETS) + (" or design" if strategy == "linear" else "")) + ";",
        "static const double CONTROLLER_TUNING_GAINS[CONTROLLER_N_TUNINGS]"
        "[CONTROLLER_N_THESIS_GAINS] = {" + ", ".join(c_array(row) for row in table) + "};",
    ]
    if strategy == "linear":
        model = make_controller(axis, "linear", params=params)
        zero = params.value("linear.zero_time_constant") if \
            "linear.zero_time_constant" in params else 0.0
        poles = list(params.value("linear.pole_time_constants")) if \
            "linear.pole_time_constants" in params else []
        assert model.continuous[1] == _den_of(poles), "lead-lag structure changed"
        lines += ["", "/* (4.5): the lead-lag's time constants (s) */",
                  f"#define CONTROLLER_ZERO_TIME_CONSTANT {c_double(zero)}",
                  f"#define CONTROLLER_POLE_TIME_CONSTANTS_N {len(poles)}",
                  "static const double CONTROLLER_POLE_TIME_CONSTANTS[] = "
                  f"{c_array(poles or [0.0])};"]
    lines += ["", parameter_header(params, "CTRL")]
    return "\n".join(lines)


def _den_of(poles: list[float]) -> list[float]:
    from controllers.laws import lead_lag_continuous

    return lead_lag_continuous(1.0, 0.0, poles)[1]


def _plant_config(entry: Entry) -> str:
    """The plant's axis and kind, and the table of its model parameters: value reference,
    parameter-file key, whether its built-in parameters (the thesis ones, or the baked
    calibrated file's: :func:`_plant_base`) have it, and the effect it belongs to
    (the order of models/effects.py EFFECTS; -1: none), for fmus/c/models/plant_fmu.c."""
    from fmus.c_plant_params import AXIS_CODES, FIELDS, KIND_CODES
    from models.effects import EFFECTS

    axis, kind = entry.attributes["AXIS"], entry.attributes["KIND"]
    base = _plant_base(entry)
    names = entry.attributes["MODEL_PARAMETERS"]
    fields = {f.key for f in FIELDS}
    missing = [n for n in names if n not in fields]
    if missing:
        raise CBuildError(f"{entry.name}: the C plants have no parameter {', '.join(missing)} "
                          "(models/compiled.py FIELDS)")
    effects = list(EFFECTS)

    def effect_of(name: str) -> int:
        return effects.index(name.split(".")[1]) if name.startswith("effects.") else -1

    table = ", ".join(f"{{VR_{c_name(n)}, {c_string(n)}, {int(n in base)}, {effect_of(n)}}}"
                      for n in names) or '{0, "", 1, -1}'
    return "\n".join([
        f"#define PLANT_FMU_AXIS {AXIS_CODES[axis]} /* {axis}: PLANT_AXIS_* of plant.h */",
        f"#define PLANT_FMU_KIND {KIND_CODES[kind]} /* {kind}: PLANT_LINEAR, ... of plant.h */",
        f"#define PLANT_N_EFFECTS {len(effects)} /* models/effects.py EFFECTS */",
        "", "/* the model parameters (fmus/catalog.py plant_entry MODEL_PARAMETERS) */",
        "typedef struct {",
        "    fmi2ValueReference vr;",
        "    const char *key;  /* parameter-file key */",
        "    int in_base;      /* the built-in (thesis) parameters have it */",
        "    int effect;       /* index of its effect (models/effects.py), -1: none */",
        "} PlantParameter;",
        f"#define PLANT_N_PARAMETERS {len(names)}",
        f"static const PlantParameter PLANT_PARAMETERS[{max(len(names), 1)}] = {{{table}}};",
        "",
        parameter_header(base, "PLANT")])


def _plant_sources(kind: str) -> tuple[str, ...]:
    from fmus.c_plant_params import SOURCES

    headers = tuple(sorted(str(p.relative_to(C_DIR)) for p in (C_DIR / "plants").glob("*.h")))
    return ("models/plant_fmu.c", *(f"plants/{s}" for s in SOURCES), *headers)


def _plant_base(entry: Entry) -> ParameterSet:
    """The plant's built-in parameters: the thesis parameters of its axis, or the
    calibrated file baked into it (fmus.catalog.calibrated_entry)."""
    from fmus.plant import base_parameter_set

    return base_parameter_set(entry.attributes["AXIS"], entry.attributes.get("BAKED_PARAMETERS"))


def _plant_generate(entry: Entry, directory: Path) -> None:
    """plant_params.c and plant_params_data.h, with the baked calibrated parameters if
    any."""
    from fmus.c_plant_params import generate

    baked = entry.attributes.get("BAKED_PARAMETERS")
    generate(directory, None if baked is None else _plant_base(entry))


PLANT_GENERATED = ("plant_params.c", "plant_params_data.h")


def c_model(entry: Entry) -> CModel | None:
    """The C implementation of the FMU ``entry`` declares (one of the catalog's or a
    calibrated plant); None for one without (GimbalHardware: the serial link to the rig,
    a Python FMU)."""
    if entry.name == "FlareSetpoint":
        return CModel(("models/flare_setpoint.c",), _setpoint_config)
    if entry.name == "VoltageSteps":
        return CModel(("models/voltage_steps.c",), _no_config)
    if "STRATEGY" in entry.attributes:
        return CModel(("models/controller.c",), _controller_config)
    if "KIND" in entry.attributes:
        return CModel(_plant_sources(entry.attributes["KIND"]), _plant_config,
                      PLANT_GENERATED, _plant_generate)
    return None


def c_models() -> dict[str, CModel]:
    """The C implementation of each FMU of the catalog that has one (:func:`c_model`)."""
    models = {name: c_model(e) for name, e in entries().items()}
    return {name: model for name, model in models.items() if model is not None}


# -- the model description -------------------------------------------------------------------

def model_description(e: Entry) -> Element:
    """The C FMU's model description: the pythonfmu FMU's (written by its slave class, as
    pythonfmu's builder does) with the C binary's generation tool, description, GUID,
    capabilities and source files."""
    import tempfile

    from fmus.base import OPTIONS
    from fmus.catalog import entry_slave_base

    name = e.name
    with tempfile.TemporaryDirectory(prefix="gimbal_c_md_") as tmp:
        instance = entry_slave_base(e)(instance_name="dummyInstance", resources=tmp)
        root = instance.to_xml({**OPTIONS, **e.spec.options, **e.options})
    description = root.get("description", "")
    if not description.endswith(RUNTIME):
        raise CBuildError(f"{name}: its description does not end with the runtime note")
    root.set("description", description[:-len(RUNTIME)] + C_RUNTIME)
    root.set("generationTool", GENERATION_TOOL)
    cosim = root.find("CoSimulation")
    cosim.set("canGetAndSetFMUstate", "true")
    cosim.set("canSerializeFMUstate", "true")
    files = SubElement(cosim, "SourceFiles")
    for source in source_names(e):
        if source.endswith(".c"):
            SubElement(files, "File", {"name": source})
    return root


def source_names(e: Entry) -> list[str]:
    """The file names in the C FMU's sources/ (flat)."""
    model = c_model(e)
    return [*LAYER, *(Path(s).name for s in model.sources), *model.generated,
            "model_config.h", f"{e.name}_vr.h",
            f"{e.name}_variables.c", *FMI_HEADERS]


def check_value_references(root: Element, spec: FmuSpec) -> None:
    """The model description's value references are the variables' indices (what the C
    table assumes)."""
    for index, (sv, var) in enumerate(zip(root.find("ModelVariables"), spec.variables,
                                          strict=True)):
        if sv.get("name") != var.name or int(sv.get("valueReference")) != index:
            raise CBuildError(f"{spec.name}: variable {index} is {sv.get('name')} with value "
                              f"reference {sv.get('valueReference')}, expected {var.name} "
                              f"with {index}")


def _xml_text(root: Element) -> str:
    indent(root, "\t")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="unicode") \
        + "\n"


def _guid(root: Element) -> str:
    """A GUID from the model description without its date and GUID: the same interface and
    sources give the same GUID."""
    saved = {a: root.get(a) for a in ("guid", "generationDateAndTime")}
    for a in saved:
        root.set(a, "")
    text = tostring(root, encoding="unicode")
    for a, value in saved.items():
        root.set(a, value or "")
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, text)) + "}"


# -- building ------------------------------------------------------------------------------

def fmi_header_dir() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def gcc() -> str:
    path = shutil.which("gcc")
    if path is None:
        raise CBuildError("gcc not found on PATH: it compiles the C FMUs' linux64 binaries "
                          "(install gcc, or build only the pythonfmu FMUs: --kind python)")
    return path


def write_sources(e: Entry, directory: Path) -> str:
    """Write the sources/ of the C FMU ``e`` declares into ``directory``; returns the model
    description text."""
    name = e.name
    model = c_model(e)
    root = model_description(e)
    check_value_references(root, e.spec)
    guid = _guid(root)
    root.set("guid", guid)
    directory.mkdir(parents=True, exist_ok=True)
    for source in LAYER:
        shutil.copyfile(C_DIR / source, directory / source)
    for source in model.sources:
        shutil.copyfile(C_DIR / source, directory / Path(source).name)
    for header in FMI_HEADERS:
        shutil.copyfile(fmi_header_dir() / header, directory / header)
    if model.generate is not None:
        model.generate(e, directory)
    (directory / f"{name}_vr.h").write_text(vr_header(e.spec), encoding="utf-8")
    (directory / "model_config.h").write_text(model_config(e, model), encoding="utf-8")
    (directory / f"{name}_variables.c").write_text(variables_source(e.spec, guid),
                                                   encoding="utf-8")
    return _xml_text(root)


def compile_binary(sources: Path, library: Path, warnings: bool = True) -> None:
    """gcc the C files of ``sources`` into the shared library ``library``."""
    c_files = sorted(str(p) for p in sources.glob("*.c"))
    command = [gcc(), *CFLAGS, *(WARNINGS if warnings else ()), f"-I{sources}", *c_files,
               "-o", str(library), "-lm"]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise CBuildError(f"gcc failed on {sources}:\n{result.stderr}")


def build_c_fmu(name: str, out: Path, workdir: Path) -> Path:
    """Generate, compile and zip the C FMU ``name`` of the catalog into ``out/<name>.fmu``."""
    return build_entry(entries()[name], out, workdir)


def build_entry(e: Entry, out: Path, workdir: Path) -> Path:
    """Generate, compile and zip the C FMU ``e`` declares (one of the catalog's or a
    calibrated plant, fmus.catalog.calibrated_entry) into ``out/<name>.fmu``.

    Parameters
    ----------
    e : Entry
        The FMU's declaration.
    out : Path
        Where the FMU goes (made if missing).
    workdir : Path
        Scratch directory for its sources and binary.

    Returns
    -------
    Path
        The FMU.
    """
    name = e.name
    model = c_model(e)
    if model is None:
        raise CBuildError(f"{name} has no C implementation")
    missing = model.missing()
    if missing:
        raise CBuildError(f"{name}: no C sources {', '.join(missing)} under "
                          f"{C_DIR.relative_to(ROOT)}")
    sources = workdir / name / "sources"
    xml = write_sources(e, sources)
    library = workdir / name / f"{name}.so"
    compile_binary(sources, library)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.fmu"
    partial = path.with_suffix(".tmp")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as fmu:
        fmu.writestr("modelDescription.xml", xml)
        fmu.write(library, f"binaries/linux64/{name}.so")
        for source in sorted(sources.iterdir()):
            fmu.write(source, f"sources/{source.name}")
    partial.replace(path)
    return path


def with_c_sources(names: list[str]) -> tuple[list[str], list[str]]:
    """``names`` split into those whose C sources exist and those without (no C model or
    its files not written yet)."""
    models = c_models()
    ready = [n for n in names if n in models and not models[n].missing()]
    return ready, [n for n in names if n not in ready]


def c_digest(python_digest: str) -> str:
    """Hash of everything the C FMUs are built from: the Python sources (the catalog, the
    parameter files), the C sources and headers, and the compiler's version."""
    h = hashlib.sha256(python_digest.encode())
    for path in sorted(C_DIR.rglob("*")):
        if path.suffix in (".c", ".h"):
            h.update(str(path.relative_to(ROOT)).encode())
            h.update(path.read_bytes())
    for header in FMI_HEADERS:
        h.update((fmi_header_dir() / header).read_bytes())
    version = subprocess.run([gcc(), "--version"], capture_output=True, text=True).stdout
    h.update(version.encode())
    return h.hexdigest()
