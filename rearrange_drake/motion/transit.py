"""Free-space transits in joint space: straight up on the arm's own IK branch, across high
above the table, straight down; checked so that the fingertips do not sink on the way."""

import math

import numpy as np
from pydrake.math import RigidTransform

from rearrange_drake.models import load_catalogue
from rearrange_drake.motion.arm_model import solve_ik
from rearrange_drake.motion.jaws import CHECK_STEP, MAX_JOINT_STEP

TRANSIT_SINK = 0.03  # m the fingertips may sink below a crossing's lower end, in joint space
TRANSIT_CLEARANCE = 0.03  # m the fingertips keep above the tallest object, sunk that much
# Free-space transits pass this high above the table (m): over the tallest object of the
# catalogue with TRANSIT_CLEARANCE to spare where a crossing sinks TRANSIT_SINK. No higher:
# TIAGo rises on its 0.07 m/s torso where its arm is folded, and every centimetre of rise is
# robot time (test_motion: test_a_transit_rises_only_to_clear_the_tallest_object).
TRANSIT_HEIGHT = (max(cls.height() for cls in load_catalogue().values())
                  + TRANSIT_SINK + TRANSIT_CLEARANCE)


def transit_waypoints(arm, q_now, q_target, z: float) -> list:
    """Joint waypoints of a free-space transit at height z: q_now, straight up to z, the target
    raised to z, q_target. Each rise is an IK chain from its own end (CHECK_STEP apart, no joint
    jump), so the arm stays on its branch while it is low; any change of branch happens up
    there, clear of what stands on the table. A rise the arm cannot finish stops as high as
    the chain got. Where the joint-space line between the raised ends lets the fingertips sink
    more than TRANSIT_SINK (a change of elbow and wrist branch swings the gripper down), an arm
    with a lift joint crosses with the lift raised by that sink (as far as it goes): TIAGo's
    0.07 m/s torso no longer climbs to the top for every such crossing
    (test_motion: test_tiago_crosses_a_change_of_branch_with_its_torso_up,
    test_tiago_raises_its_torso_only_as_far_as_a_crossing_needs). Where the crossing still
    sinks more than TRANSIT_SINK below z (the lift at its top, or no lift), both ends rise
    RAISE_STEP higher and it is tried again, up to MAX_TRANSIT_RAISE; the one that sinks
    least is taken
    (test_motion: test_a_crossing_the_lift_cannot_lift_enough_rises_higher)."""
    best = None
    for extra in np.arange(0.0, MAX_TRANSIT_RAISE + 1e-9, RAISE_STEP):  # bounded
        high = _crossing(arm, q_now, q_target, z + float(extra))
        # How far the fingertips go below z (or below the lower end, where a rise stopped
        # short of z) anywhere along the crossing.
        floor = min(z, *(arm.grasp_pose(q).translation()[2] for q in high))
        sink = max(floor - _lowest(arm, q0, q1) for q0, q1 in zip(high, high[1:]))
        if best is None or sink < best[0]:
            best = (sink, high)
        if sink <= TRANSIT_SINK:
            break
    waypoints = [np.asarray(q_now, float)]
    for q in best[1]:
        if np.max(np.abs(q - waypoints[-1])) > 1e-6:
            waypoints.append(q)
    return waypoints + [np.asarray(q_target, float)]  # at least two, even when already there


RAISE_STEP = 0.05  # m a crossing that sinks too far is raised by, at a time
MAX_TRANSIT_RAISE = 0.10  # m above z at most


def _crossing(arm, q_now, q_target, z: float) -> list:
    """The high waypoints of a transit at height z: both ends risen to z, and where the line
    between them sinks more than TRANSIT_SINK and the arm has a lift joint, the same two with
    the lift raised by that sink (as far as it goes) between them."""
    high = [_risen(arm, q_now, z), _risen(arm, q_target, z)]
    sink = crossing_sink(arm, *high) if arm.kind.lift_joint else 0.0
    if sink > TRANSIT_SINK:
        k = arm.plant.GetJointByName(arm.kind.lift_joint, arm.model).position_start()
        raised = [q.copy() for q in high]
        for q in raised:
            q[k] = min(arm.upper[k] - arm.margins[k], q[k] + sink)
        high = [high[0], *raised, high[1]]
    return high


CROSSING_SAMPLES = 20  # points checked along a crossing's joint-space line


def crossing_sink(arm, q0, q1) -> float:
    """How far the grasp frame sinks below the lower of its two ends along the joint-space
    line from q0 to q1 (sampled)."""
    ends = min(arm.grasp_pose(np.asarray(q, float)).translation()[2] for q in (q0, q1))
    return max(0.0, ends - _lowest(arm, q0, q1))


def _lowest(arm, q0, q1) -> float:
    """The grasp frame's lowest height along the joint-space line from q0 to q1 (sampled,
    the ends included)."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    return min(arm.grasp_pose((1 - u) * q0 + u * q1).translation()[2]
               for u in np.linspace(0.0, 1.0, CROSSING_SAMPLES))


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

