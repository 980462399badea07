"""LfdTrajectorySource: executes plans as gripper pose and jaw schedules, and closes the loop.

Inputs: plan (Plan), <arm>.gripper_state and <arm>.state ([q, v]) per arm. Outputs per arm: <arm>.X_WG_desired
(RigidTransform of the grasp frame, for DifferentialInverseKinematicsIntegrator) and
<arm>.gripper_width; capture_request (a counter for PerceptionSystem) and done.

The loop: park every arm out of the camera's view -> raise capture_request -> wait for the plan
made from that capture -> execute its moves one after another (planning.motion) -> park ->
capture again; it ends when a plan is empty or max_rounds are spent. After each lift the jaws
are checked: closed on nothing means the grasp failed; the arm lets go, backs off, and the next
capture replans (a retry). Every output reads only state and time (no feedthrough).
"""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from rearrange_drake.models import load_catalogue
from rearrange_drake.planning.motion import OPEN, schedule_move
from rearrange_drake.scene import Plan

UPDATE_PERIOD = 0.02
EMPTY_GRASP = 0.003  # m: jaws this close after a lift hold nothing
PARK_HEIGHT_SPEED = 0.15  # m/s
SETTLED_SPEED = 0.02  # rad/s: joints slower than this are still, the camera may look
MAX_SETTLE = 5.0  # s waited at most for that after a park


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


@dc.dataclass(frozen=True)
class Execution:
    phase: str = "start"  # start | park | wait_plan | move | done
    round: int = 0
    capture: int = 0
    t_end: float = 0.0  # end of the current park or move
    queue: tuple = ()  # moves left in this round
    active: str = ""  # the arm moving now
    t_lift: float = -1.0  # when to check the active arm's grasp (-1: checked or none)
    expected_width: float = 0.0
    trajectories: tuple = ()  # ((arm, PiecewisePose, width PiecewisePolynomial), ...)
    records: tuple = ()
    retries: int = 0
    reason: str = ""  # why execution ended

    def trajectory(self, arm: str):
        for name, pose, width in self.trajectories:
            if name == arm:
                return pose, width
        raise KeyError(arm)

    def with_trajectory(self, arm: str, pose, width) -> "Execution":
        rest = tuple(t for t in self.trajectories if t[0] != arm)
        return dc.replace(self, trajectories=rest + ((arm, pose, width),))


def _hold(pose: RigidTransform, t: float, width: float = OPEN):
    return (PiecewisePose.MakeLinear([t, t + 1.0], [pose, pose]),
            PiecewisePolynomial.ZeroOrderHold([t, t + 1.0], np.array([[width, width]])))


def _park_trajectory(start: RigidTransform, park: RigidTransform, t: float):
    """Straight up to the park height first, then across: never sweeps low over the table."""
    up = RigidTransform(start.rotation(), [*start.translation()[:2], park.translation()[2]])
    rise = max(0.3, abs(park.translation()[2] - start.translation()[2]) / PARK_HEIGHT_SPEED)
    across = max(0.5, float(np.linalg.norm(park.translation() - up.translation())) /
                 PARK_HEIGHT_SPEED)
    times = [t, t + rise, t + rise + across]
    pose = PiecewisePose.MakeLinear(times, [start, up, park])
    width = PiecewisePolynomial.ZeroOrderHold([t, times[-1] + 1], np.array([[OPEN, OPEN]]))
    return pose, width, times[-1]


