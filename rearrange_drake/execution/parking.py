"""Where the arms park so the camera sees the whole table: candidate gripper poses beside
each arm's base, out of the camera's view, and how much of the table an arm hides."""

import collections
import math

import numpy as np
from pydrake.math import RigidTransform

from rearrange_drake.models import TABLE_HEIGHT, TABLE_SIZE
from rearrange_drake.motion.arm_model import ArmModel, nearest_turn, solve_ik, solve_top_down
from rearrange_drake.motion.jaws import SELF_CLEARANCE
from rearrange_drake.motion.schedule import transit_clearances

PARK_HEIGHT = 0.35  # m above the table
# Tried in turn: a higher park only for an arm that reaches none at PARK_HEIGHT (neither a
# UR3 nor TIAGo reaches one 0.45 m up beside its base: 20 candidates of 20 failed IK solves each,
# 1.3 s a run for nothing; test_execution: test_a_higher_park_is_tried_only_when_none_is_reached)
PARK_HEIGHTS = (PARK_HEIGHT, PARK_HEIGHT + 0.1)
PARK_BACK = (0.05, 0.15, 0.0, 0.1)  # m outward from the arm's base (away from the table centre)
PARK_SIDE = (0.15, -0.15, 0.25, -0.25, 0.0)  # m sideways from it


def visible_points(arm: ArmModel, q, camera, table_half) -> int:
    """How many samples of the arm's surface hide some of the table from the camera: points
    whose line of sight lands on the table top."""
    seen = 0
    eye = camera.X_WC[:3, 3]
    for p in arm.surface_samples(q):
        if p[2] <= TABLE_HEIGHT:
            continue
        s = (eye[2] - TABLE_HEIGHT) / (eye[2] - p[2])  # the ray from the camera through p ...
        hit = eye + s * (p - eye)  # ... meets the table plane here
        if abs(hit[0]) <= table_half[0] and abs(hit[1]) <= table_half[1]:
            seen += 1
    return seen


def table_hider(camera):
    """f(arm, q) -> how many of the arm's surface samples hide the table from the camera."""
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    return lambda arm, q: visible_points(arm, q, camera, half)


KEPT_PARKS = 16  # (arm, camera) setups whose park candidates a process keeps
_kept_parks: collections.OrderedDict = collections.OrderedDict()


def park_candidates(arm: ArmModel, camera) -> list[RigidTransform]:
    """Gripper poses beside the arm's base that the camera does not see and the arm can reach
    (IK-checked, bounded by the offsets tried), at the first of PARK_HEIGHTS that has any:
    park_target picks among them at each park. Kept per process for the KEPT_PARKS latest
    setups (the arm's kind, base pose and home, the camera: all they depend on): a batch
    worker builds the same station run after run, and the 20 IK solves cost 0.4 s
    (test_execution: test_park_candidates_are_solved_once_per_arm_and_camera)."""
    key = (arm.kind, _values(arm.X_WB.GetAsMatrix4()), _values(arm.home), camera.width,
           camera.height, camera.fx, camera.fy, camera.cx, camera.cy, _values(camera.X_WC))
    if key not in _kept_parks:
        _kept_parks[key] = tuple(find_park_candidates(arm, camera))
        while len(_kept_parks) > KEPT_PARKS:
            _kept_parks.popitem(last=False)
    _kept_parks.move_to_end(key)
    return [RigidTransform(pose) for pose in _kept_parks[key]]


def _values(array) -> tuple:
    return tuple(float(x) for x in np.ravel(array))


def find_park_candidates(arm: ArmModel, camera) -> list[RigidTransform]:
    """park_candidates, solved afresh."""
    base = arm.X_WB.translation()
    outward = np.array([base[0], base[1]]) / max(np.linalg.norm(base[:2]), 1e-9)
    lateral = np.array([-outward[1], outward[0]])
    out = []
    for height in PARK_HEIGHTS:
        if out:
            break
        z = TABLE_HEIGHT + height
        for back in PARK_BACK:
            for side in PARK_SIDE:
                xy = base[:2] + back * outward + side * lateral
                u, v = camera.project(np.array([xy[0], xy[1], z]))
                if 0 <= u < camera.width and 0 <= v < camera.height:
                    continue  # the gripper itself in view
                yaw = math.atan2(lateral[1], lateral[0])
                q = solve_top_down(arm, [xy[0], xy[1], z], yaw, arm.home)
                if q is not None:
                    out.append(arm.grasp_pose(q))
    return out or [arm.grasp_pose(arm.home)]


def park_target(arm: ArmModel, candidates, q_now, hides_table=None
                ) -> tuple[RigidTransform, np.ndarray]:
    """Of the arm's park candidates, the one reachable from its current joints that hides
    least of the table (hides_table(arm, q) -> a count; None: all count the same), with its
    joints, each turned to lie nearest q_now (SNOPT from far joints may land a whole turn away:
    the straight transit to that swung a parking UR3 47 cm below the table top in the dense
    table random_both_2, its wrist left lying on a fork; test_execution:
    test_the_park_is_the_turn_of_each_joint_nearest_the_arm); home when none is reachable.

    A park whose joints, or whose transit from q_now, bring the arm's links within
    SELF_CLEARANCE of its own gripper (clear_of_itself) comes after every clear one, and IK
    from the home joints is tried for it too; of parks none of which is clear, the one that
    keeps most clearance. random_both_0: TIAGo's park from IK at its joints folded its gripper
    8 mm into its own torso lift link for the whole run (190 N of contact force), and the UR3's
    last park swung its fingers into its upper arm (test_execution:
    test_a_park_that_folds_the_gripper_into_the_arm_is_not_taken)."""
    best = None
    for pose in candidates:
        for seed in (q_now, arm.home):  # the arm's own branch first
            q = solve_ik(arm, pose, seed)
            if q is None:
                continue
            q = nearest_turn(arm, q, q_now)
            clearance = clear_of_itself(arm, q_now, q)
            hides = hides_table(arm, q) if hides_table else 0
            score = (0, hides, 0.0) if clearance >= SELF_CLEARANCE else (1, -clearance, hides)
            if best is None or score < best[0]:
                best = (score, pose, q)
            if clearance >= SELF_CLEARANCE:
                break
        if best is not None and best[0] == (0, 0, 0.0):
            break
    if best is None:
        return arm.grasp_pose(arm.home), arm.home
    return best[1], best[2]


def clear_of_itself(arm: ArmModel, q_now, q) -> float:
    """How far (m) the arm's links keep from its gripper at the park q and on the transit's
    joint-space line there from q_now (transit_clearances), not counting what q_now
    itself lacks: an arm already folded onto its gripper is judged by where it goes. At most
    SELF_CLEARANCE: park_target ranks the parks that come nearer by how near, and the others
    all the same."""
    # from q_now (the first) to q (the last)
    along = transit_clearances(arm, q_now, q, SELF_CLEARANCE)
    line = min(along)
    return line if line < along[0] else along[-1]
