"""Free-space transits in joint space: straight up on the arm's own IK branch, across high
above the table, straight down; checked so that the fingertips do not sink on the way."""

import math

import numpy as np
from pydrake.math import RigidTransform

from rearrange_drake.models import load_catalogue
from rearrange_drake.robots import GRIPPER
from rearrange_drake.motion.arm_model import solve_ik, top_down_rotation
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
    (test_motion: test_a_crossing_the_lift_cannot_lift_enough_rises_higher). A crossing that
    still sinks too far is then held up at its lowest point by via waypoints (held_up). Sink
    is measured at the gripper's lowest corner, not at the fingertips' centre: a gripper
    tilted on the way hangs one finger lower."""
    best = None
    for extra in np.arange(0.0, MAX_TRANSIT_RAISE + 1e-9, RAISE_STEP):  # bounded
        high = _crossing(arm, q_now, q_target, z + float(extra))
        # How far the gripper goes below z (or below a leg's lower end, where a rise stopped
        # short of z) anywhere along the crossing; per leg: a rise that stopped low at one
        # end does not excuse the legs between the raised waypoints.
        sink = max(_leg_floor(arm, q0, q1, z) - _lowest(arm, q0, q1)
                   for q0, q1 in zip(high, high[1:]))
        if best is None or sink < best[0]:
            best = (sink, high)
        if sink <= TRANSIT_SINK:
            break
    high = best[1]
    if best[0] > TRANSIT_SINK:
        high = [high[0]] + [q for q0, q1 in zip(high, high[1:])
                            for q in held_up(arm, q0, q1, _leg_floor(arm, q0, q1, z),
                                             MAX_VIA_DEPTH) + [q1]]
    waypoints = [np.asarray(q_now, float)]
    for q in high:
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
        high = [high[0], *(_lifted(arm, q, sink) for q in high), high[1]]
    return high


def _lifted(arm, q, rise: float) -> np.ndarray:
    """q with the arm's lift joint raised by `rise` (as far as its limit less its margin
    lets it): the gripper straight up, the other joints as they are."""
    k = arm.plant.GetJointByName(arm.kind.lift_joint, arm.model).position_start()
    q = np.array(q, float)
    q[k] = min(arm.upper[k] - arm.margins[k], q[k] + rise)
    return q


CROSSING_SAMPLES = 20  # points checked along a crossing's joint-space line


MAX_VIA_DEPTH = 3  # held_up's halvings of a sagging leg: at most 7 via waypoints a leg

# The open gripper's bottom corners in the grasp frame (fingertips' centre; y the closing
# axis): the fingers' outer edges, where a tilted gripper hangs lowest.
_OPEN_HALF_SPAN = GRIPPER.stroke / 2 + GRIPPER.finger_size[1]
_BOTTOM_CORNERS = np.array([[x, y, 0.0] for x in (-GRIPPER.finger_size[0] / 2,
                                                 GRIPPER.finger_size[0] / 2)
                            for y in (-_OPEN_HALF_SPAN, _OPEN_HALF_SPAN)])


def _leg_floor(arm, q0, q1, z: float) -> float:
    """The height a leg's gripper should keep to: z, or the leg's lower end if lower."""
    return min(z, _bottom(arm, q0), _bottom(arm, q1))


def _bottom(arm, q) -> float:
    """The height of the open gripper's lowest bottom corner at q (the grasp frame's height
    when the gripper points straight down)."""
    X = arm.grasp_pose(np.asarray(q, float))
    return float(np.min(_BOTTOM_CORNERS @ X.rotation().matrix()[2] + X.translation()[2]))


def crossing_sink(arm, q0, q1) -> float:
    """How far the gripper's lowest corner sinks below the lower of its two ends along the
    joint-space line from q0 to q1 (sampled)."""
    ends = min(_bottom(arm, q) for q in (q0, q1))
    return max(0.0, ends - _lowest(arm, q0, q1))


def _lowest(arm, q0, q1) -> float:
    """The gripper's lowest corner's lowest height along the joint-space line from q0 to q1
    (sampled, the ends included)."""
    return _lowest_sample(arm, q0, q1)[0]


def _lowest_sample(arm, q0, q1) -> tuple[float, np.ndarray]:
    """(lowest corner height, the joints there) along the line from q0 to q1, sampled."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    return min(((_bottom(arm, q), q) for q in
                ((1 - u) * q0 + u * q1 for u in np.linspace(0.0, 1.0, CROSSING_SAMPLES))),
               key=lambda pair: pair[0])


def held_up(arm, q0, q1, floor: float, depth: int = MAX_VIA_DEPTH) -> list:
    """Via waypoints between q0 and q1 (not included) that keep the gripper's lowest corner
    within TRANSIT_SINK of floor: where the line sinks more, the joints at its lowest sample
    are lifted (IK seeded there, the gripper straight down at the same place and heading,
    floor high) and both halves are checked in turn, at most `depth` halvings deep. A via IK
    cannot reach, or one that does not sink less, is left out: the line stays as it is
    (test_motion: test_a_crossing_that_tilts_the_gripper_down_is_held_up)."""
    lowest, q_low = _lowest_sample(arm, q0, q1)
    if floor - lowest <= TRANSIT_SINK or depth <= 0:
        return []
    X = arm.grasp_pose(q_low)
    heading = X.rotation().matrix()[:2, 1]  # the closing axis's direction over the table
    yaw = math.atan2(heading[1], heading[0])
    via = solve_ik(arm, RigidTransform(top_down_rotation(yaw),
                                       [*X.translation()[:2], floor]), q_low)
    if via is None or max(floor - _lowest(arm, q0, via), floor - _lowest(arm, via, q1)) >= \
            floor - lowest:
        return []
    return (held_up(arm, q0, via, floor, depth - 1) + [via]
            + held_up(arm, via, q1, floor, depth - 1))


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
    short = z - float(arm.grasp_pose(q).translation()[2])
    if short > 1e-4 and arm.kind.lift_joint:
        # The chain stopped short (an arm left by differential IK past its working limits has
        # no IK step from there): a lift rises straight up without moving the other joints.
        # A crossing from the low pose swept TIAGo's fingers through a row of cups
        # (test_motion: test_a_crossing_that_tilts_the_gripper_down_is_held_up).
        q = _lifted(arm, q, short)
    return q

