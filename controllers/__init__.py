"""Control laws of the flare motion simulator (Ch. 4): linear, gain scheduling + PD and
the final feed-forward + PD controllers, per gimbal, with the thesis's tuned values."""

from __future__ import annotations

from controllers.laws import (
    EXTENSION_GAINS,
    STALE_ENCODER_COUNTS,
    Controller,
    Extension,
    FinalController,
    GainSchedulingController,
    LinearController,
)
from controllers.schedules import INVERSE_GAINS
from models.params import ParameterSet, load_builtin, parse, read_package_data
from models.sensors import radians_per_count

STRATEGIES = ("linear", "gain_scheduling", "final")
TARGETS = ("linear", "simplified", "nonlinear", "gimbal")

# Which tuned set applies to a target the thesis did not tune a strategy on: gain
# scheduling was designed on the simplified model (Tables 4.1/4.4) and the final controller
# on the non-linear model (Tables 4.7/4.9); on the simpler models we use those sets.
TUNING_FOR_TARGET = {
    "linear": {"linear": "linear", "simplified": "simplified", "nonlinear": "nonlinear",
               "gimbal": "gimbal"},
    "gain_scheduling": {"linear": "simplified", "simplified": "simplified",
                        "nonlinear": "nonlinear", "gimbal": "gimbal"},
    "final": {"linear": "nonlinear", "simplified": "nonlinear", "nonlinear": "nonlinear",
              "gimbal": "gimbal"},
}


_DATA = read_package_data("controllers")


def load_controller_params(axis: str) -> ParameterSet:
    """The thesis controller parameters of ``axis`` (``controllers/data/<axis>.toml``)."""
    if axis not in _DATA:
        raise ValueError(f"unknown axis {axis!r}; expected inner or outer")
    return parse(_DATA[axis], f"controllers/data/{axis}.toml")


def tuned_values(axis: str, strategy: str, target: str,
                 params: ParameterSet | None = None) -> dict[str, float]:
    """The thesis's tuned values of ``strategy`` for ``target`` (see TUNING_FOR_TARGET).

    For ``linear`` the result is ``{"gain": P}``; otherwise the PD (and FF) gains.
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}; expected one of {', '.join(STRATEGIES)}")
    if target not in TARGETS:
        raise ValueError(f"unknown target {target!r}; expected one of {', '.join(TARGETS)}")
    params = params or load_controller_params(axis)
    tuning = TUNING_FOR_TARGET[strategy][target]
    if strategy == "linear":
        return {"gain": params.value(f"linear.tuned_gain.{tuning}")}
    return params.section(f"{strategy}.{tuning}")


def make_controller(axis: str, strategy: str, target: str = "nonlinear",
                    values: dict[str, float] | None = None,
                    params: ParameterSet | None = None) -> Controller:
    """Build a controller of ``axis`` with the thesis values tuned for ``target``.

    Parameters
    ----------
    axis : {"inner", "outer"}
    strategy : {"linear", "gain_scheduling", "final"}
    target : {"linear", "simplified", "nonlinear", "gimbal"}
        Which tuned set to use; ``"design"`` for the linear controller's design gain
        (2.4 V/rad inner, 8 V/rad outer).
    values : dict, optional
        Overrides of individual gains (``gain``, ``kP``, ``kD``, ``kN``, ``kFF``; for the
        final controller also its extension's ``kI``, ``kV``, ``kA``, ``uC``, ``tF``,
        ``uD``, zero unless given: controllers.laws.Extension).
    params : ParameterSet, optional
        Controller parameter file; by default the thesis's.
    """
    params = params or load_controller_params(axis)
    period = params.value("sample.period")
    if strategy == "linear" and target == "design":
        gains = {"gain": params.value("linear.design_gain")}
    else:
        gains = tuned_values(axis, strategy, target, params)
    allowed = set(gains) | ({"ff_corner_hz", *EXTENSION_GAINS} if strategy == "final" else set())
    unknown = set(values or {}) - allowed
    if unknown:
        raise ValueError(f"{strategy} controller has no gain(s) {', '.join(sorted(unknown))}; "
                         f"expected {', '.join(sorted(allowed))}")
    gains.update(values or {})
    if strategy == "linear":
        zero = params.value("linear.zero_time_constant") if "linear.zero_time_constant" in \
            params else 0.0
        poles = tuple(params.value("linear.pole_time_constants")) if \
            "linear.pole_time_constants" in params else ()
        return LinearController(period, gains["gain"], zero, poles)
    inverse_gain = INVERSE_GAINS[axis](params)
    if strategy == "gain_scheduling":
        return GainSchedulingController(period, gains["kP"], gains["kD"], gains["kN"],
                                        inverse_gain)
    # final: gain scheduling is kept on the outer gimbal only (Sect. 4.4.1 / 4.4.2)
    return FinalController(period, gains["kP"], gains["kD"], gains["kN"], gains["kFF"],
                           gains["ff_corner_hz"], inverse_gain if axis == "outer" else None,
                           Extension.of(gains), stale_step(axis))


def stale_step(axis: str) -> float:
    """The final controller's stale-measurement threshold for ``axis`` (rad): the set
    point's motion in one sample beyond which a repeated reading of the gimbal's encoder
    (models/data/<axis>.toml ``sensors.encoder_counts``) is a frozen sensor."""
    counts = int(load_builtin(axis).value("sensors.encoder_counts"))
    return STALE_ENCODER_COUNTS * radians_per_count(counts)


__all__ = ["EXTENSION_GAINS", "STRATEGIES", "TARGETS", "TUNING_FOR_TARGET", "Controller",
           "Extension", "FinalController",
           "GainSchedulingController", "LinearController", "load_controller_params",
           "make_controller", "tuned_values"]
