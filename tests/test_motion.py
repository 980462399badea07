"""motion: arm models and IK, reach, jaw plans, transits, move schedules and the rollout of
differential IK along them."""

import dataclasses as dc
import itertools
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import DifferentialInverseKinematicsIntegrator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from rearrange_drake.execution.executor import TRANSIT_Z
from rearrange_drake.execution.state import transit
from rearrange_drake.geometry import obb_corners, obbs_overlap
from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.motion import jaws
from rearrange_drake.motion.arm_model import (DIFF_IK_PERIOD, PRISMATIC_MARGIN, diff_ik_parameters,
                                              ik_branches, solve_ik, solve_top_down,
                                              top_down_rotation)
from rearrange_drake.motion.jaws import (APPROACH, ARM_TABLE_CLEARANCE, CARRY, FINGER_CLEARANCE,
                                         JAW_MARGIN, RELEASE_MARGIN, finger_footprints,
                                         jaw_opening, move_geometry, move_jaw_plans, plan_move)
from rearrange_drake.motion.reach import Reach
from rearrange_drake.motion.schedule import _schedule, follow, schedule_move
from rearrange_drake.motion.transit import (TRANSIT_CLEARANCE, TRANSIT_HEIGHT, TRANSIT_SINK,
                                            crossing_sink, held_up, transit_waypoints)
from rearrange_drake.scene import Move

KNIFE_MOVE = Move(0, "knife", "ur3", (0.06, -0.12, 2.0), (0.0, -0.2, math.pi / 2), False)


def test_move_schedule_shape(ur3):
    s = schedule_move(KNIFE_MOVE, ur3, 5.0, ur3.home)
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


def test_a_slid_grasp_holds_the_object_at_the_slid_point_all_the_way(ur3):
    from rearrange_drake.motion.grasp import grasp_point_xy
    knife = load_catalogue()["knife"]
    s = schedule_move(dc.replace(KNIFE_MOVE, grasp_slide=-0.01), ur3, 0.0, ur3.home)
    pick, place = KNIFE_MOVE.pick, KNIFE_MOVE.place
    np.testing.assert_allclose(s.poses[0].translation()[:2],
                               grasp_point_xy(knife, pick[:2], pick[2], -0.01), atol=1e-9)
    np.testing.assert_allclose(s.poses[-1].translation()[:2],
                               grasp_point_xy(knife, place[:2], place[2], -0.01), atol=1e-9)
    # 1 cm along the knife from where the unslid grasp comes down, at both ends.
    plain = schedule_move(KNIFE_MOVE, ur3, 0.0, ur3.home)
    for k in (0, -1):
        assert np.linalg.norm(s.poses[k].translation()[:2] -
                              plain.poses[k].translation()[:2]) == pytest.approx(0.01)


def test_shifted_schedule_keeps_its_shape(ur3):
    s = schedule_move(KNIFE_MOVE, ur3, 0.0, ur3.home)
    later = s.shifted(3.5)
    np.testing.assert_allclose(later.times, np.array(s.times) + 3.5)
    np.testing.assert_allclose(later.width_times, np.array(s.width_times) + 3.5)
    assert later.t_lift == pytest.approx(s.t_lift + 3.5) and later.poses == s.poses
    # Its joints (differential IK rolled out along it) too, the original left where it was.
    assert s.joints.start_time() == s.times[0] and s.joints.end_time() == pytest.approx(s.end)
    for t in np.linspace(s.times[0], s.end, 9):
        np.testing.assert_allclose(later.joints.value(t + 3.5), s.joints.value(t), atol=1e-12)


def test_a_transit_stays_high_where_the_arm_changes_its_branch(tiago):
    # TIAGo from above a placed apple to above the next pick: the two IK solutions lie on
    # different branches. Risen first (IK chains on each branch), the branch change happens
    # high up and the fingertips never go below where they start or end.
    q_from = solve_top_down(tiago, [-0.124, 0.014, 0.85], 0.3, tiago.home)
    q_to = solve_top_down(tiago, [-0.11, 0.13, 0.884], 1.2, tiago.home)
    assert np.max(np.abs(q_to - q_from)) > 2.0  # a branch change
    waypoints = transit_waypoints(tiago, q_from, q_to, TABLE_HEIGHT + TRANSIT_HEIGHT)
    np.testing.assert_allclose(waypoints[0], q_from)
    np.testing.assert_allclose(waypoints[-1], q_to)
    traj, end = transit(waypoints, 0.0, tiago)
    heights = [tiago.grasp_pose(traj.value(t).ravel()).translation()[2]
               for t in np.linspace(0.0, end, 50)]
    assert min(heights) > 0.85 - 0.005
    assert max(heights) > 0.85 + 0.08
    # An arm already where it is sent, above the transit height (a park): still a transit.
    q_high = waypoints[2]
    still = transit_waypoints(tiago, q_high, q_high, TABLE_HEIGHT + 0.1)
    assert len(still) == 2
    transit(still, 0.0, tiago)


