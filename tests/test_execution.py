"""Execution: plans (order, arms, what cannot move), move schedules, and the diagram embedded
in a user's own simulation."""

import math

import numpy as np
import pytest

from rearrange_drake.models import TABLE_HEIGHT
from rearrange_drake.planning.arm_model import make_arm_model
from rearrange_drake.planning.motion import APPROACH, CARRY, schedule_move
from rearrange_drake.planning.planner import Reach, make_plan
from rearrange_drake.scene import (GoalScene, GoalSlot, Move, ObjectObservation, OrientedBox,
                                   SceneObservation)
from rearrange_drake.station import base_pose
from rearrange_drake.scenario import RobotSpec

UR3 = RobotSpec(kind="ur3", name="ur3", base_xyz=[0.0, -0.42, 0.75], base_yaw_deg=90)


TIAGO = RobotSpec(kind="tiago", name="tiago", base_xyz=[0.0, 0.62, 0.0], base_yaw_deg=-90)


@pytest.fixture(scope="module")
def ur3():
    return make_arm_model("ur3", "ur3", base_pose(UR3))


@pytest.fixture(scope="module")
def tiago():
    return make_arm_model("tiago", "tiago", base_pose(TIAGO))


def _obj(k, label, xy, yaw):
    return ObjectObservation(label, k, None, OrientedBox((0, 0), (1, 1), 0), (0, 0), "up", xy,
                             0.76, yaw, xy, yaw + math.pi / 2, (0.19, 0.02), 0.01, False, 1.0)


def _scene(objects, slots, assignment):
    obs = SceneObservation(tuple(objects), 1, 0.0, None, TABLE_HEIGHT)
    goal = GoalScene(tuple(slots), tuple(assignment), 1, "", "", (), 0, 1.0)
    return obs, goal


def test_plan_orders_assigns_and_skips_tidy_objects(ur3):
    objects = [_obj(0, "fork", (-0.15, -0.15), 0.5), _obj(1, "knife", (0.06, -0.12), 2.0),
               _obj(2, "spoon", (0.15, -0.25), math.pi / 2)]
    slots = [GoalSlot("fork", (-0.05, -0.18), math.pi / 2), GoalSlot("knife", (0.0, -0.18),
                                                                     math.pi / 2),
             GoalSlot("spoon", (0.15, -0.25), math.pi / 2)]
    obs, goal = _scene(objects, slots, [0, 1, 2])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert [m.label for m in plan.moves] == ["fork", "knife"]  # the spoon is already tidy
    assert all(m.arm == "ur3" and not m.buffer for m in plan.moves)
    assert plan.moves[0].place == (-0.05, -0.18, math.pi / 2) and not plan.unmovable


def test_goal_out_of_reach_is_reported_and_the_rest_planned(ur3):
    objects = [_obj(0, "fork", (-0.15, -0.15), 0.5), _obj(1, "knife", (0.06, -0.12), 2.0)]
    slots = [GoalSlot("fork", (0.45, 0.30), 0.0), GoalSlot("knife", (0.0, -0.18), math.pi / 2)]
    obs, goal = _scene(objects, slots, [0, 1])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert [m.label for m in plan.moves] == ["knife"]
    assert plan.unmovable == ((0, "fork", "no arm reaches its goal"),)


def test_swap_in_a_plan_uses_a_buffer(ur3):
    objects = [_obj(0, "knife", (-0.08, -0.18), math.pi / 2), _obj(1, "knife", (0.08, -0.18),
                                                                   math.pi / 2)]
    # Force the swap: knife 0 to knife 1's place and back (an assignment made elsewhere).
    slots = [GoalSlot("knife", (0.08, -0.18), math.pi / 2 + 0.5),
             GoalSlot("knife", (-0.08, -0.18), math.pi / 2 + 0.5)]
    obs, goal = _scene(objects, slots, [0, 1])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert [m.buffer for m in plan.moves].count(True) == 1 and len(plan.moves) == 3


def test_invalid_goal_gives_an_empty_plan_with_the_reason():
    obs, _ = _scene([_obj(0, "fork", (0, 0), 0)], [], [-1])
    goal = GoalScene((), (-1,), 1, "", "", (), -1, 0.0, None, "no imagined scene holds it")
    plan = make_plan(obs, goal, Reach([]))
    assert plan.done and plan.unmovable == ((0, "fork", "no imagined scene holds it"),)


