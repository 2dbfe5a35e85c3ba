"""Co-simulation speed, measured in one run (ratios; the machine is shared and noisy):

1. flare_final_mil.toml through the FMUs (the demo),
2. the same wiring of trivial pass-through FMUs built with plain pythonfmu (the floor set
   by fmpy and pythonfmu: same number of FMUs, same connections and recorded variables),
3. the same closed loops simulated directly in Python (no FMI).

    .venv/bin/python bench/cosim.py [--repeats 7]

Each figure is the best of --repeats runs of the simulation loop (instantiation excluded).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.closed_loop import simulate_closed_loop  # noqa: E402
from analysis.results import thesis_setpoint  # noqa: E402
from controllers import make_controller  # noqa: E402
from cosim.master import run  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from models import make_plant  # noqa: E402

FLARE = ROOT / "scenarios" / "flare_final_mil.toml"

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


def build_floor(folder: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    for name, stateful in (("Stateful", True), ("Feedthrough", False)):
        script = folder / f"{name}.py"
        script.write_text(PASS_THROUGH.format(name=name, stateful=stateful))
        FmuBuilder.build_FMU(script, dest=folder, needsExecutionTool=False)
    path = folder / "floor.toml"
    path.write_text(FLOOR_SCENARIO.format())
    return path


def best_rtf(scenario, repeats: int) -> float:
    best = 0.0
    for _ in range(repeats):
        result = run(scenario)
        if not result.completed:
            raise SystemExit(f"{scenario.name}: {result.error}")
        best = max(best, result.real_time_factor)
    return best


def direct_rtf(repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for axis in ("inner", "outer"):
            simulate_closed_loop(make_plant(axis, "nonlinear"),
                                 make_controller(axis, "final", "gimbal"),
                                 thesis_setpoint(axis), 2.5)
        best = min(best, time.perf_counter() - t0)
    return 2.5 / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    demo = load_scenario(FLARE)
    with tempfile.TemporaryDirectory() as tmp:
        floor = load_scenario(build_floor(Path(tmp)))
        # interleaved so that a change of machine load hits all three alike
        rtf_demo = rtf_floor = rtf_direct = 0.0
        for _ in range(3):
            rtf_demo = max(rtf_demo, best_rtf(demo, args.repeats))
            rtf_floor = max(rtf_floor, best_rtf(floor, args.repeats))
            rtf_direct = max(rtf_direct, direct_rtf(args.repeats))
    print(f"real-time factor (simulated s per wall s), best of {3 * args.repeats} runs:")
    print(f"  flare_final_mil through 5 FMUs      {rtf_demo:8.1f}x")
    print(f"  5 pass-through FMUs, same wiring    {rtf_floor:8.1f}x  (the fmpy/pythonfmu floor)")
    print(f"  direct Python simulation            {rtf_direct:8.1f}x")
    print(f"demo cost / floor cost: {rtf_floor / rtf_demo:.2f}  (goal <= 2)")
    print(f"demo cost / direct Python cost: {rtf_direct / rtf_demo:.2f}")
    print(f"demo real-time factor >= 50: {'yes' if rtf_demo >= 50 else 'NO'}")


if __name__ == "__main__":
    main()