def test_tiago_crosses_a_change_of_branch_with_its_torso_up(tiago):
    # A random table's park after a fork's release: from the retreat above the fork to the
    # park beside the base, the elbow and wrist change branch (in joint space the gripper
    # swung down to 9 cm above the table).
    q_retreat = np.array([0.1355, 2.1131, 0.7533, 1.3344, 1.6267, -0.7589, 1.3593, -0.898])
    q_park = np.array([0.2497, 1.6597, 1.0208, -2.2302, 2.2862, -2.0179, 1.247, 0.9768])
    waypoints = transit_waypoints(tiago, q_retreat, q_park, TRANSIT_Z)
    sink = crossing_sink(tiago, waypoints[1], waypoints[-2])
    assert sink > 0.1  # the bare crossing
    # The torso goes up for it by as much as the gripper would sink, as far as it goes (here
    # to the top: 0.35 m less its margin).
    top = tiago.upper[0] - tiago.margins[0]
    assert max(q[0] for q in waypoints) == pytest.approx(
        min(top, max(waypoints[1][0], waypoints[-2][0]) + sink), abs=1e-9)
    traj, end = transit(waypoints, 0.0, tiago)
    start = tiago.grasp_pose(q_retreat).translation()
    lowest = math.inf
    for t in np.linspace(0.0, end, 200):
        p = tiago.grasp_pose(traj.value(t).ravel()).translation()
        if math.dist(p[:2], start[:2]) > 0.05:  # away from the rise above the fork
            lowest = min(lowest, p[2])
    # Over the tallest object with its clearance, less the centimetre the spline strays.
    tallest = max(cls.height() for cls in load_catalogue().values())
    assert lowest > TABLE_HEIGHT + tallest + TRANSIT_CLEARANCE - 0.01


def test_ik_from_home_is_not_solved_twice(ur3, monkeypatch):
    """_ik_seeds leaves home out when the seed is home, the restarts the same: SNOPT from
    the same seed gives the same answer, a pose in reach or out of it, so the second solve
    only cost time (an unreachable grasp asked from home: two failures a yaw)."""
    from rearrange_drake.motion import arm_model
    seeds = arm_model._ik_seeds(ur3, ur3.home)
    other = arm_model._ik_seeds(ur3, ur3.home + 0.1)
    assert len(seeds) == 1 + arm_model.IK_RESTARTS and len(other) == len(seeds) + 1
    np.testing.assert_array_equal(other[1], ur3.home)
    for a, b in zip(seeds[1:], other[2:]):
        np.testing.assert_array_equal(a, b)
    here = ur3.grasp_pose(ur3.home)
    near = RigidTransform(here.rotation(), here.translation() + [0.03, 0.02, -0.02])
    far = RigidTransform(top_down_rotation(0.3), [0.0, 0.5, 0.76])  # 0.9 m from the base
    for X in (near, far):
        first, again = solve_ik(ur3, X, ur3.home), solve_ik(ur3, X, ur3.home)
        assert (first is None) == (again is None) == (X is far)
        assert first is None or np.array_equal(first, again)
    calls = []
    solve = arm_model.solve_ik
    monkeypatch.setattr(arm_model, "solve_ik",
                        lambda *args, **kw: calls.append(1) or solve(*args, **kw))
    assert arm_model.solve_top_down(ur3, far.translation(), 0.3, ur3.home) is None
    assert len(calls) == 2 * (1 + arm_model.IK_RESTARTS)


def test_ik_gives_the_turn_of_a_joint_nearest_the_seed(ur3, tiago):
    # mixed_two_arms: the UR3 parked, then sent above a pair of scissors. IK from a random
    # restart put the shoulder lift at 4.72 rad (-1.56 a turn less) and the last wrist at
    # -4.57 (1.71): the transit's straight joint-space line swung the gripper 10 cm into the
    # table, through a fork and a knife.
    from rearrange_drake.motion.arm_model import nearest_turn
    q_park = np.array([1.09, -2.05, 1.18, -0.7, -1.57, -0.48])
    far = np.array([-1.26, 4.72, 1.87, 1.27, 1.57, -4.57])
    near = nearest_turn(ur3, far, q_park)
    np.testing.assert_allclose(near, [-1.26, 4.72 - 2 * math.pi, 1.87, 1.27, 1.57,
                                      -4.57 + 2 * math.pi], atol=1e-12)
    np.testing.assert_allclose(ur3.grasp_pose(near).GetAsMatrix4(),
                               ur3.grasp_pose(far).GetAsMatrix4(), atol=1e-9)
    # Every branch IK gives for the scissors' approach lies within half a turn of the park.
    g, plan = plan_move("scissors", (0.11979, -0.269225, 0.172444),
                        (-0.05541, -0.132034, 1.57286), ur3, q_park)
    assert plan is not None and np.max(np.abs(plan.q_above - q_park)) <= math.pi
    waypoints = transit_waypoints(ur3, q_park, plan.q_above, TRANSIT_Z)
    lowest = min(ur3.grasp_pose((1 - u) * q0 + u * q1).translation()[2]
                 for q0, q1 in zip(waypoints, waypoints[1:]) for u in np.linspace(0, 1, 41))
    assert lowest > g.z + APPROACH - 0.005
    # A joint whose range is less than a turn keeps its value (TIAGo's torso and arm).
    q = tiago.home + 0.1
    np.testing.assert_array_equal(nearest_turn(tiago, q, q + 2 * math.pi), q)


