"""bench e2e: whole runs in physics, every scenario in scenarios/ and seeded random tables.

Each case is `run_scenario` as the `run` command does it (no replay page): perception,
imagination, planning and execution with closed-loop corrections. Random tables hold 3-6
objects from the whole catalogue, for each arm setup (UR3, TIAGo, both); among each setup's
tables at least one needs a buffer move: if none of the drawn seeds does, seeds are scanned
(a bounded search) for one whose first plan holds a buffer move, and it replaces the last table.

Errors are against the imagined goal, in the plant (not as observed). Runs go in parallel
processes with --jobs (each one is single-threaded).
"""

import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from rearrange_drake.bench import (BenchArgumentError, count, nonnegative_float, positive_int,
                                   result, steps, target)

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
SETUPS = {  # the arm mounts of the shipped scenarios
    "ur3": [{"kind": "ur3", "base_xyz": [0.0, -0.42, 0.75], "base_yaw_deg": 90}],
    "tiago": [{"kind": "tiago", "base_xyz": [0.0, 0.62, 0.0], "base_yaw_deg": -90}],
}
SETUPS["both"] = SETUPS["ur3"] + SETUPS["tiago"]
MAX_BUFFER_SEEDS = 20  # seeds scanned at most for a table that needs a buffer move
# --randomize: the world the robot's nominal models must cope with (scenario key `world`).
RANDOM_WORLD = {"friction": [0.5, 1.0], "mass_scale": 0.2, "com_offset": 0.005,
                "size_scale": 0.03, "table_height": 0.01}
TARGETS = {
    "within_tolerance_share": (">=", 1.0),
    "position_error_cm_mean": ("<=", 0.3), "position_error_cm_max": ("<=", 0.5),
    "yaw_error_rad_mean": ("<=", 0.01), "yaw_error_rad_max": ("<=", 0.02),
    "bystander_disturbance_mm_max": ("<=", 5.0),
    "wall_s_4_objects_median": ("<=", 90.0),
}


def add_arguments(parser) -> None:
    parser.add_argument("--scenarios", default=str(SCENARIOS),
                        help="folder of scenario files, each run once ('' for none)")
    parser.add_argument("--tables", type=count, default=20, help="random tables per arm setup")
    parser.add_argument("--setups", default="ur3,tiago,both",
                        help="comma-separated arm setups for the random tables: ur3, tiago, both")
    parser.add_argument("--seed", type=int, default=0, help="first random table's seed")
    parser.add_argument("--duration", type=nonnegative_float, default=200.0,
                        help="simulated seconds each run may take at most "
                             "(simulation.max_duration; 0: each run's automatic cap)")
    parser.add_argument("--jobs", type=positive_int, default=1,
                        help="runs in parallel (processes)")
    parser.add_argument("--keep", default="", help="folder to keep each run's outputs in")
    parser.add_argument("--noise", default="none",
                        help="camera model preset of every case: none, kinect, d435")
    parser.add_argument("--randomize", action="store_true",
                        help="an uncertain world in every case (RANDOM_WORLD: masses, centres "
                             "of mass, sizes, frictions, table height)")


def random_table(setup: str, seed: int, duration: float) -> dict:
    """A random table's scenario (as raw YAML data): 3-6 objects, seeded; at most `duration`
    simulated seconds (0: the automatic cap)."""
    n = 3 + seed % 4
    return {"name": f"random_{setup}_{seed}", "seed": seed, "robots": SETUPS[setup],
            "random_objects": {"count": n}, "simulation": {"max_duration": duration},
            "outputs": {"replay": False}}


def first_plan_has_buffer(raw: dict) -> bool:
    """Whether the table's first plan holds a buffer move: the run's own diagram, simulated
    only until that plan exists (the arms park, the camera captures, imagination and the
    planner answer), so the preview is what the run will do."""
    from rearrange_drake.run import build_simulation
    from rearrange_drake.scenario import scenario_from_dict

    _, rearrangement, _, simulator = build_simulation(
        scenario_from_dict(raw, f"<bench e2e {raw['name']}>"))
    context = simulator.get_mutable_context()
    planner_context = rearrangement.planner.GetMyContextFromRoot(context)
    simulator.Initialize()
    for k in range(1, 51):  # bounded: the first plan comes within a few simulated seconds
        simulator.AdvanceTo(0.2 * k)
        plan = rearrangement.planner.GetOutputPort("plan").Eval(planner_context)
        if plan.plan_id > 0:
            return any(m.buffer for m in plan.moves)
    return False


