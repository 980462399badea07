"""PlannerSystem: a Plan for every goal assignment that arrives.

Inputs: observation (SceneObservation), goal (GoalScene). Output: plan (Plan), from state only.
When the goal carries a newer capture id than the last plan, the objects of that observation
that sit outside tolerance of their slots are ordered and assigned to arms (planning.planner).
"""

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from rearrange_drake.planning.planner import make_plan
from rearrange_drake.scene import Plan, Tolerance
from rearrange_drake.systems import POLL_PERIOD
from rearrange_drake.timing import StageTimer



class PlannerSystem(LeafSystem):
    def __init__(self, reach, tolerance: Tolerance = Tolerance(), period: float = POLL_PERIOD,
                 timer: StageTimer | None = None):
        super().__init__()
        self._timer = timer or StageTimer()
        self._reach, self._tolerance = reach, tolerance
        self._observation = self.DeclareAbstractInputPort("observation",
                                                          AbstractValue.Make(object()))
        self._goal = self.DeclareAbstractInputPort("goal", AbstractValue.Make(object()))
        self._plan = self.DeclareAbstractState(AbstractValue.Make(Plan((), 0)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "plan", lambda: AbstractValue.Make(Plan((), 0)), self._output,
            prerequisites_of_calc={self.abstract_state_ticket(self._plan)})

    def _update(self, context, state) -> EventStatus:
        goal = self._goal.Eval(context)
        obs = self._observation.Eval(context)
        current = context.get_abstract_state(self._plan).get_value()
        if goal.capture_id <= current.plan_id or goal.capture_id != obs.capture_id:
            return EventStatus.DidNothing()  # (systems: POLL_PERIOD)
        with self._timer.stage("planning"):
            plan = make_plan(obs, goal, self._reach, self._tolerance)
        state.get_mutable_abstract_state(self._plan).set_value(plan)
        return EventStatus.Succeeded()

    def _output(self, context, output) -> None:
        output.set_value(context.get_abstract_state(self._plan).get_value())
