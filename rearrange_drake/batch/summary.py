"""A batch's summary: bench e2e's metrics over the runs' figures, its targets, and the
benchmark JSON shape of shared/DESIGN.md (`summary.json`, `bench e2e --json`)."""

import math
import statistics

import numpy as np

TARGETS = {
    "within_tolerance_share": (">=", 1.0),
    "position_error_cm_mean": ("<=", 0.3), "position_error_cm_max": ("<=", 0.5),
    "yaw_error_rad_mean": ("<=", 0.01), "yaw_error_rad_max": ("<=", 0.02),
    "bystander_disturbance_mm_max": ("<=", 5.0),
    # Issue 17: unplanned arm contacts at most 1 per 10 objects, none pushing over 2 mm;
    # every object left untidied reported with its reason.
    "collisions_per_10_objects": ("<=", 1.0), "collision_push_mm_max": ("<=", 2.0),
    "untidied_without_reason_total": ("<=", 0),
    "wall_s_4_objects_median": ("<=", 90.0),
    # Issue 19: faster runs, and a batch that scales and loses nothing.
    "realtime_factor_median": (">=", 2.0),
    "robot_s_per_object_median": ("<=", 6.0),
    "scaling_2_workers": (">=", 1.8),
    "runs_lost": ("<=", 0),
}
PER_SETUP = ("within_tolerance_share", "position_error_cm_mean", "wall_s_median",
             "robot_s_per_object_median")


def summarize(cases: list[dict]) -> dict:
    """bench e2e's metrics over runs' figures (task.figures): errors pooled over objects,
    medians over runs."""
    pos = [e for c in cases for e in c["position_error_cm"]]
    yaw = [e for c in cases for e in c["yaw_error_rad"]]
    n = sum(c["objects"] for c in cases)
    four = [c["wall_s"] for c in cases if c["objects"] == 4]
    stat = lambda f, v: float(f(v)) if v else math.nan
    present = lambda key: [c[key] for c in cases if c.get(key) is not None]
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
        "collisions_per_10_objects": (10 * sum(c.get("collisions", 0) for c in cases) / n
                                      if n else math.nan),
        # arms touching themselves or each other (report.arm_self_contacts): no plan means one
        "arm_self_contacts_total": sum(c.get("arm_self_contacts", 0) for c in cases),
        "untidied_without_reason_total": sum(c.get("untidied_without_reason", 0)
                                             for c in cases),
        "objects_without_goal": sum(c["no_goal"] for c in cases),
        "unmovable_total": sum(c["unmovable"] for c in cases),
        "runs_with_buffer_moves": sum(c["buffer_moves"] > 0 for c in cases),
        "rounds_mean": stat(np.mean, [c["rounds"] for c in cases]),
        "arms_together_s_total": sum(c.get("arms_together_s", 0.0) for c in cases),
        "wall_s_4_objects_median": stat(statistics.median, four),
        "wall_s_median": stat(statistics.median, [c["wall_s"] for c in cases]),
        "realtime_factor_median": stat(statistics.median, [c["realtime_factor"] for c in cases]),
        # Issue 17: per run, the robot's simulated time per object it moved and the wall time
        # per object on the table (runs where nothing moved have no robot figure).
        "robot_s_per_object_median": stat(statistics.median, present("robot_s_per_object")),
        "wall_s_per_object_median": stat(statistics.median, present("wall_s_per_object")),
    }


def target(value: float, op: str, limit: float) -> dict:
    """{"op", "value", "met"} of a metric against its limit (as bench.target)."""
    met = value >= limit if op == ">=" else value <= limit
    return {"op": op, "value": limit, "met": bool(met)}


def targets_of(metrics: dict) -> dict:
    """Each target whose metric exists and is a number (NaN: no run measured it)."""
    return {k: target(metrics[k], op, v) for k, (op, v) in TARGETS.items()
            if k in metrics and not math.isnan(metrics[k])}