def test_a_reused_ik_program_solves_as_a_fresh_one(ur3, tiago):
    # solve_ik re-poses one program per arm; a program built afresh for each pose (as solve_ik
    # did before) must give the same joints, bit for bit, or the same failure.
    from pydrake.math import RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    from rearrange_drake.motion.arm_model import motion_weights

    def fresh(arm, X, q_seed, tol=1e-4, angle=2e-3):
        ik = InverseKinematics(arm.plant)
        world, p = arm.plant.world_frame(), X.translation()
        ik.AddPositionConstraint(arm.grasp_frame, [0, 0, 0], world, p - tol, p + tol)
        ik.AddOrientationConstraint(arm.grasp_frame, RotationMatrix(), world, X.rotation(),
                                    angle)
        prog, lower, upper = ik.get_mutable_prog(), arm.lower + arm.margins, arm.upper - arm.margins
        prog.AddBoundingBoxConstraint(lower, upper, ik.q())
        seed = np.clip(q_seed, lower, upper)
        prog.AddQuadraticErrorCost(np.diag(motion_weights(arm)) * 0.01, seed, ik.q())
        prog.SetInitialGuess(ik.q(), seed)
        result = Solve(prog)
        return result.GetSolution(ik.q()) if result.is_success() else None

    rng = np.random.default_rng(3)
    outcomes = set()
    for arm in (ur3, tiago):
        for _ in range(12):
            X = RigidTransform(top_down_rotation(rng.uniform(-math.pi, math.pi)),
                               [rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3),
                                TABLE_HEIGHT + rng.uniform(0.0, 0.4)])
            seed = rng.uniform(arm.lower, arm.upper)
            expected, got = fresh(arm, X, seed), solve_ik(arm, X, seed)
            outcomes.add(expected is None)
            if expected is None:
                assert got is None
            else:
                np.testing.assert_array_equal(got, expected)
    assert outcomes == {True, False}  # solutions and failures both compared


def test_follow_ik_solves_a_chain_as_solve_ik_does(ur3, tiago, monkeypatch):
    # Jaw plans follow a move's poses CHECK_STEP apart with follow_ik (Gauss-Newton); each
    # answer must be a solution of solve_ik's problem: the pose within its tolerance, the
    # joints inside the limits less margins, next to SNOPT's from the same seed.
    from pydrake.math import RotationMatrix

    from rearrange_drake.motion import arm_model

    snopt_calls = []
    solve = arm_model.solve_ik
    monkeypatch.setattr(arm_model, "solve_ik", lambda *a, **k: (snopt_calls.append(1),
                                                               solve(*a, **k))[1])
    rng = np.random.default_rng(5)
    gaps, solved = [], 0
    for arm, y in ((ur3, -0.05), (tiago, 0.1)):
        for _ in range(6):
            pick = np.array([rng.uniform(-0.25, 0.25), y + rng.uniform(-0.1, 0.1)])
            place = np.array([rng.uniform(-0.25, 0.25), y + rng.uniform(-0.1, 0.1)])
            yaw, turn = rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5)
            q = next(ik_branches(arm, RigidTransform(top_down_rotation(yaw),
                                                     [*pick, TABLE_HEIGHT + 0.13]), arm.home))
            for u in np.linspace(0.0, 1.0, 20)[1:]:
                X = RigidTransform(top_down_rotation(yaw + u * turn),
                                   [*(pick + u * (place - pick)), TABLE_HEIGHT + 0.13])
                snopt_calls.clear()
                got, expected = arm_model.follow_ik(arm, X, q), solve(arm, X, q)
                assert (got is None) == (expected is None)
                if got is None:
                    break
                solved += 1
                X_got = arm.grasp_pose(got)
                assert np.max(np.abs(X_got.translation() - X.translation())) <= 1e-4 + 1e-8
                R = X_got.rotation().inverse() @ X.rotation()
                assert R.ToAngleAxis().angle() <= 2e-3 + 1e-8  # (SNOPT: on the bound)
                assert np.all(got >= arm.lower + arm.margins)
                assert np.all(got <= arm.upper - arm.margins)
                if not snopt_calls:  # Gauss-Newton's own answer
                    gaps.append(np.max(np.abs(got - expected)))
                q = expected
    assert solved >= 150 and len(gaps) >= 0.9 * solved  # SNOPT only where Newton fails
    assert np.median(gaps) < 0.01 and max(gaps) < 0.05


def test_a_transit_that_folds_the_fingers_into_the_arm_is_not_preferred(ur3):
    # random_both_2 of the dense tables: from its park the UR3 was sent to a folded-back
    # branch above a lone cell phone (shoulder pan 2.95, lift -2.7 to -2.95, elbow +-0.24);
    # on the way the open fingers ran into its upper arm and forearm and jammed there, 20 cm
    # above the phone, and the grasp closed on nothing, three times.
    from rearrange_drake.motion.jaws import SELF_CLEARANCE
    from rearrange_drake.motion.schedule import transit_self_clearance
    park = np.array([1.094, -2.05, 1.177, -0.699, -1.567, -0.477])
    folded = np.array([2.948, -2.734, -0.236, 1.401, -1.57, -0.338])  # what was chosen
    move = Move(0, "cell phone", "ur3", (0.17748, -0.09921, 0.14498),
                (0.16951, -0.09789, 0.0), False)
    assert transit_self_clearance(ur3, park, folded) < SELF_CLEARANCE
    g = move_geometry(move.label, move.pick, move.place)
    above = jaws._top_down(g.pick_xy, g.z + APPROACH, 0.0).translation()
    np.testing.assert_allclose(ur3.grasp_pose(folded).translation(), above, atol=0.01)
    chosen = schedule_move(move, ur3, 0.0, park)
    assert chosen.tracked
    assert transit_self_clearance(ur3, park, chosen.q_above) >= SELF_CLEARANCE
    # Every branch a jaw plan starts from keeps its links off the gripper there.
    for plan in move_jaw_plans(move.label, move.pick, move.place, ur3, park, g):
        assert ur3.gripper_clearance(plan.q_above) >= SELF_CLEARANCE


def test_a_carry_path_is_fitted_once(monkeypatch):
    # Imagination's doable check, the planner and the executor all ask for a move's path; the
    # TPGMM is fitted once and the path handed out read-only, the same as a fresh fit.
    from rearrange_drake.lfd.table_paths import lfd_path
    pick, place = np.array([0.0512, -0.2101]), np.array([-0.1307, -0.1553])
    fresh = lfd_path(pick, place)
    fits = []
    monkeypatch.setattr(jaws, "lfd_path", lambda a, b: fits.append(1) or lfd_path(a, b))
    jaws._carry_path.cache_clear()
    first = jaws.carry_path(pick, place)
    again = jaws.carry_path(list(pick), tuple(place))
    assert len(fits) == 1 and again is first
    np.testing.assert_array_equal(first, fresh)
    with pytest.raises(ValueError):
        first[0, 0] = 1.0
    jaws._carry_path.cache_clear()


