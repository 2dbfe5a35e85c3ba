"""The catalog: every FMU of the set declared once. Names, variables, units, descriptions
and start values come from here and from the parameter files; build.py, the FMU classes,
the scenario loader's checks and docs/fmus.md all read them from this module."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

from controllers import STRATEGIES, load_controller_params, tuned_values
from controllers.laws import EXTENSION_DESCRIPTIONS
from controllers.tuning_file import GAIN_UNITS, OPTIONAL_GAINS
from fmus.base import DeclaredSlave
from fmus.controller import ControllerSlave
from fmus.excitation import StepTestSlave
from fmus.plant import PlantSlave, base_parameter_set
from fmus.setpoint import SetpointSlave
from fmus.variables import (
    DELAYED_HOST,
    FmuSpec,
    Variable,
    parameter,
    real_input,
    real_output,
)
from hardware import link_defaults
from hardware.approach import setting_fields
from hardware.device_clock import SAMPLE_DEVICE_TIME, SETPOINT_DEVICE_TIME
from hardware.link import COUNTERS, FAULT_OUTPUT, STATUS_OUTPUT, counter_output
from measures.accuracy import MEASURED_AT
from models import AXES, DEFAULT_MAX_STEP, PLANT_KINDS, make_plant
from models.drive import VOLTAGE_LIMIT
from models.effects import EFFECTS
from models.nonlinear import COULOMB_KEY
from models.params import load_builtin

#: the runtime requirement, in every model description's description (docs/fmu_hosts.md)
RUNTIME = ("Needs CPython 3.11 (shared libpython) with numpy and scipy in the host's process "
           "(pythonfmu 0.7; docs/fmu_hosts.md)")

KIND_TITLES = {"nonlinear": "Nonlinear", "simplified": "Simplified", "linear": "Linear"}
STRATEGY_TITLES = {"linear": "Linear", "gain_scheduling": "GainScheduling", "final": "Final"}
KIND_EQUATIONS = {
    ("inner", "nonlinear"): "(3.11)-(3.19), Fig. 3.6", ("inner", "simplified"): "(3.20)-(3.22)",
    ("inner", "linear"): "(3.23)", ("outer", "nonlinear"): "(3.11), (3.24)-(3.29), Fig. 3.17",
    ("outer", "simplified"): "(3.30)-(3.32)", ("outer", "linear"): "(3.33)",
}
STRATEGY_EQUATIONS = {
    ("inner", "linear"): "P control (4.2)", ("outer", "linear"): "lead-lag (4.5)",
    ("inner", "gain_scheduling"): "PD + inverse gain (4.8)-(4.11)",
    ("outer", "gain_scheduling"): "PD + inverse gain (4.12)-(4.15)",
    ("inner", "final"): "feed-forward + PD (4.16)-(4.20)",
    ("outer", "final"): "feed-forward + PD + inverse gain (4.21)-(4.25)",
}


@dataclass(frozen=True)
class Entry:
    """One FMU: its spec, the slave class that implements it, and build options that
    differ from build.py's defaults."""

    spec: FmuSpec
    base: type[DeclaredSlave]
    attributes: dict
    options: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.spec.name


def plant_name(axis: str, kind: str) -> str:
    return f"{axis.capitalize()}{KIND_TITLES[kind]}Plant"


def controller_name(axis: str, strategy: str) -> str:
    return f"{axis.capitalize()}{STRATEGY_TITLES[strategy]}Controller"


DRIVE_RANGE = (-VOLTAGE_LIMIT, VOLTAGE_LIMIT)  # V: the drive's clamp, a hard limit

PLANT_OUTPUTS = (
    real_output("position", "rad", "Gimbal position theta_m (encoder angle)"),
    real_output("rate", "rad/s", "Gimbal rate omega_m"),
    real_output("current", "A", "Armature current i_a (quasi-static (u_a - K w)/R where the "
                "model has no armature, see docs/models.md)"),
    real_output("applied_voltage", "V", "Voltage after the input filter and the dead zone, u_a",
                limits=DRIVE_RANGE),
)


