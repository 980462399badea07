"""The LeafSystems on their own (FixValue on the inputs, Eval the outputs, as Drake's own
custom_test.py does), and the rearrangement embedded in a user's diagram."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from conftest import ROOT, observed, scene
from rearrange_drake.motion.reach import Reach
from rearrange_drake.motion.schedule import TRACK_PATH_TOLERANCE
from rearrange_drake.rearrangement import add_rearrangement
from rearrange_drake.robots import GRIPPER
from rearrange_drake.run import build_simulation
from rearrange_drake.scenario import load_scenario
from rearrange_drake.scene import GoalSlot, Plan
from rearrange_drake.station import make_station
from rearrange_drake.systems.imagination import no_goal
from rearrange_drake.systems.lfd_source import LfdTrajectorySource
from rearrange_drake.systems.planner import PlannerSystem


def _fix_arm(system, context, arm, q, width=GRIPPER.stroke):
    nv = arm.plant.num_velocities()
    system.GetInputPort("ur3.state").FixValue(context, np.concatenate([q, np.zeros(nv)]))
    system.GetInputPort("ur3.gripper_state").FixValue(context, [width, 0.0])


def test_lfd_source_holds_home_then_parks_and_asks_for_a_capture(ur3):
    source = LfdTrajectorySource({"ur3": ur3}, {"ur3": [ur3.grasp_pose(ur3.home)]})
    context = source.CreateDefaultContext()
    source.GetInputPort("plan").FixValue(context, AbstractValue.Make(Plan((), 0)))
    _fix_arm(source, context, ur3, ur3.home)
    np.testing.assert_array_equal(source.GetOutputPort("ur3.joint_command").Eval(context),
                                  ur3.home)
    assert source.GetOutputPort("ur3.gripper_width").Eval(context)[0] == GRIPPER.stroke
    assert source.GetOutputPort("capture_request").Eval(context)[0] == 0
    assert source.GetOutputPort("done").Eval(context)[0] == 0
    simulator = Simulator(source, context)
    simulator.AdvanceTo(0.001)  # the update at t = 0 parks the arm
    assert source.execution(context).parked == ("ur3",)
    assert source.execution(context).command("ur3").in_transit(0.001)
    # In a transit the commanded grasp-frame pose is the joint command's own.
    q = source.GetOutputPort("ur3.joint_command").Eval(context)
    desired = source.GetOutputPort("ur3.X_WG_desired").Eval(context)
    assert desired.IsNearlyEqualTo(ur3.grasp_pose(q), 1e-9)
    simulator.AdvanceTo(source.execution(context).t_end + 0.05)  # parked and still
    assert source.GetOutputPort("capture_request").Eval(context)[0] == 1


def test_planner_system_plans_once_per_capture(ur3):
    planner = PlannerSystem(Reach([ur3]))
    context = planner.CreateDefaultContext()
    obs, goal = scene([observed(0, "fork", (-0.15, -0.15), 0.5)],
                      [GoalSlot("fork", (-0.05, -0.18), math.pi / 2)], [0], capture_id=3)
    planner.GetInputPort("observation").FixValue(context, AbstractValue.Make(obs))
    planner.GetInputPort("goal").FixValue(context, AbstractValue.Make(goal))
    assert planner.GetOutputPort("plan").Eval(context).plan_id == 0  # nothing planned yet
    Simulator(planner, context).AdvanceTo(0.001)
    plan = planner.GetOutputPort("plan").Eval(context)
    assert plan.plan_id == 3 and [m.label for m in plan.moves] == ["fork"]
    assert plan.moves[0].arm == "ur3"


def test_polls_that_find_nothing_new_change_no_state(ur3):
    """A poll with nothing new returns DidNothing, so the Simulator applies no update (no copy
    back, nothing downstream invalidated); the one poll that plans is the one update."""
    planner = PlannerSystem(Reach([ur3]))
    context = planner.CreateDefaultContext()
    obs, goal = scene([observed(0, "fork", (-0.15, -0.15), 0.5)],
                      [GoalSlot("fork", (-0.05, -0.18), math.pi / 2)], [0], capture_id=3)
    planner.GetInputPort("observation").FixValue(context, AbstractValue.Make(obs))
    goal_input = planner.GetInputPort("goal").FixValue(context, AbstractValue.Make(no_goal()))
    simulator = Simulator(planner, context)
    simulator.AdvanceTo(0.1)  # 11 polls, no goal yet
    assert simulator.get_num_unrestricted_updates() == 0
    goal_input.GetMutableData().set_value(goal)
    simulator.AdvanceTo(0.2)
    assert simulator.get_num_unrestricted_updates() == 1
    assert planner.GetOutputPort("plan").Eval(context).plan_id == 3
    simulator.AdvanceTo(0.3)  # planned already: the goal is not new
    assert simulator.get_num_unrestricted_updates() == 1


def test_the_camera_scene_renders_what_the_plant_holds():
    """The renderer lives in the camera's own SceneGraph, posed from the plant only when the
    camera renders (systems/camera_scene.py): the plant's SceneGraph has none, and an object
    moved in the plant's context is drawn where it now is, its label and depth with it."""
    station = make_station(load_scenario(ROOT / "scenarios" / "cutlery_ur3.yaml",
                                         ["camera.noise=none"]))
    assert station.scene_graph.RendererCount() == 0
    context = station.diagram.CreateDefaultContext()
    plant_context = station.plant.GetMyContextFromRoot(context)
    camera = station.camera_model()
    name = next(iter(station.objects))
    body = station.object_body(name)

    def mask_centre_and_depth():
        labels = np.array(station.diagram.GetOutputPort("camera.label_image").Eval(
            context).data)[..., 0]
        depth = np.array(station.diagram.GetOutputPort("camera.depth_image").Eval(
            context).data)[..., 0]
        v, u = np.nonzero(labels == int(body.index()))
        return np.array([u.mean(), v.mean()]), float(depth[v, u][depth[v, u] > 0].min())  # its top

    centre, depth = mask_centre_and_depth()
    X_WO = station.plant.EvalBodyPoseInWorld(plant_context, body)
    lift = RigidTransform(X_WO.rotation(), X_WO.translation() + [0.04, 0.03, 0.05])
    station.plant.SetFreeBodyPose(plant_context, body, lift)
    moved_centre, moved_depth = mask_centre_and_depth()
    expected = camera.project(lift.translation()) - camera.project(X_WO.translation())
    np.testing.assert_allclose(moved_centre - centre, expected, atol=1.5)
    assert moved_depth == pytest.approx(depth - 0.05, abs=0.001)


