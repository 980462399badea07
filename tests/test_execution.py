"""execution: the loop as a state machine (Executor.step on plain readings, no Simulator), its
checkpoints and parking."""

import dataclasses as dc
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from conftest import UR3_ROBOT, _arm_model
from rearrange_drake.execution.executor import Executor
from rearrange_drake.execution.parking import park_target
from rearrange_drake.execution.state import (ARRIVAL_TOLERANCE, EMPTY_GRASP, MAX_SETTLE,
                                             MAX_WAIT, ArmReading, Busy, Phase, Readings,
                                             due_checkpoint, still_busy, still_coming)
from rearrange_drake.motion.schedule import TRACK_PATH_TOLERANCE, schedule_move
from rearrange_drake.robots import GRIPPER
from rearrange_drake.scene import CameraModel, Move, Plan

KNIFE_MOVE = Move(0, "knife", "ur3", (0.06, -0.12, 2.0), (0.0, -0.2, math.pi / 2), False)


@pytest.fixture(scope="module")
def executor(ur3):
    """One UR3, parked where it starts (its home is out of the camera's view)."""
    return Executor({"ur3": ur3}, {"ur3": [ur3.grasp_pose(ur3.home)]}, max_rounds=2)


def readings(arm, q=None, moving=False, width=GRIPPER.stroke, plan=Plan((), 0)) -> Readings:
    q = arm.home if q is None else q
    v = np.full(len(q), 0.1 if moving else 0.0)
    return Readings({arm.name: ArmReading(np.asarray(q, float), v, width)}, plan)


def test_the_loop_parks_the_arms_then_captures_once_they_are_still(executor, ur3):
    ex, commands = executor.step(executor.initial(), readings(ur3), 0.0)
    assert ex.phase is Phase.PARK and ex.parked == ("ur3",) and ex.capture == 0
    assert list(commands) == ["ur3"] and commands["ur3"].in_transit(0.0)
    assert ex.command("ur3") is commands["ur3"]
    assert executor.step(ex, readings(ur3), ex.t_end - 0.01) == (ex, {})  # on its way
    held, _ = executor.step(ex, readings(ur3, moving=True), ex.t_end + 0.5)
    assert held is ex  # there, but still moving: the camera waits ...
    late, _ = executor.step(ex, readings(ur3, moving=True), ex.t_end + MAX_SETTLE + 0.01)
    assert late.phase is Phase.WAIT_PLAN and late.capture == 1  # ... at most MAX_SETTLE
    looked, _ = executor.step(ex, readings(ur3), ex.t_end)
    assert looked.phase is Phase.WAIT_PLAN and looked.capture == 1


def _waiting(executor, ur3):
    ex, _ = executor.step(executor.initial(), readings(ur3), 0.0)
    ex, _ = executor.step(ex, readings(ur3), ex.t_end)
    assert ex.phase is Phase.WAIT_PLAN
    return ex


def test_an_empty_plan_of_this_capture_ends_the_loop_and_says_why(executor, ur3):
    ex = _waiting(executor, ur3)
    t = ex.t_end + 0.1
    assert executor.step(ex, readings(ur3, plan=Plan((), 0)), t)[0] is ex  # an older plan
    done, _ = executor.step(ex, readings(ur3, plan=Plan((), ex.capture)), t)
    assert done.done and done.reason == "every object is within tolerance"
    stuck, _ = executor.step(ex, readings(ur3, plan=Plan((), ex.capture,
                                                          ((0, "fork", "no arm reaches it"),))), t)
    assert stuck.done and stuck.reason == "nothing more can be moved"
    assert executor.step(done, readings(ur3), t + 1.0) == (done, {})  # done stays done


