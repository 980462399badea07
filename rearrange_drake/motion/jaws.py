"""How the gripper does one move, checked with IK before it runs: which way the jaws close
and turn, on which IK branch, how wide they open beside neighbours, where the fingers and the
palm come down, and the carried object kept clear of the arm's own links.

Poses are of the gripper's grasp frame (fingertip centre) in the world. The carried object
turns with the gripper, so the jaws turn by exactly goal yaw - pick yaw; of the two equivalent
jaw orientations at the pick (the jaws are symmetric) the one IK finds for both ends is used.
"""

import dataclasses as dc
import functools
import itertools
import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from rearrange_drake.geometry import obb_corners, obbs_overlap, rotation_2d
from rearrange_drake.lfd.table_paths import MIN_LFD_DISTANCE, lfd_path
from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.motion.arm_model import follow_ik, ik_branches, top_down_rotation
from rearrange_drake.motion.grasp import (RELEASE_MARGIN, fingertip_height, grasp_point_xy,
                                          grip_width)
from rearrange_drake.robots import GRIPPER

APPROACH = 0.10  # m above the grasp, on the way down and up
CARRY = 0.12  # m above the grasp height while carrying: a long object tilting in the jaws
# (a knife held by its handle) must clear its neighbours with its tip
TURN_LIFT = 0.03  # m: an object turned where it stands is lifted only this much (its turned
# footprint is checked clear; a folded arm near its base may not reach CARRY there)
JAW_MARGIN = 0.03  # m: around an object the jaws open only its grasp width plus this, so the
# fingers do not come down on a neighbour a tidy layout placed a few centimetres away
MIN_RELEASE_MARGIN = 0.004  # m: the jaws let go this much wider than the object, at the least,
# beside a neighbour closer than RELEASE_MARGIN (motion.grasp)
FINGER_CLEARANCE = 0.003  # m: a finger coming down keeps this far from a neighbour's footprint
OPENING_STEP = 0.003  # m: openings tried from width + JAW_MARGIN down to width + RELEASE_MARGIN
ARM_TABLE_CLEARANCE = 0.01  # m: the arm's links (not the gripper) stay this far above the top
HELD_CLEARANCE = 0.01  # m: and this far from the box of the object they carry
LINK_CLEARANCE = 0.01  # m: and, where a jaw plan can, this far from every neighbour's box
SELF_CLEARANCE = 0.01  # m: the arm's links keep this far from the gripper's box (above the
# pick, and along the transit there: motion.schedule), or the fingers jam against the arm
MAX_BRANCHES = 3  # IK branches above the pick tried per jaw direction (the seed's first)
MAX_JOINT_STEP = 1.0  # rad between checked poses at most CHECK_STEP apart: more is a branch change
CHECK_STEP = 0.03  # m (and CHECK_TURN rad) between the poses checked along a move
CHECK_TURN = 0.3


@dc.dataclass(frozen=True)
class JawPlan:
    pick_yaw: float  # jaw closing direction at the pick (world)
    turn: float  # how far the jaws (and the object) turn on the way, signed, may exceed pi
    q_above: np.ndarray  # joints above the pick on the branch the whole move stays on
    # Per joint, how far it travels (summed |dq| along the IK chain) in each part of the move:
    # the descent to the grasp, the lift, the carry, the descent to the place, the retreat
    # (SEGMENTS):
    # what the schedule's timing must give the joints time for (motion.schedule).
    joint_travel: tuple = ()
    # m: the closest the arm's links (not the gripper) come to a neighbour's box along the
    # chain (inf: no neighbours given); motion.schedule prefers plans above LINK_CLEARANCE.
    link_clearance: float = math.inf


SEGMENTS = ("descend", "lift", "carry", "place", "retreat")



