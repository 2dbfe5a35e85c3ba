"""Parameter files: every number with its unit, its thesis source and, where the seed text
is garbled or silent, the reconstruction we chose.

A parameter file is TOML. A *parameter* is an inline table with at least ``value``,
``unit`` and ``source``; optional keys are ``reconstructed`` (why the value is ours, not
the thesis's) and ``domain`` (the input range a fitted polynomial is valid on). Any other
table nests parameters; top-level strings are metadata (``axis``, ``description``).

The same format carries calibrated parameters (``gimbal calibrate``), so a plant, an FMU
and a scenario load thesis and calibrated values through one reader.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from models.errors import ModelsError
from models.functions import EdgeHeldPolynomial

REQUIRED_KEYS = ("value", "unit", "source")
OPTIONAL_KEYS = ("reconstructed", "domain")


class ParameterFileError(ModelsError, ValueError):
    """A parameter file that cannot be used; the message names the file and key."""


@dataclass(frozen=True)
class Parameter:
    """One number (or list of numbers) from a parameter file.

    Attributes
    ----------
    name : str
        Dotted key, e.g. ``"motor.R"``.
    value : float or list
        The value in SI units (``unit`` says which).
    unit : str
        Unit of ``value``.
    source : str
        Thesis equation, table or section it comes from (or the calibration run).
    reconstructed : str or None
        Why the value is a reconstruction, or None when the thesis gives it.
    domain : tuple of float or None
        Input range of a fitted polynomial; outside it the polynomial is held at the edge.
    """

    name: str
    value: Any
    unit: str
    source: str
    reconstructed: str | None = None
    domain: tuple[float, float] | None = None


def _is_parameter(node: Any) -> bool:
    return isinstance(node, Mapping) and "value" in node


def _check_number_tree(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, int | float):
        return not math.isnan(value)
    if isinstance(value, list):
        return len(value) > 0 and all(_check_number_tree(v) for v in value)
    return False


def _parse_parameter(origin: str, name: str, node: Mapping[str, Any]) -> Parameter:
    missing = [k for k in REQUIRED_KEYS if k not in node]
    if missing:
        raise ParameterFileError(
            f"{origin}: key '{name}' lacks {', '.join(missing)} "
            f"(a parameter needs value, unit and source)"
        )
    unknown = sorted(set(node) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise ParameterFileError(
            f"{origin}: key '{name}' has unknown field(s) {', '.join(unknown)} "
            f"(allowed: {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)})"
        )
    if not _check_number_tree(node["value"]):
        raise ParameterFileError(
            f"{origin}: key '{name}.value' is {node['value']!r}; expected a number "
            f"or a non-empty list of numbers"
        )
    domain = node.get("domain")
    if domain is not None:
        if not (
            isinstance(domain, list)
            and len(domain) == 2
            and _check_number_tree(domain)
            and domain[0] < domain[1]
        ):
            raise ParameterFileError(
                f"{origin}: key '{name}.domain' is {domain!r}; expected [low, high] with low < high"
            )
        domain = (float(domain[0]), float(domain[1]))
    for key in ("unit", "source"):
        if not isinstance(node[key], str):
            raise ParameterFileError(f"{origin}: key '{name}.{key}' must be a string")
    return Parameter(
        name=name,
        value=node["value"],
        unit=node["unit"],
        source=node["source"],
        reconstructed=node.get("reconstructed"),
        domain=domain,
    )


def _walk(origin: str, prefix: str, node: Mapping[str, Any], out: dict[str, Parameter],
          meta: dict[str, str]) -> None:
    for key, child in node.items():
        name = f"{prefix}{key}"
        if _is_parameter(child):
            out[name] = _parse_parameter(origin, name, child)
        elif isinstance(child, Mapping):
            _walk(origin, f"{name}.", child, out, meta)
        elif isinstance(child, str) and not prefix:
            meta[key] = child
        else:
            raise ParameterFileError(
                f"{origin}: key '{name}' is {child!r}; expected a parameter table "
                f"{{ value = ..., unit = ..., source = ... }}"
            )


class ParameterSet(Mapping[str, Parameter]):
    """All parameters of one file, by dotted name.

    Parameters
    ----------
    parameters : dict of str to Parameter
        The parameters.
    meta : dict of str to str
        Top-level string entries (``axis``, ``description``, ``model`` ...).
    origin : str
        Where the set came from (a path or ``package:name``), used in messages.
    """

    def __init__(self, parameters: dict[str, Parameter], meta: dict[str, str], origin: str):
        self._parameters = dict(parameters)
        self.meta = dict(meta)
        self.origin = origin
        #: names read so far: a model built from this set tells which parameters it uses
        #: (the plant FMUs expose exactly those, see fmus/catalog.py)
        self.accessed: set[str] = set()

    def __getitem__(self, name: str) -> Parameter:
        try:
            parameter = self._parameters[name]
        except KeyError:
            raise KeyError(f"{self.origin}: no parameter '{name}'") from None
        self.accessed.add(name)
        return parameter

    def __iter__(self) -> Iterator[str]:
        return iter(self._parameters)

    def __len__(self) -> int:
        return len(self._parameters)

    def value(self, name: str) -> Any:
        """Return the value of parameter ``name`` (a float, or a copy of a list)."""
        value = self[name].value
        return copy.deepcopy(value) if isinstance(value, list) else float(value)

    def section(self, prefix: str) -> dict[str, Any]:
        """Return ``{short_name: value}`` for every parameter under ``prefix.``."""
        head = f"{prefix}."
        return {k[len(head):]: self.value(k) for k in self._parameters if k.startswith(head)}

    def polynomial(self, name: str) -> EdgeHeldPolynomial:
        """The fitted polynomial ``name``, held at the edges of its ``domain``."""
        p = self[name]
        if p.domain is None or not isinstance(p.value, list):
            raise ParameterFileError(
                f"{self.origin}: '{name}' must be a coefficient list with a domain")
        return EdgeHeldPolynomial(p.value, p.domain)

    def with_values(self, values: Mapping[str, Any], source: str) -> ParameterSet:
        """Return a copy with some values replaced.

        Parameters
        ----------
        values : mapping of str to value
            New values by dotted name; each name must exist and keep its shape.
        source : str
            Recorded as the source of every replaced value (e.g. a calibration run).
        """
        updated = dict(self._parameters)
        for name, value in values.items():
            old = self[name]
            if isinstance(old.value, list) != isinstance(value, list):
                raise ParameterFileError(
                    f"{self.origin}: '{name}' expects "
                    f"{'a list' if isinstance(old.value, list) else 'a number'}, got {value!r}"
                )
            if not _check_number_tree(value):
                raise ParameterFileError(f"{self.origin}: '{name}' = {value!r} is not numeric")
            updated[name] = Parameter(name, value, old.unit, source, None, old.domain)
        return ParameterSet(updated, self.meta, self.origin)

    def with_parameters(self, added: Mapping[str, Parameter]) -> ParameterSet:
        """Return a copy with parameters added (or replaced whole), e.g. effects."""
        return ParameterSet({**self._parameters, **added}, self.meta, self.origin)

    def without(self, prefix: str) -> ParameterSet:
        """Return a copy without the parameters under ``prefix.``."""
        head = f"{prefix}."
        kept = {k: v for k, v in self._parameters.items() if not k.startswith(head)}
        return ParameterSet(kept, self.meta, self.origin)

    def to_toml(self) -> str:
        """Serialise back to the parameter-file format (round-trips through :func:`load`)."""
        lines = [f'{key} = {_toml_value(val)}' for key, val in self.meta.items()]
        by_table: dict[str, list[Parameter]] = {}
        for p in self._parameters.values():
            table, _, _ = p.name.rpartition(".")
            by_table.setdefault(table, []).append(p)
        for table, params in by_table.items():
            lines.append("")
            if table:
                lines.append(f"[{table}]")
            for p in params:
                fields = [f"value = {_toml_value(p.value)}", f"unit = {_toml_value(p.unit)}",
                          f"source = {_toml_value(p.source)}"]
                if p.domain is not None:
                    fields.append(f"domain = {_toml_value(list(p.domain))}")
                if p.reconstructed is not None:
                    fields.append(f"reconstructed = {_toml_value(p.reconstructed)}")
                lines.append(f"{p.name.rpartition('.')[2]} = {{ {', '.join(fields)} }}")
        return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    return str(value)


def parse(text: str, origin: str) -> ParameterSet:
    """Parse parameter-file text; ``origin`` names it in error messages."""
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterFileError(f"{origin}: not valid TOML ({exc})") from None
    parameters: dict[str, Parameter] = {}
    meta: dict[str, str] = {}
    _walk(origin, "", tree, parameters, meta)
    return ParameterSet(parameters, meta, origin)


def load(path: str | Path) -> ParameterSet:
    """Load a parameter file from disk."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterFileError(f"{path}: cannot read parameter file ({exc.strerror})") from None
    return parse(text, str(path))


