"""RunReport: what a run did, as JSON a person (or a script) can check.

Every figure is SI (m, rad, s) with its unit in its key's name (`xyz_m`, `yaw_rad`,
`t_start_s`); every yaw lies in (-pi, pi]; a figure that does not exist is null, never NaN.
`report.schema.json` beside this module is the reference for every key, and each report the
tests write is validated against it (tests/test_report.py).

How a run ends (`ending.name`, ENDINGS) and what is left (per object `status` and `reason`)
decide its exit status: EXIT_TIDY only when the loop ended on its own (`done`,
`nothing_to_do`) and every reachable object is within tolerance in the plant, else
EXIT_UNFINISHED.
"""

import importlib.metadata
import json
import math
import os
import platform
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw

import rearrange_drake
from rearrange_drake.execution.state import Phase
from rearrange_drake.geometry import yaw_error
from rearrange_drake.imagination.matching import assign
from rearrange_drake.models import load_catalogue

REPORT_VERSION = 7  # 4: SI keys with units, one record per object, endings, tolerances;
# 5: the arms' contacts with themselves and each other (arm_self_contacts); 6: an object is
# within tolerance only upright (tolerances.tilt_rad); 7: each move's grasp_raise_m and
# whether it was a push (pushed)
# An object tilted further from upright than this is not in place, wherever it lies: a cup
# knocked upside down onto its goal slot had its position and yaw within tolerance
# (test_report: test_an_upturned_object_on_its_slot_is_not_within_tolerance).
UPRIGHT_TOLERANCE = 0.05  # rad
SCHEMA_PATH = Path(__file__).with_name("report.schema.json")

ENDINGS = {  # ending.name -> what it means
    "done": "the loop ended with nothing left that an arm can move",
    "nothing_to_do": "the first look found nothing to move",
    "no_goal": "imagination found no valid tidy layout",
    "max_rounds": "execution.max_rounds rounds were spent with moves still planned",
    "time_limit": "simulation.max_duration ran out before the loop ended",
}
EXIT_TIDY = 0  # every reachable object within tolerance, the loop ended on its own
EXIT_UNFINISHED = 3  # any other ending, or an object left out of tolerance
# Per object: within_tolerance, or why not. out_of_reach objects do not count against a run.
STATUSES = ("within_tolerance", "out_of_tolerance", "out_of_reach", "not_movable", "no_goal")

R_POSE = 6  # decimals of metres and radians in the report (micrometres, microradians)


def wrap_yaw(yaw: float) -> float:
    """The yaw in (-pi, pi]."""
    return math.pi - (math.pi - float(yaw)) % (2 * math.pi)


def _r(value: float, digits: int = R_POSE) -> float:
    return round(float(value), digits)


def _xy(v) -> list:
    return [_r(v[0]), _r(v[1])]


def pose2(xy, yaw: float) -> dict:
    """A pose on the table: {"xy_m", "yaw_rad"}."""
    return {"xy_m": _xy(xy), "yaw_rad": _r(wrap_yaw(yaw))}


def object_pose_record(station, plant_context, name: str) -> dict:
    """World pose of an object from the plant: xyz (m), yaw (rad, in (-pi, pi]) and tilt (rad
    from upright)."""
    X = station.plant.EvalBodyPoseInWorld(plant_context, station.object_body(name))
    rpy = RollPitchYaw(X.rotation())
    return {"xyz_m": [_r(v) for v in X.translation()],
            "yaw_rad": _r(wrap_yaw(rpy.yaw_angle())),
            "tilt_rad": _r(math.hypot(rpy.roll_angle(), rpy.pitch_angle()))}