@cache
def thesis_experiment() -> dict[str, float]:
    """Start and stop of the DefaultExperiment of the plants, controllers and set point: the
    thesis flare run (scenarios/flare_final_mil.toml), from 0 over the flare's duration."""
    return {"start_time": 0.0, "stop_time": load_builtin("flare").value("ejection.duration")}


def used_model_parameters(axis: str, kind: str, baked: str | None = None) -> list[str]:
    """Scalar parameters the model reads (building it once records them)."""
    params = base_parameter_set(axis, baked)
    make_plant(axis, kind, params)
    return [name for name in params if name in params.accessed
            and not isinstance(params[name].value, list)]


def optional_model_parameters(kind: str) -> list[Variable]:
    """Parameters a parameter file (gimbal calibrate's) may give the non-linear model beyond
    the thesis ones: the Coulomb friction of its ``load_torque = "coulomb"`` model and every
    effect (models/effects.py). Start 0: absent."""
    if kind != "nonlinear":
        return []
    out = [parameter(COULOMB_KEY, 0.0, "N.m", "Coulomb friction torque of a parameter file's "
                     "load_torque = \"coulomb\" model (0: not in this model; docs/models.md)")]
    for effect, spec in EFFECTS.items():
        for key, (unit, meaning) in spec.items():
            out.append(parameter(f"effects.{effect}.{key}", 0.0, unit,
                                 f"Effect {effect}: {meaning} (0: the effect is absent unless "
                                 "the parameter file has it; setting it adds the effect, "
                                 "models/effects.py)"))
    return out


def plant_entry(axis: str, kind: str, name: str | None = None, baked: str | None = None,
                note: str = "") -> Entry:
    """The plant FMU of ``axis``/``kind`` (optionally with baked calibrated parameters)."""
    params = base_parameter_set(axis, baked)
    model_parameters = used_model_parameters(axis, kind, baked)
    variables: list[Variable] = [
        real_input("voltage", "V", "Commanded input voltage u_i, clamped to +-24 V (Sect. 2.2)"),
        *PLANT_OUTPUTS,
        parameter("initial_position", params.value("travel.lower"), "rad",
                  "Position at rest at the start (default: the lower end of the travel, "
                  "where the thesis flare set point starts)"),
        parameter("max_step", DEFAULT_MAX_STEP, "s", "Largest internal integration step "
                  "(docs/performance.md)"),
        parameter("parameter_file", "", "", "Path of a parameter file (e.g. from gimbal "
                  "calibrate) to use instead of the built-in values; empty: built in"),
        parameter("encoder_counts", 0, "", "Quantise the position output like an encoder of "
                  "this many counts per revolution (0: exact); the virtual gimbal's is "
                  "sensors.encoder_counts"),
    ]
    for pname in model_parameters:
        p = params[pname]
        description = p.source + (" [reconstructed, see docs/models.md]" if p.reconstructed
                                  else "")
        variables.append(parameter(pname, p.value, p.unit, description))
    variables += [v for v in optional_model_parameters(kind)
                  if v.name not in model_parameters]
    model_parameters += [v.name for v in optional_model_parameters(kind)
                         if v.name not in model_parameters]
    title = f"{axis} gimbal, {kind} model {KIND_EQUATIONS[(axis, kind)]}"
    spec = FmuSpec(name or plant_name(axis, kind), f"Flare motion simulator: {title}{note}. "
                   f"{RUNTIME}", tuple(variables), feedthrough=False, **thesis_experiment())
    return Entry(spec, PlantSlave, {"AXIS": axis, "KIND": kind, "BAKED_PARAMETERS": baked,
                                    "MODEL_PARAMETERS": tuple(model_parameters)})


