"""The pythonfmu slave every FMU of the set derives from: variables registered from an
:class:`~fmus.variables.FmuSpec`, a model description that passes ``fmpy.validate_fmu``
(units, output dependencies, initial unknowns), internal state in get/set FMU state, and a
``do_step`` that reports failure instead of raising.

Subclasses only say how to build the wrapped object from the parameter values
(``create``), how to step it (``advance``) and how to read the outputs (``outputs``).
"""

from __future__ import annotations

import math
import traceback
from abc import abstractmethod
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

from fmus.errors import FmuError
from fmus.variables import DISPLAY_UNITS, TYPE_DEFINITIONS, FmuSpec, Variable

AUTHOR = "Gimbal HILS FMU set"
#: the model description's version attribute (the FMU set's interface version)
MODEL_VERSION = "0.12"
TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
CONVERT = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
#: the capability flags of every FMU's model description (pythonfmu's builder options; an
#: FMU's spec may add its own: :meth:`fmus.variables.FmuSpec.options`)
OPTIONS = {
    "needsExecutionTool": False,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
    "canHandleVariableCommunicationStepSize": True,
    "canBeInstantiatedOnlyOncePerProcess": False,
}


class ModelError(FmuError):
    """A failure inside the wrapped model that the FMU reports as an error."""


