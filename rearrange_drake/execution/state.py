"""The execution loop's state: plain frozen values, no Drake systems.

`Execution` is everything the loop remembers between two updates (its phase, the round, the
moves waiting and running, what each arm is commanded, what happened); `Readings` is what it
reads from the robot at an update. `execution.executor.Executor.step` maps one to the next.
"""

import dataclasses as dc
import enum
import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from rearrange_drake.motion.schedule import MoveSchedule
from rearrange_drake.robots import GRIPPER
from rearrange_drake.scene import Plan, SharedValue

UPDATE_PERIOD = 0.02  # s between two steps of the loop
EMPTY_GRASP = 0.003  # m: jaws this close after a lift hold nothing
SETTLED_SPEED = 0.02  # rad/s: joints slower than this are still, the camera may look
MAX_SETTLE = 5.0  # s waited at most for that after a park
TRANSIT_SPEED_SHARE = 0.9  # of each joint's rated speed (and acceleration) in transits
MIN_TRANSIT = 0.5  # s
ARRIVAL_TOLERANCE = 0.0015  # m: at a checkpoint the fingertips must be this close to the command
MAX_WAIT = 3.0  # s a move is held back, in all, at most
CHECKPOINT_WINDOW = 1.5 * UPDATE_PERIOD  # s after a checkpoint in which an update still sees it


class Phase(enum.Enum):
    START = "start"  # nothing done yet: park every arm
    PARK = "park"  # the arms go out of the camera's view; then capture
    WAIT_PLAN = "wait_plan"  # waiting for the plan made from the capture
    MOVE = "move"  # executing the plan's moves
    DONE = "done"  # the loop has ended (Execution.reason says why)


@dc.dataclass(frozen=True)
class MoveRecord:
    round: int
    object_index: int
    label: str
    arm: str
    buffer: bool
    t_start: float
    t_end: float
    grasped: bool | None  # None until checked
    path_xy: tuple  # the carried path (table plane), for plots
    pick: tuple = ()  # the object's (x, y, yaw) where it was picked
    place: tuple = ()  # and where it was to go
    waited: float = 0.0  # s the move was held at its checkpoints for the arm to arrive
    tracked: bool = True  # its schedule is one differential IK follows (motion.schedule.follow)
    grasp_slide: float = 0.0  # m the grasp point was slid along the object (scene.Move)
    grasp_raise: float = 0.0  # m the fingertips were raised on it (scene.Move)
    push: bool = False  # pushed along its length with the jaws closed (scene.Move.push)


@dc.dataclass(frozen=True)
class ArmCommand:
    """What one arm is told to do from now on, in joint space: a transit until joint_end,
    then the move's joints (differential IK rolled out along its Cartesian pose schedule:
    motion.schedule.follow), or without a move the transit's end held; and the jaw width
    throughout."""
    joint: PiecewisePolynomial  # the joint-space transit
    joint_end: float  # it ends here; the move's joints take over (inf: no move, held)
    pose: PiecewisePose  # the move's grasp-frame poses (a park: its pose, held)
    width: PiecewisePolynomial
    follow: PiecewisePolynomial | None = None  # the move's joints, from joint_end

    def in_transit(self, t: float) -> bool:
        """Whether the transit (or the hold at its end) commands the arm at t."""
        return self.follow is None or t < self.joint_end

    def joints(self, t: float) -> np.ndarray:
        """The joint command at t."""
        trajectory = self.joint if self.in_transit(t) else self.follow
        return trajectory.value(clamp(t, trajectory))[:, 0]

    def pose_at(self, t: float) -> RigidTransform:
        return RigidTransform(self.pose.GetPose(clamp(t, self.pose)).GetAsMatrix4())

    def width_at(self, t: float) -> float:
        return float(self.width.value(clamp(t, self.width))[0, 0])


@dc.dataclass(frozen=True)
class Busy:
    """An arm at work until t_end: a move (record: its index in Execution.records) or a
    back-off to a park pose (record None)."""
    arm: str
    t_end: float
    t_lift: float | None  # when to check its grasp; None: checked, or nothing to check
    record: int | None
    region: tuple  # (x_min, y_min, x_max, y_max) of the table it works over, grown
    schedule: MoveSchedule | None = None  # a move's schedule, as now timed (see hold_back)


@dc.dataclass(frozen=True)
class Execution(SharedValue):
    phase: Phase = Phase.START
    round: int = 0
    capture: int = 0  # the capture requested last (PerceptionSystem's counter)
    t_end: float = 0.0  # end of the current park of every arm
    queue: tuple = ()  # moves not yet started this round, in the plan's order
    busy: tuple = ()  # (Busy, ...): arms executing a move, or backing off, now
    parked: tuple = ()  # arms out of the way at a park pose
    commands: tuple = ()  # ((arm, ArmCommand), ...)
    records: tuple = ()
    retries: int = 0
    skipped: tuple = ()  # ((round, object index, label, arm), ...): moves IK could not do here
    reason: str = ""  # why execution ended

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    def command(self, arm: str) -> ArmCommand:
        for name, command in self.commands:
            if name == arm:
                return command
        raise KeyError(arm)

    def with_command(self, arm: str, command: ArmCommand) -> "Execution":
        rest = tuple(c for c in self.commands if c[0] != arm)
        return dc.replace(self, commands=rest + ((arm, command),))


