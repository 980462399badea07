"""LfdTrajectorySource: executes plans as arm and jaw schedules, and closes the loop.

Inputs: plan (Plan); per arm <arm>.gripper_state and <arm>.state ([q, v]).
Outputs per arm: <arm>.X_WG_desired (grasp-frame pose for DifferentialInverseKinematicsIntegrator),
<arm>.joint_command and <arm>.use_joint_command (free-space transits, in joint space),
<arm>.gripper_width; and capture_request (a counter for PerceptionSystem), done.

Free space is crossed in joint space (to an IK solution seeded from where the arm is), so no
Cartesian path runs through a singularity; every contact phase (descend, grasp, lift, carry
along the LfD path, place, release, retreat) is Cartesian, tracked by differential IK, which
re-syncs to the measured joints while a joint-space transit runs.

The loop: park every arm out of the camera's view -> raise capture_request -> wait for the plan
made from that capture -> execute its moves -> park -> capture again; it ends when a plan is
empty or max_rounds are spent. Moves start in the plan's order (the planner interleaves the
arms where it can); with two arms the next move starts while the other arm still works when
their work regions (where the grippers go, grown by planning.order.WORKSPACE_MARGIN) do not
overlap, otherwise they take turns; an idle arm in the way backs off to a park pose first.
After each lift the jaws are checked: closed on nothing means the grasp failed; that arm lets
go and parks, the others finish, and the next capture replans (a retry).
Every output reads only state and time (no direct feedthrough).
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from rearrange_drake.models import TABLE_HEIGHT
from rearrange_drake.planning.arm_model import solve_ik
from rearrange_drake.planning.motion import (OPEN, TRANSIT_HEIGHT, MoveSchedule, schedule_move,
                                             transit_waypoints)
from rearrange_drake.planning.order import regions_overlap, work_region
from rearrange_drake.scene import Plan, SharedValue
from rearrange_drake.timing import StageTimer

UPDATE_PERIOD = 0.02
EMPTY_GRASP = 0.003  # m: jaws this close after a lift hold nothing
SETTLED_SPEED = 0.02  # rad/s: joints slower than this are still, the camera may look
MAX_SETTLE = 5.0  # s waited at most for that after a park
TRANSIT_SPEED_SHARE = 0.4  # of each joint's rated speed, in joint-space transits
MIN_TRANSIT = 1.0  # s
ARRIVAL_TOLERANCE = 0.0015  # m: at a checkpoint the fingertips must be this close to the command
MAX_WAIT = 3.0  # s a move is held back, in all, at most
TRANSIT_Z = TABLE_HEIGHT + TRANSIT_HEIGHT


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
    tracked: bool = True  # its schedule is one differential IK follows (motion.tracks)


@dc.dataclass(frozen=True)
class ArmCommand:
    joint: PiecewisePolynomial | None  # a joint-space transit, or None
    joint_end: float  # the transit ends here; the Cartesian schedule takes over (inf: held)
    pose: PiecewisePose
    width: PiecewisePolynomial


@dc.dataclass(frozen=True)
class Busy:
    """An arm at work until t_end: a move (record: its index in Execution.records) or a
    back-off to a park pose (record -1)."""
    arm: str
    t_end: float
    t_lift: float  # when to check its grasp; -1: checked, or nothing to check
    record: int
    region: tuple  # (x_min, y_min, x_max, y_max) of the table it works over, grown
    schedule: MoveSchedule | None = None  # a move's schedule, as now timed (see _hold_back)


@dc.dataclass(frozen=True)
class Execution(SharedValue):
    phase: str = "start"  # start | park | wait_plan | move | done
    round: int = 0
    capture: int = 0
    t_end: float = 0.0  # end of the current park of every arm
    queue: tuple = ()  # moves not yet started this round, in the plan's order
    busy: tuple = ()  # (Busy, ...): arms executing a move, or backing off, now
    parked: tuple = ()  # arms out of the way at a park pose
    failed: bool = False  # a grasp failed this round: start nothing more, then look again
    commands: tuple = ()  # ((arm, ArmCommand), ...)
    records: tuple = ()
    retries: int = 0
    skipped: tuple = ()  # ((round, object index, label, arm), ...): moves IK could not do here
    reason: str = ""  # why execution ended

    def command(self, arm: str) -> ArmCommand:
        for name, command in self.commands:
            if name == arm:
                return command
        raise KeyError(arm)

    def with_command(self, arm: str, command: ArmCommand) -> "Execution":
        rest = tuple(c for c in self.commands if c[0] != arm)
        return dc.replace(self, commands=rest + ((arm, command),))


def _hold_pose(pose: RigidTransform, t: float) -> PiecewisePose:
    return PiecewisePose.MakeLinear([t, t + 1.0], [pose, pose])


def _constant_width(t: float, width: float = OPEN) -> PiecewisePolynomial:
    return PiecewisePolynomial.ZeroOrderHold([t, t + 1.0], np.array([[width, width]]))


def _transit(waypoints, t0: float, v_max) -> tuple[PiecewisePolynomial, float]:
    """A smooth joint-space move through waypoints (zero end velocities) and its end time."""
    times = [t0]
    for a, b in zip(waypoints, waypoints[1:]):
        times.append(times[-1] + max(MIN_TRANSIT / 2, float(
            np.max(np.abs(b - a) / (TRANSIT_SPEED_SHARE * v_max)))))
    traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, np.column_stack(waypoints), np.zeros(len(waypoints[0])),
        np.zeros(len(waypoints[0])))
    return traj, times[-1]


def due_checkpoint(schedule: MoveSchedule, t: float, waited: float) -> float | None:
    """The checkpoint of the schedule reached at t (within an update), if the move may still
    wait (waited + the wait so far <= MAX_WAIT). Checkpoints: the jaws closing, the jaws
    opening, the end."""
    for c in (*schedule.width_times[1:], schedule.end):
        if 0.0 <= t - c < 1.5 * UPDATE_PERIOD and waited + (t - c) <= MAX_WAIT:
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
    arrived (retired at once, it left an arm 7 cm below its retreat to start the next transit
    there, through the cup it had just let go)."""
    return tuple(b for b in busy if t <= b.t_end)