def load_for_axis(path: str | Path, axis: str) -> ParameterSet:
    """Load a gimbal parameter file and check that it is for gimbal ``axis``.

    Raises
    ------
    ParameterFileError
        The file cannot be read or parsed, or its ``axis`` is another.
    """
    params = load(path)
    found = params.meta.get("axis")
    if found != axis:
        raise ParameterFileError(f"{path}: parameter file is for axis {found!r}, expected "
                                 f"{axis!r}")
    return params


def read_package_data(package: str) -> dict[str, str]:
    """Text of every ``<package>/data/*.toml``, read once at import.

    Read eagerly: inside an FMU the package is imported from the FMU's extracted resources,
    and a host may delete that directory while the interpreter (and this module) lives on
    (fmpy.simulate_fmu does); a later FMU of the same process then still finds its data.
    """
    folder = resources.files(package) / "data"
    return {entry.name[:-5]: entry.read_text(encoding="utf-8")
            for entry in folder.iterdir() if entry.name.endswith(".toml")}


_BUILTIN = read_package_data("models")


def load_builtin(name: str) -> ParameterSet:
    """Load one of the thesis parameter files shipped in ``models/data`` (``inner``,
    ``outer``, ``flare``)."""
    if name not in _BUILTIN:
        raise ParameterFileError(f"no built-in parameter file '{name}' in models/data")
    return parse(_BUILTIN[name], f"models/data/{name}.toml")
