"""One run in a worker, on any engine: the scenario rebuilt from its raw data, simulated as
the `run` command does it, and its figures (bench e2e's per-run figures) returned as plain
data. An exception comes back as an error record, never raised: the batch records it and
retries; only a lost worker (killed, out of memory) is the engine's to report."""

import os
import socket
import time
import traceback
from pathlib import Path

# Fields of a run's figures that are wall-clock measurements: they differ from run to run
# and engine to engine; every other figure is the same for the same seeds
# (test_batch: test_both_engines_give_the_same_figures).
TIMING_FIELDS = ("wall_s", "realtime_factor", "stage_s", "wall_s_per_object")


def figures(report, wall_s: float, case: str, setup: str) -> dict:
    """A run's figures from its RunReport: placement errors (cm, rad; against the plant's
    true poses), moves, retries, bystanders, contacts, how it ended, times.

    robot_s: the moves' simulated seconds (each move's t_end - t_start, summed over the
    arms); objects_moved: the distinct objects they carried (a move no record names counts
    once per class); robot_s_per_object: their ratio (None where nothing moved)."""
    ex, objects, totals = report.execution, report.objects, report.totals
    mm = lambda m: 1000 * m if m is not None else 0.0  # none: no bystander, no contact
    moves = ex["moves"]
    robot_s = sum(m["t_end_s"] - m["t_start_s"] for m in moves)
    moved = {m["object"] if m["object"] is not None else f"<{m['class']}>" for m in moves}
    return {
        "case": case, "setup": setup, "objects": len(objects),
        "within_tolerance": totals["within_tolerance"],
        "position_error_cm": [100 * o["position_error_m"] for o in objects
                              if o["position_error_m"] is not None],
        "yaw_error_rad": [o["yaw_error_rad"] for o in objects if o["yaw_error_rad"] is not None],
        "no_goal": sum(o["goal"] is None for o in objects),
        # issue 17: every object left untidied says why (report.json's reason)
        "untidied_without_reason": sum(o["status"] != "within_tolerance" and not o["reason"]
                                       for o in objects),
        "unmovable": len(ex["unmovable"]), "moves": len(moves),
        "buffer_moves": sum(m["buffer"] for m in moves),
        "rounds": ex["rounds"], "grasp_retries": ex["grasp_retries"],
        "arms_together_s": ex["arms_together_s"],
        "bystander_disturbance_mm": mm(totals["bystander_disturbance_m_max"]),
        "collisions": totals["collisions"],
        "collision_push_mm": mm(totals["collision_push_m_max"]),
        "arm_self_contacts": totals["arm_self_contacts"],
        "end": report.ending, "exit_status": report.exit_status,
        "sim_s": round(report.sim_time_s, 3), "wall_s": round(wall_s, 2),
        "realtime_factor": round(report.realtime_factor or 0.0, 3),
        "robot_s": round(robot_s, 3), "objects_moved": len(moved),
        "robot_s_per_object": round(robot_s / len(moved), 3) if moved else None,
        "wall_s_per_object": round(wall_s / len(objects), 2) if objects else None,
        "stage_s": report.timings["stage_s"],
    }


def run_one(spec: dict) -> dict:
    """Simulates one run (RunSpec.to_dict()) and returns its figures; its outputs go to
    spec['keep'] when set, else none are made (run_scenario without a folder)."""
    from rearrange_drake.run import run_scenario
    from rearrange_drake.scenario import apply_overrides, scenario_from_dict

    scenario = scenario_from_dict(apply_overrides(spec["raw"], ()), spec["source"])
    start = time.perf_counter()
    report = run_scenario(scenario, Path(spec["keep"]) if spec.get("keep") else None)
    wall = time.perf_counter() - start
    return figures(report, wall, scenario.name, spec["setup"])


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def warm_up(hold_s: float = 0.0) -> str:
    """Imports what every run needs (the simulation and the scenario reader: about 1 s of a
    worker's first run otherwise) and returns the worker's id, no sooner than hold_s after it
    began. The engines' start runs it in the workers they start, so that it returns with
    them ready to run (engines.py; test_batch: test_an_engine_starts_with_its_workers_ready)."""
    began = time.monotonic()
    import rearrange_drake.run  # noqa: F401
    import rearrange_drake.scenario  # noqa: F401
    time.sleep(max(0.0, hold_s - (time.monotonic() - began)))
    return worker_id()


def execute(spec: dict, running_dir: str | None = None) -> dict:
    """The task every engine runs: {"status": "ok", figures...} or {"status": "error",
    "error": the traceback}. While it runs, running_dir (when given) holds a file
    `<slug of the key>.pid` with this worker's pid: which process runs which run (the tests
    kill a worker through it)."""
    from rearrange_drake.batch.runs import slug
    marker = Path(running_dir) / f"{slug(spec['key'])}.pid" if running_dir else None
    worker = worker_id()
    if marker is not None:
        try:
            marker.write_text(f"{os.getpid()}\n")
        except OSError:  # a worker on another machine: no shared folder, no marker
            marker = None
    try:
        record = {"status": "ok", **run_one(spec)}
    except Exception as e:  # noqa: BLE001 - any failure of a run is recorded, not fatal
        record = {"status": "error", "error": f"{type(e).__name__}: {e}",
                  "traceback": traceback.format_exc(limit=20)}
    finally:
        if marker is not None:
            marker.unlink(missing_ok=True)
    record["worker"] = worker
    return record