@dc.dataclass(frozen=True)
class HeldBox:
    """A carried object's bounding box (corners lo, hi in its own frame O, z up from the
    table) and the grasp frame's place in O (the fingertip centre, jaws closing along O's y)."""
    lo: np.ndarray
    hi: np.ndarray
    grasp_xyz: np.ndarray

    def X_GO(self, flip: float) -> RigidTransform:
        """Pose of the object in the grasp frame, for jaws at the object's yaw + pi/2 + flip."""
        return RigidTransform(top_down_rotation(math.pi / 2 + flip), self.grasp_xyz).inverse()


def held_box(label: str, slide: float = 0.0, raised: float = 0.0) -> HeldBox:
    """The box of a `label` object held at its grasp point slid `slide` along it, the
    fingertips `raised` above their height (motion.grasp.highest_raise)."""
    cls = load_catalogue()[label]
    lo, hi = cls.bounds()
    return HeldBox(np.array(lo), np.array(hi),
                   np.array([cls.grasp.xy[0] + slide, cls.grasp.xy[1],
                             fingertip_height(cls, raised)]))


def held_clearance(arm, q, X_WG: RigidTransform, held: HeldBox, flip: float,
                   cap: float = math.inf) -> float:
    """Distance from the arm's links at q to the box of an object held with the grasp frame at
    X_WG (link surface points to the box; inf without links), at most cap
    (ArmModel.surface_distance: cap without links)."""
    X_OW = (X_WG @ held.X_GO(flip)).inverse()
    return arm.surface_distance(q, [(X_OW, held.lo, held.hi)], cap=cap)


def plan_jaws(pick_yaw: float, place_yaw: float, arm, pick_xyz, place_xyz, path_xy, q_seed,
              approach: float, carry: float, held: HeldBox | None = None) -> JawPlan | None:
    """The first of jaw_plans, or None: whether (and how) the arm can make the move."""
    return next(jaw_plans(pick_yaw, place_yaw, arm, pick_xyz, place_xyz, path_xy, q_seed,
                          approach, carry, held), None)


def jaw_plans(pick_yaw: float, place_yaw: float, arm, pick_xyz, place_xyz, path_xy, q_seed,
              approach: float, carry: float, held: HeldBox | None = None, neighbours=()):
    """Jaw directions and turns the arm can follow from pick to place without a joint running
    into its limit, best first (a generator: later ones are solved only when asked for).

    The jaws are symmetric (two closing directions at the pick) and the object's yaw change can
    be made turning either way round (turn or turn - 2 pi sign(turn)). For each of the four, IK
    is solved along the move (down to the grasp, up to carry height, along the carry, down to
    the place, back up to the retreat) at poses CHECK_STEP apart, each seeded from the one
    before (with `held`, the object's box kept HELD_CLEARANCE from the arm's own links from
    the grasp to the place), from up to
    MAX_BRANCHES IK solutions above the pick (the seed's branch first: a turn one elbow or
    wrist configuration cannot make, another often can); each option with no joint jump over
    MAX_JOINT_STEP is given (a wrist with +-120 degrees of roll cannot always turn the short
    way); a branch whose links come within SELF_CLEARANCE of the gripper above the pick is
    passed over. At most 2 x 2 x MAX_BRANCHES. neighbours ((label, (x, y, yaw)), ...: what stands on
    the table meanwhile) set each plan's link_clearance.
    """
    short = math.remainder(place_yaw - pick_yaw, 2 * math.pi)
    turns = (short, short - math.copysign(2 * math.pi, short or 1.0))
    path_xy = np.asarray(path_xy, float)
    progress = arc_fraction(path_xy)
    length = float(np.sum(np.linalg.norm(np.diff(path_xy, axis=0), axis=1)))
    z = pick_xyz[2]
    for flip in (0.0, math.pi):
        a = pick_yaw + math.pi / 2 + flip
        options = []  # (turn, the poses checked along the move), independent of the branch
        for turn in turns:
            parts = [_vertical(pick_xyz, z + approach, z, a), _vertical(pick_xyz, z, z + carry, a)]
            n = max(2, math.ceil(max(length / CHECK_STEP, abs(turn) / CHECK_TURN)))
            carry_poses = []
            for u in np.linspace(0.0, 1.0, n + 1)[1:]:
                xy = [np.interp(u, progress, path_xy[:, k]) for k in range(2)]
                carry_poses.append(_top_down(xy, z + carry, a + u * turn))
            parts += [carry_poses, _vertical(place_xyz, z + carry, z, a + turn),
                      _vertical(place_xyz, z, z + approach, a + turn)]
            options.append((turn, parts))
        # Branches not folded onto the fingers (the clearance only compared with the
        # threshold, so capped there).
        branches = (q for q in ik_branches(arm, _top_down(pick_xyz, z + approach, a), q_seed,
                                           MAX_JOINT_STEP)
                    if arm.gripper_clearance(q, SELF_CLEARANCE) >= SELF_CLEARANCE)
        # Lazily: a later branch is solved only when the ones before fail.
        for q_above in itertools.islice(branches, MAX_BRANCHES):
            for turn, parts in options:
                poses = [pose for part in parts for pose in part]
                span = (len(parts[0]) - 1, len(poses) - len(parts[-1]))  # the grasp to the place
                carried = (held, flip, *span) if held is not None else None
                chain = _follows(arm, poses, q_above, carried)
                if chain is not None:
                    yield JawPlan(a, turn, q_above, _travel(q_above, chain, parts),
                                  neighbour_clearance(arm, chain, neighbours))


