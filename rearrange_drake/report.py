"""RunReport: what a run did, as JSON a person (or a script) can check."""

import dataclasses as dc
import json
import math
import os
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw

from rearrange_drake.geometry import yaw_error
from rearrange_drake.imagination.matching import assign
from rearrange_drake.models import load_catalogue

REPORT_VERSION = 3  # 3: robots lose max_joint_error_from_home_rad (arms end parked, not home)


def object_pose_record(station, plant_context, name: str) -> dict:
    """World pose of an object from the plant: xyz (m) and yaw (rad, in [-pi, pi))."""
    X = station.plant.EvalBodyPoseInWorld(plant_context, station.object_body(name))
    rpy = RollPitchYaw(X.rotation())
    return {"xyz": [round(float(v), 6) for v in X.translation()],
            "yaw": round(float(rpy.yaw_angle()), 6),
            "tilt": round(float(math.hypot(rpy.roll_angle(), rpy.pitch_angle())), 6)}


@dc.dataclass
class RunReport:
    scenario: str
    source: str
    seed: int
    robots: list[dict]
    objects: list[dict]
    sim_time_s: float
    wall_time_s: float
    timings: dict[str, float]
    files: list[str] = dc.field(default_factory=list)
    observation: dict = dc.field(default_factory=dict)  # what perception saw at t = 0
    execution: dict = dc.field(default_factory=dict)  # the goal, moves, rounds and errors

    @classmethod
    def from_run(cls, scenario, station, plant_context, initial_poses, sim_time, timings):
        catalogue = load_catalogue()
        robots = []
        for arm in station.arms.values():
            q = station.plant.GetPositions(plant_context, arm.model)
            robots.append({"name": arm.name, "kind": arm.kind.kind,
                           "base_xyz": [round(float(v), 6) for v in arm.X_WB.translation()],
                           "home": [round(float(v), 6) for v in arm.home],
                           "final_q": [round(float(v), 6) for v in q]})
        objects = []
        for name, label in station.object_labels.items():
            objects.append({"name": name, "class": label,
                            "symmetry": catalogue[label].symmetry,
                            "initial": initial_poses[name],
                            "final": object_pose_record(station, plant_context, name)})
        return cls(scenario=scenario.name, source=scenario.source, seed=scenario.seed,
                   robots=robots, objects=objects, sim_time_s=float(sim_time), wall_time_s=0.0,
                   timings={k: round(v, 4) for k, v in timings.items()})

    @property
    def realtime_factor(self) -> float:
        simulate = self.timings.get("simulate_s", 0.0)
        return self.sim_time_s / simulate if simulate > 0 else float("nan")

    def to_dict(self) -> dict:
        data = {"version": REPORT_VERSION, **dc.asdict(self)}
        data["realtime_factor"] = round(self.realtime_factor, 4)
        data["wall_time_s"] = round(self.wall_time_s, 3)
        return data

    def write(self, path) -> None:
        path = Path(path)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        os.replace(tmp, path)

    def summary(self, out_dir) -> str:
        lines = [f"scenario {self.scenario}: {len(self.robots)} arm(s), "
                 f"{len(self.objects)} object(s)",
                 f"simulated {self.sim_time_s:.2f} s in {self.wall_time_s:.1f} s wall "
                 f"(real-time factor {self.realtime_factor:.2f})"]
        ex = self.execution
        for r in self.robots:
            moves = [m for m in (ex or {}).get("moves", []) if m["arm"] == r["name"]]
            busy = sum(m["t_end"] - m["t_start"] for m in moves)
            lines.append(f"  {r['name']} ({r['kind']}): {len(moves)} move(s), {busy:.1f} s "
                         f"moving")
        if ex:
            lines.append(f"goal: {'imagined' if ex['goal_valid'] else 'none'}"
                         + (f" ({ex['goal_reason']})" if ex['goal_reason'] else "")
                         + f"; {len(ex['moves'])} move(s) in {ex['rounds']} round(s), "
                           f"{ex['grasp_retries']} grasp retr(ies); {ex['end']}")
            if ex["objects"]:
                lines.append(f"within tolerance: {ex['within_tolerance']}/{len(ex['objects'])}; "
                             f"position error mean {ex['position_error_cm_mean']:.2f} cm, "
                             f"max {ex['position_error_cm_max']:.2f} cm; yaw error mean "
                             f"{ex['yaw_error_rad_mean']:.4f} rad; bystanders moved at most "
                             f"{ex['bystander_disturbance_mm_max']:.1f} mm; "
                             f"{ex['collisions_total']} unplanned arm contact(s), pushing at "
                             f"most {ex['collision_push_mm_max']:.1f} mm")
        if self.observation:
            seen = [o["class"] for o in self.observation["objects"]]
            lines.append(f"perception ({self.observation['backend']}): {len(seen)} object(s) "
                         f"seen" + (f": {', '.join(seen)}" if seen else "")
                         + (f" -- {self.observation['error']}" if self.observation["error"]
                            else ""))
        lines.append("outputs: " + ", ".join(str(Path(out_dir) / f) for f in self.files))
        return "\n".join(lines)


