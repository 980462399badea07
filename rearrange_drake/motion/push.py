"""Pushing a flat object along its own length with the jaws closed: the planned move that
separates two objects lying side by side, touching, when neither can be grasped beside the
other (a fork against a phone's long side: a finger comes down on the other object at every
grasp slide and raise, and a grasp tried anyway tips the fork over).

The closed fingers come down PUSH_GAP behind one end of the object, to PUSH_HEIGHT above the
table, push it `distance` along its x axis (slowly, PUSH_PACE) and rise again. The object
slides along its neighbour's side until its grasp point is clear of it; the next capture sees
where it went and the next round's plan grasps it. Pure geometry here; the schedule is
motion.schedule.schedule_push.
"""

import math

import numpy as np

from rearrange_drake.geometry import obb_corners, obbs_overlap, rotation_2d
from rearrange_drake.models import TABLE_SIZE, ObjectClass, load_catalogue
from rearrange_drake.motion.grasp import PALM_MARGIN
from rearrange_drake.robots import GRIPPER

PUSH_HEIGHT = 0.004  # m: the closed fingertips' height above the table while pushing
MIN_PUSH_FACE = 0.004  # m of the object's end above the fingertips: what they push against
# (a fork is pushed by its 10 mm handle, never by its 5 mm tines)
PUSH_GAP = 0.01  # m between the closed fingers and the object's end where they come down
PUSH_STEP = 0.01  # m between the push distances tried
MAX_PUSH = 0.08  # m pushed at most
PUSH_CLEARANCE = 0.003  # m the closed fingers keep from every object but the pushed one
TABLE_MARGIN = 0.03  # m the pushed object stays inside the table's edge
CLOSED_FINGERS = (GRIPPER.finger_size[0], 2 * GRIPPER.finger_size[1])  # m: the closed jaws'
# footprint, along the object and across it (the jaws close across it, as for a grasp)


def end_height(cls: ObjectClass, side: float) -> float:
    """How high (m) the object stands at its end on `side` (+1: its +x end, -1: its -x end):
    the tallest of its colliding shapes within PUSH_GAP of that end."""
    lo, hi = cls.bounds()
    end = hi[0] if side > 0 else lo[0]
    shapes = cls.collision_shapes or [p for p in cls.parts if p.collision]
    tops = [p.xyz[2] + p.size[2] / 2 for p in shapes if p.shape == "box"
            and abs(math.remainder(p.yaw, math.pi)) < 1e-6
            and abs(p.xyz[0] + side * p.size[0] / 2 - end) <= PUSH_GAP]
    return max(tops, default=0.0)


def pushable_sides(cls: ObjectClass) -> tuple[float, ...]:
    """The directions (+1, -1 along its x axis) an object can be pushed in: pushed from its
    other end, which stands MIN_PUSH_FACE over the fingertips; none for an object that is not
    longer than it is wide (a cup, a fruit: it would roll or turn)."""
    length, width = cls.footprint()
    if length < 1.5 * width:
        return ()
    return tuple(s for s in (1.0, -1.0)
                 if end_height(cls, -s) >= PUSH_HEIGHT + MIN_PUSH_FACE)


def pusher_xy(cls: ObjectClass, pose, direction: float, travel: float) -> np.ndarray:
    """World xy of the closed fingers' centre behind the object at pose (x, y, yaw), pushing
    it `direction` (+1/-1) along its x axis, `travel` m on from where they come down
    (PUSH_GAP behind its end: a push of distance d ends at travel PUSH_GAP + d)."""
    lo, hi = cls.bounds()
    back = lo[0] if direction > 0 else hi[0]  # the end pushed against
    x = back - direction * (PUSH_GAP + CLOSED_FINGERS[0] / 2) + direction * travel
    return np.asarray(pose[:2], float) + rotation_2d(pose[2]) @ [x, 0.0]


def pushed_pose(pose, direction: float, distance: float) -> tuple[float, float, float]:
    """The object's pose after a push of `distance` along its x axis, `direction` (+1/-1)."""
    axis = rotation_2d(pose[2]) @ [1.0, 0.0]
    xy = np.asarray(pose[:2], float) + direction * distance * axis
    return (float(xy[0]), float(xy[1]), float(pose[2]))


def push_clear(label: str, pose, direction: float, distance: float, others) -> bool:
    """Whether a push of a `label` object at pose by `distance` keeps the closed fingers
    PUSH_CLEARANCE off every other object (others: (label, pose) pairs, where they stand),
    and the palm above them off every one taller than its underside (less PALM_MARGIN: an
    orange beside a book's push met TIAGo's palm), from where they come down to where they
    stop (sampled PUSH_STEP apart), and leaves the object inside the table (TABLE_MARGIN)
    and off every other object but those it already touches (it slides along its
    neighbour's side; test_motion: test_a_push_keeps_the_palm_off_a_tall_neighbour)."""
    catalogue = load_catalogue()
    cls = catalogue[label]
    footprints = [obb_corners(at[:2], catalogue[other].footprint(), at[2])
                  for other, at in others]
    underside = PUSH_HEIGHT + GRIPPER.palm_above_fingertips
    tall = [f for f, (other, _) in zip(footprints, others)
            if catalogue[other].height() > underside - PALM_MARGIN]
    travel = PUSH_GAP + distance
    for t in np.unique(np.r_[np.arange(0.0, travel, PUSH_STEP), travel]):
        centre = pusher_xy(cls, pose, direction, float(t))
        fingers = obb_corners(centre, CLOSED_FINGERS, pose[2])
        palm = obb_corners(centre, GRIPPER.palm_size[:2], pose[2])
        if any(obbs_overlap(fingers, f, PUSH_CLEARANCE) for f in footprints) or \
                any(obbs_overlap(palm, f, 0.0) for f in tall):
            return False
    start = obb_corners(pose[:2], cls.footprint(), pose[2])
    moved = obb_corners(pushed_pose(pose, direction, distance)[:2], cls.footprint(), pose[2])
    half = np.array(TABLE_SIZE) / 2 - TABLE_MARGIN
    if np.any(np.abs(moved) > half):
        return False
    return not any(obbs_overlap(moved, f, 0.0) and not obbs_overlap(start, f, 0.001)
                   for f in footprints)


def push_distances() -> tuple[float, ...]:
    """The push distances tried, shortest first (bounded by MAX_PUSH)."""
    n = int(round(MAX_PUSH / PUSH_STEP))
    return tuple(PUSH_STEP * k for k in range(2, n + 1))
