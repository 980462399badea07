"""One move as a timed gripper pose schedule: approach from above, grasp, lift, carry along a
path learned from demonstrations, place, release, retreat.

Poses are of the gripper's grasp frame (fingertip centre) in the world. The carried object
turns with the gripper, so the jaws turn by exactly goal yaw - pick yaw; of the two equivalent
jaw orientations at the pick (the jaws are symmetric) the one IK finds for both ends is used.
"""

import dataclasses as dc
import itertools
import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from rearrange_drake.geometry import obb_corners, obbs_overlap, rotation_2d
from rearrange_drake.lfd.datasets import choose_dataset, shipped_dataset
from rearrange_drake.lfd.relevance import LfdConfig, generate_path_from
from rearrange_drake.lfd.tpgmm import TaskFrame
from rearrange_drake.models import TABLE_HEIGHT, TABLE_SIZE, load_catalogue
from rearrange_drake.planning.arm_model import (DIFF_IK_PERIOD, diff_ik_parameters, ik_branches,
                                                solve_ik, top_down_rotation)
from rearrange_drake.planning.grasp import fingertip_height, grasp_point_xy

APPROACH = 0.10  # m above the grasp, on the way down and up
CARRY = 0.12  # m above the grasp height while carrying: a long object tilting in the jaws
# (a knife held by its handle) must clear its neighbours with its tip
TURN_LIFT = 0.03  # m: an object turned where it stands is lifted only this much (its turned
# footprint is checked clear; a folded arm near its base may not reach CARRY there)
PLACE_CLEARANCE = 0.002  # released this much above where it was picked from the table
SPEED = 0.18  # m/s of the fingertips
TURN_RATE = 1.0  # rad/s
MIN_SEGMENT = 0.4  # s
MIN_JERK_PEAK = 1.875  # peak over mean speed of a minimum-jerk profile
SET_DOWN_HEIGHT = 0.02  # m: descents slow down this high above the grasp and the release
SET_DOWN_SLOWDOWN = 2.0  # and takes this many times its usual duration from there
GRIP_TIME = 0.8  # s to close, or open, with the arm still
JAW_MOVE_TIME = 0.4  # s: each change of the jaw command is a smooth step this long (at rest at
# both ends, within GRIP_TIME): a jump, or a ramp's corner, kicked the fingers open past the
# release width, the right one onto a neighbour 3 mm away
OPEN = 0.085
CLOSED = 0.0
JAW_MARGIN = 0.03  # m: around an object the jaws open only its grasp width plus this, so the
# fingers do not come down on a neighbour a tidy layout placed a few centimetres away
TRANSIT_HEIGHT = 0.25  # m above the table: free-space transits pass this high
RELEASE_MARGIN = 0.012  # m: to let go the jaws open only this much wider than the object (a
# wide-open finger pushed the neighbour a tidy layout had placed beside it)
FINGER_SIZE = (0.022, 0.010)  # m: a finger's footprint, across and along the closing axis
FINGER_CLEARANCE = 0.003  # m: a finger coming down keeps this far from a neighbour's footprint
# The palm (parallel_gripper.sdf): its footprint across and along the closing axis, and how high
# its underside is above the fingertips: a neighbour taller than that is in its way down.
PALM_SIZE = (0.05, 0.125)
PALM_ABOVE_FINGERTIPS = 0.06
OPENING_STEP = 0.003  # m: openings tried from width + JAW_MARGIN down to width + RELEASE_MARGIN
MIN_LFD_DISTANCE = 0.03  # m: shorter moves go straight
PATH_POINTS = 25  # LfD path samples kept for the schedule
PATH_EDGE_MARGIN = 0.02  # m: a carried path stays this far inside the table's edge
PATH_END_TOLERANCE = 0.02  # m: a usable path ends this close to the pick and the place