def _together(records) -> float:
    """Simulated seconds during which moves of two different arms ran at once."""
    total = 0.0
    for i, a in enumerate(records):
        for b in records[i + 1:]:
            if a.arm != b.arm:
                total += max(0.0, min(a.t_end, b.t_end) - max(a.t_start, b.t_start))
    return total


MOVE_MATCH = 0.03  # m: a move picked an object up from within this of it, or put it there


def _matches(pose, xy) -> bool:
    """Whether a move's pick or place pose (empty: unknown) lies within MOVE_MATCH of xy."""
    return bool(pose) and math.hypot(pose[0] - xy[0], pose[1] - xy[1]) <= MOVE_MATCH


def _is_move_of(record, obj: dict) -> bool:
    """Whether a move record carried this object: it picked it up where the object stood at
    the start, or put it down where the object ended."""
    return _matches(record.pick, obj["initial"]["xyz"]) or \
        _matches(record.place, obj["final"]["xyz"])


def collisions(touches, records, objects, edges=()) -> list[dict]:
    """Arm-object contacts that no move explains: per (arm, object), the first and last time,
    the number of samples, and how far those contacts pushed the object (pushed_mm, the most
    of any one contact).

    Samples (t, arm, object, x, y) are grouped into episodes (consecutive samples of the same
    pair); an episode is the arm's own work if, when it began, that arm was running a move of
    an object of this class that picked it up from within MOVE_MATCH of where it then stood,
    or was putting it down there (contact may begin at the grasp, or at the release). An
    episode's push runs from the edge (the contact log's (t, arm, object, x, y) of the update
    before a contact began, or after it ended) just before it to the one just after it, or,
    without edges, from its first sample to its last."""
    names = {o["name"]: o["class"] for o in objects}
    episodes: dict = {}
    for t, arm, name, x, y in touches:
        if name not in names:
            continue
        runs = episodes.setdefault((arm, name), [])
        if runs and t - runs[-1]["t_last"] <= EPISODE_GAP:
            runs[-1]["t_last"] = t
            runs[-1]["samples"] += 1
        else:
            runs.append({"t_first": t, "t_last": t, "samples": 1, "xy": (x, y)})
        runs[-1]["xy_last"] = (x, y)
    out = []
    for (arm, name), runs in episodes.items():
        hits = [e for e in runs if not _explained(e, arm, names[name], records)]
        if hits:
            pair = [(t, (x, y)) for t, a, n, x, y in edges if (a, n) == (arm, name)]
            out.append({"arm": arm, "object": name, "t_first": hits[0]["t_first"],
                        "t_last": hits[-1]["t_last"], "samples": sum(e["samples"] for e in hits),
                        "pushed_mm": round(max(_pushed(e, pair) for e in hits), 2)})
    return out


def _pushed(episode: dict, edges) -> float:
    """mm the object moved over a contact episode: from the last edge at or before its first
    sample to the first edge at or after its last one (else its first and last samples)."""
    before = [xy for t, xy in edges if t <= episode["t_first"]]
    after = [xy for t, xy in edges if t >= episode["t_last"]]
    start = before[-1] if before else episode["xy"]
    end = after[0] if after else episode["xy_last"]
    return 1000 * math.hypot(end[0] - start[0], end[1] - start[1])


def _explained(episode: dict, arm: str, label: str, records) -> bool:
    t, xy = episode["t_first"], episode["xy"]
    return any(r.arm == arm and r.label == label and r.t_start <= t <= r.t_end + CONTACT_GRACE
               and (_matches(r.pick, xy) or _matches(r.place, xy)) for r in records)


EPISODE_GAP = 0.2  # s: samples of one pair further apart than this are separate contacts
CONTACT_GRACE = 0.5  # s after a move ends in which its arm may still brush its object


