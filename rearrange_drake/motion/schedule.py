"""One move as a timed gripper pose and jaw schedule: approach from above, grasp, lift, carry
along the LfD path, place, release, retreat; and differential IK rolled out along it (`follow`):
the check that the arm can follow the move, and the joints the arm is then commanded."""

import copy
import dataclasses as dc
import itertools
import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.motion.arm_model import DIFF_IK_PERIOD, diff_ik_parameters, top_down_rotation
from rearrange_drake.motion.grasp import RELEASE_MARGIN, grip_width
from rearrange_drake.motion.jaws import (APPROACH, LINK_CLEARANCE, SEGMENTS, SELF_CLEARANCE,
                                         JawPlan, MoveGeometry, arc_fraction, jaw_opening,
                                         jaw_plans, move_geometry, move_jaw_plans)
from rearrange_drake.motion.push import PUSH_GAP, PUSH_HEIGHT, pusher_xy

PLACE_CLEARANCE = 0.002  # released this much above where it was picked from the table
SPEED = 0.5  # m/s the fingertips' peak speed: every segment is a minimum-jerk motion
TURN_RATE = 3.0  # rad/s the jaws' peak turn rate
MIN_SEGMENT = 0.15  # s
MIN_JERK_PEAK = 1.875  # peak over mean speed of a minimum-jerk profile
SEGMENT_KEYS = 12  # keyframes of a straight segment's minimum-jerk profile
SET_DOWN_HEIGHT = 0.02  # m: descents slow down this high above the grasp and the release
SET_DOWN_SLOWDOWN = 2.0  # and takes this many times its usual duration from there
GRIP_TIME = 0.3  # s to close, or open, with the arm still
JAW_MOVE_TIME = 0.3  # s: each change of the jaw command is a smooth step this long, at rest at
# both ends (within GRIP_TIME): a jump kicks the fingers open past the release width
# (test_grasp: test_jaws_let_go_without_opening_past_the_release_width)
JOINT_SPEED_SHARE = 0.7  # of each joint's rated speed a segment's timing plans for (at its
# minimum-jerk peak): differential IK may use VELOCITY_SHARE (0.8), the rest is room to track;
# each move's rollout (follow) checks it is enough, else the move is slowed (PACES)
TRACK_TOLERANCE = 0.002  # m: differential IK, rolled out, comes this close at each checkpoint
TRACK_ANGLE_TOLERANCE = 0.02  # rad
TRACK_PATH_TOLERANCE = 0.005  # m: and this close everywhere between them
LAG_CHECK_STEPS = 20  # differential IK steps (0.1 s) between two looks at the lag


@dc.dataclass
class MoveSchedule:
    times: list[float]
    poses: list[RigidTransform]
    width_times: list[float]
    widths: list[float]
    path_xy: np.ndarray  # the carried path in the table plane, for plots
    t_lift: float  # when the object should be off the table (grasp check)
    q_above: np.ndarray  # joints at the first pose, on the branch the move was checked on
    tracked: bool = True  # differential IK, rolled out, follows it (`follow` with check)
    # That rollout (motion.schedule.follow), the arm's joint command: set by schedule_move and
    # schedule_push, shared with the executor's ArmCommand, so never changed in place
    # (shifted copies it).
    joints: PiecewisePolynomial | None = None

    @property
    def end(self) -> float:
        return self.times[-1]

    def pose_trajectory(self) -> PiecewisePose:
        return PiecewisePose.MakeLinear(self.times, self.poses)

    def shifted(self, dt: float) -> "MoveSchedule":
        """The same schedule, dt seconds later."""
        joints = None
        if self.joints is not None:
            joints = copy.copy(self.joints)
            joints.shiftRight(dt)
        return dc.replace(self, times=[t + dt for t in self.times],
                          width_times=[t + dt for t in self.width_times], t_lift=self.t_lift + dt,
                          joints=joints)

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



def _duration(a: RigidTransform, b: RigidTransform, pace: float = 1.0) -> float:
    """A minimum-jerk straight motion from a to b peaking at SPEED and TURN_RATE (divided by
    pace)."""
    dist = float(np.linalg.norm(b.translation() - a.translation()))
    turn = float(a.rotation().InvertAndCompose(b.rotation()).ToAngleAxis().angle())
    return pace * max(MIN_SEGMENT, MIN_JERK_PEAK * max(dist / SPEED, turn / TURN_RATE))