def test_move_schedule_shape(ur3):
    move = Move(0, "knife", "ur3", (0.06, -0.12, 2.0), (0.0, -0.2, math.pi / 2), False)
    s = schedule_move(move, ur3, 5.0, ur3.home)
    assert s is not None and s.times[0] == 5.0 and np.all(np.diff(s.times) > 0)
    z = np.array([p.translation()[2] for p in s.poses])
    grasp_z = TABLE_HEIGHT + 0.003
    assert z[0] == pytest.approx(grasp_z + APPROACH)  # starts above the pick
    assert z.min() == pytest.approx(grasp_z, abs=1e-9)  # down to the fingertip height
    assert np.isclose(z, grasp_z + CARRY).sum() >= 10  # carried along the LfD path
    # Open (knife 20 mm + margin), closed, and only a little open to let go.
    assert s.widths == pytest.approx([0.05, 0.0, 0.032])
    assert s.width_times[1] < s.t_lift < s.width_times[2]
    # The jaws turn by exactly the object's yaw change.
    first, last = s.poses[0].rotation(), s.poses[-1].rotation()
    turn = math.atan2(last.col(1)[1], last.col(1)[0]) - math.atan2(first.col(1)[1],
                                                                   first.col(1)[0])
    assert math.remainder(turn - (math.pi / 2 - 2.0), 2 * math.pi) == pytest.approx(0, abs=1e-6)