def _tables(args, overrides) -> list[dict]:
    """(setup, raw scenario data) of each random table, the --set overrides applied."""
    from rearrange_drake.scenario import apply_overrides
    setups = [s.strip() for s in args.setups.split(",") if s.strip()]
    for s in setups:
        if s not in SETUPS:
            raise BenchArgumentError(f"--setups: unknown arm setup {s!r} (ur3, tiago, both)")
    table = lambda setup, seed: apply_overrides(random_table(setup, seed, args.duration),
                                                overrides)
    tables = []
    for setup in setups:
        drawn = [table(setup, args.seed + k) for k in range(args.tables)]
        if drawn and not any(first_plan_has_buffer(raw) for raw in drawn):
            for k in range(args.tables, args.tables + MAX_BUFFER_SEEDS):
                raw = table(setup, args.seed + k)
                if first_plan_has_buffer(raw):
                    drawn[-1] = raw
                    break
        tables += [(setup, raw) for raw in drawn]
    return tables


def world_overrides(noise: str, randomize: bool) -> list[str]:
    """--set items that give a case the camera model and world of --noise and --randomize."""
    items = [f"camera.noise={noise}"]
    if randomize:
        items += [f"world.{key}={value}" for key, value in RANDOM_WORLD.items()]
    return items


def run_case(case: tuple) -> dict:
    """One run: (kind, setup, scenario path or raw data, keep folder, --set items for a file)
    -> its figures."""
    from rearrange_drake.run import run_scenario
    from rearrange_drake.scenario import load_scenario, scenario_from_dict

    kind, setup, source, keep, overrides = case
    if kind == "file":
        scenario = load_scenario(source, ["outputs.replay=false", *overrides])
    else:
        scenario = scenario_from_dict(source, f"<bench e2e {source['name']}>")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(keep) / scenario.name if keep else Path(tmp) / "run"
        start = time.perf_counter()
        report = run_scenario(scenario, out)
        wall = time.perf_counter() - start
    ex, objects, totals = report.execution, report.objects, report.totals
    mm = lambda m: 1000 * m if m is not None else 0.0  # none: no bystander, no contact
    return {
        "case": scenario.name, "setup": setup, "objects": len(objects),
        "within_tolerance": totals["within_tolerance"],
        "position_error_cm": [100 * o["position_error_m"] for o in objects
                              if o["position_error_m"] is not None],
        "yaw_error_rad": [o["yaw_error_rad"] for o in objects if o["yaw_error_rad"] is not None],
        "no_goal": sum(o["goal"] is None for o in objects),
        "unmovable": len(ex["unmovable"]), "moves": len(ex["moves"]),
        "buffer_moves": sum(m["buffer"] for m in ex["moves"]),
        "rounds": ex["rounds"], "grasp_retries": ex["grasp_retries"],
        "arms_together_s": ex["arms_together_s"],
        "bystander_disturbance_mm": mm(totals["bystander_disturbance_m_max"]),
        "collisions": totals["collisions"],
        "collision_push_mm": mm(totals["collision_push_m_max"]),
        "end": report.ending, "exit_status": report.exit_status,
        "sim_s": round(report.sim_time_s, 3), "wall_s": round(wall, 2),
        "realtime_factor": round(report.realtime_factor or 0.0, 3),
        "stage_s": report.timings["stage_s"],
    }