@dc.dataclass(frozen=True)
class ArmReading:
    """One arm as measured at an update."""
    q: np.ndarray
    v: np.ndarray
    gripper_width: float  # m between the jaws


@dc.dataclass(frozen=True)
class Readings:
    """What the loop reads at an update: every arm, and the planner's latest plan."""
    arms: dict  # arm name -> ArmReading
    plan: Plan


def hold_pose(pose: RigidTransform, t: float) -> PiecewisePose:
    return PiecewisePose.MakeLinear([t, t + 1.0], [pose, pose])


def constant_width(t: float, width: float = GRIPPER.stroke) -> PiecewisePolynomial:
    return PiecewisePolynomial.ZeroOrderHold([t, t + 1.0], np.array([[width, width]]))


def transit(waypoints, t0: float, arm) -> tuple[PiecewisePolynomial, float]:
    """A joint-space move along the straight lines between the waypoints, at rest at each, and
    its end time. Each leg is the fastest synchronised trapezoid (or triangle) of speed that
    keeps every joint within TRANSIT_SPEED_SHARE of its rated speed and acceleration (the
    binding joint accelerates, cruises, brakes; the others keep pace). The path is exactly the
    joint-space lines transit_waypoints checked (crossing_sink); a spline through the same
    waypoints strays from them, once by 9 cm down onto a cup TIAGo had just set down, and
    stopping at the few waypoints costs about what the spline's detours do
    (test_execution: test_a_transit_keeps_to_the_rated_speeds_and_accelerations). At least
    MIN_TRANSIT long."""
    v = TRANSIT_SPEED_SHARE * np.asarray(arm.rated_speeds, float)
    a = TRANSIT_SPEED_SHARE * np.asarray(arm.rated_accelerations, float)
    times, knots, rates = [0.0], [np.asarray(waypoints[0], float)], [np.zeros(len(v))]
    for q0, q1 in zip(waypoints, waypoints[1:]):
        step = np.asarray(q1, float) - np.asarray(q0, float)
        if np.max(np.abs(step)) < 1e-12:
            continue
        for u, rate, dt in _trapezoid(step, v, a):
            times.append(times[-1] + dt)
            knots.append(np.asarray(q0, float) + u * step)
            rates.append(rate * step)
    if len(times) == 1:  # already there: held
        times.append(MIN_TRANSIT)
        knots.append(knots[0])
        rates.append(rates[0])
    scale = max(1.0, MIN_TRANSIT / times[-1])
    traj = PiecewisePolynomial.CubicHermite([t0 + scale * t for t in times],
                                            np.column_stack(knots),
                                            np.column_stack(rates) / scale)
    return traj, traj.end_time()


def _trapezoid(step, v, a) -> list[tuple[float, float, float]]:
    """The fastest rest-to-rest profile of u from 0 to 1 along `step` with each joint's speed
    |step| u' within v and acceleration |step| u'' within a: (u, u', duration since the knot
    before) at the end of each phase (speeding up, cruising if it does, slowing down). A
    cubic Hermite through these knots is the profile exactly (each phase is a quadratic)."""
    moving = np.abs(step) > 1e-12
    top = float(np.min(v[moving] / np.abs(step[moving])))  # u' at most
    push = float(np.min(a[moving] / np.abs(step[moving])))  # u'' at most
    rate = min(top, math.sqrt(push))  # a triangle where the top speed is never reached
    ramp = rate / push  # s to reach it
    cruise = 1.0 / rate - ramp  # s at it (0 for a triangle)
    phases = [(0.5 * rate * ramp, rate, ramp)]
    if cruise > 1e-9:
        phases.append((1.0 - 0.5 * rate * ramp, rate, cruise))
    phases.append((1.0, 0.0, ramp))
    return phases


def due_checkpoint(schedule: MoveSchedule, t: float, waited: float) -> float | None:
    """The checkpoint of the schedule reached at t (within CHECKPOINT_WINDOW), if the move may
    still wait (waited + the wait so far <= MAX_WAIT). Checkpoints: the jaws closing, the jaws
    opening, the end."""
    for c in (*schedule.width_times[1:], schedule.end):
        if 0.0 <= t - c < CHECKPOINT_WINDOW and waited + (t - c) <= MAX_WAIT:
            return c
    return None


def still_coming(here, target, joint_speeds) -> bool:
    """Whether to wait for an arm at a checkpoint: not there yet and still moving. One that
    stopped short (held up by the table, by the object it sets down) is not waited for."""
    return (float(np.linalg.norm(np.subtract(here, target))) > ARRIVAL_TOLERANCE
            and float(np.max(np.abs(joint_speeds))) > SETTLED_SPEED)


def still_busy(busy, t: float) -> tuple:
    """The work not finished at t. Work ends once its end has passed: a move held back at its
    end checkpoint ends at t, and stays until the next update looks again whether its arm has
    arrived, so the next transit never starts below the retreat
    (test_execution: test_a_move_held_at_its_end_stays_busy_until_its_arm_arrives)."""
    return tuple(b for b in busy if t <= b.t_end)


def clamp(t: float, traj) -> float:
    return min(max(t, traj.start_time()), traj.end_time())
