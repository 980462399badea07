"""bench imagination: the procedural imaginer and selection on seeded random tables.

Each table (3-8 objects, as in bench perception) is rendered and perceived (geometric backend);
the imaginer proposes `--candidates` scenes, drawn with one extra object or one missing at the
given rates, as a generative model sometimes draws them (paper Table 1's categories); selection
picks the goal. Reach: the arms of the mixed two-arm scenario. Reported: the share of exact /
approximate / invalid candidates, of tables with a valid goal, tidiness before and after,
seconds per 10 candidates (everything: building the renderer for the table's objects,
rendering, perceiving and selecting), and the goal-extraction error of the chosen scenes
(goals read from the image against the poses the layout generator intended).

Issue 17 adds three kinds of table: dense ones (`--dense-tables`, 8-15 objects placed as a
scenario's random_objects does it, within the arms' reach, 1.5 cm apart and a third touching
a neighbour), tidy ones (`--tidy-tables`, laid out as imagination itself would), and the same
tidy tables with one object displaced. valid_goal_share is over the random and dense tables;
moves_per_object_tidy_tables counts the objects a tidy table's goal would move (beyond the
planner's tolerance), extra_moves_one_displaced_mean the moves beyond the displaced object.
"""

import math
import statistics
import time
from pathlib import Path

import numpy as np