def test_a_plans_move_starts_with_a_transit_then_its_schedule(executor, ur3):
    ex = _waiting(executor, ur3)
    t = ex.t_end + 0.1
    ex, commands = executor.step(ex, readings(ur3, plan=Plan((KNIFE_MOVE,), ex.capture)), t)
    assert ex.phase is Phase.MOVE and ex.round == 1 and ex.queue == () and ex.parked == ()
    (record,) = ex.records
    assert record.label == "knife" and record.arm == "ur3" and record.grasped is None
    (busy,) = ex.busy
    command = commands["ur3"]
    assert command.in_transit(t) and not command.in_transit(command.joint_end)
    assert t < command.joint_end < busy.t_lift < busy.t_end == record.t_end
    # Where the transit ends, the move's joints take over without a jump, above the pick ...
    end = command.joint_end
    np.testing.assert_allclose(command.joint.value(end)[:, 0], command.joints(end), atol=1e-9)
    above = ur3.grasp_pose(command.joints(end)).translation()
    np.testing.assert_allclose(above, command.pose_at(end).translation(), atol=2e-3)
    # ... and follow the Cartesian schedule to its end (differential IK rolled out along it).
    for u in np.linspace(end, busy.t_end, 40):
        lag = ur3.grasp_pose(command.joints(u)).translation() - command.pose_at(u).translation()
        assert np.linalg.norm(lag) < TRACK_PATH_TOLERANCE, u


def test_jaws_closed_on_nothing_after_the_lift_are_a_failed_grasp_and_a_retry(executor, ur3):
    ex = _waiting(executor, ur3)
    ex, _ = executor.step(ex, readings(ur3, plan=Plan((KNIFE_MOVE,), ex.capture)), ex.t_end + 0.1)
    t_lift = ex.busy[0].t_lift
    held, _ = executor.step(ex, readings(ur3, width=0.02), t_lift)  # holding the knife
    assert held.records[0].grasped and held.busy[0].t_lift is None and held.retries == 0
    empty, commands = executor.step(ex, readings(ur3, width=EMPTY_GRASP / 2), t_lift)
    assert empty.records[0].grasped is False and empty.retries == 1
    assert empty.busy[0].record is None and "ur3" in commands  # it backs off to park
    assert empty.parked == ("ur3",)


def test_a_failed_grasp_drops_the_moves_that_depend_on_it_and_runs_the_rest(executor, ur3):
    # After the knife: a fork set down 2 cm beside where the knife was to be picked (its
    # fingers would land on the knife, wherever the failed grasp left it), a spoon put where
    # that fork stood (it waits for the fork), and a far cup move that depends on neither.
    fork = Move(1, "fork", "ur3", (0.25, -0.2, 0.0), (0.06, -0.14, 2.0), False)
    spoon = Move(2, "spoon", "ur3", (0.2, -0.3, 0.0), (0.25, -0.2, 0.0), False)
    cup = Move(3, "cup", "ur3", (-0.3, -0.2, 0.0), (-0.25, -0.1, 0.0), False)
    ex = _waiting(executor, ur3)
    plan = Plan((KNIFE_MOVE, fork, spoon, cup), ex.capture)
    ex, _ = executor.step(ex, readings(ur3, plan=plan), ex.t_end + 0.1)
    assert [m.label for m in ex.queue] == ["fork", "spoon", "cup"]
    empty, _ = executor.step(ex, readings(ur3, width=EMPTY_GRASP / 2), ex.busy[0].t_lift)
    assert [m.label for m in empty.queue] == ["cup"] and empty.phase is Phase.MOVE
    # Once the arm has parked, the cup's move starts this round.
    later, _ = executor.step(empty, readings(ur3), empty.busy[0].t_end + 0.01)
    assert later.queue == () and [r.label for r in later.records] == ["knife", "cup"]


def test_no_more_rounds_than_max_rounds(executor, ur3):
    ex = _waiting(executor, ur3)
    spent = dc.replace(ex, round=executor.max_rounds)
    done, _ = executor.step(spent, readings(ur3, plan=Plan((KNIFE_MOVE,), ex.capture)),
                            ex.t_end + 0.1)
    assert done.done and done.reason == f"max_rounds ({executor.max_rounds}) spent"