def mean_or_none(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


def max_or_none(values) -> float | None:
    return float(np.max(values)) if len(values) else None


def versions() -> dict:
    """The versions a run was made with."""
    try:
        drake = importlib.metadata.version("drake")
    except importlib.metadata.PackageNotFoundError:  # a Drake built from source
        drake = None
    return {"rearrange_drake": rearrange_drake.__version__, "drake": drake,
            "python": platform.python_version(), "numpy": np.__version__}


# ---------------------------------------------------------------- endings

def ending_of(execution, goal, plan, last_observation) -> str:
    """How the loop ended (a key of ENDINGS): it had not ended (time_limit), rounds ran out
    with moves still planned (max_rounds), there was no layout for what it saw (no_goal), the
    first plan was already empty (nothing_to_do), or a later one was (done)."""
    if execution.phase is not Phase.DONE:
        return "time_limit"
    if plan.moves:
        return "max_rounds"
    if not goal.valid and last_observation is not None and last_observation.objects:
        return "no_goal"
    return "nothing_to_do" if execution.round == 0 else "done"


def ending_reason(name: str, execution, goal, cap: float) -> str:
    if name == "time_limit":
        return (f"the {cap:g} s limit came in round {execution.round} "
                f"({execution.phase.value}, {len(execution.records)} move(s) made)")
    if name == "no_goal":
        return goal.reason or ENDINGS[name]
    if name == "nothing_to_do":
        if not goal.valid:  # nothing was seen: imagination had nothing to imagine for
            return f"the first look found {goal.reason or 'nothing on the table'}"
        return "the first look found " + ("nothing that an arm can move" if execution.reason
                                          == "nothing more can be moved" else
                                          "every object within tolerance")
    return execution.reason or ENDINGS[name]


# ---------------------------------------------------------------- objects

MOVE_MATCH = 0.03  # m: a move picked an object up from within this of it, or put it there


def _matches(pose, xy) -> bool:
    """Whether a move's pick or place pose (empty: unknown) lies within MOVE_MATCH of xy."""
    return bool(pose) and math.hypot(pose[0] - xy[0], pose[1] - xy[1]) <= MOVE_MATCH


def move_owners(records, objects) -> list:
    """For each move record, in order, the name of the object it carried (None if none
    matches): the object of its class standing nearest its pick, within MOVE_MATCH, where
    the moves before it have put each object (a grasp that failed leaves its object where
    it was; a push may not have moved it: it may stand at either end), else one it put down
    where that object ended. Followed this way, an object's later moves (on from a buffer
    spot, a correction, a push tried again) keep its name
    (test_report: test_every_move_of_an_object_moved_through_a_buffer_keeps_its_name,
    test_a_push_tried_again_keeps_its_objects_name)."""
    where = {o["name"]: [o["initial"]["xyz_m"][:2]] for o in objects}
    owners = []
    for r in records:
        mine = [o for o in objects if o["class"] == r.label]
        near = [(min(math.hypot(r.pick[0] - xy[0], r.pick[1] - xy[1]) for xy in
                     where[o["name"]]), o["name"])
                for o in mine if any(_matches(r.pick, xy) for xy in where[o["name"]])]
        name = min(near)[1] if near else next(
            (o["name"] for o in mine if _matches(r.place, o["final"]["xyz_m"])), None)
        if name is not None and r.grasped is not False and len(r.place) == 3:
            where[name] = [*where[name], r.place[:2]] if r.push else [r.place[:2]]
        owners.append(name)
    return owners


def object_records(objects, goal, execution, plan, last_observation, tolerance,
                   ending: str) -> list[dict]:
    """One record per object (objects: name, class, initial and final plant poses): its goal
    slot (the imagined layout matched to where the objects ended), the final pose as last
    observed, errors (yaw modulo the class's symmetry) and whether they are within
    `tolerance` (the scenario's execution section), its status and why, how far it moved and
    which arms moved it (bystander: no move did)."""
    catalogue = load_catalogue()
    finals = [(o["class"], o["final"]["xyz_m"][:2], o["final"]["yaw_rad"]) for o in objects]
    match = assign(finals, [(s.label, s.xy, s.yaw) for s in goal.slots]) if goal.valid \
        else [-1] * len(objects)
    observed = [] if last_observation is None else list(last_observation.objects)
    seen = assign(finals, [(o.label, o.xy, o.yaw) for o in observed]) if observed \
        else [-1] * len(objects)
    # The plan's object indices (unmovable, moves) are the last observation's when it was
    # made from it.
    current = last_observation is not None and plan.plan_id == last_observation.capture_id
    unmovable = {k: why for k, _, why in plan.unmovable} if current else {}
    owners = move_owners(execution.records, objects)
    rows = []
    for o, j, k in zip(objects, match, seen):
        period = catalogue[o["class"]].symmetry_period()
        final = o["final"]
        row = {"name": o["name"], "class": o["class"], "symmetry": catalogue[o["class"]].symmetry,
               "initial": o["initial"], "goal": None, "final": final, "final_observed": None,
               "position_error_m": None, "yaw_error_rad": None, "within_tolerance": False}
        if k >= 0:
            row["final_observed"] = pose2(observed[k].xy, observed[k].yaw)
        if j >= 0:
            s = goal.slots[j]
            e_pos = math.hypot(final["xyz_m"][0] - s.xy[0], final["xyz_m"][1] - s.xy[1])
            e_yaw = yaw_error(final["yaw_rad"], s.yaw, period)
            row.update(goal=pose2(s.xy, s.yaw), position_error_m=_r(e_pos),
                       yaw_error_rad=_r(e_yaw),
                       within_tolerance=bool(e_pos <= tolerance.position_tolerance and
                                             e_yaw <= tolerance.yaw_tolerance and
                                             final["tilt_rad"] <= UPRIGHT_TOLERANCE))
        mine = [r for r, name in zip(execution.records, owners) if name == o["name"]]
        row["moved_m"] = _r(math.hypot(final["xyz_m"][0] - o["initial"]["xyz_m"][0],
                                       final["xyz_m"][1] - o["initial"]["xyz_m"][1]))
        row["arms"] = sorted({r.arm for r in mine})
        row["moves"] = len(mine)
        row["bystander"] = not mine
        status, reason = _status(row, goal, unmovable.get(k), ending, execution, k, current,
                                 observed[k] if k >= 0 else None, tolerance, period)
        failed = sum(r.grasped is False for r in mine)
        # Grasps that closed on nothing: a neighbour in the way, or a grasp that missed.
        if failed and status == "out_of_tolerance":
            reason += f"; {failed} of its grasps closed on nothing"
        row.update(status=status, reason=reason, reachable=status != "out_of_reach")
        rows.append(row)
    return rows


def _off(row) -> str:
    tilt = row["final"]["tilt_rad"]
    return (f"{1000 * row['position_error_m']:.1f} mm and {row['yaw_error_rad']:.3f} rad "
            f"from its goal" + (f", tilted {tilt:.2f} rad from upright"
                                if tilt > UPRIGHT_TOLERANCE else ""))


def _status(row, goal, why, ending, execution, k, current, seen, tolerance, period):
    """(status, reason) of one object record: reason is None when it is within tolerance."""
    if row["within_tolerance"]:
        return "within_tolerance", None
    if not goal.valid:
        return "no_goal", ("time ran out before a goal was imagined" if ending == "time_limit"
                           else goal.reason or "imagination found no valid tidy layout")
    if why is not None and why.startswith("no arm reaches"):
        return "out_of_reach", why
    if row["goal"] is None:
        return "no_goal", why or "no goal slot for it in the imagined scene"
    if why is not None:
        return "not_movable", why
    if ending == "time_limit":
        busy = {execution.records[b.record].object_index: b.arm for b in execution.busy
                if b.record is not None}
        queued = {m.object_index for m in execution.queue}
        if current and k in busy:
            return "out_of_tolerance", f"{_off(row)}: time ran out while {busy[k]} moved it"
        if current and k in queued:
            return "out_of_tolerance", f"{_off(row)}: time ran out before its move began"
        return "out_of_tolerance", f"{_off(row)}: time ran out"
    if ending == "max_rounds":
        return "out_of_tolerance", f"{_off(row)} when the last round was spent"
    if seen is None:
        return "out_of_tolerance", f"{_off(row)}; the last look did not see it"
    s_pos = math.hypot(seen.xy[0] - row["goal"]["xy_m"][0], seen.xy[1] - row["goal"]["xy_m"][1])
    s_yaw = yaw_error(seen.yaw, row["goal"]["yaw_rad"], period)
    if s_pos <= tolerance.position_tolerance and s_yaw <= tolerance.yaw_tolerance:
        return "out_of_tolerance", (f"{_off(row)}; the last look saw it "
                                    f"{1000 * s_pos:.1f} mm and {s_yaw:.3f} rad off, "
                                    f"within tolerance")
    return "out_of_tolerance", f"{_off(row)} after the last look"


# ---------------------------------------------------------------- moves and contacts

def _together(records) -> float:
    """Simulated seconds during which moves of two different arms ran at once."""
    total = 0.0
    for i, a in enumerate(records):
        for b in records[i + 1:]:
            if a.arm != b.arm:
                total += max(0.0, min(a.t_end, b.t_end) - max(a.t_start, b.t_start))
    return total


def move_records(records, objects) -> list[dict]:
    """Every move, the object it carried named (move_owners)."""
    out = []
    for r, name in zip(records, move_owners(records, objects)):
        out.append({"round": r.round, "object": name, "class": r.label,
                    "arm": r.arm, "buffer": r.buffer, "t_start_s": _r(r.t_start, 3),
                    "t_end_s": _r(r.t_end, 3), "waited_s": _r(r.waited, 3),
                    "grasped": r.grasped, "tracked": r.tracked,
                    "grasp_slide_m": _r(r.grasp_slide),
                    "grasp_raise_m": _r(r.grasp_raise),
                    "pushed": r.push,
                    "pick": pose2(r.pick[:2], r.pick[2]) if len(r.pick) == 3 else None,
                    "place": pose2(r.place[:2], r.place[2]) if len(r.place) == 3 else None})
    return out


EPISODE_GAP = 0.2  # s: samples of one pair further apart than this are separate contacts
CONTACT_GRACE = 0.5  # s after a move ends in which its arm may still brush its object


def collisions(touches, records, objects, edges=()) -> list[dict]:
    """Arm-object contacts that no move explains: per (arm, object), the first and last time,
    the number of samples, and how far those contacts pushed the object (pushed_m, the most
    of any one contact).

    Samples (t, arm, object, x, y) are grouped into episodes (consecutive samples of the same
    pair); an episode is the arm's own work if, when it began, that arm was running a move of
    an object of this class that picked it up from within MOVE_MATCH of where it then stood,
    or was putting it down there (contact may begin at the grasp, or at the release). An
    episode's push runs from the edge (the contact log's (t, arm, object, x, y) of the update
    before a contact began, or after it ended) just before it to the one just after it, or,
    without edges, from its first sample to its last."""
    names = {o["name"]: o["class"] for o in objects}
    episodes = _episodes(((arm, name), t, (x, y)) for t, arm, name, x, y in touches
                         if name in names)
    out = []
    for (arm, name), runs in episodes.items():
        hits = [e for e in runs if not _explained(e, arm, names[name], records)]
        if hits:
            pair = [(t, (x, y)) for t, a, n, x, y in edges if (a, n) == (arm, name)]
            out.append({"arm": arm, "object": name, "t_first_s": _r(hits[0]["t_first"], 3),
                        "t_last_s": _r(hits[-1]["t_last"], 3),
                        "samples": sum(e["samples"] for e in hits),
                        "pushed_m": _r(max(_pushed(e, pair) for e in hits))})
    return out


def _episodes(samples) -> dict:
    """key -> its episodes in time order, from samples (key, t, xy) in time order: runs of a
    key's samples no more than EPISODE_GAP apart, each {t_first, t_last, samples, xy (at the
    first sample), xy_last}."""
    episodes: dict = {}
    for key, t, xy in samples:
        runs = episodes.setdefault(key, [])
        if runs and t - runs[-1]["t_last"] <= EPISODE_GAP:
            runs[-1]["t_last"] = t
            runs[-1]["samples"] += 1
        else:
            runs.append({"t_first": t, "t_last": t, "samples": 1, "xy": xy})
        runs[-1]["xy_last"] = xy
    return episodes


def arm_self_contacts(arm_pairs) -> list[dict]:
    """The arms' contacts with themselves and each other (no plan means one: a park or a
    transit that folds the gripper into the arm, two arms meeting): per pair of bodies, its
    episodes (_episodes of the samples (t, arm, body, arm, body)) merged into the first and
    last time and the number of samples."""
    episodes = _episodes(((arm_a, body_a, arm_b, body_b), t, None)
                         for t, arm_a, body_a, arm_b, body_b in arm_pairs)
    return [{"arms": [arm_a, arm_b], "bodies": [body_a, body_b],
             "t_first_s": _r(runs[0]["t_first"], 3), "t_last_s": _r(runs[-1]["t_last"], 3),
             "samples": sum(e["samples"] for e in runs), "episodes": len(runs)}
            for (arm_a, body_a, arm_b, body_b), runs in episodes.items()]


def _pushed(episode: dict, edges) -> float:
    """m the object moved over a contact episode: from the last edge at or before its first
    sample to the first edge at or after its last one (else its first and last samples)."""
    before = [xy for t, xy in edges if t <= episode["t_first"]]
    after = [xy for t, xy in edges if t >= episode["t_last"]]
    start = before[-1] if before else episode["xy"]
    end = after[0] if after else episode["xy_last"]
    return math.hypot(end[0] - start[0], end[1] - start[1])


def _explained(episode: dict, arm: str, label: str, records) -> bool:
    t, xy = episode["t_first"], episode["xy"]
    return any(r.arm == arm and r.label == label and r.t_start <= t <= r.t_end + CONTACT_GRACE
               and (_matches(r.pick, xy) or _matches(r.place, xy)) for r in records)


# ---------------------------------------------------------------- sections

def capture_record(obs) -> dict:
    """What one look of the camera saw (a SceneObservation)."""
    return {"capture_id": int(obs.capture_id), "t_s": _r(obs.time, 3), "error": obs.error or None,
            "table_height_m": _r(obs.table_height),
            "objects": [{"class": o.label, **pose2(o.xy, o.yaw),
                         "size_m": _xy(o.size), "height_m": _r(o.height),
                         "has_handle": bool(o.has_handle), "direction": o.direction,
                         "grasp_xy_m": _xy(o.grasp_xy), "grasp_z_m": _r(o.z),
                         "score": _r(o.score, 4)} for o in obs.objects]}


def goal_record(goal) -> dict:
    return {"valid": bool(goal.valid), "reason": goal.reason or None,
            "prompt": goal.prompt or None,
            "tidiness": _r(goal.tidiness, 4) if goal.valid else None,
            "slots": [{"class": s.label, **pose2(s.xy, s.yaw)} for s in goal.slots],
            "candidates": [{"index": c.index, "category": c.category, "extra": c.extra,
                            "seen": list(c.seen), "tidiness": _r(c.tidiness, 4),
                            "reachable": bool(c.reachable)} for c in goal.candidates]}


def execution_record(execution, plan, objects, touches=(), edges=(), arm_pairs=(),
                     last_observation=None) -> dict:
    """The moves, rounds, retries, skipped moves, what the last plan could not move, and the
    arm contacts no move explains."""
    observed = [] if last_observation is None else list(last_observation.objects)
    current = last_observation is not None and plan.plan_id == last_observation.capture_id
    finals = [(o["class"], o["final"]["xyz_m"][:2], o["final"]["yaw_rad"]) for o in objects]
    seen = assign(finals, [(o.label, o.xy, o.yaw) for o in observed]) if observed \
        else [-1] * len(objects)
    name_of = {k: o["name"] for o, k in zip(objects, seen) if k >= 0} if current else {}
    hits = collisions(touches, execution.records, objects, edges)
    return {
        "rounds": execution.round, "grasp_retries": execution.retries,
        "arms_together_s": _r(_together(execution.records), 3),
        "loop_end": execution.reason or None,
        "moves": move_records(execution.records, objects),
        "skipped": [{"round": r, "class": label, "arm": arm} for r, _, label, arm in
                    execution.skipped],
        "unmovable": [{"object": name_of.get(i), "class": label, "why": why}
                      for i, label, why in plan.unmovable],
        "collisions": hits,
        "arm_contact_samples": len(touches),  # every (t, arm, object) contact sampled
        "arm_self_contacts": arm_self_contacts(arm_pairs),
    }


def totals_record(rows, execution_section) -> dict:
    with_goal = [r for r in rows if r["position_error_m"] is not None]
    bystanders = [r["moved_m"] for r in rows if r["bystander"]]  # objects no move picked up
    hits = execution_section["collisions"]
    return {
        "objects": len(rows), "reachable": sum(r["reachable"] for r in rows),
        "within_tolerance": sum(r["within_tolerance"] for r in rows),
        "position_error_m_mean": mean_or_none([r["position_error_m"] for r in with_goal]),
        "position_error_m_max": max_or_none([r["position_error_m"] for r in with_goal]),
        "yaw_error_rad_mean": mean_or_none([r["yaw_error_rad"] for r in with_goal]),
        "yaw_error_rad_max": max_or_none([r["yaw_error_rad"] for r in with_goal]),
        "bystander_disturbance_m_max": max_or_none(bystanders),
        "collisions": len(hits),
        "collision_push_m_max": max_or_none([h["pushed_m"] for h in hits]),
        "arm_self_contacts": sum(e["episodes"] for e in execution_section["arm_self_contacts"]),
    }


def exit_status(ending: str, rows) -> int:
    ended = ending in ("done", "nothing_to_do")
    tidy = all(r["within_tolerance"] for r in rows if r["reachable"])
    return EXIT_TIDY if ended and tidy else EXIT_UNFINISHED


def ending_record(ending: str, execution, goal, cap: float, rows) -> dict:
    """How the run ended, why, its exit status, the reachable objects left out of tolerance
    and those out of every arm's reach. A loop that ended on its own while the plant has a
    reachable object out of tolerance says so in its reason."""
    left = [r["name"] for r in rows if r["reachable"] and not r["within_tolerance"]]
    reason = ending_reason(ending, execution, goal, cap)
    if ending in ("done", "nothing_to_do") and left:
        reason += (f" as the robot saw it; in the plant {len(left)} reachable object(s) are "
                   f"out of tolerance")
    return {"name": ending, "reason": reason, "exit_status": exit_status(ending, rows),
            "left": left, "out_of_reach": [r["name"] for r in rows if not r["reachable"]]}


def robot_records(station, plant_context) -> list[dict]:
    out = []
    for arm in station.arms.values():
        q = station.plant.GetPositions(plant_context, arm.model)
        joints = []
        for k, name in enumerate(arm.kind.joints):
            joint = station.plant.GetJointByName(name, arm.model)
            unit = "m" if joint.type_name() == "prismatic" else "rad"
            joints.append({"name": name, "unit": unit, "home": _r(arm.home[k]),
                           "final": _r(q[k])})
        out.append({"name": arm.name, "kind": arm.kind.kind,
                    "base_xyz_m": [_r(v) for v in arm.X_WB.translation()],
                    "base_yaw_rad": _r(wrap_yaw(RollPitchYaw(arm.X_WB.rotation()).yaw_angle())),
                    "joints": joints})
    return out


# ---------------------------------------------------------------- the report

class RunReport:
    """A run's report: the JSON document of report.schema.json (`data`), with the figures
    callers use most as properties."""

    def __init__(self, data: dict):
        self.data = data

    @property
    def sim_time_s(self) -> float:
        return self.data["simulation"]["simulated_s"]

    @property
    def realtime_factor(self) -> float | None:
        return self.data["simulation"]["realtime_factor"]

    @property
    def ending(self) -> str:
        return self.data["ending"]["name"]

    @property
    def exit_status(self) -> int:
        return self.data["ending"]["exit_status"]

    @property
    def objects(self) -> list[dict]:
        return self.data["objects"]

    @property
    def totals(self) -> dict:
        return self.data["totals"]

    @property
    def execution(self) -> dict:
        return self.data["execution"]

    @property
    def timings(self) -> dict:
        return self.data["timings"]

    @property
    def files(self) -> list[str]:
        return self.data["files"]

    def to_dict(self) -> dict:
        return self.data

    def to_json(self) -> str:
        # allow_nan=False: NaN is not JSON (test_report: test_reports_are_strict_json)
        return json.dumps(self.data, indent=2, allow_nan=False) + "\n"

    def write(self, path) -> None:
        path = Path(path)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(self.to_json())
        os.replace(tmp, path)

    def summary(self, out_dir) -> str:
        d = self.data
        sim, ending, tot = d["simulation"], d["ending"], d["totals"]
        cap = f"{sim['max_duration_s']:g} s" + (" (automatic)" if sim["max_duration_automatic"]
                                                else "")
        rtf = sim["realtime_factor"]
        lines = [f"scenario {d['scenario']['name']}: {len(d['robots'])} arm(s), "
                 f"{tot['objects']} object(s)",
                 f"simulated {sim['simulated_s']:.2f} s of at most {cap} in "
                 f"{d['wall_time_s']:.1f} s wall"
                 + (f" (real-time factor {rtf:.2f})" if rtf is not None else "")]
        ex = d["execution"]
        for r in d["robots"]:
            moves = [m for m in ex["moves"] if m["arm"] == r["name"]]
            busy = sum(m["t_end_s"] - m["t_start_s"] for m in moves)
            lines.append(f"  {r['name']} ({r['kind']}): {len(moves)} move(s), {busy:.1f} s "
                         f"moving")
        goal = d["goal"]
        lines.append(f"goal: {'imagined' if goal['valid'] else 'none'}"
                     + (f" ({goal['reason']})" if goal["reason"] else "")
                     + f"; {len(ex['moves'])} move(s) in {ex['rounds']} round(s), "
                       f"{ex['grasp_retries']} grasp retr(ies)")
        captures = d["perception"]["captures"]
        if captures:
            first = captures[0]
            seen = [o["class"] for o in first["objects"]]
            lines.append(f"perception ({d['perception']['backend']}), first look at "
                         f"t = {first['t_s']:.1f} s with the arms parked: {len(seen)} of "
                         f"{tot['objects']} object(s) seen"
                         + (f": {', '.join(seen)}" if seen else "")
                         + (f" -- {first['error']}" if first["error"] else ""))
        else:
            lines.append(f"perception ({d['perception']['backend']}): the run ended before "
                         f"its first look")
        if tot["objects"]:
            mm = lambda v: "-" if v is None else f"{1000 * v:.1f} mm"
            rad = lambda v: "-" if v is None else f"{v:.4f} rad"
            tol = d["tolerances"]
            lines.append(f"within tolerance ({1000 * tol['position_m']:g} mm, "
                         f"{tol['yaw_rad']:g} rad): {tot['within_tolerance']} of "
                         f"{tot['objects']} ({tot['reachable']} reachable); position error "
                         f"mean {mm(tot['position_error_m_mean'])}, max "
                         f"{mm(tot['position_error_m_max'])}; yaw error mean "
                         f"{rad(tot['yaw_error_rad_mean'])}, max {rad(tot['yaw_error_rad_max'])}")
            by = tot["bystander_disturbance_m_max"]
            push = tot["collision_push_m_max"]
            lines.append(("no bystanders (every object was moved)" if by is None else
                          f"bystanders moved at most {mm(by)}") + f"; {tot['collisions']} "
                         f"unplanned arm contact(s)" + ("" if push is None else
                                                        f", pushing at most {mm(push)}")
                         + f"; {tot['arm_self_contacts']} arm self-contact(s)")
        for o in d["objects"]:
            if o["status"] != "within_tolerance":
                lines.append(f"  left: {o['name']} ({o['status'].replace('_', ' ')}): "
                             f"{o['reason']}")
        lines.append(f"ended: {ending['name']} -- {ending['reason']}; exit status "
                     f"{ending['exit_status']}")
        lines.append("outputs: " + ", ".join(str(Path(out_dir) / f) for f in d["files"]))
        return "\n".join(lines)