class LfdTrajectorySource(LeafSystem):
    def __init__(self, arms: dict, park_poses: dict, start_poses: dict, max_rounds: int = 3,
                 hides_table=None, period: float = UPDATE_PERIOD):
        """arms: name -> ArmModel (control plants); park_poses: name -> [RigidTransform]
        candidate grasp-frame poses out of the camera's view; start_poses: name -> the
        grasp frame at home; hides_table(arm, q) -> how much of the table the arm hides."""
        super().__init__()
        self._arms, self._park, self._start = arms, park_poses, start_poses
        self._hides_table = hides_table
        self._max_rounds = max_rounds
        self._plan = self.DeclareAbstractInputPort("plan", AbstractValue.Make(Plan((), 0)))
        self._grip = {a: self.DeclareVectorInputPort(f"{a}.gripper_state", 2) for a in arms}
        self._arm_state = {a: self.DeclareVectorInputPort(
            f"{a}.state", m.plant.num_positions() + m.plant.num_velocities())
            for a, m in arms.items()}
        initial = Execution()
        for arm in arms:
            initial = initial.with_trajectory(arm, *_hold(start_poses[arm], 0.0))
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        ticket = {self.abstract_state_ticket(self._state), self.time_ticket()}
        for arm in arms:
            self.DeclareAbstractOutputPort(
                f"{arm}.X_WG_desired", lambda: AbstractValue.Make(RigidTransform()),
                lambda c, o, arm=arm: o.set_value(self._pose(c, arm)), prerequisites_of_calc=ticket)
            self.DeclareVectorOutputPort(
                f"{arm}.gripper_width", 1, lambda c, o, arm=arm: o.SetFromVector(
                    [self._width(c, arm)]), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("capture_request", 1, lambda c, o: o.SetFromVector(
            [self.execution(c).capture]), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("done", 1, lambda c, o: o.SetFromVector(
            [1.0 if self.execution(c).phase == "done" else 0.0]), prerequisites_of_calc=ticket)

    # ------------------------------------------------------------ outputs

    def execution(self, context) -> Execution:
        return context.get_abstract_state(self._state).get_value()

    def _pose(self, context, arm) -> RigidTransform:
        pose, _ = self.execution(context).trajectory(arm)
        t = min(max(context.get_time(), pose.start_time()), pose.end_time())
        return RigidTransform(pose.GetPose(t).GetAsMatrix4())

    def _width(self, context, arm) -> float:
        _, width = self.execution(context).trajectory(arm)
        t = min(max(context.get_time(), width.start_time()), width.end_time())
        return float(width.value(t)[0, 0])

    # ------------------------------------------------------------ the loop

    def _update(self, context, state) -> None:
        ex = self.execution(context)
        t = context.get_time()
        new = self._step(ex, t, context)
        if new is not ex:
            state.get_mutable_abstract_state(self._state).set_value(new)

    def _settled(self, context) -> bool:
        for arm, port in self._arm_state.items():
            nq = self._arms[arm].plant.num_positions()
            if np.abs(port.Eval(context)[nq:]).max() > SETTLED_SPEED:
                return False
        return True

    def _current_pose(self, ex: Execution, arm: str, t: float) -> RigidTransform:
        pose, _ = ex.trajectory(arm)
        return RigidTransform(pose.GetPose(min(t, pose.end_time())).GetAsMatrix4())

    def _park_pose(self, arm: str, context) -> RigidTransform:
        """Of the arm's park candidates, the one that, reached from its current joints (the
        branch differential IK follows), hides least of the table."""
        from rearrange_drake.planning.arm_model import solve_ik
        model = self._arms[arm]
        q_now = self._arm_state[arm].Eval(context)[:model.plant.num_positions()]
        best = None
        for pose in self._park[arm]:
            q = solve_ik(model, pose, q_now)
            if q is None:
                continue
            score = self._hides_table(model, q) if self._hides_table else 0
            if best is None or score < best[0]:
                best = (score, pose)
            if score == 0:
                break
        return best[1] if best else self._park[arm][0]

    def _park_all(self, ex: Execution, t: float, context=None) -> Execution:
        end = t
        for arm in self._arms:
            target = self._park_pose(arm, context) if context is not None else self._park[arm][0]
            pose, width, t_end = _park_trajectory(self._current_pose(ex, arm, t), target, t)
            ex = ex.with_trajectory(arm, pose, width)
            end = max(end, t_end)
        return dc.replace(ex, phase="park", t_end=end, active="", t_lift=-1.0)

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
                return dc.replace(ex, phase="done", reason=f"max_rounds ({self._max_rounds}) spent")
            ex = dc.replace(ex, round=ex.round + 1, queue=plan.moves)
            return self._next_move(ex, t, context)
        if ex.phase == "move":
            if ex.t_lift >= 0 and t >= ex.t_lift:
                width = self._grip[ex.active].Eval(context)[0]
                grasped = bool(width > EMPTY_GRASP)
                records = ex.records[:-1] + (dc.replace(ex.records[-1], grasped=grasped),)
                ex = dc.replace(ex, t_lift=-1.0, records=records)
                if not grasped:  # let go, back off, look again: the next round retries
                    ex = dc.replace(ex, retries=ex.retries + 1, queue=())
                    return self._park_all(ex, t, context)
            if t < ex.t_end:
                return ex
            return self._next_move(ex, t, context) if ex.queue else self._park_all(ex, t, context)
        raise RuntimeError(f"unknown phase {ex.phase}")  # a bug, not an input

    def _next_move(self, ex: Execution, t: float, context) -> Execution:
        queue = list(ex.queue)
        while queue:  # bounded by the plan's length
            move = queue.pop(0)
            arm = self._arms[move.arm]
            start = self._current_pose(ex, move.arm, t)
            schedule = schedule_move(move, arm, start, t, arm.home)
            if schedule is None:  # IK failed here after all: skip it, the next round replans
                continue
            record = MoveRecord(ex.round, move.object_index, move.label, move.arm, move.buffer,
                                t, schedule.end, None, tuple(map(tuple, schedule.path_xy)))
            ex = ex.with_trajectory(move.arm, schedule.pose_trajectory(),
                                    schedule.width_trajectory())
            return dc.replace(ex, phase="move", queue=tuple(queue), t_end=schedule.end,
                              active=move.arm, t_lift=schedule.t_lift,
                              expected_width=load_catalogue()[move.label].grasp.width,
                              records=ex.records + (record,))
        return self._park_all(dc.replace(ex, queue=()), t, context)