class DeclaredSlave(Fmi2Slave):
    """A pythonfmu slave whose interface is an :class:`FmuSpec`.

    Values live in ``self.values`` (by variable name); the wrapped object is built in
    ``exit_initialization_mode`` from the parameter values, so a host may set parameters
    after instantiation.
    """

    SPEC: ClassVar[FmuSpec]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        spec = self.SPEC
        self.modelName = spec.name
        self.description = spec.description
        self.author = AUTHOR
        self.version = MODEL_VERSION
        # outputs read NaN only until the model exists; in initialisation mode reading an
        # output builds it from the values set so far (outputs are initial unknowns), and
        # setting an input there recomputes them
        self.values: dict[str, Any] = {v.name: (v.start if v.causality != "output" else
                                                float("nan")) for v in spec.variables}
        #: variables the host set (a parameter set to its start value still acts)
        self.explicitly_set: set[str] = set()
        self.model: Any = None
        self.failed: str | None = None
        self._initializing = False
        self._stale = True  # a parameter changed since the model was built
        self.default_experiment = DefaultExperiment(**spec.default_experiment)
        for var in spec.variables:
            self._register(var)
        #: value reference -> name of the Real variables, and of the Real inputs
        self._reals = {sv.value_reference: sv.name for sv in self.vars.values()
                       if isinstance(sv, Real)}
        inputs = {v.name for v in spec.by_causality("input")}
        self._real_inputs = {vr: name for vr, name in self._reals.items() if name in inputs}
        #: the inputs :meth:`set_real` stores directly: the Real inputs once the model is
        #: initialised (step mode), none before
        self._stored_inputs: dict[int, str] = {}

    # -- registration ----------------------------------------------------------------
    def _register(self, var: Variable) -> None:
        convert = CONVERT[var.type]
        name = var.name
        is_output = var.causality == "output"
        is_input = var.causality == "input"

        def getter():
            if is_output and self._initializing and (self.model is None or self._stale):
                self._build_for_initialization()
            return self.values[name]

        def setter(value):
            value = convert(value)
            if is_input and not math.isfinite(value):
                # the call returns fmi2Error (fmus/shim/status_shim.c); the value is refused
                self.log(f"{self.SPEC.name}: input {name} = {value!r} refused: not a finite "
                         "number", Fmi2Status.error)
                return
            self.values[name] = value
            self.explicitly_set.add(name)
            if var.causality == "parameter":
                self._stale = True
            self.on_set(name)
            if is_input and self._initializing and self.model is not None and not self._stale:
                # in initialisation mode the outputs follow the inputs set there (a
                # controller's first sample, fmus/controller.py)
                self.refresh_outputs()

        kwargs = dict(causality=getattr(Fmi2Causality, var.causality),
                      variability=getattr(Fmi2Variability, var.variability),
                      description=var.description, getter=getter)
        if is_output:
            kwargs["initial"] = Fmi2Initial.calculated
        else:
            kwargs["setter"] = setter
            kwargs["start"] = var.start
        self.register_variable(TYPES[var.type](name, **kwargs), nested=False)

    def on_set(self, name: str) -> None:
        """Called after the host sets ``name`` (tunable parameters act on it); not for a
        finite input set in step mode, which :meth:`set_real` only stores."""

    # -- the values, every step ------------------------------------------------------
    # pythonfmu's get_real and set_real check each variable's type and call its getter or
    # setter; these run once per step and FMU, and the FMUs' speed is benchmarked against
    # the pythonfmu floor (bench/cosim.py). In step mode reading a Real is a look-up in
    # ``values``, and a finite input only needs storing; everything else (initialisation
    # mode, a parameter, a refused value, a wrong value reference) takes pythonfmu's path.
    # No float() on the values read: pythonfmu's binary converts each with PyFloat_AsDouble.
    def get_real(self, vrs: list[int]) -> list[float]:
        if not self._initializing:
            reals, values = self._reals, self.values
            try:
                return [values[reals[vr]] for vr in vrs]
            except KeyError:
                pass  # not a Real: pythonfmu's TypeError
        return super().get_real(vrs)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        stored, inputs, isfinite = self.values, self._stored_inputs, math.isfinite
        for vr, value in zip(vrs, values, strict=False):
            name = inputs.get(vr)
            if name is not None and isfinite(value):
                stored[name] = float(value)
            else:
                super().set_real([vr], [value])

    # -- model description -----------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        root = super().to_xml(model_options or {})
        _add_units(root, self.SPEC)
        _add_type_definitions(root, self.SPEC)
        _write_model_structure(root, self.SPEC)
        return root

    # -- life cycle ------------------------------------------------------------------
    # No exception may leave a method of this class: pythonfmu 0.7's handler
    # (handle_py_exception) releases the instance's Python objects without clearing its
    # pointers, so freeing the instance afterwards releases them twice and corrupts the
    # interpreter (a later FMU load segfaults), and it returns fmi2Fatal. A failure is
    # logged with status fmi2Error instead: the binary's status layer (fmus/shim/
    # status_shim.c) then returns fmi2Error from the call that logged it.
    def enter_initialization_mode(self):
        self._initializing = True
        self._stored_inputs = {}

    def exit_initialization_mode(self):
        self._initializing = False
        if self.model is None or self._stale:
            self._initialize_model()
        self._stored_inputs = self._real_inputs

    def _build_for_initialization(self) -> None:
        """Build the model in initialisation mode, for a host that reads the outputs there
        (subclasses that must not build twice, the hardware, override this)."""
        self._initialize_model()

    def _initialize_model(self) -> bool:
        try:
            self.model = self.create()
        except Exception as exc:
            self.model = None
            self.failed = f"initialisation failed: {exc}"
            self.log(f"{self.SPEC.name}: {self.failed}", Fmi2Status.error)
            return False
        self.failed = None
        self._stale = False
        self.refresh_outputs()
        return True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.failed is not None or self.model is None:
            return self._fail(self.failed or "not initialised")
        fixed = self.SPEC.fixed_step
        if fixed is not None and abs(step_size - fixed) > 1e-9 * fixed:
            return self._fail(f"communication step {step_size:g} s differs from the sample "
                              f"period {fixed:g} s this FMU runs at "
                              "(canHandleVariableCommunicationStepSize is false)")
        try:
            self.advance(current_time, step_size)
        except Exception as exc:
            # An exception would become fmi2Fatal and the host would never call terminate;
            # an error status lets the host stop cleanly and terminate every FMU.
            return self._fail(f"{type(exc).__name__}: {exc}", traceback.format_exc())
        self.refresh_outputs()
        return True

    def terminate(self):
        self.log(f"{self.SPEC.name}: terminated", Fmi2Status.ok, category="logAll")

    def _fail(self, message: str, details: str = "") -> bool:
        """Log why the step failed (status fmi2Error: the step returns fmi2Error) and
        return False (pythonfmu's fmi2Discard, which the status layer turns into the
        logged fmi2Error)."""
        self.failed = message
        self.log(f"{self.SPEC.name}: step failed: {message}", Fmi2Status.error)
        if details:
            self.log(details, Fmi2Status.error, category="logAll")
        return False

    def refresh_outputs(self) -> None:
        self.values.update(self.outputs())

    # -- FMU state: registered values and the wrapped object's internal state ----------
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"values": dict(self.values),
                "model": list(self.model.get_state()) if self.model is not None else None,
                "extra": self.extra_state()}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self.values.update(state["values"])
        if state["model"] is not None:
            if self.model is None:
                self.model = self.create()
            self.model.set_state(tuple(state["model"]))
        self.restore_extra_state(state["extra"])

    def extra_state(self) -> dict[str, Any]:
        """Wrapper state beyond the values and the model (JSON-serialisable)."""
        return {}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`extra_state` returned."""

    # -- what subclasses provide -----------------------------------------------------
    def parameter(self, name: str) -> Any:
        return self.values[name]

    @abstractmethod
    def create(self) -> Any:
        """Build the wrapped object from the parameter values."""

    @abstractmethod
    def advance(self, current_time: float, step_size: float) -> None:
        """Advance the wrapped object over one communication step, inputs in ``values``."""

    @abstractmethod
    def outputs(self) -> dict[str, Any]:
        """Current output values by name."""


def pin_script_globals(namespace: dict) -> None:
    """Give the FMU script's module dict the reference pythonfmu 0.7's loader takes away.

    Its ``findClass`` (PySlaveInstance.cpp) imports the script, re-executes it with the
    module dict as globals, and then ``Py_DECREF``s that dict although ``PyModule_GetDict``
    returned a borrowed reference: once per instantiation. With nothing else holding the
    dict it is freed on the first instance, and the second instance of the FMU in one
    process fails ("module has no attribute ...") or corrupts the heap. The generated
    script calls this at module level, which runs on import and again at every
    re-execution, just before each decref, so the count stays balanced.
    """
    import ctypes

    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))


# -- model description helpers --------------------------------------------------------

# Unit definitions in SI base-unit exponents (FMI 2.0 section 2.2.2); every unit a variable
# uses must be defined. Units without a clean base-unit form are declared by name only.
BASE_UNITS = {
    "s": {"s": 1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "A": {"A": 1},
    "Hz": {"s": -1}, "1/s": {"s": -1}, "ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2}, "kg.m2": {"kg": 1, "m": 2},
    "N.m": {"kg": 1, "m": 2, "s": -2}, "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "deg": {"rad": 1},
    "V/rad": {"kg": 1, "m": 2, "s": -3, "A": -1, "rad": -1},
    "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}, "V/V": {}, "1": {},
}
BASE_FACTORS = {"deg": 0.017453292519943295}


def _add_units(root: Element, spec: FmuSpec) -> None:
    """UnitDefinitions (with the display units, mrad) and each Real's unit."""
    units = sorted({v.unit for v in spec.variables if v.type == "Real" and v.unit} |
                   {TYPE_DEFINITIONS[v.declared_type].unit for v in spec.variables
                    if v.declared_type})
    if not units:
        return
    definitions = Element("UnitDefinitions")
    for unit in units:
        node = SubElement(definitions, "Unit", {"name": unit})
        if unit in BASE_UNITS:
            attrs = {k: str(e) for k, e in BASE_UNITS[unit].items()}
            if unit in BASE_FACTORS:
                attrs["factor"] = repr(BASE_FACTORS[unit])
            SubElement(node, "BaseUnit", attrs)
        for display, (base, factor) in DISPLAY_UNITS.items():
            if base == unit:
                SubElement(node, "DisplayUnit", {"name": display, "factor": repr(factor)})
    # FMI 2.0 element order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories...
    children = list(root)
    index = next(i for i, c in enumerate(children) if c.tag == "CoSimulation") + 1
    root.insert(index, definitions)
    by_name = {v.name: v for v in spec.variables}
    for sv in root.find("ModelVariables"):
        var = by_name[sv.get("name")]
        if var.type == "Real" and var.unit:
            sv.find("Real").set("unit", var.unit)