def test_a_move_is_held_at_a_checkpoint_while_its_arm_is_still_coming(executor, ur3):
    ex = _waiting(executor, ur3)
    ex, _ = executor.step(ex, readings(ur3, plan=Plan((KNIFE_MOVE,), ex.capture)), ex.t_end + 0.1)
    s = ex.busy[0].schedule
    close = s.width_times[1]
    far = ur3.home  # nowhere near the grasp, and moving
    held, commands = executor.step(ex, readings(ur3, q=far, moving=True), close + 0.01)
    assert held.records[0].waited == pytest.approx(0.01)
    assert held.busy[0].schedule.width_times[1] == pytest.approx(close + 0.01)
    # The arm is commanded the checkpoint's joints again, the rest of its joints 0.01 s later.
    np.testing.assert_allclose(commands["ur3"].joints(close + 0.01), s.joints.value(close)[:, 0],
                               atol=1e-12)
    assert held.busy[0].t_lift == pytest.approx(ex.busy[0].t_lift + 0.01)
    assert "ur3" in commands
    # Stopped short (not moving): not waited for.
    assert executor.step(ex, readings(ur3, q=far), close + 0.01)[0].records[0].waited == 0.0


def test_a_move_waits_at_its_checkpoints_only_for_an_arm_still_coming(ur3):
    s = schedule_move(KNIFE_MOVE, ur3, 0.0, ur3.home)
    close, open_, end = s.width_times[1], s.width_times[2], s.end
    assert due_checkpoint(s, close + 0.01, 0.0) == close
    assert due_checkpoint(s, open_, 0.0) == open_ and due_checkpoint(s, end + 0.02, 0.0) == end
    assert due_checkpoint(s, (close + open_) / 2, 0.0) is None  # between checkpoints
    assert due_checkpoint(s, close + 0.01, MAX_WAIT) is None  # waited enough
    # Held back by dt at the closing checkpoint, the jaws close dt later and the move ends later.
    later = s.shifted(0.02)
    assert later.width_times[1] == pytest.approx(close + 0.02) and later.end > end
    # The joints the arm follows are held back with it: the checkpoint's posture again.
    np.testing.assert_allclose(later.joints.value(close + 0.02), s.joints.value(close), atol=1e-12)
    target = np.array([0.1, -0.2, 0.8])
    lagging, moving, still = target + [0, 0, 2 * ARRIVAL_TOLERANCE], np.full(6, 0.3), np.zeros(6)
    assert still_coming(lagging, target, moving)
    assert not still_coming(lagging, target, still)  # stopped short: held up, go on
    assert not still_coming(target + [0, 0, ARRIVAL_TOLERANCE / 2], target, moving)  # there


def test_a_move_held_at_its_end_stays_busy_until_its_arm_arrives(ur3):
    s = schedule_move(KNIFE_MOVE, ur3, 0.0, ur3.home)
    t = s.end + 0.016  # the update after the end, the arm still rising to the retreat
    held = s.shifted(t - s.end)  # what hold-back does: the end checkpoint is now
    busy = (Busy("ur3", held.end, None, 0, (0, 0, 0, 0), held),)
    assert still_busy(busy, t) == busy  # looked at again next update
    assert still_busy(busy, t + 0.02) == ()


def test_the_park_pose_is_the_reachable_one_that_hides_least(ur3):
    here = ur3.grasp_pose(ur3.home)
    unreachable = here.__class__(here.rotation(), [2.0, 2.0, 1.0])
    hides = lambda arm, q: 5 if np.allclose(q, ur3.home, atol=1e-3) else 0
    pose, q = park_target(ur3, [unreachable, here], ur3.home, hides)
    assert pose.IsExactlyEqualTo(here) and np.allclose(ur3.grasp_pose(q).translation(),
                                                       here.translation(), atol=1e-3)
    pose, q = park_target(ur3, [unreachable], ur3.home, hides)  # none reachable: home
    np.testing.assert_array_equal(q, ur3.home)


class _CameraSeeingNothing:  # every park candidate out of view
    width, height = 640, 480

    def project(self, p):
        return -1.0, -1.0


@pytest.mark.parametrize("reached_at", [(0.35, 0.45), (0.45,)])
def test_a_higher_park_is_tried_only_when_none_is_reached(ur3, monkeypatch, reached_at):
    from rearrange_drake.execution import parking
    from rearrange_drake.models import TABLE_HEIGHT
    asked = []

    def solve_top_down(arm, xyz, yaw, seed):  # reaches only the heights of `reached_at`
        height = round(xyz[2] - TABLE_HEIGHT, 6)
        asked.append(height)
        return arm.home if height in reached_at else None

    monkeypatch.setattr(parking, "solve_top_down", solve_top_down)
    candidates = parking.find_park_candidates(ur3, _CameraSeeingNothing())
    offsets = len(parking.PARK_BACK) * len(parking.PARK_SIDE)
    if 0.35 in reached_at:  # reached at the first height: the second is never asked
        assert asked == [0.35] * offsets
    else:
        assert asked == [0.35] * offsets + [0.45] * offsets
    assert len(candidates) == offsets