def _clamp(t: float, traj) -> float:
    return min(max(t, traj.start_time()), traj.end_time())


class LfdTrajectorySource(LeafSystem):
    def __init__(self, arms: dict, park_poses: dict, max_rounds: int = 3, hides_table=None,
                 period: float = UPDATE_PERIOD, timer: StageTimer | None = None):
        """arms: name -> ArmModel (control plants); park_poses: name -> [RigidTransform]
        candidate grasp-frame poses out of the camera's view; hides_table(arm, q) -> how much
        of the table the arm hides from the camera at q."""
        super().__init__()
        self._arms, self._park, self._hides_table = arms, park_poses, hides_table
        self._timer = timer or StageTimer()
        self._max_rounds = max_rounds
        self._plan = self.DeclareAbstractInputPort("plan", AbstractValue.Make(Plan((), 0)))
        self._grip = {a: self.DeclareVectorInputPort(f"{a}.gripper_state", 2) for a in arms}
        self._arm_state = {a: self.DeclareVectorInputPort(
            f"{a}.state", m.plant.num_positions() + m.plant.num_velocities())
            for a, m in arms.items()}
        initial = Execution()
        for name, arm in arms.items():
            home_pose = arm.grasp_pose(arm.home)
            hold = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([arm.home] * 2))
            initial = initial.with_command(name, ArmCommand(hold, 0.0, _hold_pose(home_pose, 0.0),
                                                            _constant_width(0.0)))
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        ticket = {self.abstract_state_ticket(self._state), self.time_ticket()}
        for name, arm in arms.items():
            nq = arm.plant.num_positions()
            self.DeclareAbstractOutputPort(
                f"{name}.X_WG_desired", lambda: AbstractValue.Make(RigidTransform()),
                lambda c, o, a=name: o.set_value(self._pose(c, a)),
                prerequisites_of_calc=ticket | {self._arm_state[name].ticket()})
            self.DeclareVectorOutputPort(
                f"{name}.joint_command", nq, lambda c, o, a=name: o.SetFromVector(
                    self._joints(c, a)), prerequisites_of_calc=ticket)
            self.DeclareAbstractOutputPort(
                f"{name}.use_joint_command", lambda: AbstractValue.Make(False),
                lambda c, o, a=name: o.set_value(self._joint_mode(c, a)),
                prerequisites_of_calc=ticket)
            self.DeclareVectorOutputPort(
                f"{name}.gripper_width", 1, lambda c, o, a=name: o.SetFromVector(
                    [self._width(c, a)]), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("capture_request", 1, lambda c, o: o.SetFromVector(
            [self.execution(c).capture]), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("done", 1, lambda c, o: o.SetFromVector(
            [1.0 if self.execution(c).phase == "done" else 0.0]), prerequisites_of_calc=ticket)

    # ------------------------------------------------------------ outputs

    def execution(self, context) -> Execution:
        return context.get_abstract_state(self._state).get_value()

    def _joint_mode(self, context, arm) -> bool:
        command = self.execution(context).command(arm)
        return command.joint is not None and context.get_time() < command.joint_end

    def _pose(self, context, arm) -> RigidTransform:
        if self._joint_mode(context, arm):  # where the arm is: differential IK follows the
            # robot meanwhile, asked for no motion (a target ahead of it, across a limit, made
            # it warn "stuck" while its output went unused)
            return self._arms[arm].grasp_pose(self._q(arm, context))
        pose = self.execution(context).command(arm).pose
        return RigidTransform(pose.GetPose(_clamp(context.get_time(), pose)).GetAsMatrix4())

    def _joints(self, context, arm) -> np.ndarray:
        command = self.execution(context).command(arm)
        if command.joint is None:
            return self._arms[arm].home
        return command.joint.value(_clamp(context.get_time(), command.joint))[:, 0]

    def _width(self, context, arm) -> float:
        width = self.execution(context).command(arm).width
        return float(width.value(_clamp(context.get_time(), width))[0, 0])

    # ------------------------------------------------------------ the loop

    def _update(self, context, state) -> None:
        ex = self.execution(context)
        new = self._step(ex, context.get_time(), context)
        if new is not ex:
            state.get_mutable_abstract_state(self._state).set_value(new)

    def _q(self, arm: str, context) -> np.ndarray:
        return self._arm_state[arm].Eval(context)[:self._arms[arm].plant.num_positions()]

    def _v(self, arm: str, context) -> np.ndarray:
        return self._arm_state[arm].Eval(context)[self._arms[arm].plant.num_positions():]

    def _settled(self, context) -> bool:
        return all(np.abs(self._v(arm, context)).max() <= SETTLED_SPEED for arm in self._arms)

    def _park_target(self, arm: str, q_now) -> tuple[RigidTransform, np.ndarray]:
        """Of the arm's park candidates, the one reachable from its current joints that hides
        least of the table, with its joints."""
        model = self._arms[arm]
        best = None
        for pose in self._park[arm]:
            q = solve_ik(model, pose, q_now)
            if q is None:
                continue
            score = self._hides_table(model, q) if self._hides_table else 0
            if best is None or score < best[0]:
                best = (score, pose, q)
            if score == 0:
                break
        if best is None:
            return model.grasp_pose(model.home), model.home
        return best[1], best[2]

    def _park_all(self, ex: Execution, t: float, context) -> Execution:
        with self._timer.stage("parking"):
            return self._plan_park(ex, t, context)

    def _plan_park(self, ex: Execution, t: float, context) -> Execution:
        end = t
        for name in self._arms:
            ex, joint_end = self._park_arm(ex, name, t, context)
            end = max(end, joint_end)
        return dc.replace(ex, phase="park", t_end=end, busy=(), failed=False)

    def _park_arm(self, ex: Execution, arm: str, t: float, context):
        """The arm's command to a park pose, through the high waypoints; and its end time."""
        model = self._arms[arm]
        q_now = self._q(arm, context)
        pose, q_park = self._park_target(arm, q_now)
        joint, joint_end = _transit(transit_waypoints(model, q_now, q_park, TRANSIT_Z), t,
                                    model.plant.GetVelocityUpperLimits())
        # Held in joint space until its next command: differential IK would let a redundant
        # arm drift in its null space (towards its working posture), maybe into view.
        ex = ex.with_command(arm, ArmCommand(joint, math.inf, _hold_pose(pose, joint_end),
                                             _constant_width(t)))
        parked = tuple(a for a in ex.parked if a != arm) + (arm,)
        return dc.replace(ex, parked=parked), joint_end

    def _gripper_xy(self, arm: str, context) -> np.ndarray:
        return self._arms[arm].grasp_pose(self._q(arm, context)).translation()[:2]

    def _step(self, ex: Execution, t: float, context) -> Execution:
        if ex.phase == "done":
            return ex
        if ex.phase == "start":
            return self._park_all(ex, t, context)
        if ex.phase == "park":
            # Capture once every arm is out of view and still (or after a bounded wait).
            if t < ex.t_end or (not self._settled(context) and t < ex.t_end + MAX_SETTLE):
                return ex
            return dc.replace(ex, phase="wait_plan", capture=ex.capture + 1)
        if ex.phase == "wait_plan":
            plan = self._plan.Eval(context)
            if plan.plan_id != ex.capture:
                return ex
            if plan.done:
                return dc.replace(ex, phase="done", reason="every object is within tolerance"
                                  if not plan.unmovable else "nothing more can be moved")
            if ex.round >= self._max_rounds:
                return dc.replace(ex, phase="done",
                                  reason=f"max_rounds ({self._max_rounds}) spent")
            ex = dc.replace(ex, phase="move", round=ex.round + 1, queue=plan.moves, busy=(),
                            failed=False)
            return self._step_moves(ex, t, context)
        if ex.phase == "move":
            return self._step_moves(ex, t, context)
        raise RuntimeError(f"unknown phase {ex.phase}")  # a bug, not an input

    def _step_moves(self, ex: Execution, t: float, context) -> Execution:
        """Checks grasps after lifts, retires finished work, starts what may start; parks
        every arm (to look again) once nothing is running and nothing more may start."""
        ex = self._hold_back(ex, t, context)
        ex = self._check_grasps(ex, t, context)
        ex = dc.replace(ex, busy=still_busy(ex.busy, t))
        if not ex.failed and ex.queue:
            with self._timer.stage("trajectories"):
                ex = self._start_moves(ex, t, context)
        if not ex.busy and (ex.failed or not ex.queue):
            return self._park_all(dc.replace(ex, queue=()), t, context)
        return ex

    def _hold_back(self, ex: Execution, t: float, context) -> Execution:
        """At a move's checkpoints (grasp pose reached, before the jaws close; set-down pose
        reached, before they open; the retreat, before the next transit) the rest of its
        schedule waits until the arm is there: a softly controlled arm (TIAGo) lags its
        command by centimetres, and closed on the top edge of a flat object, or swept its
        fingers sideways over a cup's rim. An arm that has stopped short (held up by the
        table or by the object it sets down) is not waited for; at most MAX_WAIT per move."""
        for k, b in enumerate(ex.busy):
            s = b.schedule
            if s is None:
                continue
            record = ex.records[b.record]
            at = due_checkpoint(s, t, record.waited)
            if at is None:
                continue
            here = self._arms[b.arm].grasp_pose(self._q(b.arm, context)).translation()
            if not still_coming(here, s.pose_trajectory().GetPose(at).translation(),
                                self._v(b.arm, context)):
                continue
            s = s.shifted(t - at)  # the checkpoint's pose is commanded again, from now on
            command = ex.command(b.arm)
            ex = ex.with_command(b.arm, dc.replace(command, pose=s.pose_trajectory(),
                                                   width=s.width_trajectory()))
            records = list(ex.records)
            records[b.record] = dc.replace(record, t_end=s.end,
                                           waited=record.waited + (t - at))
            busy = list(ex.busy)
            busy[k] = dc.replace(b, schedule=s, t_end=s.end,
                                 t_lift=s.t_lift if b.t_lift >= 0 else b.t_lift)
            ex = dc.replace(ex, busy=tuple(busy), records=tuple(records))
        return ex

    def _check_grasps(self, ex: Execution, t: float, context) -> Execution:
        """After each lift: jaws closed on nothing mean the grasp failed. That arm lets go and
        backs off to a park pose; the other arms finish their moves; the next capture replans
        (a retry)."""
        for k, b in enumerate(ex.busy):
            if b.t_lift < 0 or t < b.t_lift:
                continue
            grasped = bool(self._grip[b.arm].Eval(context)[0] > EMPTY_GRASP)
            records = list(ex.records)
            records[b.record] = dc.replace(records[b.record], grasped=grasped)
            checked = dc.replace(b, t_lift=-1.0)
            ex = dc.replace(ex, records=tuple(records))
            if not grasped:
                with self._timer.stage("parking"):
                    ex, end = self._park_arm(ex, b.arm, t, context)
                checked = Busy(b.arm, end, -1.0, -1, b.region)
                ex = dc.replace(ex, failed=True, queue=(), retries=ex.retries + 1)
            busy = list(ex.busy)
            busy[k] = checked
            ex = dc.replace(ex, busy=tuple(busy))
        return ex

    def _start_moves(self, ex: Execution, t: float, context) -> Execution:
        """Starts moves from the head of the queue, in the plan's order, while the head's arm
        is free and its work region overlaps no other arm's. An idle arm in the way (not
        parked) backs off to a park pose first. Bounded by the queue's length."""
        for _ in range(len(ex.queue)):
            move = ex.queue[0]
            if any(b.arm == move.arm for b in ex.busy):
                return ex  # its arm is still at work: the plan's order is kept
            points = [self._gripper_xy(move.arm, context), move.pick[:2], move.place[:2]]
            region = work_region(points)
            if any(regions_overlap(region, b.region) for b in ex.busy):
                return ex  # the other arm works there now: take turns
            in_way = [a for a in self._arms if a != move.arm and a not in ex.parked and
                      regions_overlap(region, work_region([self._gripper_xy(a, context)]))]
            for arm in in_way:
                with self._timer.stage("parking"):
                    ex, end = self._park_arm(ex, arm, t, context)
                ex = dc.replace(ex, busy=ex.busy + (Busy(arm, end, -1.0, -1, region),))
            if in_way:
                return ex
            ex = self._start_move(dc.replace(ex, queue=ex.queue[1:]), move, points, t, context)
        return ex

    def _start_move(self, ex: Execution, move, points, t: float, context) -> Execution:
        """The move's joint-space transit and Cartesian schedule as its arm's command; the
        move is skipped (the next round replans it) if IK fails here after all."""
        model = self._arms[move.arm]
        q_now = self._q(move.arm, context)
        schedule = schedule_move(move, model, 0.0, q_now)
        if schedule is None:  # the planner's IK found it, this one does not: say so, skip it
            # and the object's later moves this round (they start where this one would end)
            skipped = (ex.round, move.object_index, move.label, move.arm)
            rest = tuple(m for m in ex.queue if m.object_index != move.object_index)
            return dc.replace(ex, skipped=ex.skipped + (skipped,), queue=rest)
        q_above = schedule.q_above
        joint, joint_end = _transit(transit_waypoints(model, q_now, q_above, TRANSIT_Z), t,
                                    model.plant.GetVelocityUpperLimits())
        schedule = schedule.shifted(joint_end)  # the Cartesian part starts after the transit
        command = ArmCommand(joint, joint_end, schedule.pose_trajectory(),
                             schedule.width_trajectory())
        record = MoveRecord(ex.round, move.object_index, move.label, move.arm, move.buffer,
                            t, schedule.end, None, tuple(map(tuple, schedule.path_xy)),
                            tuple(move.pick), tuple(move.place), tracked=schedule.tracked)
        region = work_region([*points, *schedule.path_xy])
        busy = Busy(move.arm, schedule.end, schedule.t_lift, len(ex.records), region, schedule)
        ex = ex.with_command(move.arm, command)
        return dc.replace(ex, busy=ex.busy + (busy,), records=ex.records + (record,),
                          parked=tuple(a for a in ex.parked if a != move.arm))
