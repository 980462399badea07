"""ImaginationSystem: imagines the tidy layout once, then only re-matches observations to it.

Input: observation (SceneObservation). Output: goal (GoalScene), computed from state only.
On the first observation with objects it imagines (expensive, once); on later observations it
assigns the observed objects to the fixed slots, so the goal never drifts while the robot works.
If no imagined scene is valid, the next observation tries again with the next seed.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from rearrange_drake.imagination.imagine import imagine_goal, rematch
from rearrange_drake.scene import GoalScene
from rearrange_drake.systems import POLL_PERIOD
from rearrange_drake.timing import StageTimer



def no_goal(reason: str = "nothing observed yet", capture_id: int = 0) -> GoalScene:
    return GoalScene((), (), capture_id, "", "", (), -1, 0.0, None, reason)


class ImaginationSystem(LeafSystem):
    def __init__(self, imaginer, read, spec, seed: int = 0,
                 reach=lambda pick_xy, place_xy: True, doable=None, fits=None,
                 period: float = POLL_PERIOD, timer: StageTimer | None = None):
        """imaginer, read (perception.observe.scene_reader), reach, doable, fits: as
        imagination.imagine.imagine_goal takes them; spec: the scenario's imagination section."""
        super().__init__()
        self._timer = timer or StageTimer()
        self._imaginer, self._read, self._spec = imaginer, read, spec
        self._seed, self._reach, self._doable, self._fits = seed, reach, doable, fits
        self._observation = self.DeclareAbstractInputPort("observation",
                                                          AbstractValue.Make(object()))
        self._goal = self.DeclareAbstractState(AbstractValue.Make(no_goal()))
        # [last capture served, imagination attempts so far]
        self._counters = self.DeclareDiscreteState(2)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "goal", lambda: AbstractValue.Make(no_goal()), self._output,
            prerequisites_of_calc={self.abstract_state_ticket(self._goal)})

    def _update(self, context, state) -> EventStatus:
        obs = self._observation.Eval(context)
        served, attempts = context.get_discrete_state(self._counters).value()
        if obs.capture_id <= served:
            return EventStatus.DidNothing()  # (systems: POLL_PERIOD)
        goal = context.get_abstract_state(self._goal).get_value()
        counters = state.get_mutable_discrete_state(self._counters)
        counters.SetAtIndex(0, obs.capture_id)
        if goal.valid:
            new = rematch(goal, obs, self._reach)
        elif obs.objects:
            rng = np.random.default_rng([self._seed, int(attempts)])
            with self._timer.stage("imagination"):
                new = imagine_goal(obs, self._imaginer, self._read, self._spec, rng,
                                   self._reach, self._doable, self._fits)
            counters.SetAtIndex(1, attempts + 1)
        else:  # answered for this capture, so the planner answers and the loop ends
            # (test_run: test_an_empty_table_ends_at_its_first_look)
            new = no_goal(obs.error or "nothing on the table to tidy", obs.capture_id)
        state.get_mutable_abstract_state(self._goal).set_value(new)
        return EventStatus.Succeeded()

    def _output(self, context, output) -> None:
        output.set_value(context.get_abstract_state(self._goal).get_value())
