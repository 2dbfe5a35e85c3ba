"""Independent gimbal test rig: the reference the calibration is judged against.

It simulates one gimbal of the flare motion simulator from the thesis's equations (input
low-pass (3.13)/(3.24), dead zone (3.14)/(3.25), DC motor (3.1c), mechanics (3.1d), end stops)
with exact stick-slip friction, optional effects, and the rig's sensors (Sect. 2.2), and writes
step-test data sets with their truth. It shares no code with the project under test.

``python -m tests.support.independent_rig --out DIR`` writes the catalogue; see :mod:`.cases`.
"""

from .cases import (
    CANDIDATES,
    EFFECT_SIZES,
    OUTSIDE,
    OUTSIDE_SIZES,
    Case,
    CaseData,
    all_cases,
    build_case,
    case_named,
    case_plant,
    make_case,
    write_case,
    write_csv,
)
from .experiment import DESIGNS, DesignedRun, StepTest, design_runs
from .physics import (
    INNER,
    OUTER,
    Measurement,
    Plant,
    Run,
    Sensors,
    Trajectory,
    alpha_beta,
    breakaway_torque,
    draw_plant,
    measure,
    nominal,
    settle,
    simulate,
    simulate_run,
    static_torque,
)

__all__ = [
    "CANDIDATES",
    "DESIGNS",
    "EFFECT_SIZES",
    "INNER",
    "OUTER",
    "OUTSIDE",
    "OUTSIDE_SIZES",
    "Case",
    "CaseData",
    "DesignedRun",
    "Measurement",
    "Plant",
    "Run",
    "Sensors",
    "StepTest",
    "Trajectory",
    "all_cases",
    "alpha_beta",
    "breakaway_torque",
    "build_case",
    "case_named",
    "case_plant",
    "design_runs",
    "draw_plant",
    "make_case",
    "measure",
    "nominal",
    "settle",
    "simulate",
    "simulate_run",
    "static_torque",
    "write_case",
    "write_csv",
]