def test_park_candidates_are_solved_once_per_arm_and_camera(ur3, monkeypatch):
    """park_candidates keeps what find_park_candidates solved for an arm and a camera: the
    same poses for an arm of the same kind, base and home built again (a batch worker's next
    run), solved anew for another base or camera, the KEPT_PARKS latest setups kept."""
    from rearrange_drake.execution import parking
    X_WC = np.array(RigidTransform(RotationMatrix.MakeXRotation(math.pi),
                                   [0, 0, 1.75]).GetAsMatrix4())
    camera = CameraModel(640, 480, 579.4, 579.4, 320.0, 240.0, X_WC)
    solved = []
    find = parking.find_park_candidates
    monkeypatch.setattr(parking, "find_park_candidates",
                        lambda arm, cam: solved.append(1) or find(arm, cam))
    monkeypatch.setattr(parking, "_kept_parks", type(parking._kept_parks)())
    first = parking.park_candidates(ur3, camera)
    again = parking.park_candidates(_arm_model(UR3_ROBOT), camera)
    assert len(solved) == 1 and len(first) == len(again) > 0
    assert all(a.IsExactlyEqualTo(b) for a, b in zip(first, find(ur3, camera)))
    assert all(a.IsExactlyEqualTo(b) for a, b in zip(first, again))
    moved = _arm_model(dict(UR3_ROBOT, base_xyz=[0.05, -0.42, 0.75]))
    parking.park_candidates(moved, camera)
    parking.park_candidates(ur3, CameraModel(640, 480, 500.0, 500.0, 320.0, 240.0, X_WC))
    assert len(solved) == 3
    monkeypatch.setattr(parking, "KEPT_PARKS", 1)
    parking.park_candidates(moved, CameraModel(640, 480, 500.0, 500.0, 320.0, 240.0, X_WC))
    assert len(solved) == 4 and len(parking._kept_parks) == 1
    parking.park_candidates(ur3, camera)  # no longer kept
    assert len(solved) == 5


def test_the_park_is_the_turn_of_each_joint_nearest_the_arm(ur3, monkeypatch):
    # The dense table random_both_2: the UR3 above a buffer spot parks; IK from its joints gave
    # the park a whole turn away in the shoulder lift (3.90) and first wrist (-6.19), and the
    # straight transit there swung the gripper 47 cm below the table top (its wrist was left
    # lying on a fork for 24 s).
    from rearrange_drake.models import TABLE_HEIGHT
    from rearrange_drake.motion.transit import _lowest, transit_waypoints
    q_now = np.array([0.375, -0.55, 0.52, -1.543, -1.571, -0.991])
    far = np.array([2.036, 3.899, 0.717, -6.189, -1.572, 0.465])
    pose = ur3.grasp_pose(far)
    from rearrange_drake.execution import parking
    monkeypatch.setattr(parking, "solve_ik", lambda arm, X, seed: far)  # what SNOPT gave
    X, q = park_target(ur3, [pose], q_now)
    assert X is pose
    np.testing.assert_allclose(ur3.grasp_pose(q).translation(), pose.translation(), atol=1e-3)
    assert np.max(np.abs(q - q_now)) <= math.pi
    waypoints = transit_waypoints(ur3, q_now, q, TABLE_HEIGHT + 0.15)
    assert min(_lowest(ur3, a, b) for a, b in zip(waypoints, waypoints[1:])) > TABLE_HEIGHT + 0.05