def _straight(keys: list, times: list, end: RigidTransform, duration: float) -> None:
    """Appends a straight motion from the last key to `end`, at rest at both ends: SEGMENT_KEYS
    keyframes equally spaced in time along a minimum-jerk profile of `duration` (the pose
    schedule interpolates linearly between them, so equal times keep the speed near the ends
    close to the profile's, nearly zero)."""
    start, t0 = keys[-1], times[-1]
    p0, p1 = start.translation(), end.translation()
    q0, q1 = start.rotation().ToQuaternion(), end.rotation().ToQuaternion()
    for tau in np.linspace(0.0, 1.0, SEGMENT_KEYS + 1)[1:]:
        u = float(_min_jerk(tau))
        keys.append(end if tau >= 1 else RigidTransform(RotationMatrix(q0.slerp(u, q1)),
                                                        (1 - u) * p0 + u * p1))
        times.append(t0 + float(tau) * duration)


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def _carry_duration(path, turn: float, pace: float = 1.0) -> float:
    """Long enough that neither the fingertips' peak speed nor the jaws' peak turn rate
    exceeds its limit (a minimum-jerk profile peaks at 1.875 times its mean; pace as in
    _duration)."""
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return pace * max(MIN_SEGMENT, MIN_JERK_PEAK * max(length / SPEED, turn / TURN_RATE))


def _descend(keys: list, times: list, near: RigidTransform, end: RigidTransform,
             pace: float, joint_time: float = 0.0) -> None:
    """Appends a descent from the last key to `end` through `near` (SET_DOWN_HEIGHT above
    it), the last part SET_DOWN_SLOWDOWN times slower; the whole at least joint_time * pace,
    shared by length."""
    start = keys[-1].translation()
    share = float(np.linalg.norm(near.translation() - start) /
                  max(np.linalg.norm(end.translation() - start), 1e-9))
    _straight(keys, times, near, max(_duration(keys[-1], near, pace),
                                     pace * share * joint_time))
    _straight(keys, times, end, max(SET_DOWN_SLOWDOWN * _duration(near, end, pace),
                                    pace * (1 - share) * joint_time))


MAX_ROLLOUTS = 4  # jaw plans rolled out at most per move and pace
PACES = (1.0, 1.6, 2.5, 4.0)  # a move's durations scaled by these in turn until one tracks


def schedule_move(move, arm, t0: float, q_seed) -> MoveSchedule | None:
    """The move's pose and jaw schedule, starting above the pick at time t0 (the arm gets
    there in joint space first: see execution.executor), or None if IK fails. Of the jaw plans
    (at most MAX_ROLLOUTS, the one soonest done from q_seed first), the first whose schedule
    differential IK follows (`follow`), else the first: IK finds each pose afresh,
    differential IK only moves along the Jacobian and can run a joint into its limit on a
    branch IK found (test_motion:
    test_a_move_differential_ik_cannot_follow_is_slowed_or_replaced_until_it_can); each plan
    first at full speed, then slower (PACES: near its joint limits an arm cannot follow the
    full speed: test_motion: test_tiagos_differential_ik_follows_a_move_near_its_joint_limits);
    none followed, the first plan at the slowest pace, marked untracked. Plans that keep the
    arm's links LINK_CLEARANCE off the move's neighbours go before all others, whatever their
    pace (test_motion: test_a_move_keeps_the_arms_links_off_its_neighbours)."""
    g = move_geometry(move.label, move.pick, move.place, move.table_height, move.grasp_slide,
                      move.grasp_raise)
    plans = list(itertools.islice(move_jaw_plans(move.label, move.pick, move.place, arm,
                                                 q_seed, g, move.neighbours, move.grasp_slide,
                                                 move.grasp_raise),
                                  MAX_ROLLOUTS))
    folds = [_folds(arm, q_seed, jaws.q_above) for jaws in plans]
    if plans and all(folds):
        twins = [twin for jaws in plans for twin in turned_twins(arm, q_seed, jaws)]
        plans += twins
        folds += [_folds(arm, q_seed, twin.q_above) for twin in twins]
    # Those whose transit there keeps the arm's links off its gripper first (folded back, the
    # fingers jam against the upper arm), then those that keep the arm's links off the
    # neighbours (else the one that comes least close), then the soonest done: getting there
    # from q_seed (a jaw direction half a turn of the wrist away costs a second or two) plus
    # the move itself at full pace.
    order = sorted(range(len(plans)), key=lambda k: (
        folds[k], plans[k].link_clearance < LINK_CLEARANCE,
        -min(plans[k].link_clearance, LINK_CLEARANCE),
        _reach_time(arm, q_seed, plans[k].q_above)
        + _schedule(move, g, plans[k], 0.0, 1.0, arm).end))
    plans = [plans[k] for k in order]
    clear = [jaws.link_clearance >= LINK_CLEARANCE for jaws in plans]
    groups = ([j for j, c in zip(plans, clear) if c], [j for j, c in zip(plans, clear) if not c])
    for group in groups:
        for pace in PACES:  # bounded: len(PACES) x the plans (MAX_ROLLOUTS, and their
            # twins: at most one a joint each) rollouts in all
            for jaws in group:
                schedule = _schedule(move, g, jaws, t0, pace, arm)
                joints = follow(arm, schedule)
                if joints is not None:
                    return dc.replace(schedule, joints=joints)
    return _untracked(arm, _schedule(move, g, plans[0], t0, PACES[-1], arm)) if plans else None