@dc.dataclass
class MoveSchedule:
    times: list[float]
    poses: list[RigidTransform]
    width_times: list[float]
    widths: list[float]
    path_xy: np.ndarray  # the carried path in the table plane, for plots
    t_lift: float  # when the object should be off the table (grasp check)
    q_above: np.ndarray  # joints at the first pose, on the branch the move was checked on
    tracked: bool = True  # differential IK, rolled out, follows it (motion.tracks)

    @property
    def end(self) -> float:
        return self.times[-1]

    def pose_trajectory(self) -> PiecewisePose:
        return PiecewisePose.MakeLinear(self.times, self.poses)

    def shifted(self, dt: float) -> "MoveSchedule":
        """The same schedule, dt seconds later."""
        return dc.replace(self, times=[t + dt for t in self.times],
                          width_times=[t + dt for t in self.width_times], t_lift=self.t_lift + dt)

    def width_trajectory(self) -> PiecewisePolynomial:
        """The jaw command: widths[0] from width_times[0], then from each later width time a
        smooth step (JAW_MOVE_TIME, zero rate at both ends) to the next width."""
        times, values = [self.width_times[0]], [self.widths[0]]
        for t, width in zip(self.width_times[1:], self.widths[1:]):
            times += [t, t + JAW_MOVE_TIME]
            values += [values[-1], width]
        times.append(times[-1] + 1.0)
        values.append(values[-1])
        return PiecewisePolynomial.CubicHermite(times, np.array([values]),
                                                np.zeros((1, len(times))))


@dc.dataclass(frozen=True)
class JawPlan:
    pick_yaw: float  # jaw closing direction at the pick (world)
    turn: float  # how far the jaws (and the object) turn on the way, signed, may exceed pi
    q_above: np.ndarray  # joints above the pick on the branch the whole move stays on


ARM_TABLE_CLEARANCE = 0.01  # m: the arm's links (not the gripper) stay this far above the top
HELD_CLEARANCE = 0.01  # m: and this far from the box of the object they carry
MAX_BRANCHES = 3  # IK branches above the pick tried per jaw direction (the seed's first)
MAX_JOINT_STEP = 1.0  # rad between checked poses at most CHECK_STEP apart: more is a branch change
CHECK_STEP = 0.03  # m (and CHECK_TURN rad) between the poses checked along a move
CHECK_TURN = 0.3
TRACK_TOLERANCE = 0.002  # m: differential IK, rolled out, comes this close at each checkpoint
TRACK_ANGLE_TOLERANCE = 0.02  # rad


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


def held_box(label: str) -> HeldBox:
    cls = load_catalogue()[label]
    lo, hi = cls.bounds()
    return HeldBox(np.array(lo), np.array(hi), np.array([*cls.grasp.xy, fingertip_height(cls)]))


def held_clearance(arm, q, X_WG: RigidTransform, held: HeldBox, flip: float) -> float:
    """Distance from the arm's links at q to the box of an object held with the grasp frame at
    X_WG (link surface points to the box; inf without links)."""
    X_OW = (X_WG @ held.X_GO(flip)).inverse()
    p = X_OW.multiply(arm.dense_surface(q).T).T
    if not len(p):
        return math.inf
    outside = np.maximum(np.maximum(held.lo - p, p - held.hi), 0.0)
    return float(np.min(np.linalg.norm(outside, axis=1)))


def plan_jaws(pick_yaw: float, place_yaw: float, arm, pick_xyz, place_xyz, path_xy, q_seed,
              approach: float, carry: float, held: HeldBox | None = None) -> JawPlan | None:
    """The first of jaw_plans, or None: whether (and how) the arm can make the move."""
    return next(jaw_plans(pick_yaw, place_yaw, arm, pick_xyz, place_xyz, path_xy, q_seed,
                          approach, carry, held), None)