@pytest.mark.parametrize("arm_name", ["ur3", "tiago"])
def test_the_surface_distance_skips_only_what_cannot_be_nearer(arm_name, request):
    # ArmModel.surface_distance reads only the cells of the links that could be nearer than
    # the best found: it must give what distance_to_box over every dense surface point gives,
    # for the gripper's box, a carried object's box and several neighbours' boxes at once.
    from rearrange_drake.geometry import distance_to_box
    from rearrange_drake.motion.arm_model import GRIPPER_BOX
    arm = request.getfixturevalue(arm_name)
    rng = np.random.default_rng(3)
    boxes = [(RigidTransform(RotationMatrix.MakeZRotation(rng.uniform(-3, 3)),
                             [*rng.uniform(-0.3, 0.3, 2), 0.0]).inverse(),
              np.array([-0.04, -0.02, TABLE_HEIGHT]), np.array([0.04, 0.02, TABLE_HEIGHT + 0.1]))
             for _ in range(3)]
    near = 0
    for _ in range(60):
        q = rng.uniform(arm.lower + arm.margins, arm.upper - arm.margins)
        X_GW = arm.grasp_pose(q).inverse()
        full = distance_to_box(X_GW.multiply(arm.dense_surface(
            q, arm.gripper_reach_bodies).T).T, *GRIPPER_BOX)
        assert arm.gripper_clearance(q) == full
        for cap in (0.01, 0.05):  # capped: min(distance, cap), even where no point is read
            assert arm.gripper_clearance(q, cap) == min(full, cap)
        near += full < 0.05
        points = arm.dense_surface(q, arm.table_bodies)
        full = min(distance_to_box(X_FW.multiply(points.T).T, lo, hi) for X_FW, lo, hi in boxes)
        assert arm.surface_distance(q, boxes, arm.table_bodies) == pytest.approx(full, abs=1e-12)
        assert arm.surface_distance(q, boxes, arm.table_bodies, 0.05) == pytest.approx(
            min(full, 0.05), abs=1e-12)
    assert near >= 3  # (the cases include arms folded near their gripper)
    assert arm.surface_distance(arm.home, []) == math.inf
    assert arm.surface_distance(arm.home, [], cap=0.01) == 0.01  # min(inf, cap)


def test_a_wrist_turned_the_other_way_round_keeps_the_fingers_off_the_arm(ur3):
    # Dense random_both_0: from above a banana (wrist 2 at +pi/2) the UR3 went for a cup
    # beside its base; every jaw plan's IK branch had wrist 2 half a turn away (+3 pi/2), and
    # turning it that way round swung the open fingers into the forearm, where they jammed
    # (6 arm self-contacts, the grasp closed on nothing). Turned the other way round, to
    # -pi/2, the same poses are reached with the fingers 48 mm off the arm.
    from rearrange_drake.motion.jaws import SELF_CLEARANCE
    from rearrange_drake.motion.schedule import transit_self_clearance, turned_twins
    q_seed = np.array([-3.648159, -1.882722, -1.738512, -1.089256, 1.570795, -5.214521])
    move = Move(0, "cup", "ur3", (-0.102067, -0.226258, -1.749819),
                (-0.101877, -0.226166, -0.011766), False)
    g = move_geometry(move.label, move.pick, move.place)
    plans = list(itertools.islice(move_jaw_plans(move.label, move.pick, move.place, ur3,
                                                 q_seed, g), 4))
    assert plans and all(transit_self_clearance(ur3, q_seed, p.q_above) < SELF_CLEARANCE
                         for p in plans)
    for plan in plans:  # a twin is the same grasp pose, one joint a whole turn away
        for twin in turned_twins(ur3, q_seed, plan):
            assert np.count_nonzero(np.abs(twin.q_above - plan.q_above) > 1e-9) == 1
            np.testing.assert_allclose(ur3.grasp_pose(twin.q_above).GetAsMatrix4(),
                                       ur3.grasp_pose(plan.q_above).GetAsMatrix4(), atol=1e-9)
    chosen = schedule_move(move, ur3, 0.0, q_seed)
    assert chosen.tracked
    assert transit_self_clearance(ur3, q_seed, chosen.q_above) >= SELF_CLEARANCE


def test_a_move_differential_ik_follows_folded_is_not_tracked(ur3):
    # random_ur3_2 of the dense tables: a phone's IK chain kept the UR3's links 47 mm off its
    # gripper, but differential IK, following the same poses at full pace, turned the elbow
    # over (0.34 -> -2.01) and set the phone down with the fingers against the upper arm;
    # the rollout passed it (the pose was followed), and the next move's transit began folded.
    from rearrange_drake.motion.jaws import SELF_CLEARANCE
    q_seed = np.array([0.437, -1.256, 1.735, -2.051, -1.571, -4.276])
    move = Move(0, "cell phone", "ur3", (-0.26, 0.04, 4.28842), (-0.17262, -0.15926, 1.57079),
                False)
    g = move_geometry(move.label, move.pick, move.place)
    plan = next(p for p in move_jaw_plans(move.label, move.pick, move.place, ur3, q_seed, g)
                if abs(p.q_above[5] + 3.989) < 0.01)  # the jaw plan the run took
    assert ur3.gripper_clearance(plan.q_above) >= SELF_CLEARANCE
    assert follow(ur3, _schedule(move, g, plan, 0.0, 1.0, ur3)) is None
    chosen = schedule_move(move, ur3, 0.0, q_seed)
    assert chosen.tracked  # slower, or by another plan, it keeps clear