PUSH_PACE = 4.0  # a push's slide takes this many times a free motion's time: the object
# slides along its neighbour at a few centimetres a second, not kicked


def schedule_push(move, arm, t0: float, q_seed) -> MoveSchedule | None:
    """A push move's (scene.Move.push) pose schedule from t0, the jaws closed throughout:
    down PUSH_GAP behind the object's end to PUSH_HEIGHT (motion.push), along its length
    until it stands at move.place, straight up again; the jaws across the object as for a
    grasp. Of the jaw plans (IK along the whole of it, at most MAX_ROLLOUTS, the nearest
    first), the first whose schedule differential IK follows at some pace (`follow`), else
    the first, untracked; None if IK fails (test_motion: test_a_push_schedule_slides_the_
    object_along_its_length)."""
    cls = load_catalogue()[move.label]
    pick, place = np.asarray(move.pick, float), np.asarray(move.place, float)
    axis = np.array([np.cos(pick[2]), np.sin(pick[2])])
    distance = float(np.dot(place[:2] - pick[:2], axis))
    direction = 1.0 if distance >= 0 else -1.0
    start = pusher_xy(cls, move.pick, direction, 0.0)
    end = pusher_xy(cls, move.pick, direction, PUSH_GAP + abs(distance))
    z = (TABLE_HEIGHT if move.table_height is None else move.table_height) + PUSH_HEIGHT
    path = np.array([start, end])
    plans = list(itertools.islice(jaw_plans(pick[2], pick[2], arm, [*start, z], [*end, z], path,
                                            q_seed, APPROACH, 0.0, None, move.neighbours),
                                  MAX_ROLLOUTS))
    plans.sort(key=lambda jaws: _reach_time(arm, q_seed, jaws.q_above))
    for pace in PACES:  # bounded: len(PACES) x MAX_ROLLOUTS rollouts
        for jaws in plans:
            schedule = _push_schedule(jaws, start, end, z, t0, pace, path)
            joints = follow(arm, schedule)
            if joints is not None:
                return dc.replace(schedule, joints=joints)
    return _untracked(arm, _push_schedule(plans[0], start, end, z, t0, PACES[-1], path)) \
        if plans else None


def _push_schedule(jaws: JawPlan, start, end, z: float, t0: float, pace: float,
                   path: np.ndarray) -> MoveSchedule:
    """The timed poses of a push (schedule_push) for jaw plan `jaws`; t_lift is the end: there
    is no grasp to check."""
    r = top_down_rotation(jaws.pick_yaw)
    at = lambda xy, h: RigidTransform(r, [xy[0], xy[1], z + h])
    keys, times = [at(start, APPROACH)], [t0]
    _descend(keys, times, at(start, SET_DOWN_HEIGHT), at(start, 0.0), pace)
    _straight(keys, times, at(end, 0.0), PUSH_PACE * _duration(keys[-1], at(end, 0.0), pace))
    _straight(keys, times, at(end, APPROACH), _duration(keys[-1], at(end, APPROACH), pace))
    return MoveSchedule(times, keys, [t0], [0.0], path, times[-1], jaws.q_above)


def turned_twins(arm, q_seed, jaws: JawPlan) -> list:
    """The jaw plan with one joint of its q_above a whole turn the other way, for each joint
    that turns more than a quarter turn from q_seed and has the range for it: the same poses
    all along the move (a whole turn moves no link), reached by turning that joint the other
    way round. Half a turn of a UR3's wrist is nearest either way; one way swings the gripper
    into the forearm, the other clears it (dense random_both_0: the fingers jammed on the
    forearm on the way to a cup beside the base; test_motion:
    test_a_wrist_turned_the_other_way_round_keeps_the_fingers_off_the_arm)."""
    out = []
    q_seed = np.asarray(q_seed, float)
    lower, upper = arm.lower + arm.margins, arm.upper - arm.margins
    for k in range(len(q_seed)):
        step = jaws.q_above[k] - q_seed[k]
        twin = jaws.q_above[k] - math.copysign(2 * math.pi, step)
        if abs(step) > math.pi / 2 and lower[k] <= twin <= upper[k]:
            q = np.array(jaws.q_above, float)
            q[k] = twin
            out.append(dc.replace(jaws, q_above=q))
    return out