def execution_record(report: RunReport, scenario, goal, plan, execution, last_observation,
                     touches=(), edges=()) -> dict:
    """Per object: its goal slot (the imagined layout, matched to where objects ended), final
    pose from the plant and as last observed, errors (yaw modulo symmetry), tolerance; and the
    moves, rounds, retries, what could not be moved, and how far bystanders were pushed."""
    rows, pos, yaw = object_rows(report.objects, goal, execution.records, last_observation,
                                 scenario.execution)
    bystanders = [r["moved_m"] for r in rows if r["bystander"]]  # objects no move picked up
    hits = collisions(touches, execution.records, rows, edges)
    return {
        "goal_valid": goal.valid, "goal_reason": goal.reason, "prompt": goal.prompt,
        "tidiness": round(goal.tidiness, 4),
        "candidates": [dc.asdict(c) for c in goal.candidates],
        "rounds": execution.round, "grasp_retries": execution.retries,
        "arms_together_s": round(_together(execution.records), 3),
        "end": execution.reason or execution.phase.value,
        "moves": [{"round": r.round, "class": r.label, "arm": r.arm, "buffer": r.buffer,
                   "t_start": round(r.t_start, 3), "t_end": round(r.t_end, 3),
                   "waited_s": round(r.waited, 3), "grasped": r.grasped,
                   "tracked": r.tracked}
                  for r in execution.records],
        "skipped": [{"round": r, "object_index": i, "class": label, "arm": arm}
                    for r, i, label, arm in execution.skipped],
        "unmovable": [{"object_index": i, "class": label, "why": why}
                      for i, label, why in plan.unmovable],
        "objects": rows,
        "within_tolerance": sum(r["within_tolerance"] for r in rows),
        "position_error_cm_mean": 100 * float(np.mean(pos)) if pos else float("nan"),
        "position_error_cm_max": 100 * float(np.max(pos)) if pos else float("nan"),
        "yaw_error_rad_mean": float(np.mean(yaw)) if yaw else float("nan"),
        "yaw_error_rad_max": float(np.max(yaw)) if yaw else float("nan"),
        "bystander_disturbance_mm_max": 1000 * max(bystanders) if bystanders else 0.0,
        "collisions": hits,
        "collisions_total": len(hits),
        "collision_push_mm_max": max((h["pushed_mm"] for h in hits), default=0.0),
        "arm_contact_samples": len(touches),  # every (t, arm, object) contact sampled
    }


def object_rows(objects, goal, records, last_observation, tolerance) -> tuple[list, list, list]:
    """One row per object of report.objects: initial and final poses, its goal slot (the
    layout matched to where the objects ended), the final pose as last observed, errors and
    whether they are within `tolerance` (the scenario's execution section), how far it moved,
    which arms moved it; bystander: no move picked it up. With the rows, the position (m) and
    yaw (rad) errors of the objects that have a goal, unrounded."""
    catalogue = load_catalogue()
    finals = [(o["class"], o["final"]["xyz"][:2], o["final"]["yaw"]) for o in objects]
    slots = [(s.label, s.xy, s.yaw) for s in goal.slots]
    match = assign(finals, slots) if goal.valid else [-1] * len(objects)
    observed = [(o.label, o.xy, o.yaw) for o in last_observation.objects]
    seen = assign(finals, observed) if observed else [-1] * len(objects)
    rows, pos, yaw = [], [], []
    for o, j, k in zip(objects, match, seen):
        row = {"name": o["name"], "class": o["class"], "initial": o["initial"],
               "final": o["final"], "goal": None, "within_tolerance": False}
        if k >= 0:
            ob = last_observation.objects[k]
            row["final_observed"] = {"xy": [round(ob.xy[0], 5), round(ob.xy[1], 5)],
                                     "yaw": round(ob.yaw, 5)}
        if j >= 0:
            s = goal.slots[j]
            e_pos = math.hypot(o["final"]["xyz"][0] - s.xy[0], o["final"]["xyz"][1] - s.xy[1])
            e_yaw = yaw_error(o["final"]["yaw"], s.yaw, catalogue[o["class"]].symmetry_period())
            row.update(goal={"xy": [round(s.xy[0], 5), round(s.xy[1], 5)], "yaw": round(s.yaw, 5)},
                       position_error_m=round(e_pos, 5), yaw_error_rad=round(e_yaw, 5),
                       within_tolerance=bool(e_pos <= tolerance.position_tolerance and
                                             e_yaw <= tolerance.yaw_tolerance))
            pos.append(e_pos)
            yaw.append(e_yaw)
        moved = math.hypot(o["final"]["xyz"][0] - o["initial"]["xyz"][0],
                           o["final"]["xyz"][1] - o["initial"]["xyz"][1])
        row["moved_m"] = round(moved, 5)
        mine = [r for r in records if r.label == o["class"] and _is_move_of(r, o)]
        row["arms"] = sorted({r.arm for r in mine})
        row["bystander"] = not mine
        rows.append(row)
    return rows, pos, yaw