def _summary(cases: list[dict]) -> dict:
    pos = [e for c in cases for e in c["position_error_cm"]]
    yaw = [e for c in cases for e in c["yaw_error_rad"]]
    n = sum(c["objects"] for c in cases)
    four = [c["wall_s"] for c in cases if c["objects"] == 4]
    stat = lambda f, v: float(f(v)) if v else math.nan
    return {
        "runs": len(cases), "objects": n,
        "within_tolerance_share": sum(c["within_tolerance"] for c in cases) / n if n else math.nan,
        "position_error_cm_mean": stat(np.mean, pos), "position_error_cm_max": stat(np.max, pos),
        "yaw_error_rad_mean": stat(np.mean, yaw), "yaw_error_rad_max": stat(np.max, yaw),
        "bystander_disturbance_mm_max": max((c["bystander_disturbance_mm"] for c in cases),
                                            default=math.nan),
        "grasp_retries_total": sum(c["grasp_retries"] for c in cases),
        "collisions_total": sum(c.get("collisions", 0) for c in cases),
        "collision_push_mm_max": max((c["collision_push_mm"] for c in cases), default=math.nan),
        "objects_without_goal": sum(c["no_goal"] for c in cases),
        "unmovable_total": sum(c["unmovable"] for c in cases),
        "runs_with_buffer_moves": sum(c["buffer_moves"] > 0 for c in cases),
        "rounds_mean": stat(np.mean, [c["rounds"] for c in cases]),
        "arms_together_s_total": sum(c.get("arms_together_s", 0.0) for c in cases),
        "wall_s_4_objects_median": stat(statistics.median, four),
        "wall_s_median": stat(statistics.median, [c["wall_s"] for c in cases]),
        "realtime_factor_median": stat(statistics.median, [c["realtime_factor"] for c in cases]),
    }


def run(args) -> dict:
    from rearrange_drake.sensor_noise import PRESETS
    if args.noise not in PRESETS:
        raise BenchArgumentError(f"--noise: unknown preset {args.noise!r} "
                                 f"(known: {', '.join(PRESETS)})")
    overrides = world_overrides(args.noise, args.randomize)
    cases = []
    if args.scenarios:
        folder = Path(args.scenarios)
        if not folder.is_dir():
            raise BenchArgumentError(f"--scenarios {folder}: no such folder")
        # --duration is each file's cap too (random tables carry theirs, random_table).
        cap = [f"simulation.max_duration={args.duration}"] if args.duration > 0 else []
        cases += [("file", "scenario", str(p), args.keep, [*overrides, *cap])
                  for p in sorted(folder.glob("*.yaml"))]
    if args.tables < 0 or args.jobs < 1:
        raise BenchArgumentError("--tables must be >= 0 and --jobs >= 1")
    cases += [("table", setup, raw, args.keep, ()) for setup, raw in _tables(args, overrides)]
    if not cases:
        raise BenchArgumentError("nothing to run: --scenarios '' and --tables 0")
    if args.jobs > 1:
        import multiprocessing
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            done = list(steps(pool.imap(run_case, cases, chunksize=1), len(cases), args))
    else:
        done = [run_case(c) for c in steps(cases, len(cases), args)]
    metrics = _summary(done)
    for setup in sorted({c["setup"] for c in done}):
        part = _summary([c for c in done if c["setup"] == setup])
        for key in ("within_tolerance_share", "position_error_cm_mean", "wall_s_median"):
            metrics[f"{setup}_{key}"] = part[key]
    targets = {k: target(metrics[k], op, v) for k, (op, v) in TARGETS.items()
               if not math.isnan(metrics[k])}
    for c in done:  # keep the JSON small: per-object lists as figures
        c["position_error_cm_max"] = max(c.pop("position_error_cm"), default=math.nan)
        c["yaw_error_rad_max"] = max(c.pop("yaw_error_rad"), default=math.nan)
    return result("e2e", metrics, targets, done)


def report(res: dict) -> str:
    lines = [("case                          obj  in-tol  pos max cm  yaw max   moves buf  "
              "retry  hits  bystander mm  wall s  rtf")]
    for c in res["cases"]:
        lines.append(f"{c['case'][:28]:28s}  {c['objects']:3d}  {c['within_tolerance']:3d}/"
                     f"{c['objects']:<2d}  {c['position_error_cm_max']:10.2f}  "
                     f"{c['yaw_error_rad_max']:7.4f}  {c['moves']:5d} {c['buffer_moves']:3d}  "
                     f"{c['grasp_retries']:5d}  {c.get('collisions', 0):4d}  "
                     f"{c['bystander_disturbance_mm']:12.1f}  "
                     f"{c['wall_s']:6.1f}  {c['realtime_factor']:.2f}")
    return "\n".join(lines)