def test_a_crossing_the_lift_cannot_lift_enough_rises_higher(tiago):
    # From above a cup TIAGo has just set down (its torso at the top already) to above a
    # remote on another branch: with the torso raised as far as it goes the crossing still
    # swung the fingertips 6.4 cm under the transit height, onto an apple 8 cm tall. Both ends
    # rise further instead, and the fingertips keep within TRANSIT_SINK of the transit height.
    q_from = np.array([0.3296, 1.2022, 0.8663, 0.8691, 2.1275, -0.7096, 0.7105, 1.3224])
    q_to = np.array([0.1981, 1.0773, 1.0208, -1.5033, 2.2862, 0.8741, -0.9457, -0.2941])
    assert q_from[0] > tiago.upper[0] - tiago.margins[0] - 0.02  # the torso near its top
    waypoints = transit_waypoints(tiago, q_from, q_to, TRANSIT_Z)
    crossing = waypoints[1:-1]
    assert max(tiago.grasp_pose(q).translation()[2] for q in crossing) > TRANSIT_Z + 0.04
    lowest = min(tiago.grasp_pose((1 - u) * q0 + u * q1).translation()[2]
                 for q0, q1 in zip(crossing, crossing[1:]) for u in np.linspace(0, 1, 41))
    assert lowest > TRANSIT_Z - TRANSIT_SINK


def _lowest_corner(arm, q0, q1):
    """The open gripper's lowest bottom corner (fingers' outer edges) along a joint line."""
    corners = [[x, y, 0.0] for x in (-0.011, 0.011) for y in (-0.0525, 0.0525)]
    return min(min(X.multiply(np.array(c))[2] for c in corners)
               for X in (arm.grasp_pose((1 - u) * q0 + u * q1) for u in np.linspace(0, 1, 41)))


def test_a_crossing_that_tilts_the_gripper_down_is_held_up(tiago):
    # random_both_3 of the dense tables: TIAGo had set a spoon down with differential IK
    # leaving its wrist past the working limits, so no IK step rose from there; the transit
    # took the low pose as its floor, and the crossing over the table, the gripper tilted 23
    # degrees, hung a finger 8.7 cm above the table through a row of cups 9 cm tall (two
    # knocked over). Now the torso lifts the arm straight up where IK cannot, the sink is
    # measured at the gripper's lowest corner on every leg, and the crossing keeps the
    # fingers 2 cm over the tallest object.
    q_from = np.array([0.288, 1.611, 1.091, -0.509, 2.254, -2.05, 0.51, -1.402])
    q_to = np.array([0.241, 1.445, 0.671, 1.35, 1.892, -0.609, 1.202, -0.55])
    assert q_from[2] > tiago.upper[2] - tiago.margins[2]  # past its working limit
    tallest = max(cls.height() for cls in load_catalogue().values())
    waypoints = transit_waypoints(tiago, q_from, q_to, TRANSIT_Z)
    crossing = waypoints[1:-1]
    assert min(_lowest_corner(tiago, q0, q1) for q0, q1 in zip(crossing, crossing[1:])) > \
        TABLE_HEIGHT + tallest + 0.02
    # A leg whose line tilts the gripper down gets via waypoints that hold it up.
    high = np.array([0.34, 1.611, 1.091, -0.509, 2.254, -2.05, 0.51, -1.402])
    across = np.array([0.311, 1.452, 0.683, 1.37, 1.88, -0.626, 1.222, -0.542])
    assert crossing_sink(tiago, high, across) > 2 * TRANSIT_SINK
    legs = [high, *held_up(tiago, high, across, TRANSIT_Z), across]
    assert len(legs) > 2
    assert all(crossing_sink(tiago, q0, q1) <= TRANSIT_SINK for q0, q1 in zip(legs, legs[1:]))


def test_a_transit_rises_only_to_clear_the_tallest_object(tiago):
    # From above one flat object to above another on the same branch: the fingertips rise
    # from the approach (10 cm above the grasp) only to the transit height, which clears the
    # catalogue's tallest object (a cup, 9 cm) by TRANSIT_SINK + TRANSIT_CLEARANCE; TIAGo's
    # torso, which the folded arm rises on, moves at most that rise (at 0.056 m/s, a second).
    tallest = max(cls.height() for cls in load_catalogue().values())
    assert TRANSIT_HEIGHT == pytest.approx(tallest + TRANSIT_SINK + TRANSIT_CLEARANCE)
    assert TRANSIT_HEIGHT < 0.16
    z = TABLE_HEIGHT + 0.003 + APPROACH
    q_from = solve_top_down(tiago, [0.17, 0.22, z], 0.0, tiago.home)
    q_to = solve_top_down(tiago, [0.2, 0.04, z], 0.0, q_from)
    waypoints = transit_waypoints(tiago, q_from, q_to, TRANSIT_Z)
    rise = TRANSIT_Z - z
    assert max(abs(q[0] - q_from[0]) for q in waypoints) < rise + 0.005
    heights = [tiago.grasp_pose(q).translation()[2] for q in waypoints[1:-1]]
    assert max(heights) == pytest.approx(TRANSIT_Z, abs=0.03)


