"""Free-space transits in joint space: straight up on the arm's own IK branch, across high
above the table, straight down; checked so that the fingertips do not sink on the way."""

import math

import numpy as np
from pydrake.math import RigidTransform

from rearrange_drake.motion.arm_model import solve_ik
from rearrange_drake.motion.jaws import CHECK_STEP, MAX_JOINT_STEP

TRANSIT_HEIGHT = 0.25  # m above the table: free-space transits pass this high


def transit_waypoints(arm, q_now, q_target, z: float) -> list:
    """Joint waypoints of a free-space transit at height z: q_now, straight up to z, the target
    raised to z, q_target. Each rise is an IK chain from its own end (CHECK_STEP apart, no joint
    jump), so the arm stays on its branch while it is low; any change of branch happens up
    there, clear of what stands on the table. A rise the arm cannot finish stops as high as
    the chain got. Where the joint-space line between the raised ends lets the fingertips sink
    more than TRANSIT_SINK (a change of elbow and wrist branch swings the gripper down), an arm
    with a lift joint crosses with the lift raised by that sink (as far as it goes; the timed
    spline strays from the joint-space line by a centimetre or two, TRANSIT_SINK covers it):
    TIAGo's 0.07 m/s torso no longer climbs to the top for every such crossing
    (test_motion: test_tiago_crosses_a_change_of_branch_with_its_torso_up,
    test_tiago_raises_its_torso_only_as_far_as_a_crossing_needs)."""
    high = [_risen(arm, q_now, z), _risen(arm, q_target, z)]
    sink = crossing_sink(arm, *high) if arm.kind.lift_joint else 0.0
    if sink > TRANSIT_SINK:
        k = arm.plant.GetJointByName(arm.kind.lift_joint, arm.model).position_start()
        raised = [q.copy() for q in high]
        for q in raised:
            q[k] = min(arm.upper[k] - arm.margins[k], q[k] + sink)
        high = [high[0], *raised, high[1]]
    waypoints = [np.asarray(q_now, float)]
    for q in high:
        if np.max(np.abs(q - waypoints[-1])) > 1e-6:
            waypoints.append(q)
    return waypoints + [np.asarray(q_target, float)]  # at least two, even when already there


TRANSIT_SINK = 0.03  # m the fingertips may sink below a crossing's lower end, in joint space
CROSSING_SAMPLES = 20  # points checked along a crossing's joint-space line


def crossing_sink(arm, q0, q1) -> float:
    """How far the grasp frame sinks below the lower of its two ends along the joint-space
    line from q0 to q1 (sampled)."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    ends = min(arm.grasp_pose(q0).translation()[2], arm.grasp_pose(q1).translation()[2])
    heights = [arm.grasp_pose((1 - u) * q0 + u * q1).translation()[2]
               for u in np.linspace(0.0, 1.0, CROSSING_SAMPLES)[1:-1]]
    return max(0.0, ends - min(heights, default=ends))


def _risen(arm, q, z: float) -> np.ndarray:
    """Joints with the grasp frame straight above where it is at q, at height z (or as high
    as an IK chain seeded step by step from q gets without a joint jump)."""
    here = arm.grasp_pose(q)
    z0 = float(here.translation()[2])
    q = np.asarray(q, float)
    if z0 >= z:
        return q
    n = max(1, math.ceil((z - z0) / CHECK_STEP))
    for h in np.linspace(z0, z, n + 1)[1:]:  # bounded by the steps
        q_next = solve_ik(arm, RigidTransform(here.rotation(), [*here.translation()[:2], h]), q)
        if q_next is None or np.max(np.abs(q_next - q)) > MAX_JOINT_STEP:
            break
        q = q_next
    return q