@dc.dataclass(frozen=True)
class MoveGeometry:
    """Where a move's fingertips go: grasp points at the pick and the place (world xy), the
    fingertip height (world z), the carried LfD path between them and the carry height."""
    pick_xy: np.ndarray
    place_xy: np.ndarray
    z: float
    path: np.ndarray
    carry: float


def move_geometry(label: str, pick, place, table_height: float | None = None,
                  slide: float = 0.0, raised: float = 0.0) -> MoveGeometry:
    """Where a move of a `label` object from pick to place ((x, y, yaw) each) takes the
    fingertips, over a table top at table_height (None: the nominal TABLE_HEIGHT; the
    observed one, where the world's table is not the nominal one), the grasp slid `slide`
    along the object (motion.grasp.grasp_slides; the same at both ends: it is held there) and
    the fingertips `raised` over a lower neighbour (motion.grasp.highest_raise)."""
    cls = load_catalogue()[label]
    pick_xy = grasp_point_xy(cls, pick[:2], pick[2], slide)
    place_xy = grasp_point_xy(cls, place[:2], place[2], slide)
    top = TABLE_HEIGHT if table_height is None else table_height
    return MoveGeometry(pick_xy, place_xy, top + fingertip_height(cls, raised),
                        carry_path(pick_xy, place_xy), carry_height(pick_xy, place_xy))


def carry_path(pick_xy, place_xy) -> np.ndarray:
    """The LfD path (lfd.table_paths.lfd_path) between two grasp points, read-only: a move's
    path is asked for by imagination (doable), the planner and the executor in turn, and a
    TPGMM fit costs tens of milliseconds (test_motion: test_a_carry_path_is_fitted_once)."""
    return _carry_path(*map(float, pick_xy), *map(float, place_xy))


