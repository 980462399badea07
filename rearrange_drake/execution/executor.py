"""The execution loop as a state machine: `Executor.step(execution, readings, t)` ->
(execution, commands). No Drake systems: systems.lfd_source.LfdTrajectorySource calls it
every UPDATE_PERIOD with what it reads from its ports, and keeps the result in its Context.

The loop: park every arm out of the camera's view -> raise the capture counter -> wait for the
plan made from that capture -> execute its moves -> park -> capture again; it ends when a plan
is empty or max_rounds are spent. Moves start in the plan's order (the planner interleaves the
arms where it can); with two arms the next move starts while the other arm still works when
their work regions (where the grippers go, grown by planning.order.WORKSPACE_MARGIN) do not
overlap, otherwise they take turns; an idle arm in the way backs off to a park pose first.
After each lift the jaws are checked: closed on nothing means the grasp failed; that arm lets
go and parks, the moves that depend on it are dropped, the others run, and the next capture
replans (a retry).

Free space is crossed in joint space (to an IK solution seeded from where the arm is), so no
Cartesian path runs through a singularity; every contact phase (descend, grasp, lift, carry
along the LfD path, place, release, retreat) is a Cartesian pose schedule, which the arm
follows in joint space as differential IK rolled out along it (motion.schedule.follow).
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from rearrange_drake.execution.parking import park_target
from rearrange_drake.execution.state import (EMPTY_GRASP, MAX_SETTLE, SETTLED_SPEED, ArmCommand,
                                             Busy, Execution, MoveRecord, Phase, Readings,
                                             constant_width, due_checkpoint, hold_pose,
                                             still_busy, still_coming, transit)
from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.motion.schedule import schedule_move, schedule_push
from rearrange_drake.motion.transit import TRANSIT_HEIGHT, transit_waypoints
from rearrange_drake.planning.order import independent_moves, regions_overlap, work_region
from rearrange_drake.timing import StageTimer

TRANSIT_Z = TABLE_HEIGHT + TRANSIT_HEIGHT


def _footprint_size(label: str) -> tuple[float, float]:
    return load_catalogue()[label].footprint()


class Executor:
    """The loop's fixed parts: the arms (name -> motion.arm_model.ArmModel, their control
    plants), their park candidates (name -> [RigidTransform], execution.parking), how many
    rounds it may take, and hides_table(arm, q) -> how much of the table an arm hides at q
    (None: every park pose counts the same). A timer (wall seconds per stage, for reports) is
    its only mutable part; nothing it decides depends on it."""

    def __init__(self, arms: dict, park_poses: dict, max_rounds: int = 3, hides_table=None,
                 timer: StageTimer | None = None):
        self.arms, self.park_poses, self.max_rounds = arms, park_poses, max_rounds
        self.hides_table = hides_table
        self.timer = timer or StageTimer()

    def initial(self) -> Execution:
        """Every arm held at home with its jaws open; nothing started."""
        ex = Execution()
        for name, arm in self.arms.items():
            hold = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([arm.home] * 2))
            ex = ex.with_command(name, ArmCommand(hold, math.inf,
                                                  hold_pose(arm.grasp_pose(arm.home), 0.0),
                                                  constant_width(0.0)))
        return ex

    def step(self, ex: Execution, readings: Readings, t: float) -> tuple[Execution, dict]:
        """The execution after the update at time t, and the arms' new commands (arm name ->
        ArmCommand, only those that changed; the execution holds every arm's command)."""
        new = self._step(ex, readings, t)
        if new is ex:
            return ex, {}
        before = dict(ex.commands)
        return new, {arm: c for arm, c in new.commands if before.get(arm) is not c}

    # ------------------------------------------------------------ phases

    def _step(self, ex: Execution, r: Readings, t: float) -> Execution:
        if ex.phase is Phase.DONE:
            return ex
        if ex.phase is Phase.START:
            return self._park_all(ex, r, t)
        if ex.phase is Phase.PARK:
            return self._after_park(ex, r, t)
        if ex.phase is Phase.WAIT_PLAN:
            return self._take_plan(ex, r, t)
        return self._step_moves(ex, r, t)

    def _after_park(self, ex: Execution, r: Readings, t: float) -> Execution:
        """Capture once every arm is out of view and still (or after MAX_SETTLE)."""
        settled = all(np.abs(a.v).max() <= SETTLED_SPEED for a in r.arms.values())
        if t < ex.t_end or (not settled and t < ex.t_end + MAX_SETTLE):
            return ex
        return dc.replace(ex, phase=Phase.WAIT_PLAN, capture=ex.capture + 1)

    def _take_plan(self, ex: Execution, r: Readings, t: float) -> Execution:
        """The plan made from the last capture, once it has come: done, or its moves queued."""
        plan = r.plan
        if plan.plan_id != ex.capture:
            return ex
        if plan.done:
            return dc.replace(ex, phase=Phase.DONE, reason="every object is within tolerance"
                              if not plan.unmovable else "nothing more can be moved")
        if ex.round >= self.max_rounds:
            return dc.replace(ex, phase=Phase.DONE, reason=f"max_rounds ({self.max_rounds}) spent")
        ex = dc.replace(ex, phase=Phase.MOVE, round=ex.round + 1, queue=plan.moves, busy=())
        return self._step_moves(ex, r, t)

    def _step_moves(self, ex: Execution, r: Readings, t: float) -> Execution:
        """Checks grasps after lifts, retires finished work, starts what may start; parks
        every arm (to look again) once nothing is running and nothing more may start."""
        ex = self._hold_back(ex, r, t)
        ex = self._check_grasps(ex, r, t)
        ex = dc.replace(ex, busy=still_busy(ex.busy, t))
        if ex.queue:
            with self.timer.stage("trajectories"):
                ex = self._start_moves(ex, r, t)
        if not ex.busy and not ex.queue:
            return self._park_all(ex, r, t)
        return ex

    # ------------------------------------------------------------ parking

    def _park_all(self, ex: Execution, r: Readings, t: float) -> Execution:
        with self.timer.stage("parking"):
            end = t
            for name in self.arms:
                ex, joint_end = self._park_arm(ex, name, r, t)
                end = max(end, joint_end)
        return dc.replace(ex, phase=Phase.PARK, t_end=end, busy=())

    def _park_arm(self, ex: Execution, arm: str, r: Readings, t: float):
        """The arm's command to a park pose, through the high waypoints; and its end time.
        Held there in joint space until its next command (a park has no Cartesian schedule:
        ArmCommand.follow None)."""
        model = self.arms[arm]
        q_now = r.arms[arm].q
        pose, q_park = park_target(model, self.park_poses[arm], q_now, self.hides_table)
        joint, joint_end = transit(transit_waypoints(model, q_now, q_park, TRANSIT_Z), t, model)
        ex = ex.with_command(arm, ArmCommand(joint, math.inf, hold_pose(pose, joint_end),
                                             constant_width(t)))
        parked = tuple(a for a in ex.parked if a != arm) + (arm,)
        return dc.replace(ex, parked=parked), joint_end

    # ------------------------------------------------------------ moves

    def _gripper_xy(self, arm: str, r: Readings) -> np.ndarray:
        return self.arms[arm].grasp_pose(r.arms[arm].q).translation()[:2]

    def _hold_back(self, ex: Execution, r: Readings, t: float) -> Execution:
        """At a move's checkpoints (grasp pose reached, before the jaws close; set-down pose
        reached, before they open; the retreat, before the next transit) the rest of its
        schedule waits until the arm is there: a softly controlled arm lags its command by
        centimetres. An arm that has stopped short (held up by the table or by the object it
        sets down) is not waited for; at most MAX_WAIT per move
        (test_execution: test_a_move_waits_at_its_checkpoints_only_for_an_arm_still_coming)."""
        for k, b in enumerate(ex.busy):
            s = b.schedule
            if s is None:
                continue
            record = ex.records[b.record]
            at = due_checkpoint(s, t, record.waited)
            if at is None:
                continue
            reading = r.arms[b.arm]
            here = self.arms[b.arm].grasp_pose(reading.q).translation()
            if not still_coming(here, s.pose_trajectory().GetPose(at).translation(), reading.v):
                continue
            s = s.shifted(t - at)  # the checkpoint's pose is commanded again, from now on
            command = ex.command(b.arm)
            ex = ex.with_command(b.arm, dc.replace(command, pose=s.pose_trajectory(),
                                                   width=s.width_trajectory(), follow=s.joints))
            records = list(ex.records)
            records[b.record] = dc.replace(record, t_end=s.end,
                                           waited=record.waited + (t - at))
            busy = list(ex.busy)
            busy[k] = dc.replace(b, schedule=s, t_end=s.end,
                                 t_lift=s.t_lift if b.t_lift is not None else None)
            ex = dc.replace(ex, busy=tuple(busy), records=tuple(records))
        return ex

    def _check_grasps(self, ex: Execution, r: Readings, t: float) -> Execution:
        """After each lift: jaws closed on nothing mean the grasp failed. That arm lets go and
        backs off to a park pose; the moves queued that depend on the failed one are dropped
        (planning.order.independent_moves), the rest run, so that one object the fingers
        cannot close on leaves the others' moves to go on; the next capture replans (a
        retry)."""
        for k, b in enumerate(ex.busy):
            if b.t_lift is None or t < b.t_lift:
                continue
            grasped = bool(r.arms[b.arm].gripper_width > EMPTY_GRASP)
            records = list(ex.records)
            records[b.record] = dc.replace(records[b.record], grasped=grasped)
            checked = dc.replace(b, t_lift=None)
            ex = dc.replace(ex, records=tuple(records))
            if not grasped:
                with self.timer.stage("parking"):
                    ex, end = self._park_arm(ex, b.arm, r, t)
                checked = Busy(b.arm, end, None, None, b.region)
                failed = records[b.record]
                queue = independent_moves(ex.queue, failed, _footprint_size)
                ex = dc.replace(ex, queue=queue, retries=ex.retries + 1)
            busy = list(ex.busy)
            busy[k] = checked
            ex = dc.replace(ex, busy=tuple(busy))
        return ex

    def _start_moves(self, ex: Execution, r: Readings, t: float) -> Execution:
        """Starts moves from the head of the queue, in the plan's order, while the head's arm
        is free and its work region overlaps no other arm's. An idle arm in the way (not
        parked) backs off to a park pose first. Bounded by the queue's length."""
        for _ in range(len(ex.queue)):
            move = ex.queue[0]
            if any(b.arm == move.arm for b in ex.busy):
                return ex  # its arm is still at work: the plan's order is kept
            points = [self._gripper_xy(move.arm, r), move.pick[:2], move.place[:2]]
            region = work_region(points)
            if any(regions_overlap(region, b.region) for b in ex.busy):
                return ex  # the other arm works there now: take turns
            in_way = [a for a in self.arms if a != move.arm and a not in ex.parked and
                      regions_overlap(region, work_region([self._gripper_xy(a, r)]))]
            for arm in in_way:
                with self.timer.stage("parking"):
                    ex, end = self._park_arm(ex, arm, r, t)
                ex = dc.replace(ex, busy=ex.busy + (Busy(arm, end, None, None, region),))
            if in_way:
                return ex
            ex = self._start_move(dc.replace(ex, queue=ex.queue[1:]), move, points, r, t)
        return ex

    def _start_move(self, ex: Execution, move, points, r: Readings, t: float) -> Execution:
        """The move's joint-space transit and Cartesian schedule as its arm's command; the
        move is skipped (the next round replans it) if IK fails here after all."""
        model = self.arms[move.arm]
        q_now = r.arms[move.arm].q
        schedule = (schedule_push if move.push else schedule_move)(move, model, 0.0, q_now)
        if schedule is None and (move.grasp_slide or move.grasp_raise):  # the planner
            # checked the arm's reach at the class's grasp point, not slid or raised
            move = dc.replace(move, grasp_slide=0.0, grasp_raise=0.0)
            schedule = schedule_move(move, model, 0.0, q_now)
        if schedule is None:  # the planner's IK found it, this one does not: say so, skip it
            # and the moves that depend on it this round (the object's later ones start where
            # this one would end; others may go where it still stands)
            skipped = (ex.round, move.object_index, move.label, move.arm)
            rest = independent_moves(ex.queue, move, _footprint_size)
            return dc.replace(ex, skipped=ex.skipped + (skipped,), queue=rest)
        joint, joint_end = transit(transit_waypoints(model, q_now, schedule.q_above, TRANSIT_Z),
                                   t, model)
        schedule = schedule.shifted(joint_end)  # the Cartesian part starts after the transit
        command = ArmCommand(joint, joint_end, schedule.pose_trajectory(),
                             schedule.width_trajectory(), schedule.joints)
        record = MoveRecord(ex.round, move.object_index, move.label, move.arm, move.buffer,
                            t, schedule.end, None, tuple(map(tuple, schedule.path_xy)),
                            tuple(move.pick), tuple(move.place), tracked=schedule.tracked,
                            grasp_slide=move.grasp_slide, grasp_raise=move.grasp_raise,
                            push=move.push)
        region = work_region([*points, *schedule.path_xy])
        busy = Busy(move.arm, schedule.end, None if move.push else schedule.t_lift,
                    len(ex.records), region, schedule)  # a push has no grasp to check
        ex = ex.with_command(move.arm, command)
        return dc.replace(ex, busy=ex.busy + (busy,), records=ex.records + (record,),
                          parked=tuple(a for a in ex.parked if a != move.arm))