def test_a_park_that_folds_the_gripper_into_the_arm_is_not_taken(tiago, monkeypatch):
    # random_both_0: IK from TIAGo's joints gave a park with the arm folded back (shoulder
    # 2.44, elbow -2.45), its gripper 8 mm inside its own torso lift link for the whole run.
    from rearrange_drake.execution import parking
    from rearrange_drake.motion.jaws import SELF_CLEARANCE
    q_now = np.array([0.236, 1.643, 1.021, -2.26, 2.248, -2.002, 1.291, 0.966])
    folded = np.array([0.316, 2.442, 1.021, -2.45, 2.249, -1.92, 1.344, 1.907])
    assert tiago.gripper_clearance(folded) < SELF_CLEARANCE  # the case is still one
    into_torso, beside = tiago.grasp_pose(folded), tiago.grasp_pose(q_now)
    ik = parking.solve_ik
    monkeypatch.setattr(parking, "solve_ik", lambda arm, X, seed: folded if X is into_torso
                        else ik(arm, X, seed))  # what SNOPT gave, from either seed
    X, q = park_target(tiago, [into_torso, beside], q_now)
    assert X is beside
    assert parking.clear_of_itself(tiago, q_now, q) >= SELF_CLEARANCE
    # With no clear park, the one that keeps most clearance.
    X, q = park_target(tiago, [into_torso], q_now)
    assert X is into_torso


def test_a_transit_keeps_to_the_rated_speeds_and_accelerations(ur3, tiago):
    from rearrange_drake.execution.executor import TRANSIT_Z
    from rearrange_drake.execution.state import MIN_TRANSIT, TRANSIT_SPEED_SHARE, transit
    from rearrange_drake.motion.arm_model import solve_top_down
    from rearrange_drake.motion.transit import transit_waypoints
    for arm, target in ((ur3, [0.15, -0.15, 0.8]), (tiago, [-0.2, 0.1, 0.8])):
        q_to = solve_top_down(arm, target, 0.7, arm.home)
        waypoints = transit_waypoints(arm, arm.home, q_to, TRANSIT_Z)
        assert len(waypoints) >= 3
        traj, end = transit(waypoints, 1.0, arm)
        assert traj.start_time() == pytest.approx(1.0)
        ts = np.linspace(1.0, end, 400)
        v = TRANSIT_SPEED_SHARE * arm.rated_speeds
        a = TRANSIT_SPEED_SHARE * arm.rated_accelerations
        speed = np.max(np.abs([traj.EvalDerivative(t, 1)[:, 0] for t in ts]), axis=0)
        accel = np.max(np.abs([traj.EvalDerivative(t, 2)[:, 0] for t in ts]), axis=0)
        assert np.all(speed <= v * (1 + 1e-6)), arm.name
        assert np.all(accel <= a * (1 + 1e-6)), arm.name
        # As fast as those limits allow: on every leg some joint reaches one of them.
        assert np.max(np.maximum(speed / v, accel / a)) > 0.999, arm.name
        np.testing.assert_allclose(traj.value(1.0)[:, 0], waypoints[0], atol=1e-9)
        np.testing.assert_allclose(traj.value(end)[:, 0], q_to, atol=1e-9)
        # Along the joint-space lines between the waypoints (what transit_waypoints checks
        # for the fingertips' sink), at rest at each waypoint.
        for t in ts:
            q = traj.value(t)[:, 0]
            gaps = [_off_segment(q, q0, q1) for q0, q1 in zip(waypoints, waypoints[1:])]
            assert min(gaps) < 1e-9, (arm.name, t)
        breaks = traj.get_segment_times()
        for w in waypoints[1:-1]:
            at = [t for t in breaks if np.max(np.abs(traj.value(t)[:, 0] - w)) < 1e-9]
            assert at and np.max(np.abs(traj.EvalDerivative(at[0], 1))) < 1e-9, arm.name
    # A transit to where the arm already is lasts MIN_TRANSIT, held.
    traj, end = transit([ur3.home, ur3.home], 2.0, ur3)
    assert end == pytest.approx(2.0 + MIN_TRANSIT)
    np.testing.assert_allclose(traj.value(2.3)[:, 0], ur3.home)


def _off_segment(q, q0, q1) -> float:
    """How far (max over joints) q is from the joint-space segment q0-q1."""
    d = np.subtract(q1, q0)
    u = float(np.clip(np.dot(np.subtract(q, q0), d) / max(np.dot(d, d), 1e-18), 0.0, 1.0))
    return float(np.max(np.abs(np.subtract(q, q0) - u * d)))