TRANSIT_SAMPLES = 20  # joints checked along a transit's line for transit_self_clearance


def _folds(arm, q_from, q_to) -> bool:
    """Whether the transit from q_from to q_to brings the arm's links within SELF_CLEARANCE
    of its gripper (only the threshold matters: the clearance capped there)."""
    return transit_self_clearance(arm, q_from, q_to, SELF_CLEARANCE) < SELF_CLEARANCE


def transit_self_clearance(arm, q_from, q_to, cap: float = math.inf) -> float:
    """The closest (m) the arm's links come to its gripper (ArmModel.gripper_clearance) along
    the joint-space line from q_from to q_to, at most cap: the transit's crossing, between its
    short rises (test_motion: test_a_transit_that_folds_the_fingers_into_the_arm_is_not_
    preferred)."""
    return min(transit_clearances(arm, q_from, q_to, cap))


def transit_clearances(arm, q_from, q_to, cap: float = math.inf) -> list[float]:
    """ArmModel.gripper_clearance (at most cap) at TRANSIT_SAMPLES joints evenly along the
    joint-space line from q_from to q_to, the first at q_from and the last at q_to exactly."""
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    return [arm.gripper_clearance((1 - u) * q_from + u * q_to, cap)
            for u in np.linspace(0.0, 1.0, TRANSIT_SAMPLES)]


def _untracked(arm, schedule: MoveSchedule) -> MoveSchedule:
    """A schedule no rollout followed, marked so, with its whole rollout as the joint command
    all the same (the arm does what differential IK would)."""
    return dc.replace(schedule, tracked=False, joints=follow(arm, schedule, check=False))


def follow(arm, schedule: MoveSchedule, check: bool = True) -> PiecewisePolynomial | None:
    """The joints Drake's differential IK steps through along the schedule's poses
    (diff_ik_parameters, every DIFF_IK_PERIOD from its q_above, open loop, the poses' own
    checkpoints stepped onto exactly), linear in time between its steps: the arm's joint
    command during the move (execution.state.ArmCommand). With check, None unless the
    rollout stays within TRACK_TOLERANCE and TRACK_ANGLE_TOLERANCE of the schedule at its
    checkpoints (the jaws closing and opening, the end), and within TRACK_PATH_TOLERANCE of
    it everywhere in between (looked at every LAG_CHECK_STEPS steps: what the planner checked
    for clearance is the commanded path), its links never within SELF_CLEARANCE of its gripper
    (looked at as often: the pose can be followed on a branch the IK chain never took, folded
    onto the fingers; test_motion: test_a_move_differential_ik_follows_folded_is_not_tracked).
    Bounded by the schedule's duration."""
    params = diff_ik_parameters(arm)
    poses = schedule.pose_trajectory()
    checks = sorted({*schedule.width_times[1:], schedule.end})
    q, t, steps = np.asarray(schedule.q_above, float), schedule.times[0], 0
    times, knots = [t], [q]
    for check_time in checks:
        while t < check_time:
            t = min(check_time, t + DIFF_IK_PERIOD)
            q_next = arm.diff_ik_step(q, poses.GetPose(t), params)
            q = q if q_next is None else q_next  # stuck: differential IK holds its joints
            times.append(t)
            knots.append(q)
            steps += 1
            if check and steps % LAG_CHECK_STEPS == 0 and (
                    _lag(arm, q, poses.GetPose(t))[0] > TRACK_PATH_TOLERANCE
                    or arm.gripper_clearance(q, SELF_CLEARANCE) < SELF_CLEARANCE):
                return None
        if check:
            position, angle = _lag(arm, q, poses.GetPose(check_time))
            if position > TRACK_TOLERANCE or angle > TRACK_ANGLE_TOLERANCE:
                return None
    if len(times) == 1:  # a schedule of no duration: held where it starts
        times.append(t + DIFF_IK_PERIOD)
        knots.append(q)
    return PiecewisePolynomial.FirstOrderHold(times, np.column_stack(knots))


def _lag(arm, q, X_desired: RigidTransform) -> tuple[float, float]:
    """How far (m, rad) the grasp frame at q is from X_desired."""
    X = arm.grasp_pose(q)
    return (float(np.linalg.norm(X.translation() - X_desired.translation())),
            float((X.rotation().inverse() @ X_desired.rotation()).ToAngleAxis().angle()))


