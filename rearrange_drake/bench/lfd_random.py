"""bench lfd-random: the paper's Fig. 9/10 and Table 3 experiments on its own demonstrations.

Random start/goal frame pairs in the demonstrations' workspace [-1, 1]^2, orientations drawn
from [0, 360) degrees. A path is feasible when it is finite, stays inside the workspace limits
(|x|, |y| <= 1.2, the paper's range), and starts and ends within `--tol` of its frames.

- ours vs tpgmm: ours is relevance selection, workspace-aware (a demonstration whose transfer
  leaves the workspace is dropped when the path would) on the oriented dataset the planner
  picks (left->right or right->left by the move's direction; short below 200 camera pixels =
  0.625 units, long above, as in the paper's set-up), falling back to the other length of the
  same direction when that path still leaves the workspace; tpgmm is classic TPGMM on the
  picked dataset (all demonstrations, no workspace);
- ours_mixed: ours on the mixed dataset alone (paper Fig. 10);
- by distance: 50-200 pixel moves (paper Table 3), ours on the short and on the long dataset
  alone, and the planner's choice with its fallback (`ours_min_feasible_share_by_distance` is
  its worst distance).
Speed: fit + selection + reproduction of one 200-point path from 25 demonstrations.
"""

import math
import statistics
import time
from pathlib import Path

import numpy as np

from rearrange_drake.bench import positive_float, positive_int, result, steps, target

PIXELS_PER_UNIT = 320.0  # the paper's camera: [-1, 1] spans 640 pixels
SHORT_BELOW = 200.0 / PIXELS_PER_UNIT
DISTANCES_PX = (50, 75, 100, 150, 200)
WORKSPACE = 1.2


def add_arguments(parser) -> None:
    default = Path(__file__).resolve().parents[3] / "shared" / "data" / "paper_demos"
    parser.add_argument("--data", default=str(default), help="folder with datosIzq, datosDch, ...")
    parser.add_argument("--pairs", type=positive_int, default=100,
                        help="random pairs per experiment")
    parser.add_argument("--tol", type=positive_float, default=0.05,
                        help="start/end tolerance (units)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random pairs")
    parser.add_argument("--timing-repeats", type=positive_int, default=15,
                        help="paths timed per method (the median counts)")


def feasible(path: np.ndarray, start, goal, tol: float) -> bool:
    return bool(np.all(np.isfinite(path)) and np.abs(path).max() <= WORKSPACE
                and np.linalg.norm(path[0] - start) <= tol
                and np.linalg.norm(path[-1] - goal) <= tol)


def _datasets(folder: Path) -> dict:
    from rearrange_drake.lfd.demos import load_paper_demos
    names = {("left_to_right", "long"): "datosIzq", ("right_to_left", "long"): "datosDch",
             ("left_to_right", "short"): "datosIzq75", ("right_to_left", "short"): "datosDch75",
             ("mixed", "long"): "datosMix"}
    return {key: load_paper_demos(folder / name) for key, name in names.items()}


def _config(tol: float = 0.05):
    from rearrange_drake.lfd.relevance import LfdConfig
    return LfdConfig(workspace=((-WORKSPACE, -WORKSPACE), (WORKSPACE, WORKSPACE)),
                     end_tolerance=tol)


def _path(demos, frames, select: bool):
    """Ours (select=True, workspace-aware) or classic TPGMM (select=False) on one dataset."""
    from rearrange_drake.lfd.relevance import LfdConfig, generate_path
    times = np.linspace(demos[0].t[0], demos[0].t[-1], len(demos[0].t))
    config = _config() if select else LfdConfig()
    return generate_path(demos, frames, times, config, select=select).path


def _planned_path(datasets, frames):
    """Ours as the planner runs it: the picked dataset, then its fallback."""
    from rearrange_drake.lfd.relevance import generate_path_from
    return generate_path_from(datasets, frames, _config())[0].path


def _other(key):
    return (key[0], "long" if key[1] == "short" else "short")


def _frames(start, goal, rng):
    from rearrange_drake.lfd.tpgmm import TaskFrame
    a0, a1 = rng.uniform(0, 2 * math.pi, 2)
    return [TaskFrame.planar(start, a0), TaskFrame.planar(goal, a1)]