def case_row(record: dict) -> dict:
    """A run's figures for a benchmark's cases: the per-object lists as their maxima, and
    where it came from (key, seed, grid)."""
    row = {k: v for k, v in record.items() if k not in ("position_error_cm", "yaw_error_rad",
                                                       "status", "digest", "traceback")}
    row["position_error_cm_max"] = max(record["position_error_cm"], default=math.nan)
    row["yaw_error_rad_max"] = max(record["yaw_error_rad"], default=math.nan)
    return row


def result(name: str, records: list[dict], extra: dict, batch: dict) -> dict:
    """The benchmark JSON of a batch's successful runs' records: metrics (with per-setup
    ones and `extra`, e.g. runs_lost), targets, the cases, and `batch`: how it ran (engine,
    jobs, address, counts) and the metrics of each --grid combination."""
    metrics = summarize(records)
    for setup in sorted({c["setup"] for c in records}):
        part = summarize([c for c in records if c["setup"] == setup])
        for key in PER_SETUP:
            metrics[f"{setup}_{key}"] = part[key]
    metrics.update(extra)
    combos = []
    grid_of = lambda c: tuple((c.get("grid") or {}).items())
    for grid in _unique(grid_of(c) for c in records):
        if grid:
            part = [c for c in records if grid_of(c) == grid]
            combos.append({"grid": dict(grid), "metrics": summarize(part)})
    if combos:
        batch = {**batch, "grid": combos}
    return {"benchmark": name, "metrics": metrics, "targets": targets_of(metrics),
            "cases": [case_row(c) for c in records], "batch": batch}


def _unique(items):
    seen = []
    for item in items:
        if item not in seen:
            seen.append(item)
    return seen


def report(res: dict) -> str:
    """One line per run: objects within tolerance, errors, moves, retries, contacts,
    bystanders, robot seconds per object, wall time, real-time factor."""
    lines = [("case                          obj  in-tol  pos max cm  yaw max   moves buf  "
              "retry  hits  bystander mm  robot s/obj  wall s  rtf")]
    for c in res["cases"]:
        robot = c.get("robot_s_per_object")
        grid = c.get("grid") or {}
        name = c["case"] + (f" [{','.join(str(v) for v in grid.values())}]" if grid else "")
        lines.append(f"{name[:28]:28s}  {c['objects']:3d}  {c['within_tolerance']:3d}/"
                     f"{c['objects']:<2d}  {c['position_error_cm_max']:10.2f}  "
                     f"{c['yaw_error_rad_max']:7.4f}  {c['moves']:5d} {c['buffer_moves']:3d}  "
                     f"{c['grasp_retries']:5d}  {c.get('collisions', 0):4d}  "
                     f"{c['bystander_disturbance_mm']:12.1f}  "
                     f"{robot if robot is not None else math.nan:11.1f}  "
                     f"{c['wall_s']:6.1f}  {c['realtime_factor']:.2f}")
    machine = (res.get("batch") or {}).get("machine")
    if machine:  # bench e2e: the machine's speed, to read the wall times against
        lines.append(f"machine reference {machine['reference_s_before']:.3f} s before, "
                     f"{machine['reference_s_after']:.3f} s after ({machine['reference']})")
    allocator = (res.get("batch") or {}).get("allocator")
    if allocator:  # the wall times depend on it too (batch/allocator.py)
        lines.append(f"workers' allocator: {allocator}")
    combos = (res.get("batch") or {}).get("grid", [])
    if combos:  # a parameter study: the headline figures per grid combination
        keys = ("runs", "within_tolerance_share", "position_error_cm_mean",
                "yaw_error_rad_mean", "robot_s_per_object_median", "realtime_factor_median")
        lines.append("grid  " + "  ".join(keys))
        for combo in combos:
            values = "  ".join(f"{combo['metrics'][k]:.4g}" for k in keys)
            lines.append(" ".join(f"{k}={v}" for k, v in combo["grid"].items()) + "  " + values)
    return "\n".join(lines)