from rearrange_drake.bench import count, positive_int, result, share, steps, target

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
    parser.add_argument("--dense-tables", type=count, default=20,
                        help="dense tables of 8-15 objects within the arms' reach")
    parser.add_argument("--tidy-tables", type=count, default=15,
                        help="tidy tables, each also run with one object displaced")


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

    def perceived(name, specs):
        station = make_station(Scenario(name=name, robots=[], objects=specs,
                                        camera=CameraSpec().noise_free()))
        context = station.diagram.CreateDefaultContext()
        port = lambda n: np.array(station.diagram.GetOutputPort(n).Eval(context).data)
        return observe(port("camera.color_image"), port("camera.depth_image"),
                       station.camera_model(), segmenter)

    def imagined(obs, k):
        start = time.perf_counter()
        goal = imagine_goal(obs, imaginer, read, spec, np.random.default_rng([args.seed, k]),
                            reach)
        return goal, (time.perf_counter() - start) * 10.0 / args.candidates

    rng = np.random.default_rng(args.seed)
    categories, cases, seconds, tidy0, tidy1, pos_err, yaw_err = [], [], [], [], [], [], []
    valid = {"random": 0, "dense": 0}
    tables = [("random", k) for k in range(args.tables)] + \
        [("dense", k) for k in range(args.dense_tables)]
    for kind, k in steps(tables, len(tables), args, "tables"):
        if kind == "random":
            specs = random_table(rng, catalogue, int(rng.integers(3, 9)))
        else:
            specs = dense_table(arms, args.seed, k)
        obs = perceived(f"{kind}{k}", specs)
        goal, secs = imagined(obs, k if kind == "random" else 10_000 + k)
        seconds.append(secs)
        categories += [c.category for c in goal.candidates if c.category != "as_found"]
        tidy0.append(tidiness([(s.label, s.xy, math.radians(s.yaw_deg)) for s in specs]))
        record = {"kind": kind, "table": k, "objects": len(specs), "observed": obs.labels(),
                  "valid": goal.valid, "reason": goal.reason,
                  "categories": [c.category for c in goal.candidates],
                  "seconds": round(seconds[-1], 3)}
        if goal.valid:
            valid[kind] += 1
            tidy1.append(goal.tidiness)
            # Goal extraction: the chosen scene read back against the layout it came from.
            if goal.candidates[goal.chosen].category != "as_found":
                chosen = imaginer.last_candidates[goal.chosen]
                chosen_obs = observe(chosen.rgb, chosen.depth, obs.camera, segmenter)
                errors = goal_extraction_errors(chosen, chosen_obs, periods)
                pos_err += [1000 * e[0] for e in errors]
                yaw_err += [math.degrees(e[1]) for e in errors]
            record["tidiness"] = round(goal.tidiness, 4)
        cases.append(record)

    def least_effort_case(kind, k, specs, key):
        """The table perceived and imagined; its case record; (observation, the indices of
        the objects its goal moves)."""
        obs = perceived(f"{kind}{k}", specs)
        goal, _ = imagined(obs, key)
        moved = moved_objects(obs, goal)
        cases.append({"kind": kind, "table": k, "objects": len(specs), "valid": goal.valid,
                      "moved": len(moved), "chosen": _chosen_category(goal)})
        return obs, moved

    # Least effort: tidy tables, then each with one object displaced.
    tidy_moves, tidy_objects, extra_moves, displaced_moved = 0, 0, [], []
    for k in steps(range(args.tidy_tables), args.tidy_tables, args, "tidy tables"):
        table_rng = np.random.default_rng([args.seed, 20_000 + k])
        specs = tidy_table(table_rng, catalogue, reach)
        if specs is None:
            cases.append({"kind": "tidy", "table": k, "error": "no tidy layout drawn"})
            continue
        obs, moved = least_effort_case("tidy", k, specs, 20_000 + k)
        tidy_moves += len(moved)
        tidy_objects += len(obs.objects)
        displaced, which = displace_one(table_rng, specs, reach)
        if displaced is None:
            cases.append({"kind": "displaced", "table": k, "error": "no spot to displace to"})
            continue
        obs, moved = least_effort_case("displaced", k, displaced, 30_000 + k)
        target_index = _observed_index(obs, displaced[which])
        extra_moves.append(len(moved - {target_index}))
        displaced_moved.append(target_index in moved)
        cases[-1]["displaced_moved"] = target_index in moved

    n = max(len(categories), 1)
    share = lambda c: categories.count(c) / n
    n_valid_tables = args.tables + args.dense_tables
    metrics = {
        "exact_share": share("exact"), "approx_share": share("approx"),
        "invalid_share": share("invalid"),
        "valid_goal_share": (valid["random"] + valid["dense"]) / max(n_valid_tables, 1),
        "valid_goal_share_random": valid["random"] / max(args.tables, 1),
        "valid_goal_share_dense": valid["dense"] / max(args.dense_tables, 1),
        "tidiness_initial_mean": float(np.mean(tidy0)),
        "tidiness_chosen_mean": float(np.mean(tidy1)) if tidy1 else float("nan"),
        "seconds_per_10_candidates_median": statistics.median(seconds),
        "goal_error_mm_median": float(np.median(pos_err)) if pos_err else float("nan"),
        "goal_error_deg_median": float(np.median(yaw_err)) if yaw_err else float("nan"),
        "moves_per_object_tidy_tables": tidy_moves / tidy_objects if tidy_objects
        else float("nan"),
        "extra_moves_one_displaced_mean": float(np.mean(extra_moves)) if extra_moves
        else float("nan"),
        "displaced_object_moved_share": float(np.mean(displaced_moved)) if displaced_moved
        else float("nan"),
    }
    targets = {
        "valid_goal_share": target(metrics["valid_goal_share"], ">=", 0.99),
        "seconds_per_10_candidates_median": target(metrics["seconds_per_10_candidates_median"],
                                                   "<=", 2.0),
        "goal_error_mm_median": target(metrics["goal_error_mm_median"], "<=", 2.0),
        "goal_error_deg_median": target(metrics["goal_error_deg_median"], "<=", 1.0),
        "moves_per_object_tidy_tables": target(metrics["moves_per_object_tidy_tables"], "<=",
                                               0.05),
        "extra_moves_one_displaced_mean": target(metrics["extra_moves_one_displaced_mean"],
                                                 "<=", 0.5),
    }
    return result("imagination", metrics, targets, cases)