def run(args) -> dict:
    from rearrange_drake.lfd.demos import movement_direction

    sets = _datasets(Path(args.data))
    rng = np.random.default_rng(args.seed)
    cases = []
    hits = {"ours": [], "tpgmm": [], "ours_mixed": []}
    for k in steps(range(args.pairs), args.pairs, args, "random pairs"):
        start, goal = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        frames = _frames(start, goal, rng)
        d = float(np.linalg.norm(goal - start))
        key = (movement_direction(start, goal), "short" if d < SHORT_BELOW else "long")
        paths = {"ours": _planned_path([sets[key], sets[_other(key)]], frames),
                 "tpgmm": _path(sets[key], frames, False),
                 "ours_mixed": _path(sets[("mixed", "long")], frames, True)}
        for method, path in paths.items():
            ok = feasible(path, start, goal, args.tol)
            hits[method].append(ok)
            cases.append({"experiment": "random", "pair": k, "method": method,
                          "dataset": "/".join(key) if method != "ours_mixed" else "mixed/long",
                          "distance": round(d, 4), "feasible": ok})

    by_distance = {}
    for px in steps(DISTANCES_PX, len(DISTANCES_PX), args, "distances"):
        d = px / PIXELS_PER_UNIT
        for k in range(args.pairs):
            for _ in range(1000):  # bounded rejection: the goal must stay in the workspace
                start = rng.uniform(-1, 1, 2)
                heading = rng.uniform(0, 2 * math.pi)
                goal = start + d * np.array([math.cos(heading), math.sin(heading)])
                if np.abs(goal).max() <= 1:
                    break
            frames = _frames(start, goal, rng)
            direction = movement_direction(start, goal)
            for length in ("short", "long"):
                ok = feasible(_path(sets[(direction, length)], frames, True), start, goal,
                              args.tol)
                by_distance.setdefault((px, length), []).append(ok)
                cases.append({"experiment": "distance", "distance_px": px, "pair": k,
                              "dataset": f"{direction}/{length}", "feasible": ok})
            pick = (direction, "short" if d < SHORT_BELOW else "long")
            ok = feasible(_planned_path([sets[pick], sets[_other(pick)]], frames), start, goal,
                          args.tol)
            by_distance.setdefault((px, "planned"), []).append(ok)
            cases.append({"experiment": "distance", "distance_px": px, "pair": k,
                          "dataset": "planned", "feasible": ok})

    timing = {}
    demos = sets[("left_to_right", "long")]
    frames = _frames(np.array([-0.6, 0.1]), np.array([0.6, -0.2]), np.random.default_rng(1))
    for method, select in (("ours", True), ("tpgmm", False)):
        _path(demos, frames, select)  # warm-up
        samples = []
        for _ in range(args.timing_repeats):
            t0 = time.perf_counter()
            _path(demos, frames, select)
            samples.append((time.perf_counter() - t0) * 1e3)
        timing[method] = statistics.median(samples)

    metrics = {f"{m}_feasible_share": float(np.mean(v)) for m, v in hits.items()}
    for px in DISTANCES_PX:
        for length in ("short", "long", "planned"):
            metrics[f"ours_{length}_feasible_share_{px}px"] = float(np.mean(by_distance[(px, length)]))
    metrics["ours_min_feasible_share_by_distance"] = float(min(
        metrics[f"ours_planned_feasible_share_{px}px"] for px in DISTANCES_PX))
    metrics["fit_reproduce_ms_median"] = timing["ours"]
    metrics["tpgmm_fit_reproduce_ms_median"] = timing["tpgmm"]
    metrics["ours_to_tpgmm_time_ratio"] = timing["ours"] / timing["tpgmm"]
    targets = {
        "ours_feasible_share": target(metrics["ours_feasible_share"], ">=", 0.99),
        "ours_min_feasible_share_by_distance": target(
            metrics["ours_min_feasible_share_by_distance"], ">=", 0.99),
        "fit_reproduce_ms_median": target(metrics["fit_reproduce_ms_median"], "<=", 50.0),
    }
    return result("lfd-random", metrics, targets, cases)


def report(res: dict) -> str:
    m = res["metrics"]
    rows = ["distance (px)   " + "  ".join(f"{px:>5d}" for px in DISTANCES_PX)]
    for length in ("short", "long", "planned"):
        rows.append(f"ours {length:7s}    " + "  ".join(
            f"{m[f'ours_{length}_feasible_share_{px}px']:5.2f}" for px in DISTANCES_PX))
    rows.append("paper: right short 98 98 98 95 93 %, right long 0 0 12 75 96 %; "
                "Fig. 9 ours 96 % vs TPGMM 47 %; Fig. 10 oriented 96 % vs mixed 68 %")
    return "\n".join(rows)