def controller_entry(axis: str, strategy: str) -> Entry:
    params = load_controller_params(axis)
    gains = tuned_values(axis, strategy, "nonlinear", params)
    tuning = {"linear": "linear.tuned_gain.nonlinear",
              "gain_scheduling": "gain_scheduling.nonlinear", "final": "final.nonlinear"}[strategy]
    variables = [
        real_input("setpoint", "rad", "Position set point theta_sp"),
        real_input("position", "rad", "Measured position theta_m"),
        real_output("voltage", "V", "Commanded voltage u_i, clamped to +-24 V: computed in "
                    "doStep from the inputs at the step's start and held over the step (no "
                    "direct feedthrough); in initialisation mode the first sample's command "
                    "for the inputs set there", discrete=True, limits=DRIVE_RANGE),
    ]
    variables.append(parameter(
        "tuning", "nonlinear", "", "Which thesis table the gains come from: linear, "
        "simplified, nonlinear or gimbal (the actual gimbal)" + (", or design (the design "
        "gain of (4.2)/(4.5))" if strategy == "linear" else "") + "; a gain parameter the "
        "host sets overrides it, even when set to its start value (see TUNING_FOR_TARGET for "
        "models the thesis did not tune this strategy on)"))
    variables.append(parameter(
        "tuning_file", "", "", "Path of a tuning file (tuning.toml from gimbal tune) for this "
        "gimbal and strategy: its gains replace those of `tuning`; a gain parameter the host "
        "sets still overrides it. Empty: none. A missing file, another gimbal's or another "
        "strategy's fails initialisation with the reason"))
    for gain, value in gains.items():
        key = tuning if strategy == "linear" else f"{tuning}.{gain}"
        variables.append(parameter(gain, value, GAIN_UNITS[gain],
                                   f"{params[key].source} (start value: tuned on the "
                                   "non-linear model)", tunable=True))
    extension = OPTIONAL_GAINS[strategy]
    if extension:
        # after the thesis's variables, so that their value references stay as they were
        variables.append(real_input(
            "setpoint_rate", "rad/s", "Rate of the set point d theta_sp/dt (the flare set "
            "point's inner_rate/outer_rate), read by the extension's feed-forward only; "
            "0 and unused with the thesis gains"))
        variables.append(real_input(
            "setpoint_acceleration", "rad/s2", "Acceleration of the set point d2 theta_sp/dt2 "
            "(the flare set point's inner_acceleration/outer_acceleration), read by the "
            "extension's acceleration feed-forward kA only, beside the steps of "
            "setpoint_rate; 0 (unconnected): the difference of setpoint_rate alone"))
        for gain in extension:
            variables.append(parameter(gain, 0.0, GAIN_UNITS[gain], EXTENSION_DESCRIPTIONS[gain]
                                       + " (an addition to the thesis, controllers.laws."
                                       "Extension; 0: the thesis structure)", tunable=True))
    variables.append(parameter(
        DELAYED_HOST, False, "", "The host applies each output a step after the doStep that "
        "computed it, and the output of initialisation (the first sample's command) over the "
        "first step: a Jacobi host (libcosim, Ecos, gimbal run --algorithm jacobi, which set "
        "it). true: the sample computed in initialisation is the first, and each doStep "
        "computes the next; false: the first doStep computes the first sample (the project "
        "master's Gauss-Seidel order, the rig)"))
    period = params.value("sample.period")
    spec = FmuSpec(controller_name(axis, strategy),
                   f"Flare motion simulator: {axis} gimbal {STRATEGY_EQUATIONS[(axis, strategy)]}"
                   f", sampled at {period * 1e3:g} ms (Tustin). {RUNTIME}",
                   tuple(variables), feedthrough=False, fixed_step=period, **thesis_experiment())
    return Entry(spec, ControllerSlave, {"AXIS": axis, "STRATEGY": strategy,
                                         "GAINS": (*gains, *extension)})