def test_tiago_raises_its_torso_only_as_far_as_a_crossing_needs(tiago):
    # From above one pick to above another on another branch: the bare crossing would let the
    # gripper sink 4.4 cm; the torso rises by that, not to the top, and the gripper keeps
    # within TRANSIT_SINK of the crossing's height.
    q_from = np.array([0.2556, 1.4123, 1.0208, 0.6079, 2.0138, -1.1023, 0.7192, 0.2946])
    q_to = np.array([0.2335, 0.779, 0.7115, -0.5329, 1.3335, -2.0244, 1.0691, -0.5952])
    waypoints = transit_waypoints(tiago, q_from, q_to, TRANSIT_Z)
    sink = crossing_sink(tiago, waypoints[1], waypoints[-2])
    assert TRANSIT_SINK < sink < 0.06
    torso = max(q[0] for q in waypoints)
    assert torso == pytest.approx(max(waypoints[1][0], waypoints[-2][0]) + sink)
    assert torso < tiago.upper[0] - tiago.margins[0] - 0.02
    traj, end = transit(waypoints, 0.0, tiago)
    lowest = min(tiago.grasp_pose(traj.value(t).ravel()).translation()[2]
                 for t in np.linspace(0.0, end, 200)
                 if 0.25 * end < t < 0.75 * end)  # the crossing, not the rise and fall
    assert lowest > TRANSIT_Z - TRANSIT_SINK


def test_tiago_keeps_its_shoulder_off_the_table(tiago):
    # Reaching across the table to its near right with the torso all the way down, the
    # shoulder's link lies on the table top.
    q = solve_top_down(tiago, [0.286, 0.01, TABLE_HEIGHT + 0.005], 0.0, tiago.home)
    assert q is not None and tiago.table_clearance(q) >= ARM_TABLE_CLEARANCE
    low = q.copy()
    low[0] = 0.0  # torso all the way down
    assert tiago.table_clearance(low) < ARM_TABLE_CLEARANCE
    assert tiago.lower[0] >= 0.06 and tiago.upper[0] == pytest.approx(0.35)


def test_ik_branches_are_distinct_solutions_of_the_same_pose(ur3):
    pose = RigidTransform(top_down_rotation(0.4), [0.1, -0.15, TABLE_HEIGHT + 0.1])
    branches = list(ik_branches(ur3, pose, ur3.home))
    assert len(branches) >= 2
    for k, q in enumerate(branches):
        np.testing.assert_allclose(ur3.grasp_pose(q).translation(), pose.translation(), atol=2e-4)
        assert all(np.max(np.abs(q - other)) > 1.0 for other in branches[:k])


def test_jaws_open_narrower_beside_a_neighbour():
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
    """Drake's differential IK integrator (with the parameters execution's rollout uses),
    kinematically, along a schedule from its q_above: the worst position (m) and angle (rad)
    it falls behind."""
    poses = s.pose_trajectory()
    worst, worst_angle = 0.0, 0.0
    for t, q in _integrator_joints(arm, s, np.arange(0.1, s.end, 0.1)):
        X, X_desired = arm.grasp_pose(q), poses.GetPose(t)
        worst = max(worst, float(np.linalg.norm(X.translation() - X_desired.translation())))
        worst_angle = max(worst_angle, (X.rotation().inverse() @ X_desired.rotation())
                          .ToAngleAxis().angle())
    return worst, worst_angle