@functools.lru_cache(maxsize=512)
def _carry_path(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    path = lfd_path(np.array([x0, y0]), np.array([x1, y1]))
    path.flags.writeable = False
    return path


def move_jaw_plans(label: str, pick, place, arm, q_seed, g: MoveGeometry, neighbours=(),
                   slide: float = 0.0, raised: float = 0.0):
    """jaw_plans for the move of geometry g (neighbours: see jaw_plans; slide and raised: the
    grasp's, as g was made with)."""
    return jaw_plans(pick[2], place[2], arm, [*g.pick_xy, g.z], [*g.place_xy, g.z], g.path,
                     q_seed, APPROACH, g.carry, held_box(label, slide, raised), neighbours)


def plan_move(label: str, pick, place, arm, q_seed) -> tuple[MoveGeometry, JawPlan | None]:
    """A move of a `label` object from pick to place: its geometry and the first jaw plan the
    arm can follow (None if none): what the planner checks."""
    g = move_geometry(label, pick, place)
    return g, next(move_jaw_plans(label, pick, place, arm, q_seed, g), None)


def finger_footprints(label: str, pose, opening: float, slide: float = 0.0) -> list:
    """Corners (4, 2) of the two fingers' footprints around a `label` object at pose
    (x, y, yaw) with the jaws open to `opening`, the grasp slid `slide` along the object:
    they close along the object's y axis."""
    cls = load_catalogue()[label]
    centre = grasp_point_xy(cls, pose[:2], pose[2], slide)
    across = rotation_2d(pose[2]) @ [0.0, 1.0]
    offset = opening / 2 + GRIPPER.finger_size[1] / 2
    return [obb_corners(centre + side * offset * across, GRIPPER.finger_size[:2],
                        pose[2])
            for side in (-1.0, 1.0)]


def palm_footprint(label: str, pose, slide: float = 0.0,
                   raised: float = 0.0) -> tuple[np.ndarray, float]:
    """Corners (4, 2) of the gripper palm's footprint over a `label` object at pose (x, y, yaw)
    as it grasps it (slid `slide` along it, the fingertips `raised`), and the height (above
    the table) of the palm's underside then."""
    cls = load_catalogue()[label]
    centre = grasp_point_xy(cls, pose[:2], pose[2], slide)
    return (obb_corners(centre, GRIPPER.palm_size[:2], pose[2]),
            fingertip_height(cls, raised) + GRIPPER.palm_above_fingertips)


def jaw_opening(label: str, pose, others=(), slide: float = 0.0) -> float:
    """How wide the jaws open to pick a `label` object at pose (x, y, yaw): its grasp width
    plus JAW_MARGIN (at most the gripper's stroke), narrowed where a finger coming down would
    land within FINGER_CLEARANCE of a neighbour (others: footprint corners), but never below the
    width plus RELEASE_MARGIN (a tidy layout puts cutlery a few centimetres apart). Bounded by
    the openings tried."""
    width = grip_width(load_catalogue()[label], slide)
    widest = min(GRIPPER.stroke, width + JAW_MARGIN)
    return _widest_clear_opening(label, pose, others, widest, min(widest, width + RELEASE_MARGIN),
                                 slide)


def release_opening(label: str, pose, others=(), slide: float = 0.0) -> float:
    """How wide the jaws open to let go of a `label` object set down at pose (x, y, yaw): its
    grasp width plus RELEASE_MARGIN, narrowed (down to MIN_RELEASE_MARGIN) where an opening
    finger would come within FINGER_CLEARANCE of a neighbour (others: footprint corners), as
    at the pick (test_motion: test_the_jaws_let_go_narrower_beside_a_neighbour)."""
    width = grip_width(load_catalogue()[label], slide)
    return _widest_clear_opening(label, pose, others, width + RELEASE_MARGIN,
                                 width + MIN_RELEASE_MARGIN, slide)


def _widest_clear_opening(label: str, pose, others, widest: float, narrowest: float,
                          slide: float = 0.0) -> float:
    """The widest opening from widest down to narrowest, OPENING_STEP apart, whose fingers keep
    FINGER_CLEARANCE from every footprint of others; narrowest where none does."""
    steps = max(0, math.floor((widest - narrowest) / OPENING_STEP + 1e-9))
    for opening in [widest - k * OPENING_STEP for k in range(steps + 1)]:
        fingers = finger_footprints(label, pose, opening, slide)
        if not any(obbs_overlap(f, c, FINGER_CLEARANCE) for f in fingers for c in others):
            return opening
    return narrowest


def _top_down(xy, z: float, yaw: float) -> RigidTransform:
    return RigidTransform(top_down_rotation(yaw), [xy[0], xy[1], z])


def _vertical(xy, z0: float, z1: float, yaw: float) -> list:
    """Poses from height z0 to z1 over xy, CHECK_STEP apart (z0 excluded)."""
    n = max(1, math.ceil(abs(z1 - z0) / CHECK_STEP))
    return [_top_down(xy, z, yaw) for z in np.linspace(z0, z1, n + 1)[1:]]



def _follows(arm, poses, q_start, carried=None) -> list | None:
    """The joints IK finds for every pose in turn, each close (in joints) to the one before,
    with the arm clear of the table top and, with carried = (held box, flip, index of the
    first pose it is held at, of the first it no longer is), clear of the object it holds;
    None where that fails."""
    q, chain = q_start, []
    for k, pose in enumerate(poses):  # bounded by the poses
        q_next = follow_ik(arm, pose, q)  # each pose CHECK_STEP from the one before
        if (q_next is None or np.max(np.abs(q_next - q)) > MAX_JOINT_STEP
                or arm.table_clearance(q_next) < ARM_TABLE_CLEARANCE):
            return None
        if (carried is not None and carried[2] <= k < carried[3]
                and held_clearance(arm, q_next, pose, carried[0], carried[1],
                                   HELD_CLEARANCE) < HELD_CLEARANCE):
            return None
        chain.append(q_next)
        q = q_next
    return chain


def neighbour_clearance(arm, chain, neighbours) -> float:
    """The closest (m) the arm's moving links (ArmModel.surface_distance of its
    table_bodies: not its mount, nor the gripper, which the jaw openings and the palm checks
    keep off them) come, at any joints of the chain, to the box of one of neighbours
    ((label, (x, y, yaw)), standing on the nominal table); inf without neighbours."""
    if not len(neighbours) or not len(chain):
        return math.inf
    catalogue = load_catalogue()
    boxes = []  # (X_FW, lo, hi) of each neighbour's box, F its frame on the table top
    for label, pose in neighbours:
        lo, hi = catalogue[label].bounds()
        X_WF = RigidTransform(RotationMatrix.MakeZRotation(pose[2]), [pose[0], pose[1], 0.0])
        boxes.append((X_WF.inverse(), np.array([lo[0], lo[1], TABLE_HEIGHT]),
                      np.array([hi[0], hi[1], TABLE_HEIGHT + hi[2]])))
    nearest = math.inf
    for q in chain:  # each capped at the nearest so far: only a nearer one changes the min
        nearest = arm.surface_distance(q, boxes, arm.table_bodies, cap=nearest)
    return nearest


def _travel(q_start, chain: list, parts: list) -> tuple:
    """Per part of the move (SEGMENTS), each joint's summed |dq| along the chain."""
    out, k, q = [], 0, np.asarray(q_start, float)
    for part in parts:
        travel = np.zeros(len(q))
        for q_next in chain[k:k + len(part)]:
            travel += np.abs(q_next - q)
            q = q_next
        out.append(travel)
        k += len(part)
    return tuple(out)


def carry_height(pick_xy, place_xy) -> float:
    """How high above its grasp height an object is carried: CARRY, or TURN_LIFT when it is
    only turned (or nudged) where it stands."""
    near = np.linalg.norm(np.subtract(place_xy, pick_xy)) < MIN_LFD_DISTANCE
    return TURN_LIFT if near else CARRY



def arc_fraction(path: np.ndarray) -> np.ndarray:
    """Share of the path's length covered at each point, 0 ... 1."""
    length = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    if length[-1] <= 1e-9:
        return np.linspace(0.0, 1.0, len(path))
    return length / length[-1]