def dense_table(arms, seed: int, k: int) -> list:
    """8-15 objects placed as a scenario's random_objects places them, before the arms of
    `arms` (a Scenario): within reach, 1.5 cm apart, a third against a neighbour (as many as
    reach holds: count is a bound)."""
    from rearrange_drake.scenario import scenario_from_dict

    rng = np.random.default_rng([seed, 40_000 + k])
    robots = [{"kind": r.kind, "base_xyz": list(r.base_xyz), "base_yaw_deg": r.base_yaw_deg}
              for r in arms.robots]
    raw = {"name": f"dense{k}", "seed": int(rng.integers(2**31)), "robots": robots,
           "random_objects": {"count": int(rng.integers(8, 16)), "min_gap": 0.015,
                              "touching": 0.3, "up_to": True}}
    return scenario_from_dict(raw, source=f"dense table {k}").objects


def tidy_table(rng, catalogue, reach, max_tries: int = 20):
    """3-8 random objects laid out as imagination lays out a table (layouts.propose_layout,
    every slot within some arm's reach): ObjectSpecs, or None if no draw fits (bounded)."""
    from rearrange_drake.imagination.layouts import propose_layout
    from rearrange_drake.scenario import ObjectSpec

    labels = list(catalogue)
    for _ in range(max_tries):
        drawn = [labels[rng.integers(len(labels))] for _ in range(int(rng.integers(3, 9)))]
        layout = propose_layout(drawn, rng, accept=lambda s: reach(s.xy, s.xy))
        if layout:
            return [ObjectSpec(label=s.label, xy=[float(s.xy[0]), float(s.xy[1])],
                               yaw_deg=math.degrees(s.yaw), name=f"o{i}")
                    for i, s in enumerate(layout)]
    return None


def displace_one(rng, specs, reach, max_tries: int = 400):
    """The table with one object (drawn at random) put down elsewhere, at least 8 cm from
    where it was, at a random yaw, 2 cm clear of the others, where an arm that reaches its
    place reaches it:
    (specs, its index), or (None, None) when no spot is found (bounded)."""
    import dataclasses as dc

    from rearrange_drake.geometry import inside_rectangle, obbs_overlap
    from rearrange_drake.models import TABLE_SIZE
    from rearrange_drake.scenario import object_corners

    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    which = int(rng.integers(len(specs)))
    others = [object_corners(s) for i, s in enumerate(specs) if i != which]
    for _ in range(max_tries):
        xy = rng.uniform([-half[0], -half[1]], [half[0], half[1]])
        moved = dc.replace(specs[which], xy=[float(xy[0]), float(xy[1])],
                           yaw_deg=float(rng.uniform(0, 360)))
        corners = object_corners(moved)
        if math.dist(xy, specs[which].xy) < 0.08 or not inside_rectangle(corners, half, 0.05):
            continue
        # Where one arm can carry it back: a one-arm table never needs a handover to tidy.
        if not reach(tuple(xy), tuple(specs[which].xy)) or any(obbs_overlap(corners, c, 0.02)
                                                               for c in others):
            continue
        return specs[:which] + [moved] + specs[which + 1:], which
    return None, None


def moved_objects(obs, goal) -> set:
    """Indices of the observed objects the goal would move: beyond the planner's tolerance
    of their slot (an object with no slot stays)."""
    from rearrange_drake.planning.planner import within_tolerance
    from rearrange_drake.scene import Tolerance

    if not goal.valid:
        return set()
    slots = goal.slots
    return {k for k, (o, j) in enumerate(zip(obs.objects, goal.assignment))
            if j >= 0 and not within_tolerance((*o.xy, o.yaw), (*slots[j].xy, slots[j].yaw),
                                               o.label, Tolerance())}


def _observed_index(obs, spec) -> int:
    """The observed object nearest where `spec` stands, of its class (-1 if none)."""
    near = [(math.dist(o.xy, spec.xy), k) for k, o in enumerate(obs.objects)
            if o.label == spec.label]
    return min(near)[1] if near else -1


def _chosen_category(goal) -> str | None:
    return goal.candidates[goal.chosen].category if goal.valid else None