def setpoint_entry() -> Entry:
    flare = load_builtin("flare")
    ej = flare.section("ejection")
    travel = {a: (load_builtin(a).value("travel.lower"), load_builtin(a).value("travel.upper"))
              for a in AXES}
    variables = (
        real_output("inner", "rad", "Inner gimbal set point (2.9), clipped to the travel "
                    "and its soft limit",
                    limits=travel["inner"]),
        real_output("outer", "rad", "Outer gimbal set point (2.10), clipped to the travel "
                    "and its soft limit",
                    limits=travel["outer"]),
        real_output("inner_rate", "rad/s", "Rate of the inner set point lead ahead: the exact "
                    "derivative of (2.9), 0 where it holds (for the final controller's "
                    "feed-forward)"),
        real_output("outer_rate", "rad/s", "Rate of the outer set point lead ahead: the exact "
                    "derivative of (2.10), 0 where it holds (for the final controller's "
                    "feed-forward)"),
        real_output("inner_acceleration", "rad/s2", "Acceleration of the inner set point lead "
                    "ahead: the second derivative of (2.9), 0 where it holds (for the final "
                    "controller's feed-forward)"),
        real_output("outer_acceleration", "rad/s2", "Acceleration of the outer set point lead "
                    "ahead: the second derivative of (2.10), 0 where it holds (for the final "
                    "controller's feed-forward)"),
        parameter("physical", False, "", "false: the thesis polynomials (2.9)/(2.10); true: "
                  "simulate the flare (2.1)-(2.6) for the ejection below and fit them"),
        parameter("height", ej["height"], "m", flare["ejection.height"].source),
        parameter("angle", ej["angle"], "deg", flare["ejection.angle"].source),
        parameter("speed", ej["speed"], "m/s", flare["ejection.speed"].source),
        parameter("duration", ej["duration"], "s", "Flare duration; the set point holds after it "
                  "(" + flare["ejection.duration"].source + ")"),
        parameter("drag", True, "", "Air drag (2.2) in the physical flare model"),
        parameter("lead", 0.0, "s", "Preview: the rates and accelerations are those of the set "
                  "points this long ahead, where the voltage computed from them will act (the "
                  "final controller's feed-forward along the path ahead, an addition to the "
                  "thesis: docs/tuning.md); the set points themselves are those of now. 0: "
                  "no preview"),
    )
    spec = FmuSpec("FlareSetpoint", "Flare motion simulator: flare set points of both gimbals "
                   f"(Ch. 2). {RUNTIME}", variables, feedthrough=False, **thesis_experiment())
    return Entry(spec, SetpointSlave, {})


STEP_TEST = {"amplitude": 0.3, "on_time": 0.25, "off_time": 0.5, "delay": 0.1, "cycles": 1,
             "alternate": True}  # the thesis step test (scenarios/step_test_*.toml)


def step_test_entry() -> Entry:
    st = STEP_TEST
    steps_per_cycle = 2 if st["alternate"] else 1
    stop = st["delay"] + st["cycles"] * steps_per_cycle * (st["on_time"] + st["off_time"])
    variables = (
        real_output("voltage", "V", "Step-test voltage: +amplitude, 0, -amplitude, 0 per cycle "
                    "(the thesis step tests, Sect. 3.3, Figs 3.7, 3.18)", discrete=True),
        parameter("amplitude", st["amplitude"], "V", "Step voltage"),
        parameter("on_time", st["on_time"], "s", "Duration of each step"),
        parameter("off_time", st["off_time"], "s", "Pause after each step (the voltage removed)"),
        parameter("delay", st["delay"], "s", "Rest before the first step"),
        parameter("cycles", st["cycles"], "", "Number of step cycles"),
        parameter("alternate", st["alternate"], "", "Follow each step by the opposite one"),
    )
    spec = FmuSpec("VoltageSteps", "Flare motion simulator: voltage step tests for "
                   f"identification (Sect. 3.3). {RUNTIME}", variables, feedthrough=False,
                   start_time=0.0, stop_time=round(stop, 9))
    return Entry(spec, StepTestSlave, {})


