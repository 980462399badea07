"""bench imagination: the procedural imaginer and selection on seeded random tables.

Each table (3-8 objects, as in bench perception) is rendered and perceived (geometric backend);
the imaginer proposes `--candidates` scenes, drawn with one extra object or one missing at the
given rates, as a generative model sometimes draws them (paper Table 1's categories); selection
picks the goal. Reach: the arms of the mixed two-arm scenario. Reported: the share of exact /
approximate / invalid candidates, of tables with a valid goal, tidiness before and after,
seconds per 10 candidates (everything: building the renderer for the table's objects,
rendering, perceiving and selecting), and the goal-extraction error of the chosen scenes
(goals read from the image against the poses the layout generator intended).
"""

import math
import statistics
import time
from pathlib import Path

import numpy as np

from rearrange_drake.bench import positive_int, result, share, steps, target

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "mixed_two_arms.yaml"


def add_arguments(parser) -> None:
    parser.add_argument("--tables", type=positive_int, default=50, help="random tables")
    parser.add_argument("--candidates", type=positive_int, default=10,
                        help="imagined scenes per table")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random tables")
    parser.add_argument("--extra-rate", type=share, default=0.2,
                        help="share of scenes drawn with one extra object")
    parser.add_argument("--missing-rate", type=share, default=0.1,
                        help="share of scenes drawn with one object missing")


def run(args) -> dict:
    from rearrange_drake.bench.perception import random_table
    from rearrange_drake.imagination.imagine import (ProceduralImaginer, goal_extraction_errors,
                                                     imagine_goal)
    from rearrange_drake.imagination.tidiness import tidiness
    from rearrange_drake.models import load_catalogue
    from rearrange_drake.perception.observe import observe, scene_reader
    from rearrange_drake.perception.segmenters import GeometricSegmenter
    from rearrange_drake.rendering import LayoutRenderer
    from rearrange_drake.robots import one_arm_reaches
    from rearrange_drake.scenario import CameraSpec, ImaginationSpec, Scenario, load_scenario
    from rearrange_drake.station import make_station

    catalogue = load_catalogue()
    periods = {k: c.symmetry_period() for k, c in catalogue.items()}
    arms = load_scenario(DEFAULT_SCENARIO)
    reach = lambda a, b: one_arm_reaches(arms.robots, a, b)
    spec = ImaginationSpec(candidates=args.candidates, extra_object_rate=args.extra_rate,
                           missing_object_rate=args.missing_rate)
    imaginer = ProceduralImaginer(spec, LayoutRenderer)
    segmenter = GeometricSegmenter()
    read = scene_reader(segmenter)
    rng = np.random.default_rng(args.seed)
    categories, cases, seconds, tidy0, tidy1, pos_err, yaw_err = [], [], [], [], [], [], []
    valid = 0
    for k in steps(range(args.tables), args.tables, args, "tables"):
        specs = random_table(rng, catalogue, int(rng.integers(3, 9)))
        station = make_station(Scenario(name=f"table{k}", robots=[], objects=specs,
                                        camera=CameraSpec().noise_free()))
        context = station.diagram.CreateDefaultContext()
        port = lambda n: np.array(station.diagram.GetOutputPort(n).Eval(context).data)
        obs = observe(port("camera.color_image"), port("camera.depth_image"),
                      station.camera_model(), segmenter)
        start = time.perf_counter()
        goal = imagine_goal(obs, imaginer, read, spec, np.random.default_rng([args.seed, k]),
                            reach)
        seconds.append((time.perf_counter() - start) * 10.0 / args.candidates)
        categories += [c.category for c in goal.candidates]
        tidy0.append(tidiness([(s.label, s.xy, math.radians(s.yaw_deg)) for s in specs]))
        record = {"table": k, "objects": len(specs), "observed": obs.labels(),
                  "valid": goal.valid, "reason": goal.reason,
                  "categories": [c.category for c in goal.candidates],
                  "seconds": round(seconds[-1], 3)}
        if goal.valid:
            valid += 1
            tidy1.append(goal.tidiness)
            # Goal extraction: the chosen scene read back against the layout it came from.
            chosen = imaginer.last_candidates[goal.chosen]
            chosen_obs = observe(chosen.rgb, chosen.depth, obs.camera, segmenter)
            errors = goal_extraction_errors(chosen, chosen_obs, periods)
            pos_err += [1000 * e[0] for e in errors]
            yaw_err += [math.degrees(e[1]) for e in errors]
            record["tidiness"] = round(goal.tidiness, 4)
        cases.append(record)
    n = max(len(categories), 1)
    share = lambda c: categories.count(c) / n
    metrics = {
        "exact_share": share("exact"), "approx_share": share("approx"),
        "invalid_share": share("invalid"), "valid_goal_share": valid / max(args.tables, 1),
        "tidiness_initial_mean": float(np.mean(tidy0)),
        "tidiness_chosen_mean": float(np.mean(tidy1)) if tidy1 else float("nan"),
        "seconds_per_10_candidates_median": statistics.median(seconds),
        "goal_error_mm_median": float(np.median(pos_err)) if pos_err else float("nan"),
        "goal_error_deg_median": float(np.median(yaw_err)) if yaw_err else float("nan"),
    }
    targets = {
        "seconds_per_10_candidates_median": target(metrics["seconds_per_10_candidates_median"],
                                                   "<=", 2.0),
        "goal_error_mm_median": target(metrics["goal_error_mm_median"], "<=", 2.0),
        "goal_error_deg_median": target(metrics["goal_error_deg_median"], "<=", 1.0),
    }
    return result("imagination", metrics, targets, cases)
