"""RunReport: what a run did, as JSON a person (or a script) can check."""

import dataclasses as dc
import json
import math
import os
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw

from rearrange_drake.models import load_catalogue

REPORT_VERSION = 1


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

    @classmethod
    def from_run(cls, scenario, station, plant_context, initial_poses, sim_time, timings):
        catalogue = load_catalogue()
        robots = []
        for arm in station.arms.values():
            q = station.plant.GetPositions(plant_context, arm.model)
            robots.append({"name": arm.name, "kind": arm.kind.kind,
                           "base_xyz": [round(float(v), 6) for v in arm.X_WB.translation()],
                           "home": [round(float(v), 6) for v in arm.home],
                           "final_q": [round(float(v), 6) for v in q],
                           "max_joint_error_from_home_rad": float(np.abs(q - arm.home).max())})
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
        lines += [f"  {r['name']} ({r['kind']}): max joint error from home "
                  f"{r['max_joint_error_from_home_rad']:.2e} rad" for r in self.robots]
        if self.observation:
            seen = [o["class"] for o in self.observation["objects"]]
            lines.append(f"perception ({self.observation['backend']}): {len(seen)} object(s) "
                         f"seen" + (f": {', '.join(seen)}" if seen else "")
                         + (f" -- {self.observation['error']}" if self.observation["error"]
                            else ""))
        lines.append("outputs: " + ", ".join(str(Path(out_dir) / f) for f in self.files))
        return "\n".join(lines)