def _reach_time(arm, q_from, q_to) -> float:
    """A lower bound on a transit's time from q_from to q_to (s): the slowest joint at
    JOINT_SPEED_SHARE of its rated speed, as a minimum-jerk motion (the transit itself rises
    and crosses high: longer)."""
    step = np.abs(np.asarray(q_to, float) - np.asarray(q_from, float))
    return MIN_JERK_PEAK * float(np.max(step / (JOINT_SPEED_SHARE * arm.rated_speeds)))


def _joint_time(arm, jaws: JawPlan, segment: str) -> float:
    """The least time (s) a segment of the move takes for its joints' travel (the jaw plan's
    IK chain) at JOINT_SPEED_SHARE of their rated speeds, as a minimum-jerk motion; 0 without
    an arm or a chain."""
    if arm is None or not jaws.joint_travel:
        return 0.0
    travel = jaws.joint_travel[SEGMENTS.index(segment)]
    return MIN_JERK_PEAK * float(np.max(travel / (JOINT_SPEED_SHARE * arm.rated_speeds)))


def _schedule(move, g: MoveGeometry, jaws: JawPlan, t0: float, pace: float = 1.0,
              arm=None) -> MoveSchedule:
    """The move's timed poses and jaw widths for jaw plan `jaws`, from t0: each segment as
    long as its Cartesian speed limits and (given the arm) its joints' travel ask, every
    duration then scaled by pace (the grip and release times too)."""
    pick_xy, place_xy, z, path, carry = g.pick_xy, g.place_xy, g.z, g.path, g.carry
    a, turn = jaws.pick_yaw, jaws.turn
    r_pick, r_place = top_down_rotation(a), top_down_rotation(a + turn)
    up = lambda xy, h, r: RigidTransform(r, [xy[0], xy[1], z + h])
    # Down to the grasp, the last centimetres slowly (as at the set-down): an arm that comes
    # in fast lags its command, and jaws closing while the fingertips still descend drag a
    # flat object's sides down and tip it in the grasp.
    keys, times = [up(pick_xy, APPROACH, r_pick)], [t0]
    _descend(keys, times, up(pick_xy, SET_DOWN_HEIGHT, r_pick), up(pick_xy, 0.0, r_pick), pace,
             _joint_time(arm, jaws, "descend"))
    t_close = times[-1]
    keys.append(keys[-1])
    times.append(t_close + pace * GRIP_TIME)
    lift = up(pick_xy, carry, r_pick)
    _straight(keys, times, lift, max(_duration(keys[-1], lift, pace),
                                     pace * _joint_time(arm, jaws, "lift")))
    t_lift = times[-1]
    # Carry: the LfD path at carry height, timed as one smooth motion (at rest at both ends),
    # the jaws turning with the distance covered, the way plan_jaws checked.
    progress = arc_fraction(path)
    duration = max(_carry_duration(path, abs(turn), pace), pace * _joint_time(arm, jaws, "carry"))
    t_carry = times[-1]
    for tau in np.linspace(0.0, 1.0, max(SEGMENT_KEYS, len(path)) + 1)[1:]:
        u = float(_min_jerk(tau))  # equal times: the speed near the ends is the profile's
        xy = [np.interp(u, progress, path[:, k]) for k in range(2)]
        keys.append(up(xy, carry, top_down_rotation(a + u * turn)))
        times.append(t_carry + float(tau) * duration)
    place = up(place_xy, PLACE_CLEARANCE, r_place)
    # The last centimetres slowly: a long object swinging in the jaws settles before it touches.
    _descend(keys, times, up(place_xy, PLACE_CLEARANCE + SET_DOWN_HEIGHT, r_place), place,
             pace, _joint_time(arm, jaws, "place"))
    t_open = times[-1]
    keys.append(place)
    times.append(t_open + pace * GRIP_TIME)
    retreat = up(place_xy, APPROACH, r_place)
    _straight(keys, times, retreat, max(_duration(place, retreat, pace),
                                        pace * _joint_time(arm, jaws, "retreat")))
    width = grip_width(load_catalogue()[move.label], move.grasp_slide)
    opening = (move.opening if move.opening is not None else
               jaw_opening(move.label, move.pick, slide=move.grasp_slide))
    release = min(opening, width + RELEASE_MARGIN if move.release is None else move.release)
    widths = ([t0, t_close, t_open], [opening, 0.0, release])
    return MoveSchedule(times, keys, *widths, np.array(path), t_lift, jaws.q_above)