def _integrator_joints(arm, s, times):
    """(t, joints) of Drake's DifferentialInverseKinematicsIntegrator run kinematically along
    the schedule's poses from its q_above, at each of the increasing times (its updates up to
    and including t applied)."""
    poses = s.pose_trajectory()

    class Command(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareAbstractOutputPort(
                "X", lambda: AbstractValue.Make(RigidTransform()),
                lambda c, o: o.set_value(poses.GetPose(min(c.get_time(), s.end))))

    builder = DiagramBuilder()
    ik = builder.AddSystem(DifferentialInverseKinematicsIntegrator(
        arm.plant, arm.plant.world_frame(), arm.grasp_frame, DIFF_IK_PERIOD,
        diff_ik_parameters(arm)))
    command = builder.AddSystem(Command())
    builder.Connect(command.get_output_port(), ik.GetInputPort("X_AE_desired"))
    simulator = Simulator(builder.Build())
    ik_context = ik.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    ik.SetPositions(ik_context, s.q_above)
    for t in times:
        simulator.AdvanceTo(t + 1e-6)
        yield t, ik.GetOutputPort("joint_positions").Eval(ik_context).copy()


def test_a_moves_joint_command_is_drakes_differential_ik_rolled_out(ur3, tiago):
    """What the arm is commanded during a move (MoveSchedule.joints, motion.schedule.follow)
    is what Drake's differential IK integrator does along the move's poses, step by step:
    the rollout replaces the integrator in the diagram, so it must not drift from it."""
    banana = Move(0, "banana", "tiago", (0.2, 0.04, 0.349), (0.11, 0.095, 4.707), False)
    for arm, move in ((ur3, KNIFE_MOVE), (tiago, banana)):
        s = schedule_move(move, arm, 0.0, arm.home)
        assert s.tracked
        np.testing.assert_array_equal(s.joints.value(0.0)[:, 0], s.q_above)
        for t, q in _integrator_joints(arm, s, np.arange(DIFF_IK_PERIOD, s.end, DIFF_IK_PERIOD)):
            here = s.joints.value(t)[:, 0]
            assert np.abs(here - q).max() < 5e-3, (arm.name, t)
            gap = arm.grasp_pose(here).translation() - arm.grasp_pose(q).translation()
            assert np.linalg.norm(gap) < 5e-4, (arm.name, t)


def test_a_move_differential_ik_cannot_follow_is_slowed_or_replaced_until_it_can(tiago,
                                                                                  monkeypatch):
    """TIAGo turning a cup where it stands, from a branch with its wrist roll near its limit.
    The IK chain of every jaw plan now runs on to the retreat (the plan that drove the wrist
    roll into its limit there is no longer offered); at full pace differential IK still lags
    the one left, and schedule_move slows it until the rollout (motion.schedule.follow)
    follows it. The rollout agrees with Drake's integrator on both. (Timed for 0.9 of the
    rated joint speeds and segments of 0.2 s at least, where full pace lags on this move; the
    mechanism, not the timing: with follow_ik's chain the move's joint travel changed a little
    and at half the speeds full pace came to track.)"""
    import rearrange_drake.motion.schedule as schedule
    monkeypatch.setattr(schedule, "JOINT_SPEED_SHARE", 0.9)
    monkeypatch.setattr(schedule, "MIN_SEGMENT", 0.2)
    move = Move(0, "cup", "tiago", (-0.3, 0.25, 1.049), (-0.2997, 0.2496, 6.2792), False)
    q_near_limit = np.array([0.285, 0.087, 1.021, -0.969, 2.169, 0.898, -0.76, 2.024])
    g = move_geometry(move.label, move.pick, move.place)
    plan = next(move_jaw_plans(move.label, move.pick, move.place, tiago, q_near_limit, g))
    fast = _schedule(move, g, plan, 0.0, 1.0, tiago)
    assert follow(tiago, fast) is None
    assert _integrator_lag(tiago, fast)[0] > 0.005
    chosen = schedule_move(move, tiago, 0.0, q_near_limit)
    assert chosen.tracked and follow(tiago, chosen) is not None and chosen.end > fast.end
    worst, worst_angle = _integrator_lag(tiago, chosen)
    assert worst < 0.005 and worst_angle < 0.02


def test_tiago_lifts_a_remote_close_to_its_shoulder(tiago):
    """0.34 m from TIAGo's shoulder the arm is folded at its elbow limit and the torso does the
    lifting: with 0.07 m kept off both ends of the torso's range (a revolute joint's margin)
    no IK exists 2 cm above the grasp."""
    assert tiago.margins[0] == PRISMATIC_MARGIN and tiago.margins[1] > PRISMATIC_MARGIN
    _, plan = plan_move("remote", (0.17, 0.22, 1.745), (-0.051, -0.031, 4.709), tiago,
                        tiago.home)
    assert plan is not None


def test_a_carried_object_keeps_clear_of_the_arms_own_links(ur3):
    # A random table's cell phone near the UR3's base, to be turned by -2.7 rad on the way:
    # without the check, the turn swings the phone's far end into the upper arm.
    pick, place = (0.0573, -0.2170, 2.7183), (-0.0551, -0.2619, 6.2824)
    held = jaws.held_box("cell phone")
    g = jaws.plan_move("cell phone", pick, place, ur3, ur3.home)[0]
    args = (pick[2], place[2], ur3, [*g.pick_xy, g.z], [*g.place_xy, g.z], g.path, ur3.home,
            jaws.APPROACH, g.carry)
    blind = jaws.plan_jaws(*args)  # the check off
    assert blind is not None

    def worst(plan):  # the smallest clearance along the carry, at carry height
        flip = math.remainder(plan.pick_yaw - pick[2] - math.pi / 2, 2 * math.pi)
        turn, a = plan.turn, plan.pick_yaw
        q, lowest = plan.q_above, math.inf
        for u in np.linspace(0.0, 1.0, 30):
            xy = [np.interp(u, np.linspace(0, 1, len(g.path)), g.path[:, k]) for k in range(2)]
            X = jaws._top_down(xy, g.z + g.carry, a + u * turn)
            q = solve_ik(ur3, X, q)
            lowest = min(lowest, jaws.held_clearance(ur3, q, X, held, flip))
        return lowest

    assert worst(blind) < jaws.HELD_CLEARANCE
    checked = jaws.plan_jaws(*args, held)
    assert checked is None or worst(checked) >= jaws.HELD_CLEARANCE


def test_reach_answers_for_points_and_objects_alike(ur3):
    reach = Reach([ur3])
    assert reach.point_reachable((0.0, -0.15))
    assert not reach.point_reachable((0.45, 0.3))  # the far corner, 0.86 m from the shoulder
    assert reach.arms_for("knife", (0.06, -0.12, 2.0)) == ["ur3"]
    assert reach.arms_for("knife", (0.45, 0.3, 0.0)) == []


def test_every_segment_of_a_schedule_is_smooth_and_within_the_speed_limit(ur3):
    from rearrange_drake.motion.schedule import SPEED
    s = schedule_move(KNIFE_MOVE, ur3, 0.0, ur3.home)
    traj = s.pose_trajectory()
    ts = np.linspace(0.0, s.end, 4000)
    p = np.array([traj.GetPose(t).translation() for t in ts])
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(ts)
    assert v.max() <= SPEED * 1.01
    for t in (s.width_times[1], s.width_times[2], s.end):  # at rest at each checkpoint
        k = int(np.searchsorted(ts, t))
        assert v[max(k - 2, 0):k].max() < 0.1 * SPEED


def test_ik_keeps_tiagos_slow_torso_where_it_is(tiago):
    """TIAGo's torso moves at 0.07 m/s, its arm joints at about 2 rad/s: of the postures that
    reach a pose, IK takes one that leaves the torso where the seed has it."""
    from rearrange_drake.motion.arm_model import motion_weights
    weights = motion_weights(tiago)
    assert weights[0] > 100 * weights[1:].max()
    q = solve_top_down(tiago, [-0.1, 0.15, TABLE_HEIGHT + 0.1], 0.4, tiago.home)
    for xy in ([0.05, 0.1], [-0.2, 0.2], [0.1, 0.05]):
        q_next = solve_top_down(tiago, [*xy, TABLE_HEIGHT + 0.1], 0.4, q)
        assert q_next is not None and abs(q_next[0] - q[0]) < 0.01, xy


def test_the_jaws_let_go_narrower_beside_a_neighbour():
    from rearrange_drake.motion.jaws import MIN_RELEASE_MARGIN, release_opening
    width = load_catalogue()["fork"].grasp.width
    fork = (0.0, 0.0, 0.0)  # along x: the fingers open along y
    assert release_opening("fork", fork) == pytest.approx(width + RELEASE_MARGIN)
    # A knife set 3.8 cm beside it (a tight row): the fingers open only as far as keeps them
    # FINGER_CLEARANCE off it.
    knife = obb_corners([-0.03, 0.038], load_catalogue()["knife"].footprint(), 0.0)
    opening = release_opening("fork", fork, [knife])
    assert width + MIN_RELEASE_MARGIN <= opening < width + RELEASE_MARGIN
    assert not any(obbs_overlap(f, knife, FINGER_CLEARANCE)
                   for f in finger_footprints("fork", fork, opening))


def test_a_move_keeps_the_arms_links_off_its_neighbours(ur3):
    """The UR3 stands at the table's edge, its forearm low over what lies near its base: a
    cup under the forearm of the first jaw plans (its links come within 2 mm of the cup's
    box) has the move take one of the plans whose links stay LINK_CLEARANCE off it."""
    from rearrange_drake.motion.jaws import LINK_CLEARANCE
    move = Move(0, "knife", "ur3", (0.1, -0.2, 1.2), (-0.15, -0.18, 1.57), False)
    g = move_geometry(move.label, move.pick, move.place)
    plans = list(move_jaw_plans(move.label, move.pick, move.place, ur3, ur3.home, g))
    assert all(p.link_clearance == math.inf for p in plans)  # no neighbours given
    cup = ("cup", (-0.097, -0.28, 0.0))
    with_cup = list(move_jaw_plans(move.label, move.pick, move.place, ur3, ur3.home, g, [cup]))
    clearances = [p.link_clearance for p in with_cup]
    assert clearances[0] < 0.005 and max(clearances) > 2 * LINK_CLEARANCE
    chosen = schedule_move(dc.replace(move, neighbours=(cup,)), ur3, 0.0, ur3.home)
    (used,) = [p for p in with_cup if np.allclose(p.q_above, chosen.q_above)]
    assert used.link_clearance >= LINK_CLEARANCE
    # The chain's clearance (each step's capped at the nearest so far) is the least of its
    # steps' clearances, each measured alone, to the bit.
    from rearrange_drake.motion.jaws import _follows, neighbour_clearance
    poses = [ur3.grasp_pose(q) for q in np.linspace(ur3.home, used.q_above, 12)]
    chain = _follows(ur3, poses, ur3.home)
    assert neighbour_clearance(ur3, chain, [cup]) == min(
        neighbour_clearance(ur3, [q], [cup]) for q in chain)


def test_a_push_schedule_slides_the_object_along_its_length(ur3):
    """A push (scene.Move.push) of a phone 5 cm along its length: the jaws stay closed; the
    fingertips come down PUSH_GAP behind its -x end to PUSH_HEIGHT, slide along its axis
    until it stands at the place, and rise; differential IK follows it."""
    from rearrange_drake.motion.push import PUSH_GAP, PUSH_HEIGHT, pusher_xy
    from rearrange_drake.motion.schedule import schedule_push
    pick = (0.05, -0.15, 0.3)
    place = (0.05 + 0.05 * math.cos(0.3), -0.15 + 0.05 * math.sin(0.3), 0.3)
    move = Move(0, "cell phone", "ur3", pick, place, True, opening=0.0, release=0.0,
                push=True)
    s = schedule_push(move, ur3, 0.0, ur3.home)
    assert s is not None and s.tracked and s.widths == [0.0]
    xyz = np.array([p.translation() for p in s.poses])
    low = np.flatnonzero(np.isclose(xyz[:, 2], TABLE_HEIGHT + PUSH_HEIGHT, atol=1e-9))
    assert xyz[:, 2].min() == pytest.approx(TABLE_HEIGHT + PUSH_HEIGHT)
    cls = load_catalogue()["cell phone"]
    start, end = pusher_xy(cls, pick, 1.0, 0.0), pusher_xy(cls, pick, 1.0, PUSH_GAP + 0.05)
    assert np.allclose(xyz[low[0], :2], start) and np.allclose(xyz[low[-1], :2], end)
    axis = np.array([math.cos(0.3), math.sin(0.3)])
    slide = xyz[low[0]:low[-1] + 1, :2] - start  # along the phone's axis only
    assert np.allclose(slide - np.outer(slide @ axis, axis), 0.0, atol=1e-9)
    assert xyz[0, 2] == pytest.approx(xyz[-1, 2]) and xyz[0, 2] > xyz[low[0], 2] + 0.05


def test_a_push_keeps_the_palm_off_a_tall_neighbour():
    """The closed fingers of a book's push pass an orange with room to spare, but the palm
    above them, 6.4 cm up, would meet it (dense random_tiago_2: TIAGo's palm pushed an orange
    2.2 mm while pushing a book): that push is not clear; a fork there is passed under."""
    from rearrange_drake.motion.push import push_clear, pusher_xy
    book = (0.0, -0.15, 0.0)
    start = pusher_xy(load_catalogue()["book"], book, 1.0, 0.0)  # behind its -x end
    beside = (start[0], start[1] + 0.07, 0.0)  # 7 cm across: off the fingers, under the palm
    assert not push_clear("book", book, 1.0, 0.03, [("orange", beside)])
    assert push_clear("book", book, 1.0, 0.03, [("fork", beside)])
