"""Reach: memoised answers to "can this arm grasp it here, and carry it there?" for a set of
arms, the queries imagination and the planner put to motion."""

import math

import numpy as np

from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.motion.arm_model import solve_top_down
from rearrange_drake.motion.grasp import FINGERTIP_CLEARANCE, closing_yaw, fingertip_height, \
    grasp_point_xy
from rearrange_drake.motion.jaws import APPROACH, plan_move


class Reach:
    """Memoised top-down reachability of grasps for a set of arms (ArmModel)."""

    def __init__(self, arms):
        self.arms = {a.name: a for a in arms}
        self._cache: dict = {}

    def solution(self, arm: str, label: str, pose) -> np.ndarray | None:
        """Joints of a top-down grasp of a `label` object at pose (x, y, yaw) by `arm` that can
        also come down to it from APPROACH above, or None."""
        key = (arm, label, round(pose[0], 3), round(pose[1], 3), round(pose[2] % math.pi, 2))
        if key not in self._cache:
            cls = load_catalogue()[label]
            self._cache[key] = self._grasp(arm, grasp_point_xy(cls, pose[:2], pose[2]),
                                           TABLE_HEIGHT + fingertip_height(cls), pose[2])
        return self._cache[key]

    def _grasp(self, arm: str, grasp_xy, z: float, yaw: float) -> np.ndarray | None:
        """Top-down IK for the fingertips at (grasp_xy, z), the jaws closing across yaw, and
        from there APPROACH above; None if either fails."""
        model = self.arms[arm]
        q = solve_top_down(model, [grasp_xy[0], grasp_xy[1], z], closing_yaw(yaw), model.home)
        if q is not None:
            q = solve_top_down(model, [grasp_xy[0], grasp_xy[1], z + APPROACH], closing_yaw(yaw),
                               q)
        return q

    def arms_for(self, label: str, *poses) -> list[str]:
        return [a for a in self.arms if all(self.solution(a, label, p) is not None
                                            for p in poses)]

    def carriers(self, label: str, pick, place) -> list[str]:
        """The arms that reach both ends and can follow the whole move in one grasp (the
        jaws turning on the way, no joint at a limit): motion.jaws.plan_move, whose jaw plans
        execution chooses from (motion.schedule.schedule_move)."""
        return [a for a in self.arms_for(label, pick, place) if self._carries(a, label, pick, place)]

    def _carries(self, arm: str, label: str, pick, place) -> bool:
        key = ("carry", arm, label, *(round(v, 3) for v in (*pick, *place)))
        if key not in self._cache:
            model = self.arms[arm]
            self._cache[key] = plan_move(label, pick, place, model, model.home)[1] is not None
        return self._cache[key]

    def point_reachable(self, xy) -> bool:
        """Whether some arm reaches a top-down grasp at the table top here (fingertips
        FINGERTIP_CLEARANCE above it), with the jaws closing along x or along y."""
        z = TABLE_HEIGHT + FINGERTIP_CLEARANCE
        return any(self._point(a, xy, z, yaw) is not None
                   for a in self.arms for yaw in (0.0, math.pi / 2))

    def _point(self, arm: str, xy, z: float, yaw: float) -> np.ndarray | None:
        key = ("point", arm, round(xy[0], 3), round(xy[1], 3), round(yaw % math.pi, 2))
        if key not in self._cache:
            self._cache[key] = self._grasp(arm, xy, z, yaw)
        return self._cache[key]