def test_embedding_in_a_users_diagram():
    """A user's own DiagramBuilder: the station, one system of theirs, add_rearrangement."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import VectorLogSink
    from rearrange_drake.rearrangement import add_rearrangement
    from rearrange_drake.scenario import load_scenario
    from rearrange_drake.station import make_station
    from conftest import ROOT

    scenario = load_scenario(ROOT / "scenarios" / "cutlery_ur3.yaml")
    station = make_station(scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    rearrangement = add_rearrangement(builder, station)
    logger = builder.AddSystem(VectorLogSink(1))  # the user's own system
    builder.Connect(rearrangement.source.GetOutputPort("capture_request"),
                    logger.get_input_port())
    simulator = Simulator(builder.Build())
    rearrangement.initialize(simulator.get_mutable_context())
    simulator.AdvanceTo(4.0)
    context = simulator.get_context()
    log = logger.FindLog(context)
    assert log.data()[0, -1] >= 1  # the arms parked and the camera was asked to look
    goal = rearrangement.imagination.GetOutputPort("goal").Eval(
        rearrangement.imagination.GetMyContextFromRoot(context))
    assert goal.valid and len(goal.slots) == 4


def test_differential_ik_is_asked_for_no_motion_during_joint_transits():
    """While a joint-space transit drives the arm, differential IK (its output unused) is set
    to where the arm is: a target ahead of it made Drake warn "stuck" ten times a TIAGo run."""
    from rearrange_drake.run import build_simulation
    from rearrange_drake.scenario import load_scenario
    from conftest import ROOT

    station, rearrangement, _, simulator = build_simulation(
        load_scenario(ROOT / "scenarios" / "fruit_desk_tiago.yaml"))
    context = simulator.get_mutable_context()
    source_context = rearrangement.source.GetMyContextFromRoot(context)
    plant_context = station.plant.GetMyContextFromRoot(context)
    arm = rearrangement.arms["tiago"]
    transit = 0
    for t in np.arange(0.05, 1.5, 0.05):  # the first park is a joint transit
        simulator.AdvanceTo(t)
        if not rearrangement.source.GetOutputPort("tiago.use_joint_command").Eval(source_context):
            continue
        transit += 1
        q = station.plant.GetPositions(plant_context, station.arms["tiago"].model)
        desired = rearrangement.source.GetOutputPort("tiago.X_WG_desired").Eval(source_context)
        assert desired.IsNearlyEqualTo(arm.grasp_pose(q), 1e-9)
    assert transit >= 10


def test_an_empty_goal_slot_is_reported_not_done(ur3):
    objects = [_obj(0, "fork", (-0.05, -0.18), math.pi / 2)]
    slots = [GoalSlot("fork", (-0.05, -0.18), math.pi / 2), GoalSlot("fork", (0.05, -0.18),
                                                                     math.pi / 2)]
    obs, goal = _scene(objects, slots, [0])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert plan.done  # nothing that can be seen needs to move ...
    assert plan.unmovable == ((-1, "fork", "its goal slot is empty and no such object is seen "
                                           "on the table"),)  # ... but one fork is missing


def test_shifted_schedule_keeps_its_shape(ur3):
    move = Move(0, "knife", "ur3", (0.06, -0.12, 2.0), (0.0, -0.2, math.pi / 2), False)
    s = schedule_move(move, ur3, 0.0, ur3.home)
    later = s.shifted(3.5)
    np.testing.assert_allclose(later.times, np.array(s.times) + 3.5)
    np.testing.assert_allclose(later.width_times, np.array(s.width_times) + 3.5)
    assert later.t_lift == pytest.approx(s.t_lift + 3.5) and later.poses == s.poses


def test_work_regions_grow_by_the_margin_and_overlap_only_when_they_meet():
    from rearrange_drake.planning.order import regions_overlap, work_region
    near = work_region([(0.0, -0.2), (0.1, -0.15)], margin=0.05)
    assert near == pytest.approx((-0.05, -0.25, 0.15, -0.1))
    far = work_region([(0.0, 0.2)], margin=0.05)
    assert not regions_overlap(near, far) and not regions_overlap(far, near)
    touching = work_region([(0.0, -0.05)], margin=0.05)
    assert regions_overlap(near, touching) and regions_overlap(touching, near)


class _TurnLimitedReach:
    """Stands in for Reach: one arm that carries anything turning at most `limit` rad."""

    def __init__(self, limit):
        self.limit = limit

    def carriers(self, label, pick, place):
        return ["arm"] if abs(math.remainder(place[2] - pick[2], 2 * math.pi)) <= self.limit \
            else []


def test_a_turn_too_large_for_one_grasp_is_split_by_turning_in_place_first():
    from rearrange_drake.planning.planner import _footprint, regrasp_yaw
    reach = _TurnLimitedReach(1.6)
    start, goal = (0.0, 0.0, 0.0), (0.2, 0.1, 3.0)
    yaw = regrasp_yaw(reach, "fork", start, goal, [])
    assert yaw is not None
    assert reach.carriers("fork", start, (0, 0, yaw)) and reach.carriers("fork", (0, 0, yaw), goal)
    # A neighbour where the turned fork would sweep: that yaw is not used.
    blocker = _footprint("knife", (0.06 * math.cos(yaw), 0.06 * math.sin(yaw), yaw))
    other = regrasp_yaw(reach, "fork", start, goal, [blocker])
    assert other is None or abs(math.remainder(other - yaw, 2 * math.pi)) > 0.1
    # Nothing helps when even half the turn is too much.
    assert regrasp_yaw(_TurnLimitedReach(0.3), "fork", start, goal, []) is None


def test_a_transit_stays_high_where_the_arm_changes_its_branch(tiago):
    # TIAGo going from above a placed apple to above the next pick: the two IK solutions lie on
    # different branches. Interpolated directly in joints the fingertips swept 7 cm down,
    # through an orange; risen first (IK chains on each branch), the branch change happens
    # high up and the fingertips never go below where they start or end.
    from rearrange_drake.planning.arm_model import solve_top_down
    from rearrange_drake.planning.motion import TRANSIT_HEIGHT, transit_waypoints
    from rearrange_drake.systems.lfd_source import _transit
    q_from = solve_top_down(tiago, [-0.124, 0.014, 0.85], 0.3, tiago.home)
    q_to = solve_top_down(tiago, [-0.11, 0.13, 0.884], 1.2, tiago.home)
    assert np.max(np.abs(q_to - q_from)) > 2.0  # a branch change
    waypoints = transit_waypoints(tiago, q_from, q_to, TABLE_HEIGHT + TRANSIT_HEIGHT)
    np.testing.assert_allclose(waypoints[0], q_from)
    np.testing.assert_allclose(waypoints[-1], q_to)
    traj, end = _transit(waypoints, 0.0, tiago.plant.GetVelocityUpperLimits())
    heights = [tiago.grasp_pose(traj.value(t).ravel()).translation()[2]
               for t in np.linspace(0.0, end, 50)]
    assert min(heights) > 0.85 - 0.005
    assert max(heights) > 0.85 + 0.08
    # An arm already where it is sent, above the transit height (a park): still a transit.
    q_high = waypoints[2]
    still = transit_waypoints(tiago, q_high, q_high, TABLE_HEIGHT + 0.1)
    assert len(still) == 2
    _transit(still, 0.0, tiago.plant.GetVelocityUpperLimits())


def test_a_move_waits_at_its_checkpoints_only_for_an_arm_still_coming(ur3):
    from rearrange_drake.systems.lfd_source import (ARRIVAL_TOLERANCE, MAX_WAIT, due_checkpoint,
                                                    still_coming)
    move = Move(0, "knife", "ur3", (0.06, -0.12, 2.0), (0.0, -0.2, math.pi / 2), False)
    s = schedule_move(move, ur3, 0.0, ur3.home)
    close, open_, end = s.width_times[1], s.width_times[2], s.end
    assert due_checkpoint(s, close + 0.01, 0.0) == close
    assert due_checkpoint(s, open_, 0.0) == open_ and due_checkpoint(s, end + 0.02, 0.0) == end
    assert due_checkpoint(s, (close + open_) / 2, 0.0) is None  # between checkpoints
    assert due_checkpoint(s, close + 0.01, MAX_WAIT) is None  # waited enough
    # Held back by dt at the closing checkpoint, the jaws close dt later and the move ends later.
    later = s.shifted(0.02)
    assert later.width_times[1] == pytest.approx(close + 0.02) and later.end > end
    target = np.array([0.1, -0.2, 0.8])
    lagging, moving, still = target + [0, 0, 2 * ARRIVAL_TOLERANCE], np.full(6, 0.3), np.zeros(6)
    assert still_coming(lagging, target, moving)
    assert not still_coming(lagging, target, still)  # stopped short: held up, go on
    assert not still_coming(target + [0, 0, ARRIVAL_TOLERANCE / 2], target, moving)  # there


def test_a_move_held_at_its_end_stays_busy_until_its_arm_arrives(ur3):
    from rearrange_drake.systems.lfd_source import Busy, still_busy
    move = Move(0, "knife", "ur3", (0.06, -0.12, 2.0), (0.0, -0.2, math.pi / 2), False)
    s = schedule_move(move, ur3, 0.0, ur3.home)
    t = s.end + 0.016  # the update after the end, the arm still rising to the retreat
    held = s.shifted(t - s.end)  # what _hold_back does: the end checkpoint is now
    busy = (Busy("ur3", held.end, -1.0, 0, (0, 0, 0, 0), held),)
    assert still_busy(busy, t) == busy  # looked at again next update
    assert still_busy(busy, t + 0.02) == ()


def test_tiago_keeps_its_shoulder_off_the_table(tiago):
    from rearrange_drake.planning.arm_model import solve_top_down
    from rearrange_drake.planning.motion import ARM_TABLE_CLEARANCE
    # Reaching across the table to its near right, IK used to drop the torso to its limit and
    # the shoulder's link lay on the table top (it held the arm up 7 mm short of a set-down).
    q = solve_top_down(tiago, [0.286, 0.01, TABLE_HEIGHT + 0.005], 0.0, tiago.home)
    assert q is not None and tiago.table_clearance(q) >= ARM_TABLE_CLEARANCE
    low = q.copy()
    low[0] = 0.0  # torso all the way down
    assert tiago.table_clearance(low) < ARM_TABLE_CLEARANCE
    assert tiago.lower[0] >= 0.06 and tiago.upper[0] == pytest.approx(0.35)


def test_ik_branches_are_distinct_solutions_of_the_same_pose(ur3):
    from pydrake.math import RigidTransform
    from rearrange_drake.planning.arm_model import ik_branches, top_down_rotation
    pose = RigidTransform(top_down_rotation(0.4), [0.1, -0.15, TABLE_HEIGHT + 0.1])
    branches = list(ik_branches(ur3, pose, ur3.home))
    assert len(branches) >= 2
    for k, q in enumerate(branches):
        np.testing.assert_allclose(ur3.grasp_pose(q).translation(), pose.translation(), atol=2e-4)
        assert all(np.max(np.abs(q - other)) > 1.0 for other in branches[:k])


def test_jaws_open_narrower_beside_a_neighbour():
    from rearrange_drake.geometry import obb_corners, obbs_overlap
    from rearrange_drake.models import load_catalogue
    from rearrange_drake.planning.motion import (FINGER_CLEARANCE, JAW_MARGIN, RELEASE_MARGIN,
                                                 finger_footprints, jaw_opening)
    width = load_catalogue()["fork"].grasp.width
    fork = (0.0, 0.0, 0.0)  # along x: the jaws close along y
    assert jaw_opening("fork", fork) == pytest.approx(width + JAW_MARGIN)
    # A knife laid parallel 4.5 cm away (a tidy row of cutlery): the fingers keep clear of it.
    knife = obb_corners([-0.03, 0.045], load_catalogue()["knife"].footprint(), 0.0)
    opening = jaw_opening("fork", fork, [knife])
    assert width + RELEASE_MARGIN <= opening < width + JAW_MARGIN
    assert not any(obbs_overlap(f, knife, FINGER_CLEARANCE)
                   for f in finger_footprints("fork", fork, opening))
    # Too close for any finger room: the narrowest opening that still lets go.
    touching = obb_corners([-0.03, 0.02], load_catalogue()["knife"].footprint(), 0.0)
    assert jaw_opening("fork", fork, [touching]) == pytest.approx(width + RELEASE_MARGIN)


def test_a_plan_narrows_the_jaws_beside_what_stands_there_when_the_move_starts(ur3):
    from rearrange_drake.planning.motion import JAW_MARGIN
    objects = [_obj(0, "fork", (0.0, -0.15), 0.0), _obj(1, "fork", (0.0, -0.11), 0.0),
               _obj(2, "knife", (0.15, -0.25), 0.0)]
    slots = [GoalSlot("fork", (-0.1, -0.2), 0.0), GoalSlot("fork", (0.0, -0.11), 0.0),
             GoalSlot("knife", (0.2, -0.15), 0.0)]
    obs, goal = _scene(objects, slots, [0, 1, 2])
    plan = make_plan(obs, goal, Reach([ur3]))
    by_object = {m.object_index: m for m in plan.moves}
    assert by_object[0].opening < 0.02 + JAW_MARGIN  # its twin lies 4 cm beside it
    assert by_object[2].opening == pytest.approx(0.02 + JAW_MARGIN)  # room all round


def test_tiagos_differential_ik_follows_a_move_near_its_joint_limits(tiago):
    """A banana turned 2.2 rad and carried towards TIAGo's base: its top-down postures lie
    against the limits of shoulder and wrist. Kinematically (no physics), differential IK must
    follow the whole schedule from the posture it was planned on."""
    move = Move(0, "banana", "tiago", (0.2, 0.04, 0.349), (0.11, 0.095, 4.707), False)
    s = schedule_move(move, tiago, 0.0, tiago.home)
    assert s is not None
    worst, _ = _integrator_lag(tiago, s)
    assert worst < 0.005, f"differential IK fell {worst * 1000:.1f} mm behind its command"


def _integrator_lag(arm, s):
    """Drake's differential IK integrator (as execution builds it), kinematically, along a
    schedule from its q_above: the worst position (m) and angle (rad) it falls behind."""
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from rearrange_drake.rearrangement import make_diff_ik
    poses = s.pose_trajectory()

    class Command(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareAbstractOutputPort(
                "X", lambda: AbstractValue.Make(RigidTransform()),
                lambda c, o: o.set_value(poses.GetPose(min(c.get_time(), s.end))))

    builder = DiagramBuilder()
    ik = builder.AddSystem(make_diff_ik(arm))
    command = builder.AddSystem(Command())
    builder.Connect(command.get_output_port(), ik.GetInputPort("X_AE_desired"))
    simulator = Simulator(builder.Build())
    ik_context = ik.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    ik.SetPositions(ik_context, s.q_above)
    worst, worst_angle = 0.0, 0.0
    for t in np.arange(0.1, s.end, 0.1):
        simulator.AdvanceTo(t)
        X = arm.grasp_pose(ik.GetOutputPort("joint_positions").Eval(ik_context))
        X_desired = poses.GetPose(t)
        worst = max(worst, float(np.linalg.norm(X.translation() - X_desired.translation())))
        worst_angle = max(worst_angle, (X.rotation().inverse() @ X_desired.rotation())
                          .ToAngleAxis().angle())
    return worst, worst_angle


def test_a_move_differential_ik_cannot_follow_gets_another_jaw_plan(tiago):
    """TIAGo turning a cup where it stands, from a branch with its wrist roll near its limit:
    IK finds every pose of the first jaw plan, but differential IK drives the wrist roll into
    its limit and sticks, 0.6 rad short of the turn. schedule_move rolls each plan out
    (motion.tracks) and takes one the integrator follows; the rollout agrees with the
    integrator itself on both."""
    from rearrange_drake.planning.motion import _schedule, move_geometry, move_jaw_plans, tracks
    move = Move(0, "cup", "tiago", (-0.3, 0.25, 1.049), (-0.2997, 0.2496, 6.2792), False)
    q_near_limit = np.array([0.285, 0.087, 1.021, -0.969, 2.169, 0.898, -0.76, 2.024])
    g = move_geometry(move.label, move.pick, move.place)
    first = _schedule(move, g, next(move_jaw_plans(move.label, move.pick, move.place, tiago,
                                                   q_near_limit, g)), 0.0)
    assert not tracks(tiago, first)
    assert _integrator_lag(tiago, first)[1] > 0.3
    chosen = schedule_move(move, tiago, 0.0, q_near_limit)
    assert chosen.tracked and tracks(tiago, chosen)
    worst, worst_angle = _integrator_lag(tiago, chosen)
    assert worst < 0.005 and worst_angle < 0.02


def test_tiago_lifts_a_remote_close_to_its_shoulder(tiago):
    """0.34 m from TIAGo's shoulder the arm is folded at its elbow limit and the torso does the
    lifting: with 0.07 m kept off both ends of the torso's range (a revolute joint's margin)
    no IK existed 2 cm above the grasp and the remote was reported as not movable."""
    from rearrange_drake.planning.arm_model import PRISMATIC_MARGIN
    from rearrange_drake.planning.motion import plan_move
    assert tiago.margins[0] == PRISMATIC_MARGIN and tiago.margins[1] > PRISMATIC_MARGIN
    _, jaws = plan_move("remote", (0.17, 0.22, 1.745), (-0.051, -0.031, 4.709), tiago,
                        tiago.home)
    assert jaws is not None


def test_a_carried_object_keeps_clear_of_the_arms_own_links(ur3):
    from rearrange_drake.planning import motion
    # A random table's cell phone near the UR3's base, to be turned by -2.7 rad on the way: the
    # turn the planner used to choose swung the phone's far end into the upper arm, which
    # knocked it out of the jaws.
    pick, place = (0.0573, -0.2170, 2.7183), (-0.0551, -0.2619, 6.2824)
    held = motion.held_box("cell phone")
    g = motion.plan_move("cell phone", pick, place, ur3, ur3.home)[0]
    args = (pick[2], place[2], ur3, [*g.pick_xy, g.z], [*g.place_xy, g.z], g.path, ur3.home,
            motion.APPROACH, g.carry)
    blind = motion.plan_jaws(*args)  # the check off
    assert blind is not None

    def worst(jaws):  # the smallest clearance along the carry, at carry height
        flip = math.remainder(jaws.pick_yaw - pick[2] - math.pi / 2, 2 * math.pi)
        turn, a = jaws.turn, jaws.pick_yaw
        q, lowest = jaws.q_above, math.inf
        for u in np.linspace(0.0, 1.0, 30):
            xy = [np.interp(u, np.linspace(0, 1, len(g.path)), g.path[:, k]) for k in range(2)]
            X = motion._top_down(xy, g.z + g.carry, a + u * turn)
            q = motion.solve_ik(ur3, X, q)
            lowest = min(lowest, motion.held_clearance(ur3, q, X, held, flip))
        return lowest

    assert worst(blind) < motion.HELD_CLEARANCE
    checked = motion.plan_jaws(*args, held)
    assert checked is None or worst(checked) >= motion.HELD_CLEARANCE


def test_an_object_no_arm_can_carry_to_its_buffer_stays_and_the_others_keep_off_it(
        ur3, monkeypatch):
    import rearrange_drake.planning.planner as planner
    from rearrange_drake.geometry import obb_corners, obbs_overlap
    from rearrange_drake.models import load_catalogue
    from rearrange_drake.planning.order import plan_order

    class ForkOnlyToItsGoal(Reach):  # as if a joint limit stopped every other way
        def carriers(self, label, pick, place):
            if label == "fork" and math.dist(place[:2], (0.06, -0.18)) > 1e-6:
                return []
            return super().carriers(label, pick, place)

    # An order that checks buffer spots for reach only (what the planner's own check, which
    # the order now makes too, may still miss): the fork's buffer leg comes to the planner.
    monkeypatch.setattr(planner, "plan_order",
                        lambda *a, carriable=None, **k: plan_order(*a, **k))
    objects = [_obj(0, "fork", (-0.06, -0.18), math.pi / 2),
               _obj(1, "knife", (0.06, -0.18), math.pi / 2)]
    slots = [GoalSlot("fork", (0.06, -0.18), math.pi / 2),
             GoalSlot("knife", (-0.06, -0.18), math.pi / 2)]
    obs, goal = _scene(objects, slots, [0, 1])
    plan = make_plan(obs, goal, ForkOnlyToItsGoal([ur3]))
    assert (0, "fork", "no arm can carry it to its buffer spot") in plan.unmovable
    assert all(m.object_index != 0 for m in plan.moves)
    fork = obb_corners((-0.06, -0.18), load_catalogue()["fork"].footprint(), math.pi / 2)
    for m in plan.moves:  # nothing is put down where the fork still stands
        size = load_catalogue()[m.label].footprint()
        assert not obbs_overlap(obb_corners(m.place[:2], size, m.place[2]), fork, 0.0)


def test_the_palm_coming_down_on_a_knife_must_clear_a_cup_not_a_fork():
    from rearrange_drake.planning.planner import palm_clear
    clear = palm_clear({"k": "knife", "c": "cup", "f": "fork"})
    knife = (-0.1, 0.01, 2.706)  # a random table's: the cup stood 8 cm from its grasp point
    cup, fork = (0.001, 0.052, 0.009), (0.001, 0.052, 2.706)
    assert not clear("k", knife, knife, {"k": knife, "c": cup})  # taller than the palm's underside
    assert clear("k", knife, knife, {"k": knife, "f": fork})  # flat: the palm passes over it
    assert clear("k", knife, knife, {"k": knife, "c": (0.15, 0.15, 0.0)})  # farther off


def test_tiago_crosses_a_change_of_branch_with_its_torso_up(tiago):
    from rearrange_drake.planning.motion import crossing_sink, transit_waypoints
    from rearrange_drake.systems.lfd_source import TRANSIT_Z, _transit
    # A random table's park after a fork's release: from the retreat above the fork to the
    # park beside the base, the elbow and wrist change branch; in joint space the gripper
    # swung down to 9 cm above the table, tilted 45 degrees, onto a cup.
    q_retreat = np.array([0.1355, 2.1131, 0.7533, 1.3344, 1.6267, -0.7589, 1.3593, -0.898])
    q_park = np.array([0.2497, 1.6597, 1.0208, -2.2302, 2.2862, -2.0179, 1.247, 0.9768])
    waypoints = transit_waypoints(tiago, q_retreat, q_park, TRANSIT_Z)
    assert crossing_sink(tiago, waypoints[1], waypoints[-2]) > 0.1  # the bare crossing
    assert max(q[0] for q in waypoints) > 0.33  # the torso goes up for it
    traj, end = _transit(waypoints, 0.0, tiago.plant.GetVelocityUpperLimits())
    start = tiago.grasp_pose(q_retreat).translation()
    lowest = math.inf
    for t in np.linspace(0.0, end, 200):
        p = tiago.grasp_pose(traj.value(t).ravel()).translation()
        if math.dist(p[:2], start[:2]) > 0.05:  # away from the rise above the fork
            lowest = min(lowest, p[2])
    assert lowest > TABLE_HEIGHT + 0.15  # was 0.09 above the table