def hardware_entry() -> Entry:
    """GimbalHardware: the two plants replaced by the serial link to the gimbals."""
    from fmus.hardware import CHANNELS, LINK_DROPOUT, HardwareSlave

    variables: list[Variable] = []
    for channel in CHANNELS:
        variables.append(real_input(f"{channel}.voltage", "V", f"Commanded voltage of the "
                                    f"{channel} gimbal, as the plant FMU's 'voltage'"))
    for channel in CHANNELS:
        for out in PLANT_OUTPUTS:
            variables.append(real_output(f"{channel}.{out.name}", out.unit,
                                         f"{channel} gimbal: {out.description} (measured: "
                                         "encoder counts, current sensor counts, alpha-beta "
                                         "rate)"))
    variables.append(real_output("round_trip", "s", "Time from sending this step's SETPOINT "
                                 "to its TELEMETRY (the link's round trip)", discrete=True))
    variables.append(real_output(MEASURED_AT, "s", "Simulated time at which the gimbals' "
                                 "state in these outputs was measured: in real time the "
                                 "middle of the exchange that brought it (the SAMPLE, "
                                 "sample_lead before the step's end, or else the SETPOINT), "
                                 "against a lockstep device the step's end; NaN before the "
                                 "first step. The errors of a run compare the position with "
                                 "the set point at this time (measures/accuracy.py)",
                                 discrete=True))
    variables.append(real_output(SETPOINT_DEVICE_TIME, "s", "When this step's SETPOINT "
                                 "arrived, on the device's clock (its TELEMETRY's device "
                                 "time), in seconds since the first step's SETPOINT arrived; "
                                 "NaN before the first step", discrete=True))
    variables.append(real_output(SAMPLE_DEVICE_TIME, "s", "When the gimbals' state in these "
                                 "outputs was sampled, on the device's clock, in seconds since "
                                 "the first step's SETPOINT arrived (the SAMPLE's, or else the "
                                 "SETPOINT's); NaN before the first step", discrete=True))
    variables.append(real_output(STATUS_OUTPUT, "1", "The device's status bits in the last "
                                 "telemetry (docs/protocol.md Status)", discrete=True))
    variables.append(real_output(FAULT_OUTPUT, "1", "The device's fault code in the last "
                                 "telemetry (0: none; docs/protocol.md Fault)", discrete=True))
    for counter in COUNTERS:
        variables.append(real_output(counter_output(counter), "1", f"The link's {counter} "
                                     "since the session opened (hardware/link.py LinkStats)",
                                     discrete=True))
    variables.append(real_output("approach_duration", "s", "How long the move to the start "
                                 "took, in initialisation (0: the gimbals were there; "
                                 "hardware/approach.py)", discrete=True))
    for channel in CHANNELS:
        variables.append(real_output(f"{channel}.approach_error", "rad", f"{channel} gimbal: "
                                     "start position minus position at the end of the move "
                                     "to the start (NaN: its approach is false)",
                                     discrete=True))
    variables += [
        parameter("port", "", "", "pyserial URL of the gimbal microprocessor: a device path "
                  "(/dev/ttyUSB0, the virtual gimbal's /dev/pts/N), socket://host:port or "
                  "loop:// (tests)"),
        parameter("baudrate", link_defaults.BAUDRATE, "", "Line speed (baud); "
                  "docs/protocol.md gives the wire time per exchange"),
        parameter("period", link_defaults.PERIOD, "s", "Control period sent in CONFIGURE; "
                  "the communication step must equal it"),
        parameter("watchdog", link_defaults.WATCHDOG, "s", "Device watchdog: drives off when "
                  "set-points stop for this long"),
        parameter("timeout", link_defaults.TIMEOUT, "s", "Wait for a reply before "
                  "retransmitting, then failing"),
        parameter("retries", link_defaults.RETRIES, "", "Retransmissions of an unanswered "
                  "set-point"),
        parameter("max_bad_frames", link_defaults.MAX_BAD_FRAMES, "", "CRC/framing errors "
                  "tolerated in a run"),
        parameter("voltage_limit", VOLTAGE_LIMIT, "V", "Device voltage clamp (Sect. 2.2)"),
        parameter("realtime", True, "", "The rig runs in real time: each step waits and "
                  "takes a SAMPLE sample_lead before its end (false: a lockstep device, whose "
                  "SETPOINT reply is the state a step later)"),
        parameter("send_offset", link_defaults.SEND_OFFSET, "s", "Real time: how long after "
                  "a step's scheduled start the SETPOINT is sent, on the rig's own schedule, so "
                  "that each voltage acts for exactly one period however late (up to this) the "
                  "host starts the step; below period - sample_lead, leaving the SETPOINT's "
                  "round trip"),
        parameter("sample_lead", link_defaults.SAMPLE_LEAD, "s", "How long before the end of "
                  "a step the real-time SAMPLE is taken: it must cover the SAMPLE's round trip "
                  "(its p99.9 on the rig's link, docs/performance.md) and the controllers; 0: no "
                  "SAMPLE, the SETPOINT reply (a measurement a step old) is the output (for "
                  "short steps, 1 kHz)"),
    ]
    variables.append(parameter("approach.file", "", "", "Where to write the trace of the move "
                               "to the start (CSV); empty: nowhere"))
    for f in setting_fields():
        variables.append(parameter(f"approach.{f.name}", f.default, f.metadata["unit"],
                                   f.metadata["doc"] + " (hardware/approach.py)"))
    for channel in CHANNELS:
        travel = load_builtin(channel).section("travel")
        variables += [
            parameter(f"{channel}.approach", False, "", f"Bring the {channel} gimbal to "
                      f"{channel}.approach_target before the first step (false: leave it "
                      "where it is, at 0 V)"),
            parameter(f"{channel}.approach_target", travel["lower"], "rad",
                      f"{channel} gimbal's start position: where the move to the start "
                      "brings it (the swap sets it to the replaced plant's "
                      "initial_position)"),
            parameter(f"{channel}.soft_lower", travel["lower"], "rad",
                      f"{channel} soft limit: no voltage driving it further below "
                      "(Sect. 2.4.2 travel)"),
            parameter(f"{channel}.soft_upper", travel["upper"], "rad",
                      f"{channel} soft limit: no voltage driving it further above "
                      "(Sect. 2.4.2 travel)"),
        ]
    # after the others, so that their value references stay as they were
    variables.append(parameter(LINK_DROPOUT, False, "", "While true the link is down: no "
                               "frame is sent, the outputs hold, and the k-th step of the "
                               "dropout ends no earlier than k periods after it began on the "
                               "wall clock, so that the device's watchdog sees the whole "
                               "silence (the scenario fault link_dropout sets it)",
                               tunable=True))
    spec = FmuSpec("GimbalHardware", "Flare motion simulator: both gimbals over the serial "
                   "link (docs/protocol.md). It cannot roll back (no FMU state), runs at a "
                   "fixed step equal to its period, and only one instance per process "
                   f"(one port). {RUNTIME}", tuple(variables), feedthrough=False,
                   **thesis_experiment())
    options = {"canHandleVariableCommunicationStepSize": False,
               "canGetAndSetFMUstate": False, "canSerializeFMUstate": False,
               "canBeInstantiatedOnlyOncePerProcess": True}
    return Entry(spec, HardwareSlave, {}, options)


