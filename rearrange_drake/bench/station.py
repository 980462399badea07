"""bench station: simulated seconds per wall second of the two-arm scenario.

The camera renders only on request: one capture (colour, depth, label) halfway through each
repeat, as perception would ask for one. The renderer's one-off start-up (the first frame) is
timed apart as `first_render_s`. No Meshcat; the arms hold home under gravity.
"""

import statistics
import time
from pathlib import Path

from rearrange_drake.bench import positive_float, positive_int, result, steps, target

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "mixed_two_arms.yaml"


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO),
                        help="scenario to simulate (the mixed two-arm table)")
    parser.add_argument("--duration", type=positive_float, default=2.0,
                        help="simulated seconds per repeat")
    parser.add_argument("--repeats", type=positive_int, default=3,
                        help="repeats; the median real-time factor counts")


def run(args) -> dict:
    from rearrange_drake.scenario import load_scenario
    from rearrange_drake.station import home_simulator, make_station

    scenario = load_scenario(args.scenario, [f"simulation.max_duration={args.duration}"])
    cases = []
    for k in steps(range(args.repeats), args.repeats, args, "repeats"):
        station = make_station(scenario)
        simulator = home_simulator(station)
        context = simulator.get_mutable_context()
        station_context = station.diagram.GetMyContextFromRoot(context)

        def capture():
            for port in ("camera.color_image", "camera.depth_image", "camera.label_image"):
                station.diagram.GetOutputPort(port).Eval(station_context)

        start = time.perf_counter()
        capture()
        first_render = time.perf_counter() - start
        simulator.Initialize()
        start = time.perf_counter()
        simulator.AdvanceTo(args.duration / 2)
        capture()
        simulator.AdvanceTo(args.duration)
        wall = time.perf_counter() - start
        cases.append({"repeat": k, "sim_s": args.duration, "wall_s": round(wall, 4),
                      "realtime_factor": round(args.duration / wall, 4),
                      "first_render_s": round(first_render, 4)})
    rtf = statistics.median(c["realtime_factor"] for c in cases)
    metrics = {"realtime_factor": rtf,
               "first_render_s": statistics.median(c["first_render_s"] for c in cases),
               "objects": len(scenario.objects), "arms": len(scenario.robots)}
    return result("station", metrics, {"realtime_factor": target(rtf, ">=", 1.0)}, cases)