@pytest.mark.slow
def test_embedding_in_a_users_diagram():
    """A user's own DiagramBuilder: the station, one system of theirs, add_rearrangement."""
    scenario = load_scenario(ROOT / "scenarios" / "cutlery_ur3.yaml")
    station = make_station(scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    rearrangement = add_rearrangement(builder, station)
    logger = builder.AddSystem(VectorLogSink(1))  # the user's own system
    builder.Connect(rearrangement.source.GetOutputPort("capture_request"),
                    logger.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(4.0)
    context = simulator.get_context()
    log = logger.FindLog(context)
    assert log.data()[0, -1] >= 1  # the arms parked and the camera was asked to look
    goal = rearrangement.imagination.GetOutputPort("goal").Eval(
        rearrangement.imagination.GetMyContextFromRoot(context))
    assert goal.valid and len(goal.slots) == 4


@pytest.mark.slow
def test_during_a_move_the_arm_is_commanded_its_differential_ik_rollout():
    """In the whole diagram, once a move's transit has ended, the station's position command
    is the move's joints (differential IK rolled out along its poses by the planner), and
    their grasp-frame pose keeps within TRACK_PATH_TOLERANCE of the move's Cartesian
    schedule, the source's X_WG_desired."""
    station, rearrangement, _, simulator = build_simulation(
        load_scenario(ROOT / "scenarios" / "cutlery_ur3.yaml"))
    context = simulator.get_mutable_context()
    source = rearrangement.source
    source_context = source.GetMyContextFromRoot(context)
    station_context = station.diagram.GetMyContextFromRoot(context)
    arm = rearrangement.arms["ur3"]
    in_move = 0
    for t in np.arange(0.1, 12.0, 0.1):
        simulator.AdvanceTo(t)
        ex = source.execution(source_context)
        command = ex.command("ur3")
        if command.in_transit(t) or not ex.busy or ex.busy[0].schedule is None:
            continue
        in_move += 1
        q = station.diagram.GetInputPort("ur3.position").Eval(station_context)
        np.testing.assert_array_equal(q, ex.busy[0].schedule.joints.value(t)[:, 0])
        desired = source.GetOutputPort("ur3.X_WG_desired").Eval(source_context)
        assert np.linalg.norm(arm.grasp_pose(q).translation() - desired.translation()) \
            < TRACK_PATH_TOLERANCE
        if in_move >= 20:
            break
    assert in_move >= 20