def jaw_plans(pick_yaw: float, place_yaw: float, arm, pick_xyz, place_xyz, path_xy, q_seed,
              approach: float, carry: float, held: HeldBox | None = None):
    """Jaw directions and turns the arm can follow from pick to place without a joint running
    into its limit, best first (a generator: later ones are solved only when asked for).

    The jaws are symmetric (two closing directions at the pick) and the object's yaw change can
    be made turning either way round (turn or turn - 2 pi sign(turn)). For each of the four, IK
    is solved along the move (down to the grasp, up to carry height, along the carry, down to
    the place) at poses CHECK_STEP apart, each seeded from the one before (with `held`, the
    object's box kept HELD_CLEARANCE from the arm's own links from the grasp on), from up to
    MAX_BRANCHES IK solutions above the pick (the seed's branch first: a turn one elbow or
    wrist configuration cannot make, another often can); each option with no joint jump over
    MAX_JOINT_STEP is given (a wrist with +-120 degrees of roll cannot always turn the short
    way). At most 2 x 2 x MAX_BRANCHES.
    """
    short = math.remainder(place_yaw - pick_yaw, 2 * math.pi)
    turns = (short, short - math.copysign(2 * math.pi, short or 1.0))
    path_xy = np.asarray(path_xy, float)
    progress = _arc_fraction(path_xy)
    length = float(np.sum(np.linalg.norm(np.diff(path_xy, axis=0), axis=1)))
    z = pick_xyz[2]
    for flip in (0.0, math.pi):
        a = pick_yaw + math.pi / 2 + flip
        options = []  # (turn, the poses checked along the move), independent of the branch
        for turn in turns:
            poses = _vertical(pick_xyz, z + approach, z, a)
            held_from = len(poses) - 1  # the grasp on
            poses += _vertical(pick_xyz, z, z + carry, a)
            n = max(2, math.ceil(max(length / CHECK_STEP, abs(turn) / CHECK_TURN)))
            for u in np.linspace(0.0, 1.0, n + 1)[1:]:
                xy = [np.interp(u, progress, path_xy[:, k]) for k in range(2)]
                poses.append(_top_down(xy, z + carry, a + u * turn))
            poses += _vertical(place_xyz, z + carry, z, a + turn)
            options.append((turn, poses))
        carried = (held, flip, held_from) if held is not None else None
        branches = ik_branches(arm, _top_down(pick_xyz, z + approach, a), q_seed, MAX_JOINT_STEP)
        # Lazily: a later branch is solved only when the ones before fail.
        for q_above in itertools.islice(branches, MAX_BRANCHES):
            for turn, poses in options:
                if _follows(arm, poses, q_above, carried):
                    yield JawPlan(a, turn, q_above)


@dc.dataclass(frozen=True)
class MoveGeometry:
    """Where a move's fingertips go: grasp points at the pick and the place (world xy), the
    fingertip height (world z), the carried LfD path between them and the carry height."""
    pick_xy: np.ndarray
    place_xy: np.ndarray
    z: float
    path: np.ndarray
    carry: float


def move_geometry(label: str, pick, place) -> MoveGeometry:
    """Where a move of a `label` object from pick to place ((x, y, yaw) each) takes the
    fingertips."""
    cls = load_catalogue()[label]
    pick_xy = grasp_point_xy(cls, pick[:2], pick[2])
    place_xy = grasp_point_xy(cls, place[:2], place[2])
    return MoveGeometry(pick_xy, place_xy, TABLE_HEIGHT + fingertip_height(cls),
                        lfd_path(pick_xy, place_xy), carry_height(pick_xy, place_xy))


def move_jaw_plans(label: str, pick, place, arm, q_seed, g: MoveGeometry):
    """jaw_plans for the move of geometry g."""
    return jaw_plans(pick[2], place[2], arm, [*g.pick_xy, g.z], [*g.place_xy, g.z], g.path,
                     q_seed, APPROACH, g.carry, held_box(label))


def plan_move(label: str, pick, place, arm, q_seed) -> tuple[MoveGeometry, JawPlan | None]:
    """A move of a `label` object from pick to place: its geometry and the first jaw plan the
    arm can follow (None if none): what the planner checks."""
    g = move_geometry(label, pick, place)
    return g, next(move_jaw_plans(label, pick, place, arm, q_seed, g), None)


def finger_footprints(label: str, pose, opening: float) -> list:
    """Corners (4, 2) of the two fingers' footprints around a `label` object at pose
    (x, y, yaw) with the jaws open to `opening`: they close along the object's y axis."""
    cls = load_catalogue()[label]
    centre = grasp_point_xy(cls, pose[:2], pose[2])
    across = rotation_2d(pose[2]) @ [0.0, 1.0]
    offset = opening / 2 + FINGER_SIZE[1] / 2
    return [obb_corners(centre + side * offset * across, FINGER_SIZE, pose[2])
            for side in (-1.0, 1.0)]


