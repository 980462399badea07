"""One move as a timed gripper pose and jaw schedule: approach from above, grasp, lift, carry
along the LfD path, place, release, retreat; and the rollout that checks differential IK
follows it as execution runs it."""

import dataclasses as dc
import itertools

import numpy as np
from pydrake.math import RigidTransform
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from rearrange_drake.models import load_catalogue
from rearrange_drake.motion.arm_model import DIFF_IK_PERIOD, diff_ik_parameters, top_down_rotation
from rearrange_drake.motion.jaws import (APPROACH, RELEASE_MARGIN, JawPlan, MoveGeometry,
                                         arc_fraction, jaw_opening, move_geometry,
                                         move_jaw_plans)

PLACE_CLEARANCE = 0.002  # released this much above where it was picked from the table
SPEED = 0.18  # m/s of the fingertips
TURN_RATE = 1.0  # rad/s
MIN_SEGMENT = 0.4  # s
MIN_JERK_PEAK = 1.875  # peak over mean speed of a minimum-jerk profile
SET_DOWN_HEIGHT = 0.02  # m: descents slow down this high above the grasp and the release
SET_DOWN_SLOWDOWN = 2.0  # and takes this many times its usual duration from there
GRIP_TIME = 0.8  # s to close, or open, with the arm still
JAW_MOVE_TIME = 0.4  # s: each change of the jaw command is a smooth step this long, at rest at
# both ends (within GRIP_TIME): a jump kicks the fingers open past the release width
# (test_grasp: test_jaws_let_go_without_opening_past_the_release_width)
TRACK_TOLERANCE = 0.002  # m: differential IK, rolled out, comes this close at each checkpoint
TRACK_ANGLE_TOLERANCE = 0.02  # rad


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



def _duration(a: RigidTransform, b: RigidTransform) -> float:
    dist = float(np.linalg.norm(b.translation() - a.translation()))
    turn = float(a.rotation().InvertAndCompose(b.rotation()).ToAngleAxis().angle())
    return max(MIN_SEGMENT, dist / SPEED, turn / TURN_RATE)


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
    there in joint space first: see execution.executor), or None if IK fails. Of the jaw plans
    (at most MAX_ROLLOUTS), the first whose schedule differential IK follows (`tracks`), else
    the first: IK finds each pose afresh, differential IK only moves along the Jacobian and can
    run a joint into its limit on a branch IK found
    (test_motion: test_a_move_differential_ik_cannot_follow_gets_another_jaw_plan)."""
    g = move_geometry(move.label, move.pick, move.place, move.table_height)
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
    progress = arc_fraction(path)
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
    widths = ([t0, t_close, t_open], [opening, 0.0, release])
    return MoveSchedule(times, keys, *widths, np.array(path), t_lift, jaws.q_above)
