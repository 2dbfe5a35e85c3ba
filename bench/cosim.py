"""Co-simulation speed, measured in one run (ratios; the machine is shared and noisy):

1. flare_final_mil.toml through the standalone C FMUs (build/fmus-c, the demo on C FMUs),
2. flare_final_mil.toml through the pythonfmu FMUs (build/fmus, the demo),
3. the same wiring of trivial pass-through C FMUs (the project's FMI layer
   fmus/c/fmi2_layer.c with the model bench/c/pass_through.c): the ceiling of the project's
   master, five FMUs with the demo's interfaces, connections and recorded values;
4. the same wiring of trivial pass-through pythonfmu FMUs (the floor set by fmpy and
   pythonfmu), and the demo on pythonfmu FMUs with its two plants replaced by pass-through
   pythonfmu FMUs with the plants' interface (what the demo would reach with plants that
   cost nothing: the share of the floor the set point and the controllers leave),
5. the same closed loops simulated directly in Python (no FMI),
6. the demo exported as SSP (cosim/ssp_export.py) on the C FMUs in Ecos (ecospy) and in
   libcosim (libcosimpy): only their stepping is timed (loading and initialisation are not),
   with no recording;
7. the C plants' own step: fmi2SetReal, fmi2DoStep and fmi2GetReal of the inner and the
   outer non-linear C plant in a loop of raw ctypes calls, and the same of the pass-through
   plant, for what the FMUs themselves cost; and each component's step in the master.

    .venv/bin/python bench/cosim.py [--repeats 7] [--cpus 1]

Each figure is the best of 3 x --repeats runs of the simulation loop (instantiation and
loading excluded), the variants interleaved run by run so that a change of machine load
hits all alike; the ratio to the ceiling is also given as the median over the rounds of
one demo run and one ceiling run one after the other. The pythonfmu demo's ratio to its
floor is also given in CPU time (the loop's thread CPU time), which a loaded machine
disturbs less than wall time.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.closed_loop import simulate_closed_loop  # noqa: E402
from analysis.results import thesis_setpoint  # noqa: E402
from controllers import make_controller  # noqa: E402
from cosim.master import run  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from models import make_plant  # noqa: E402

FLARE = ROOT / "scenarios" / "flare_final_mil.toml"
C_FMU_DIR = ROOT / "build" / "fmus-c"
PASS_THROUGH_C = Path(__file__).resolve().parent / "c" / "pass_through.c"

# Plain pythonfmu FMUs: two inputs copied to four outputs. "Stateful" declares that its
# outputs do not depend on its inputs at the same instant (as the plants and the set point
# do), "Feedthrough" leaves the dependencies out (as pythonfmu does; treated as direct
# feedthrough, like the controllers).
PASS_THROUGH = '''
from xml.etree.ElementTree import SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial


class {name}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.a = self.b = 0.0
        self.x = self.y = self.z = self.w = 0.0
        for n in ("a", "b"):
            self.register_variable(Real(n, causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous))
        for n in ("x", "y", "z", "w"):
            self.register_variable(Real(n, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.exact))

    def do_step(self, t, h):
        self.x, self.y, self.z, self.w = self.a, self.b, self.a, self.b
        return True

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        if {stateful}:
            for unknown in root.find("ModelStructure").find("Outputs"):
                unknown.set("dependencies", "")
        return root
'''

FLOOR_SCENARIO = '''
[scenario]
name = "floor"
stop_time = 2.5
step = 0.01
connections = [
    "setpoint.x -> inner_controller.a", "inner_plant.x -> inner_controller.b",
    "inner_controller.x -> inner_plant.a",
    "setpoint.y -> outer_controller.a", "outer_plant.x -> outer_controller.b",
    "outer_controller.x -> outer_plant.a",
]
record = ["setpoint.x", "inner_plant.x", "inner_plant.y", "inner_plant.z", "inner_controller.x",
          "setpoint.y", "outer_plant.x", "outer_plant.y", "outer_plant.z", "outer_controller.x"]

[components.setpoint]
fmu = "Stateful.fmu"
start = {{ a = 4.805, b = 2.08 }}
[components.inner_controller]
fmu = "Feedthrough.fmu"
[components.outer_controller]
fmu = "Feedthrough.fmu"
[components.inner_plant]
fmu = "Stateful.fmu"
start = {{ b = 0.0 }}
[components.outer_plant]
fmu = "Stateful.fmu"
start = {{ b = 0.0 }}
'''


# A pass-through pythonfmu FMU with the plants' interface (voltage in; position, rate,
# current, applied voltage out; initial_position): the demo's plants at the floor's cost
PASS_PLANT = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial


class PassPlantPython(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.voltage = self.initial_position = 0.0
        self.position = self.rate = self.current = self.applied_voltage = 0.0
        self.register_variable(Real("voltage", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("initial_position", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        for n in ("position", "rate", "current", "applied_voltage"):
            self.register_variable(Real(n, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.exact))

    def exit_initialization_mode(self):
        self.position = self.initial_position

    def do_step(self, t, h):
        self.rate, self.current, self.applied_voltage = 0.0, self.voltage, self.voltage
        return True

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        for unknown in root.find("ModelStructure").find("Outputs"):
            unknown.set("dependencies", "")
        return root
'''


def plants_at_floor(folder: Path, demo) -> Path:
    """The demo's scenario with its two plants replaced by :data:`PASS_PLANT` FMUs built
    into ``folder``; returns the scenario file."""
    from pythonfmu.builder import FmuBuilder

    script = folder / "PassPlantPython.py"
    script.write_text(PASS_PLANT)
    FmuBuilder.build_FMU(script, dest=folder, needsExecutionTool=False)
    text = FLARE.read_text()
    for plant in ("InnerNonlinearPlant", "OuterNonlinearPlant"):
        text = text.replace(f'fmu = "{plant}"', f'fmu = "{folder / "PassPlantPython.fmu"}"')
    text = text.replace('tuning_file = "../', f'tuning_file = "{ROOT}/')
    path = folder / "plants_at_floor.toml"
    path.write_text(text)
    return path


def build_floor(folder: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    for name, stateful in (("Stateful", True), ("Feedthrough", False)):
        script = folder / f"{name}.py"
        script.write_text(PASS_THROUGH.format(name=name, stateful=stateful))
        FmuBuilder.build_FMU(script, dest=folder, needsExecutionTool=False)
    path = folder / "floor.toml"
    path.write_text(FLOOR_SCENARIO.format())
    return path


# -- the ceiling: pass-through C FMUs with the demo's interfaces --------------------------

#: the component of the demo -> the pass-through FMU standing in for it
PASS_THROUGH_FOR = {"setpoint": "PassSetpoint", "inner_controller": "PassController",
                    "outer_controller": "PassController", "inner_plant": "PassPlant",
                    "outer_plant": "PassPlant"}


def pass_through_shapes(demo) -> list[tuple[str, list[tuple[str, str, float]], bool]]:
    """(FMU name, its Real variables as (name, causality, start), sampled) of each
    pass-through FMU: the variables that the demo's connections and record use on the
    components it stands in for, with the causality and start of the demo's own FMUs, so
    that the demo's connections and record apply unchanged. A sampled one (the controllers:
    discrete outputs) steps first and holds its output over the step."""
    used: dict[str, set[str]] = {name: set() for name in demo.components}
    for c in demo.connections:
        used[c.source].add(c.output)
        used[c.target].add(c.input)
    for component, variable in demo.record:
        used[component].add(variable)
    variables: dict[str, dict[str, tuple[str, float]]] = {}  # FMU -> name -> (causality, start)
    sampled: set[str] = set()
    for component, names in used.items():
        info = demo.components[component].variables
        fmu = PASS_THROUGH_FOR[component]
        for name in sorted(names):
            v = info[name]
            variables.setdefault(fmu, {}).setdefault(name, (v.causality, float(v.start or 0.0)))
            if v.causality == "output" and v.variability == "discrete":
                sampled.add(fmu)
    return [(fmu, [(n, c, start) for n, (c, start) in shapes.items()], fmu in sampled)
            for fmu, shapes in variables.items()]


def _variability(causality: str, sampled: bool) -> str:
    if causality == "parameter":
        return "tunable"
    return "discrete" if sampled and causality == "output" else "continuous"


def _pass_through_xml(name: str, variables, sampled: bool, guid: str, step: float) -> str:
    rows, outputs = [], []
    for vr, (var, causality, start) in enumerate(variables):
        variability = _variability(causality, sampled)
        initial = ' initial="exact"' if causality == "output" else ""
        rows.append(f'    <ScalarVariable name={quoteattr(var)} valueReference="{vr}" '
                    f'causality="{causality}" variability="{variability}"{initial}>'
                    f'<Real start="{start!r}"/></ScalarVariable>')
        if causality == "output":
            outputs.append(vr + 1)
    # a sampled component (discrete outputs, a fixed step) steps first, as the demo's
    # controllers do (cosim/fmu_files.read_variables); the others' outputs depend on no input
    deps = "" if sampled else ' dependencies=""'
    unknowns = "\n".join(f'      <Unknown index="{i}"{deps}/>' for i in outputs)
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{guid}" '
        'generationTool="bench/cosim.py" variableNamingConvention="structured">',
        f'  <CoSimulation modelIdentifier="{name}" needsExecutionTool="false" '
        f'canHandleVariableCommunicationStepSize="{"false" if sampled else "true"}" '
        'canNotUseMemoryManagementFunctions="true"/>',
        f'  <DefaultExperiment startTime="0.0" stopTime="2.5" stepSize="{step!r}"/>',
        "  <ModelVariables>", *rows, "  </ModelVariables>",
        "  <ModelStructure>", "    <Outputs>", unknowns, "    </Outputs>",
        "  </ModelStructure>", "</fmiModelDescription>", ""])


def _pass_through_table(name: str, variables, guid: str, fixed_step: float) -> str:
    rows = "\n".join(f'    {{"{var}", TYPE_REAL, CAUSALITY_{causality.upper()}, '
                     f'VARIABILITY_{_variability(causality, False).upper()}, '
                     f'{float(start)!r}, NULL}},' for var, causality, start in variables)
    return "\n".join([
        "#include <stddef.h>", '#include "model.h"',
        f'const char MODEL_IDENTIFIER[] = "{name}";',
        f'const char MODEL_GUID[] = "{guid}";',
        f"const double MODEL_FIXED_STEP = {fixed_step!r};",
        f"const size_t MODEL_N_VARIABLES = {len(variables)};",
        "const Variable MODEL_VARIABLES[] = {", rows, "};", ""])


def build_pass_through_c(folder: Path, demo) -> Path:
    """The pass-through C FMUs of ``demo``'s shapes (:func:`pass_through_shapes`) in
    ``folder``: the project's FMI layer (fmus/c/fmi2_layer.c, model.h) with
    bench/c/pass_through.c, compiled with the C FMUs' gcc line (fmus/c_build.py
    compile_binary); returns ``folder``."""
    from fmus.c_build import C_DIR, FMI_HEADERS, LAYER, compile_binary, fmi_header_dir

    step = demo.step

    for name, variables, sampled in pass_through_shapes(demo):
        sources = folder / name / "sources"
        sources.mkdir(parents=True)
        for source in LAYER:
            shutil.copyfile(C_DIR / source, sources / source)
        for header in FMI_HEADERS:
            shutil.copyfile(fmi_header_dir() / header, sources / header)
        shutil.copyfile(PASS_THROUGH_C, sources / PASS_THROUGH_C.name)
        guid = "{" + str(uuid.uuid4()) + "}"
        (sources / f"{name}_variables.c").write_text(
            _pass_through_table(name, variables, guid, step if sampled else 0.0))
        library = folder / name / f"{name}.so"
        compile_binary(sources, library)
        with zipfile.ZipFile(folder / f"{name}.fmu", "w") as fmu:
            fmu.writestr("modelDescription.xml",
                         _pass_through_xml(name, variables, sampled, guid, step))
            fmu.write(library, f"binaries/linux64/{name}.so")
    return folder


def ceiling_scenario(folder: Path, demo) -> Path:
    """The demo's wiring (connections, record, step, stop time) on the pass-through C FMUs
    of ``folder``; returns the scenario file."""
    def strings(items):
        return "[" + ", ".join(f'"{item}"' for item in items) + "]"

    lines = ["[scenario]", 'name = "ceiling"', f"start_time = {demo.start_time!r}",
             f"stop_time = {demo.stop_time!r}", f"step = {demo.step!r}",
             f"connections = {strings(str(c) for c in demo.connections)}",
             f"record = {strings(f'{c}.{v}' for c, v in demo.record)}"]
    for name in demo.components:
        lines += ["", f"[components.{name}]", f'fmu = "{PASS_THROUGH_FOR[name]}.fmu"']
    path = folder / "ceiling.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


# -- the demo on the C FMUs, its SSP in Ecos and libcosim -------------------------------

def load_c_demo():
    """flare_final_mil.toml with the FMUs of build/fmus-c (``$GIMBAL_FMU_DIR``; the loader
    hands the C controllers their tuning files' gains as parameters)."""
    from cosim.fmu_files import FMU_DIR_ENV

    saved = os.environ.get(FMU_DIR_ENV)
    os.environ[FMU_DIR_ENV] = str(C_FMU_DIR)
    try:
        scenario = load_scenario(FLARE)
    finally:
        if saved is None:
            del os.environ[FMU_DIR_ENV]
        else:
            os.environ[FMU_DIR_ENV] = saved
    for comp in scenario.components.values():
        if C_FMU_DIR.resolve() not in Path(comp.fmu).resolve().parents:
            raise SystemExit(f"{comp.name}: {comp.fmu} is not a C FMU (build them: "
                             "python build.py --kind c)")
    return scenario


def ecos_rtf(ssp: Path, scenario) -> float:
    """Ecos on ``ssp``: only ``step`` over the whole run is timed."""
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.lib import EcosLib

    from cosim.ssp_export import parameter_set_name

    EcosLib.set_log_level("err")
    with EcosSimulation(ssp_path=str(ssp), step_size=scenario.step) as sim:
        if not sim.init(parameter_set=parameter_set_name(scenario)):
            raise SystemExit("Ecos: init failed")
        t0 = time.perf_counter()
        sim.step(scenario.steps)
        wall = time.perf_counter() - t0
        sim.terminate()
    return scenario.steps * scenario.step / wall


def libcosim_rtf(ssp: Path, scenario) -> float:
    """libcosim on ``ssp`` (its default parameter set, the one SSP export writes): the
    first step initialises the FMUs and is not timed; the other steps are."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), round(scenario.step * 1e9))
    if not ex.step(1):
        raise SystemExit("libcosim: the first step failed")
    t0 = time.perf_counter()
    ok = ex.step(scenario.steps - 1)
    wall = time.perf_counter() - t0
    if not ok:
        raise SystemExit("libcosim: a step failed")
    return (scenario.steps - 1) * scenario.step / wall


def raw_step_us(scenario, name: str, voltages) -> tuple[float, float]:
    """Microseconds per step of component ``name`` (a plant) in a loop of raw ctypes calls:
    fmi2SetReal of its voltage, fmi2DoStep, fmi2GetReal of position, rate and current (what
    the FMU costs without any master); then fmi2DoStep alone, as many steps again with the
    last voltage."""
    from ctypes import c_double, c_uint

    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    comp = scenario.components[name]
    with tempfile.TemporaryDirectory() as tmp:
        fmu = FMU2Slave(guid=comp.guid, unzipDirectory=extract(str(comp.fmu), tmp),
                        modelIdentifier=comp.model_identifier, instanceName=name)
        fmu.instantiate()
        fmu.setupExperiment(startTime=scenario.start_time)
        fmu.enterInitializationMode()
        for var, value in comp.parameters.items():
            fmu.setReal([comp.variables[var].value_reference], [value])
        fmu.exitInitializationMode()
        in_vr = (c_uint * 1)(comp.variables["voltage"].value_reference)
        out_vr = (c_uint * 3)(*(comp.variables[v].value_reference
                                for v in ("position", "rate", "current")))
        in_val, out_val = (c_double * 1)(), (c_double * 3)()
        set_real, do_step, get_real = (fmu.dll.fmi2SetReal, fmu.dll.fmi2DoStep,
                                       fmu.dll.fmi2GetReal)
        c, h = fmu.component, scenario.step
        t0 = time.perf_counter()
        for n, u in enumerate(voltages):
            in_val[0] = u
            set_real(c, in_vr, 1, in_val)
            if do_step(c, scenario.time(n), h, 1) > 1:
                raise SystemExit(f"{name}: step {n} failed")
            get_real(c, out_vr, 3, out_val)
        wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        for n in range(len(voltages), 2 * len(voltages)):
            if do_step(c, scenario.time(n), h, 1) > 1:
                raise SystemExit(f"{name}: step {n} failed")
        wall_step = time.perf_counter() - t0
        fmu.terminate()
        fmu.freeInstance()
    return wall / len(voltages) * 1e6, wall_step / len(voltages) * 1e6


#: the rows of the table: label, variant, note
TABLE = (
    ("demo (flare_final_mil) on 5 C FMUs, project master", "demo_c", ""),
    ("demo on 5 pythonfmu FMUs, project master", "demo_py", ""),
    ("5 pass-through C FMUs, same wiring, project master", "ceiling",
     "  (the ceiling of the project's master)"),
    ("5 pass-through pythonfmu FMUs, same wiring", "floor", "  (the fmpy/pythonfmu floor)"),
    ("demo on pythonfmu FMUs, its plants pass-through pythonfmu FMUs", "plants_at_floor",
     "  (no plant cost)"),
    ("direct Python simulation (no FMI)", "direct", ""),
    ("demo SSP on C FMUs in Ecos (stepping only)", "ecos", ""),
    ("demo SSP on C FMUs in libcosim (stepping only)", "libcosim", ""),
    ("5 pass-through C FMUs' SSP in Ecos (stepping only)", "ecos_ceiling", ""),
    ("5 pass-through C FMUs' SSP in libcosim (stepping only)", "libcosim_ceiling", ""),
)


#: the CPU real-time factors of the runs of :func:`rtf_of`, by scenario (id; the least CPU
#: time is what a loaded machine leaves of a run: time the process waited is not in it)
CPU_RTF: dict[int, float] = {}


def rtf_of(scenario) -> float:
    """Real-time factor of one run of the project's master (its loop's wall time); the
    run's real-time factor in this thread's CPU time, from the progress call after its
    first step to the one after its last, goes into :data:`CPU_RTF`."""
    marks = []
    result = run(scenario, progress=lambda n, steps, wall: marks.append(time.thread_time()),
                 progress_every=scenario.steps)
    if not result.completed:
        raise SystemExit(f"{scenario.name}: {result.error}")
    cpu = (scenario.steps - 1) * scenario.step / (marks[-1] - marks[0])
    CPU_RTF[id(scenario)] = max(CPU_RTF.get(id(scenario), 0.0), cpu)
    return result.real_time_factor


def direct_rtf() -> float:
    t0 = time.perf_counter()
    for axis in ("inner", "outer"):
        simulate_closed_loop(make_plant(axis, "nonlinear"),
                             make_controller(axis, "final", "gimbal"),
                             thesis_setpoint(axis), 2.5)
    return 2.5 / (time.perf_counter() - t0)


def step_medians(scenario) -> dict[str, float]:
    """Median time (s) of each component's step (fmi2SetReal, fmi2DoStep, fmi2GetReal) in
    one run of the project's master with every component timed."""
    result = run(scenario, timed=tuple(scenario.components))
    return {n: s["median_s"] for n, s in result.timing["component_step_time"].items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--cpus", type=lambda text: {int(c) for c in text.split(",")},
                        metavar="LIST", help="run pinned to these CPUs (e.g. 1): Ecos steps "
                        "its FMUs in a TBB parallel_for over the CPUs it may use, whose "
                        "hand-offs cost more than five small FMUs' steps; pinned to one CPU "
                        "it steps them in turn (the master is single-threaded either way)")
    args = parser.parse_args()
    if args.cpus:  # before ecospy loads TBB, which reads the affinity mask once
        os.sched_setaffinity(0, args.cpus)
        print(f"pinned to CPU(s) {sorted(os.sched_getaffinity(0))}")
    rounds = 3 * args.repeats
    from cosim.ssp_export import export_ssp

    demo = load_scenario(FLARE)
    demo_c = load_c_demo()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "py").mkdir()
        floor = load_scenario(build_floor(tmp / "py"))
        (tmp / "pass_plant").mkdir()
        at_floor = load_scenario(plants_at_floor(tmp / "pass_plant", demo))
        ceiling = load_scenario(ceiling_scenario(
            build_pass_through_c(tmp / "c", demo), demo))
        ssp = export_ssp(demo_c, tmp / "ssp").path
        ceiling_ssp = export_ssp(ceiling, tmp / "ssp").path
        check = run(demo_c)
        if not check.completed:
            raise SystemExit(f"the demo on C FMUs: {check.error}")
        variants = {
            "demo_c": lambda: rtf_of(demo_c),
            "ceiling": lambda: rtf_of(ceiling),
            "demo_py": lambda: rtf_of(demo),
            "floor": lambda: rtf_of(floor),
            "plants_at_floor": lambda: rtf_of(at_floor),
            "direct": direct_rtf,
            "ecos": lambda: ecos_rtf(ssp, demo_c),
            "libcosim": lambda: libcosim_rtf(ssp, demo_c),
            "ecos_ceiling": lambda: ecos_rtf(ceiling_ssp, ceiling),
            "libcosim_ceiling": lambda: libcosim_rtf(ceiling_ssp, ceiling),
        }
        plants = {p: check.column(f"{p.replace('plant', 'controller')}.voltage")[:-1]
                  for p in ("inner_plant", "outer_plant")}
        # interleaved run by run so that a change of machine load hits all alike
        rtf = dict.fromkeys(variants, 0.0)
        paired = []  # demo on C FMUs / ceiling, of two runs one after the other
        plant_us = {(key, p): (float("inf"), float("inf")) for p in plants
                    for key in ("demo_c", "ceiling")}
        timed = {"demo_c": {}, "ceiling": {}}
        for _ in range(rounds):
            this = {key: function() for key, function in variants.items()}
            paired.append(this["demo_c"] / this["ceiling"])
            for key, value in this.items():
                rtf[key] = max(rtf[key], value)
            for plant, voltages in plants.items():
                for key, scenario in (("demo_c", demo_c), ("ceiling", ceiling)):
                    plant_us[key, plant] = tuple(map(min, plant_us[key, plant],
                                                     raw_step_us(scenario, plant, voltages)))
            for key, scenario in (("demo_c", demo_c), ("ceiling", ceiling)):
                for name, median in step_medians(scenario).items():
                    timed[key][name] = min(timed[key].get(name, float("inf")), median)
    ratio = rtf["demo_c"] / rtf["ceiling"]
    step_s = demo_c.step
    print(f"real-time factor (simulated s per wall s), best of {rounds} runs:")
    for label, key, note in TABLE:
        print(f"  {label:56s} {rtf[key]:9.1f}x{note}")
    print(f"demo on C FMUs / ceiling: {ratio:.2f} of the best-ofs, "
          f"{float(np.median(paired)):.2f} median of {rounds} paired runs "
          f"(goal >= 0.7: {'yes' if ratio >= 0.7 else 'NO'})")
    print(f"demo SSP in Ecos >= 2000x: {'yes' if rtf['ecos'] >= 2000 else 'NO'}")
    for host in ("ecos", "libcosim"):
        demo_us, ceiling_us = (step_s / rtf[key] * 1e6 for key in (host, f"{host}_ceiling"))
        print(f"one 10 ms step in {host}: {demo_us:.1f} us on the demo, {ceiling_us:.1f} us on "
              f"the pass-through FMUs ({demo_us - ceiling_us:.1f} us more)")
    ratio_py = rtf["demo_py"] / rtf["floor"]
    cpu = {key: CPU_RTF[id(scenario)] for key, scenario in
           (("demo_py", demo), ("floor", floor), ("plants_at_floor", at_floor))}
    cpu_py = cpu["demo_py"] / cpu["floor"]
    print(f"demo on pythonfmu FMUs / pass-through pythonfmu floor: {ratio_py:.2f} "
          f"(goal >= 0.6: {'yes' if ratio_py >= 0.6 else 'NO'}); with its plants "
          f"pass-through (no plant cost): {rtf['plants_at_floor'] / rtf['floor']:.2f}")
    print(f"  the same in CPU time (best of {rounds}: demo {cpu['demo_py']:.1f}x, floor "
          f"{cpu['floor']:.1f}x, plants pass-through {cpu['plants_at_floor']:.1f}x): "
          f"{cpu_py:.2f} (goal >= 0.6: {'yes' if cpu_py >= 0.6 else 'NO'}); with its plants "
          f"pass-through: {cpu['plants_at_floor'] / cpu['floor']:.2f}")
    print("the plants alone in a raw ctypes loop, per step: fmi2SetReal, fmi2DoStep, "
          "fmi2GetReal; fmi2DoStep alone:")
    for plant in ("inner_plant", "outer_plant"):
        (full, step), (pass_full, pass_step) = (plant_us[key, plant]
                                                for key in ("demo_c", "ceiling"))
        print(f"  {plant:12s} non-linear C plant {full:5.1f} us, {step:5.1f} us; "
              f"pass-through {pass_full:5.1f} us, {pass_step:5.1f} us")
    print("per component step in the project's master (fmi2SetReal, fmi2DoStep, fmi2GetReal;"
          f" the least of {rounds} runs' medians):")
    print(f"  {'':18s} {'C demo':>9s} {'ceiling':>9s}")
    for name in demo_c.components:
        demo_us, ceiling_us = (timed[key][name] * 1e6
                               for key in ("demo_c", "ceiling"))
        print(f"  {name:18s} {demo_us:6.1f} us {ceiling_us:6.1f} us")
    print(f"one 10 ms step at the ceiling: {step_s / rtf['ceiling'] * 1e6:.1f} us of master; "
          f"on the C demo: {step_s / rtf['demo_c'] * 1e6:.1f} us")


if __name__ == "__main__":
    main()