def palm_footprint(label: str, pose) -> tuple[np.ndarray, float]:
    """Corners (4, 2) of the gripper palm's footprint over a `label` object at pose (x, y, yaw)
    as it grasps it, and the height (above the table) of the palm's underside then."""
    cls = load_catalogue()[label]
    centre = grasp_point_xy(cls, pose[:2], pose[2])
    return obb_corners(centre, PALM_SIZE, pose[2]), fingertip_height(cls) + PALM_ABOVE_FINGERTIPS


def jaw_opening(label: str, pose, others=()) -> float:
    """How wide the jaws open to pick a `label` object at pose (x, y, yaw): its grasp width
    plus JAW_MARGIN (at most OPEN), narrowed where a finger coming down would land within
    FINGER_CLEARANCE of a neighbour (others: footprint corners), but never below the width
    plus RELEASE_MARGIN (a tidy layout puts cutlery a few centimetres apart). Bounded by the
    openings tried."""
    width = load_catalogue()[label].grasp.width
    widest = min(OPEN, width + JAW_MARGIN)
    narrowest = min(widest, width + RELEASE_MARGIN)
    steps = max(0, math.floor((widest - narrowest) / OPENING_STEP + 1e-9))
    for opening in [widest - k * OPENING_STEP for k in range(steps + 1)]:
        fingers = finger_footprints(label, pose, opening)
        if not any(obbs_overlap(f, c, FINGER_CLEARANCE) for f in fingers for c in others):
            return opening
    return narrowest


def _top_down(xy, z: float, yaw: float) -> RigidTransform:
    return RigidTransform(top_down_rotation(yaw), [xy[0], xy[1], z])


def _vertical(xy, z0: float, z1: float, yaw: float) -> list:
    """Poses from height z0 to z1 over xy, CHECK_STEP apart (z0 excluded)."""
    n = max(1, math.ceil(abs(z1 - z0) / CHECK_STEP))
    return [_top_down(xy, z, yaw) for z in np.linspace(z0, z1, n + 1)[1:]]


def transit_waypoints(arm, q_now, q_target, z: float) -> list:
    """Joint waypoints of a free-space transit at height z: q_now, straight up to z, the target
    raised to z, q_target. Each rise is an IK chain from its own end (CHECK_STEP apart, no joint
    jump), so the arm stays on its branch while it is low; any change of branch happens up
    there, clear of what stands on the table. A rise the arm cannot finish stops as high as
    the chain got. Where the joint-space line between the raised ends lets the fingertips sink
    more than TRANSIT_SINK (TIAGo changing its elbow and wrist branch swung its gripper down
    15 cm, onto a cup), an arm with a lift joint crosses with the lift all the way up."""
    high = [_risen(arm, q_now, z), _risen(arm, q_target, z)]
    if arm.kind.lift_joint and crossing_sink(arm, *high) > TRANSIT_SINK:
        k = arm.plant.GetJointByName(arm.kind.lift_joint, arm.model).position_start()
        raised = [q.copy() for q in high]
        for q in raised:
            q[k] = arm.upper[k] - arm.margins[k]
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


def _follows(arm, poses, q_start, carried=None) -> bool:
    """Whether IK finds every pose in turn, each close (in joints) to the one before, with
    the arm clear of the table top and, with carried = (held box, flip, index of the first
    pose it is held at), clear of the object it holds."""
    q = q_start
    for k, pose in enumerate(poses):  # bounded by the poses
        q_next = solve_ik(arm, pose, q)
        if (q_next is None or np.max(np.abs(q_next - q)) > MAX_JOINT_STEP
                or arm.table_clearance(q_next) < ARM_TABLE_CLEARANCE):
            return False
        if (carried is not None and k >= carried[2]
                and held_clearance(arm, q_next, pose, carried[0], carried[1]) < HELD_CLEARANCE):
            return False
        q = q_next
    return True


def carry_height(pick_xy, place_xy) -> float:
    """How high above its grasp height an object is carried: CARRY, or TURN_LIFT when it is
    only turned (or nudged) where it stands."""
    near = np.linalg.norm(np.subtract(place_xy, pick_xy)) < MIN_LFD_DISTANCE
    return TURN_LIFT if near else CARRY


