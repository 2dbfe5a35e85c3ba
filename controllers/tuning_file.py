"""Tuning files: a controller's gains from ``gimbal tune``, in the controller parameter-file
format (``controllers/data/<axis>.toml``), with their provenance.

A tuning file holds one tuned set, ``[<strategy>.tuned]``, with the gains of that strategy
(the names of the thesis tables: ``kP``, ``kD``, ``kN``, ``kFF``, ``ff_corner_hz`` for the
final controller; ``gain`` for the linear one), and top-level strings: ``axis``,
``strategy``, and the provenance (``plant_parameters``, ``objective``, ``date``, ``seed``).
The controller FMUs read it through their ``tuning_file`` parameter; the scenario loader
checks it at load time (cosim/component_checks.py). Light: no optimiser is imported here.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from controllers.laws import EXTENSION_GAINS
from models.params import ParameterFileError, ParameterSet, _toml_value, load

#: the section of a tuning file that holds the gains, per strategy
TUNED_SECTION = "{strategy}.tuned"
#: unit of each gain (V, rad, s)
GAIN_UNITS = {"gain": "V/rad", "kP": "V/rad", "kD": "V.s/rad", "kN": "1/s", "kFF": "V/rad",
              "ff_corner_hz": "Hz", "kI": "V/(rad.s)", "kV": "V.s/rad", "kA": "V.s2/rad",
              "uC": "V", "tF": "s", "uD": "V"}
#: the gains of the thesis's structure of each strategy (Tables 4.1-4.10): positive
THESIS_GAINS = {"linear": ("gain",), "gain_scheduling": ("kP", "kD", "kN"),
                "final": ("kP", "kD", "kN", "kFF", "ff_corner_hz")}
#: gains of a strategy's extension (controllers.laws.Extension): zero or positive, zero
#: (the thesis structure) when a tuning file lacks them
OPTIONAL_GAINS = {"linear": (), "gain_scheduling": (), "final": EXTENSION_GAINS}
#: the gains a tuning of each strategy gives
STRATEGY_GAINS = {s: THESIS_GAINS[s] + OPTIONAL_GAINS[s] for s in THESIS_GAINS}
#: the tunings shipped with the project (``make tune``): the final controllers tuned on the
#: thesis's non-linear models, a tuning of their own beside the thesis tables
SHIPPED_TUNINGS = {axis: Path(__file__).parent / "data" / "tuned" / f"{axis}.toml"
                   for axis in ("inner", "outer")}
PROVENANCE = ("plant_parameters", "setpoint", "objective", "date", "seed")
#: the set point's preview a tuning is made for by default (s): one sample period
#: (controllers/data/*.toml sample.period), the extra delay of a Jacobi host; the demo's
#: FlareSetpoint runs with it (scenarios/flare_final_mil.toml, tests/analysis/test_tuning.py)
PREVIEW_LEAD = 0.01


class TuningFileError(ValueError):
    """A tuning file that cannot be used: the message names the file and the reason."""


def read_tuning_file(path: str | Path, axis: str, strategy: str) -> dict[str, float]:
    """The gains of a tuning file for the ``strategy`` controller of gimbal ``axis``.

    Parameters
    ----------
    path : str or Path
        A ``tuning.toml`` written by ``gimbal tune``.
    axis : {"inner", "outer"}
        The gimbal of the controller that reads it.
    strategy : {"linear", "gain_scheduling", "final"}
        Its strategy.

    Returns
    -------
    dict
        Gain name -> value (units :data:`GAIN_UNITS`).

    Raises
    ------
    TuningFileError
        The file is missing or unreadable, for another gimbal, of an unknown or another
        strategy, or lacks a gain.
    """
    try:
        params = load(path)
    except ParameterFileError as exc:
        raise TuningFileError(f"tuning file {exc}") from None
    return gains_of(params, axis, strategy)


def gains_of(params: ParameterSet, axis: str, strategy: str) -> dict[str, float]:
    """The gains of a parsed tuning file (see :func:`read_tuning_file`)."""
    where = f"tuning file {params.origin}"
    found_axis = params.meta.get("axis")
    if found_axis != axis:
        raise TuningFileError(f"{where} is for the {found_axis!r} gimbal, expected {axis!r}")
    found = params.meta.get("strategy")
    if found not in STRATEGY_GAINS:
        raise TuningFileError(f"{where}: strategy {found!r} is unknown; expected one of "
                              f"{', '.join(STRATEGY_GAINS)}")
    if found != strategy:
        raise TuningFileError(f"{where} tunes the {found} controller, not the {strategy} one")
    section = params.section(TUNED_SECTION.format(strategy=strategy))
    missing = [g for g in THESIS_GAINS[strategy] if g not in section]
    if missing:
        raise TuningFileError(f"{where} lacks {', '.join(missing)} in "
                              f"[{TUNED_SECTION.format(strategy=strategy)}]")
    unknown = sorted(set(section) - set(STRATEGY_GAINS[strategy]))
    if unknown:
        raise TuningFileError(f"{where}: [{TUNED_SECTION.format(strategy=strategy)}] has "
                              f"{', '.join(unknown)}, not gains of the {strategy} controller "
                              f"(expected {', '.join(STRATEGY_GAINS[strategy])})")
    values = {g: section.get(g, 0.0) for g in STRATEGY_GAINS[strategy]}

    def number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    bad = [g for g in THESIS_GAINS[strategy] if not number(values[g]) or not values[g] > 0]
    bad += [g for g in OPTIONAL_GAINS[strategy] if not number(values[g]) or not values[g] >= 0]
    if bad:
        raise TuningFileError(f"{where}: {', '.join(bad)} must be numbers, "
                              "positive (zero allowed for the extension gains "
                              f"{', '.join(OPTIONAL_GAINS[strategy]) or 'none'})")
    return {g: float(v) for g, v in values.items()}


def tuning_toml(axis: str, strategy: str, gains: Mapping[str, float],
                provenance: Mapping[str, str], source: str) -> str:
    """The text of a tuning file.

    Parameters
    ----------
    axis, strategy : str
        The controller it tunes.
    gains : mapping
        Gain name -> value (:data:`STRATEGY_GAINS` of the strategy).
    provenance : mapping
        :data:`PROVENANCE` keys -> text (plant file, objective, date, seed).
    source : str
        The source recorded on each gain.
    """
    lines = ["# Controller gains tuned by `gimbal tune` (analysis/tuning.py), in the format "
             "of controllers/data/<axis>.toml.",
             f"axis = {_toml_value(axis)}", f"strategy = {_toml_value(strategy)}"]
    lines += [f"{k} = {_toml_value(str(provenance[k]))}" for k in PROVENANCE]
    lines += ["", f"[{TUNED_SECTION.format(strategy=strategy)}]"]
    for g in (*THESIS_GAINS[strategy], *(g for g in OPTIONAL_GAINS[strategy] if g in gains)):
        lines.append(f"{g} = {{ value = {_toml_value(float(gains[g]))}, unit = "
                     f"{_toml_value(GAIN_UNITS[g])}, source = {_toml_value(source)} }}")
    return "\n".join(lines) + "\n"
