"""One move as a timed gripper pose schedule: approach from above, grasp, lift, carry along a
path learned from demonstrations, place, release, retreat.

Poses are of the gripper's grasp frame (fingertip centre) in the world. The carried object
turns with the gripper, so the jaws turn by exactly goal yaw - pick yaw; of the two equivalent
jaw orientations at the pick (the jaws are symmetric) the one IK finds for both ends is used.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from rearrange_drake.lfd.datasets import choose_dataset, load_dataset
from rearrange_drake.lfd.relevance import generate_path
from rearrange_drake.lfd.tpgmm import TaskFrame
from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.planning.arm_model import solve_ik_seeds, top_down_rotation
from rearrange_drake.planning.grasp import fingertip_height, grasp_point_xy

APPROACH = 0.10  # m above the grasp, on the way down and up
CARRY = 0.12  # m above the grasp height while carrying: a long object tilting in the jaws
# (a knife held by its handle) must clear its neighbours with its tip
PLACE_CLEARANCE = 0.002  # released this much above where it was picked from the table
SPEED = 0.12  # m/s of the fingertips
TURN_RATE = 1.0  # rad/s
MIN_SEGMENT = 0.4  # s
MIN_JERK_PEAK = 1.875  # peak over mean speed of a minimum-jerk profile
SET_DOWN_HEIGHT = 0.02  # m: the descent slows down this high above the release
SET_DOWN_SLOWDOWN = 2.0  # and takes this many times its usual duration from there
GRIP_TIME = 0.8  # s to close, or open, with the arm still
OPEN = 0.085
CLOSED = 0.0
JAW_MARGIN = 0.03  # m: around an object the jaws open only its grasp width plus this, so the
# fingers do not come down on a neighbour a tidy layout placed a few centimetres away
MIN_LFD_DISTANCE = 0.03  # m: shorter moves go straight
PATH_POINTS = 25  # LfD path samples kept for the schedule


@dc.dataclass
class MoveSchedule:
    times: list[float]
    poses: list[RigidTransform]
    width_times: list[float]
    widths: list[float]
    path_xy: np.ndarray  # the carried path in the table plane, for plots
    t_lift: float  # when the object should be off the table (grasp check)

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
        return PiecewisePolynomial.ZeroOrderHold(self.width_times + [self.width_times[-1] + 1],
                                                 np.array([self.widths + [self.widths[-1]]]))


def jaw_yaws(pick_yaw: float, place_yaw: float, arm, pick_xyz, place_xyz, q_seed):
    """Jaw closing directions at pick and place, and IK seeds, that the arm can do, or None."""
    turn = math.remainder(place_yaw - pick_yaw, 2 * math.pi)
    for flip in (0.0, math.pi):
        a = pick_yaw + math.pi / 2 + flip
        b = a + turn
        q0 = solve_ik_seeds(arm, RigidTransform(top_down_rotation(a), pick_xyz), q_seed)
        if q0 is None:
            continue
        q1 = solve_ik_seeds(arm, RigidTransform(top_down_rotation(b), place_xyz), q0)
        if q1 is not None:
            return a, b
    return None


def lfd_path(start_xy, goal_xy, n: int = PATH_POINTS) -> np.ndarray:
    """A human-like path in the table plane from the package's oriented datasets (Alg. 2),
    with its ends pinned exactly to start and goal."""
    start_xy, goal_xy = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    d = float(np.linalg.norm(goal_xy - start_xy))
    if d < MIN_LFD_DISTANCE:
        return np.linspace(start_xy, goal_xy, n)
    heading = math.atan2(*(goal_xy - start_xy)[::-1])
    demos = load_dataset(choose_dataset(start_xy, goal_xy))
    frames = [TaskFrame.planar(start_xy, heading), TaskFrame.planar(goal_xy, heading)]
    t = np.linspace(0.0, demos[0].t[-1], len(demos[0].t))
    path = generate_path(demos, frames, t).path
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


def _carry_duration(progress, path, turn: float) -> float:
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


def schedule_move(move, arm, t0: float, q_seed) -> MoveSchedule | None:
    """The move's pose and jaw schedule, starting above the pick at time t0 (the arm gets
    there in joint space first: see systems.lfd_source), or None if IK fails."""
    cls = load_catalogue()[move.label]
    pick_xy = grasp_point_xy(cls, move.pick[:2], move.pick[2])
    place_xy = grasp_point_xy(cls, move.place[:2], move.place[2])
    z = TABLE_HEIGHT + fingertip_height(cls)
    yaws = jaw_yaws(move.pick[2], move.place[2], arm, [*pick_xy, z], [*place_xy, z], q_seed)
    if yaws is None:
        return None
    a, b = yaws
    r_pick, r_place = top_down_rotation(a), top_down_rotation(b)
    up = lambda xy, h, r: RigidTransform(r, [xy[0], xy[1], z + h])
    path = lfd_path(pick_xy, place_xy)
    keys = [up(pick_xy, APPROACH, r_pick), up(pick_xy, 0.0, r_pick)]
    times = [t0]
    for pose in keys[1:]:
        times.append(times[-1] + _duration(keys[len(times) - 1], pose))
    t_close = times[-1]
    keys.append(keys[-1])
    times.append(t_close + GRIP_TIME)
    lift = up(pick_xy, CARRY, r_pick)
    keys.append(lift)
    times.append(times[-1] + _duration(keys[-2], lift))
    t_lift = times[-1]
    # Carry: the LfD path at carry height, timed as one smooth motion (at rest at both ends),
    # the jaws turning with the distance covered.
    progress = _arc_fraction(path)
    turn = float(r_pick.InvertAndCompose(r_place).ToAngleAxis().angle())
    phases = _carry_phases(progress, _carry_duration(progress, path, turn))
    t_carry = times[-1]
    for xy, u, tau in zip(path[1:], progress[1:], phases[1:]):
        rot = r_pick.ToQuaternion().slerp(float(u), r_place.ToQuaternion())
        keys.append(RigidTransform(RotationMatrix(rot), [xy[0], xy[1], z + CARRY]))
        times.append(t_carry + tau)
    place = up(place_xy, PLACE_CLEARANCE, r_place)
    near = up(place_xy, PLACE_CLEARANCE + SET_DOWN_HEIGHT, r_place)
    keys.append(near)
    times.append(times[-1] + _duration(keys[-2], near))
    keys.append(place)
    # The last centimetres slowly: a long object swinging in the jaws settles before it touches.
    times.append(times[-1] + SET_DOWN_SLOWDOWN * _duration(near, place))
    t_open = times[-1]
    keys.append(place)
    times.append(t_open + GRIP_TIME)
    retreat = up(place_xy, APPROACH, r_place)
    keys.append(retreat)
    times.append(times[-1] + _duration(place, retreat))
    opening = min(OPEN, cls.grasp.width + JAW_MARGIN)
    widths = ([t0, t_close, t_open], [opening, CLOSED, opening])
    return MoveSchedule(times, keys, *widths, np.array(path), t_lift)