def _add_type_definitions(root: Element, spec: FmuSpec) -> None:
    """TypeDefinitions of the declared types the variables use, and on each Real its
    declaredType, displayUnit and hard limits (min/max)."""
    used = sorted({v.declared_type for v in spec.variables if v.declared_type})
    if used:
        types = Element("TypeDefinitions")
        for name in used:
            t = TYPE_DEFINITIONS[name]
            node = SubElement(types, "SimpleType", {"name": t.name})
            attrs = {"quantity": t.quantity, "unit": t.unit, "nominal": repr(t.nominal)}
            if t.display_unit:
                attrs["displayUnit"] = t.display_unit
            SubElement(node, "Real", attrs)
        index = next(i for i, c in enumerate(root) if c.tag == "UnitDefinitions") + 1
        root.insert(index, types)
    by_name = {v.name: v for v in spec.variables}
    for sv in root.find("ModelVariables"):
        var = by_name[sv.get("name")]
        if var.type != "Real":
            continue
        real = sv.find("Real")
        if var.declared_type:
            t = TYPE_DEFINITIONS[var.declared_type]
            real.set("declaredType", t.name)
            if t.display_unit:
                real.set("displayUnit", t.display_unit)
        for attr in ("min", "max"):
            value = getattr(var, attr)
            if value is not None:
                real.set(attr, repr(float(value)))


def _write_model_structure(root: Element, spec: FmuSpec) -> None:
    """Outputs with their dependencies and the InitialUnknowns fmpy's validator expects."""
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    index = {v.name: i + 1 for i, v in enumerate(spec.variables)}
    inputs = " ".join(str(index[v.name]) for v in spec.by_causality("input"))
    outputs = spec.by_causality("output")
    if not outputs:
        return
    node = SubElement(structure, "Outputs")
    for var in outputs:
        attrs = {"index": str(index[var.name]), "dependencies": inputs if spec.feedthrough else ""}
        if spec.feedthrough and inputs:
            attrs["dependenciesKind"] = " ".join("dependent" for _ in inputs.split())
        SubElement(node, "Unknown", attrs)
    initial = SubElement(structure, "InitialUnknowns")
    for var in outputs:
        SubElement(initial, "Unknown", {"index": str(index[var.name])})
