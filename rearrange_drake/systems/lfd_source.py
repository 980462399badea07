"""LfdTrajectorySource: executes plans as arm and jaw schedules, and closes the loop.

Inputs: plan (Plan); per arm <arm>.gripper_state ([width, rate]) and <arm>.state ([q, v]).
Outputs per arm: <arm>.joint_command (the station's position command: joint-space transits,
then each move's joints, differential IK rolled out along its poses by the planner:
motion.schedule.follow), <arm>.X_WG_desired (the grasp-frame pose commanded: the move's
Cartesian schedule, else the joint command's own pose; for plots or a user's own controller),
<arm>.gripper_width; and capture_request (a counter for PerceptionSystem), done.

Its behaviour is execution.executor.Executor.step: every period the system reads its ports
into execution.state.Readings, steps the executor and keeps the Execution in its abstract
state. Every output reads only that state and time, so there is no direct feedthrough and
the loop through capture_request is not algebraic.
"""

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem

from rearrange_drake.execution.executor import Executor
from rearrange_drake.execution.state import UPDATE_PERIOD, ArmReading, Execution, Readings
from rearrange_drake.scene import Plan
from rearrange_drake.timing import StageTimer


class LfdTrajectorySource(LeafSystem):
    def __init__(self, arms: dict, park_poses: dict, max_rounds: int = 3, hides_table=None,
                 period: float = UPDATE_PERIOD, timer: StageTimer | None = None):
        """arms: name -> ArmModel (control plants); park_poses: name -> [RigidTransform]
        candidate grasp-frame poses out of the camera's view; hides_table(arm, q) -> how much
        of the table the arm hides from the camera at q (see execution.Executor)."""
        super().__init__()
        self._arms = arms
        self._executor = Executor(arms, park_poses, max_rounds, hides_table, timer)
        self._plan = self.DeclareAbstractInputPort("plan", AbstractValue.Make(Plan((), 0)))
        self._grip = {a: self.DeclareVectorInputPort(f"{a}.gripper_state", 2) for a in arms}
        self._arm_state = {a: self.DeclareVectorInputPort(
            f"{a}.state", m.plant.num_positions() + m.plant.num_velocities())
            for a, m in arms.items()}
        self._state = self.DeclareAbstractState(AbstractValue.Make(self._executor.initial()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        ticket = {self.abstract_state_ticket(self._state), self.time_ticket()}
        for name, arm in arms.items():
            self.DeclareAbstractOutputPort(
                f"{name}.X_WG_desired", lambda: AbstractValue.Make(RigidTransform()),
                lambda c, o, a=name: o.set_value(self._pose(c, a)), prerequisites_of_calc=ticket)
            self.DeclareVectorOutputPort(
                f"{name}.joint_command", arm.plant.num_positions(),
                lambda c, o, a=name: o.SetFromVector(self._command(c, a).joints(c.get_time())),
                prerequisites_of_calc=ticket)
            self.DeclareVectorOutputPort(
                f"{name}.gripper_width", 1, lambda c, o, a=name: o.SetFromVector(
                    [self._command(c, a).width_at(c.get_time())]), prerequisites_of_calc=ticket)
        # These two are the execution's alone, not the time's: perception polls the request
        # every POLL_PERIOD, and it is computed again only when the execution changes.
        executed = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort("capture_request", 1, lambda c, o: o.SetFromVector(
            [self.execution(c).capture]), prerequisites_of_calc=executed)
        self.DeclareVectorOutputPort("done", 1, lambda c, o: o.SetFromVector(
            [1.0 if self.execution(c).done else 0.0]), prerequisites_of_calc=executed)

    @property
    def executor(self) -> Executor:
        return self._executor

    def execution(self, context) -> Execution:
        return context.get_abstract_state(self._state).get_value()

    def readings(self, context) -> Readings:
        """What the executor reads: each arm's joints, speeds and jaw width, and the plan."""
        arms = {}
        for name, arm in self._arms.items():
            x = self._arm_state[name].Eval(context)
            nq = arm.plant.num_positions()
            arms[name] = ArmReading(x[:nq], x[nq:], float(self._grip[name].Eval(context)[0]))
        return Readings(arms, self._plan.Eval(context))

    def _update(self, context, state) -> EventStatus:
        ex = self.execution(context)
        new, _ = self._executor.step(ex, self.readings(context), context.get_time())
        if new is ex:
            return EventStatus.DidNothing()  # (systems: POLL_PERIOD)
        state.get_mutable_abstract_state(self._state).set_value(new)
        return EventStatus.Succeeded()

    def _command(self, context, arm):
        return self.execution(context).command(arm)

    def _pose(self, context, arm) -> RigidTransform:
        command, t = self._command(context, arm), context.get_time()
        if command.in_transit(t):
            return self._arms[arm].grasp_pose(command.joints(t))
        return command.pose_at(t)