def lfd_path(start_xy, goal_xy, n: int = PATH_POINTS) -> np.ndarray:
    """A human-like path in the table plane from the package's oriented datasets (Alg. 2):
    the dataset for the move's direction and length, the other length if that path would leave
    the table; its ends then pinned exactly to start and goal."""
    start_xy, goal_xy = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    d = float(np.linalg.norm(goal_xy - start_xy))
    if d < MIN_LFD_DISTANCE:
        return np.linspace(start_xy, goal_xy, n)
    heading = math.atan2(*(goal_xy - start_xy)[::-1])
    name = choose_dataset(start_xy, goal_xy)
    direction, length = name.rsplit("_", 1)
    other = f"{direction}_{'long' if length == 'short' else 'short'}"
    frames = [TaskFrame.planar(start_xy, heading), TaskFrame.planar(goal_xy, heading)]
    half = np.array(TABLE_SIZE) / 2 - PATH_EDGE_MARGIN
    config = LfdConfig(workspace=(-half, half), end_tolerance=PATH_END_TOLERANCE)
    datasets = [list(shipped_dataset(name)), list(shipped_dataset(other))]
    path = generate_path_from(datasets, frames, config)[0].path
    s = np.linspace(0.0, 1.0, len(path))[:, None]
    path = path + (1 - s) * (start_xy - path[0]) + s * (goal_xy - path[-1])
    keep = np.linspace(0, len(path) - 1, n).round().astype(int)
    return path[keep]


def _duration(a: RigidTransform, b: RigidTransform) -> float:
    dist = float(np.linalg.norm(b.translation() - a.translation()))
    turn = float(a.rotation().InvertAndCompose(b.rotation()).ToAngleAxis().angle())
    return max(MIN_SEGMENT, dist / SPEED, turn / TURN_RATE)


def _arc_fraction(path: np.ndarray) -> np.ndarray:
    """Share of the path's length covered at each point, 0 ... 1."""
    length = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    if length[-1] <= 1e-9:
        return np.linspace(0.0, 1.0, len(path))
    return length / length[-1]


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def _carry_duration(path, turn: float) -> float:
    """Long enough that neither the fingertips' peak speed nor the jaws' peak turn rate
    exceeds its limit (a minimum-jerk profile peaks at 1.875 times its mean)."""
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return max(MIN_SEGMENT, MIN_JERK_PEAK * max(length / SPEED, turn / TURN_RATE))


def _carry_phases(progress: np.ndarray, duration: float) -> np.ndarray:
    """Times (from the carry's start) at which a minimum-jerk motion reaches each share of the
    path: strictly increasing, 0 at the start and `duration` at the end."""
    grid = np.linspace(0.0, 1.0, 2001)
    tau = np.interp(progress, _min_jerk(grid), grid)
    tau = np.maximum.accumulate(tau + np.arange(len(tau)) * 1e-6)  # strictly increasing
    return duration * tau / tau[-1]


def _descend(keys: list, times: list, near: RigidTransform, end: RigidTransform) -> None:
    """Appends a descent from the last key to `end` through `near` (SET_DOWN_HEIGHT above
    it), the last part SET_DOWN_SLOWDOWN times slower."""
    times.append(times[-1] + _duration(keys[-1], near))
    keys.append(near)
    times.append(times[-1] + SET_DOWN_SLOWDOWN * _duration(near, end))
    keys.append(end)


MAX_ROLLOUTS = 4  # jaw plans rolled out at most per move


def schedule_move(move, arm, t0: float, q_seed) -> MoveSchedule | None:
    """The move's pose and jaw schedule, starting above the pick at time t0 (the arm gets
    there in joint space first: see systems.lfd_source), or None if IK fails. Of the jaw plans
    (at most MAX_ROLLOUTS), the first whose schedule differential IK follows (`tracks`), else
    the first: IK finds each pose afresh, differential IK only moves along the Jacobian, and
    TIAGo's, turning a cup on a branch IK had found, drove its wrist roll into its limit and
    stuck, 0.6 rad short of the turn."""
    g = move_geometry(move.label, move.pick, move.place)
    first = None
    plans = move_jaw_plans(move.label, move.pick, move.place, arm, q_seed, g)
    for jaws in itertools.islice(plans, MAX_ROLLOUTS):
        schedule = _schedule(move, g, jaws, t0)
        if tracks(arm, schedule):
            return schedule
        first = first or dc.replace(schedule, tracked=False)
    return first