@cache
def entries() -> dict[str, Entry]:
    """Every FMU of the set by name."""
    out = [setpoint_entry(), step_test_entry()]
    out += [plant_entry(a, k) for a in AXES for k in PLANT_KINDS]
    out += [controller_entry(a, s) for a in AXES for s in STRATEGIES]
    out.append(hardware_entry())
    return {e.name: e for e in out}


def entry(name: str) -> Entry:
    try:
        return entries()[name]
    except KeyError:
        raise KeyError(f"no FMU named {name!r}; known: {', '.join(entries())}") from None


def calibrated_entry(name: str, baked: str) -> Entry:
    """A non-linear plant FMU named ``name`` with the parameter file text ``baked`` (from
    ``gimbal calibrate``) built in; the file's ``axis`` says which gimbal."""
    from models.params import parse

    axis = parse(baked, f"baked parameters of {name}").meta.get("axis")
    if axis not in AXES:
        raise ValueError(f"baked parameters of {name}: axis {axis!r}, expected one of "
                         f"{', '.join(AXES)}")
    return plant_entry(axis, "nonlinear", name, baked,
                       note=" with calibrated parameters built in")


def calibrated_slave_base(name: str, baked: str) -> type[DeclaredSlave]:
    """:func:`slave_base` of a calibrated plant FMU (build.py --calibrated)."""
    return entry_slave_base(calibrated_entry(name, baked))


def slave_base(name: str) -> type[DeclaredSlave]:
    """The base class the generated script of FMU ``name`` derives from (see build.py)."""
    return entry_slave_base(entry(name))


def entry_slave_base(e: Entry) -> type[DeclaredSlave]:
    """The slave class of the FMU ``e`` declares: its base with the spec and attributes."""
    return type(f"{e.name}Base", (e.base,), {"SPEC": e.spec, **e.attributes})