def tracks(arm, schedule: MoveSchedule) -> bool:
    """Whether Drake's differential IK, run as execution runs it (diff_ik_parameters, every
    DIFF_IK_PERIOD along the schedule's poses from its q_above: the integrator's own state is
    open loop), stays within TRACK_TOLERANCE and TRACK_ANGLE_TOLERANCE of the schedule at its
    checkpoints (the jaws closing and opening, the end). Bounded by the schedule's duration."""
    params = diff_ik_parameters(arm)
    poses = schedule.pose_trajectory()
    checks = sorted({*schedule.width_times[1:], schedule.end})
    q, t = np.asarray(schedule.q_above, float), schedule.times[0]
    for check in checks:
        while t < check:
            t = min(check, t + DIFF_IK_PERIOD)
            q_next = arm.diff_ik_step(q, poses.GetPose(t), params)
            q = q if q_next is None else q_next  # stuck: the integrator holds its joints
        X, X_desired = arm.grasp_pose(q), poses.GetPose(check)
        if (np.linalg.norm(X.translation() - X_desired.translation()) > TRACK_TOLERANCE or
                (X.rotation().inverse() @ X_desired.rotation()).ToAngleAxis().angle()
                > TRACK_ANGLE_TOLERANCE):
            return False
    return True


def _schedule(move, g: MoveGeometry, jaws: JawPlan, t0: float) -> MoveSchedule:
    """The move's timed poses and jaw widths for jaw plan `jaws`, from t0."""
    pick_xy, place_xy, z, path, carry = g.pick_xy, g.place_xy, g.z, g.path, g.carry
    a, turn = jaws.pick_yaw, jaws.turn
    r_pick, r_place = top_down_rotation(a), top_down_rotation(a + turn)
    up = lambda xy, h, r: RigidTransform(r, [xy[0], xy[1], z + h])
    # Down to the grasp, the last centimetres slowly (as at the set-down): an arm that comes
    # in fast lags its command, and jaws closing while the fingertips still descend drag a
    # flat object's sides down and tip it in the grasp.
    keys, times = [up(pick_xy, APPROACH, r_pick)], [t0]
    _descend(keys, times, up(pick_xy, SET_DOWN_HEIGHT, r_pick), up(pick_xy, 0.0, r_pick))
    t_close = times[-1]
    keys.append(keys[-1])
    times.append(t_close + GRIP_TIME)
    lift = up(pick_xy, carry, r_pick)
    keys.append(lift)
    times.append(times[-1] + _duration(keys[-2], lift))
    t_lift = times[-1]
    # Carry: the LfD path at carry height, timed as one smooth motion (at rest at both ends),
    # the jaws turning with the distance covered, the way plan_jaws checked.
    progress = _arc_fraction(path)
    phases = _carry_phases(progress, _carry_duration(path, abs(turn)))
    t_carry = times[-1]
    for xy, u, tau in zip(path[1:], progress[1:], phases[1:]):
        keys.append(up(xy, carry, top_down_rotation(a + float(u) * turn)))
        times.append(t_carry + tau)
    place = up(place_xy, PLACE_CLEARANCE, r_place)
    # The last centimetres slowly: a long object swinging in the jaws settles before it touches.
    _descend(keys, times, up(place_xy, PLACE_CLEARANCE + SET_DOWN_HEIGHT, r_place), place)
    t_open = times[-1]
    keys.append(place)
    times.append(t_open + GRIP_TIME)
    retreat = up(place_xy, APPROACH, r_place)
    keys.append(retreat)
    times.append(times[-1] + _duration(place, retreat))
    width = load_catalogue()[move.label].grasp.width
    opening = move.opening if move.opening is not None else jaw_opening(move.label, move.pick)
    release = min(opening, width + RELEASE_MARGIN)
    widths = ([t0, t_close, t_open], [opening, CLOSED, release])
    return MoveSchedule(times, keys, *widths, np.array(path), t_lift, jaws.q_above)
