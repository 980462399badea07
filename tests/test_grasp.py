"""Each arm's gripper closes on a catalogue object and lifts it 10 cm, held by friction alone.

The arm follows joint waypoints from IK on its control plant; the object is a free body in the
simulation plant (no weld, no teleport).
"""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.motion.arm_model import make_arm_model, solve_top_down
from rearrange_drake.motion.grasp import (closing_yaw, fingertip_height, grasp_point_xy,
                                          MAX_COM_OFFSET, centre_of_mass_x, grasp_slides,
                                          grip_width, highest_raise)
from rearrange_drake.motion.jaws import jaw_opening
from rearrange_drake.motion.schedule import JAW_MOVE_TIME
from rearrange_drake.robots import GRIPPER
from rearrange_drake.scenario import scenario_from_dict
from rearrange_drake.station import base_pose, make_station
from rearrange_drake.systems.contact_log import make_contact_log

UR3 = {"kind": "ur3", "base_xyz": [0.0, -0.42, 0.75], "base_yaw_deg": 90}
TIAGO = {"kind": "tiago", "base_xyz": [0.0, 0.62, 0.0], "base_yaw_deg": -90}
LIFT = 0.10


def _waypoints(arm, start_xyz, end_xyz, yaw, q_seed, n=4):
    qs = []
    for s in np.linspace(0, 1, n + 1)[1:]:
        q = solve_top_down(arm, (1 - s) * np.asarray(start_xyz) + s * np.asarray(end_xyz), yaw,
                           q_seed)
        assert q is not None, f"IK failed at {start_xyz} -> {end_xyz}"
        qs.append(q)
        q_seed = q
    return qs


def _one_object(robot, label, xy, yaw_deg, slide=0.0, raised=0.0):
    """A station with one arm and one object, the arm's control plant, the object's class and
    yaw, its grasp point (slid `slide` along it, the fingertips `raised`), a point 12 cm above
    it and IK there."""
    scenario = scenario_from_dict({"robots": [robot],
                                   "objects": [{"label": label, "xy": xy, "yaw_deg": yaw_deg}]})
    station = make_station(scenario)
    spec = scenario.robots[0]
    arm = make_arm_model(spec.name, spec.kind, base_pose(spec))
    cls = load_catalogue()[label]
    yaw = np.radians(yaw_deg)
    gxy = grasp_point_xy(cls, xy, yaw, slide)
    grasp = [gxy[0], gxy[1], TABLE_HEIGHT + fingertip_height(cls, raised)]
    above = [gxy[0], gxy[1], grasp[2] + 0.12]
    q_above = solve_top_down(arm, above, closing_yaw(yaw), arm.home)
    assert q_above is not None
    return station, spec, arm, cls, yaw, grasp, above, q_above


@pytest.mark.parametrize("robot,label,xy,yaw_deg,slide,raised", [
    (UR3, "fork", [0.0, -0.12], 20.0, 0.0, 0.0),
    (UR3, "cell phone", [0.10, -0.10], 90.0, 0.0, 0.0),
    (TIAGO, "apple", [0.0, 0.12], 0.0, 0.0, 0.0),
    (TIAGO, "remote", [-0.10, 0.10], 135.0, 0.0, 0.0),
    (UR3, "spoon", [0.0, -0.12], 20.0, 0.0, 0.0),
    (UR3, "knife", [0.05, -0.10], 60.0, 0.0, 0.0),
    (TIAGO, "spoon", [-0.05, 0.10], 135.0, 0.0, 0.0),
    (UR3, "book", [0.0, -0.12], 90.0, 0.0, 0.0),
    # Grasps slid as far as they go (motion.grasp.grasp_slides: 2 cm off the centre of mass; 3
    # cm off, the phone drags its far end on the table).
    (UR3, "fork", [0.0, -0.12], 20.0, -0.01, 0.0),
    (UR3, "cell phone", [0.10, -0.10], 90.0, -0.02, 0.0),
    (TIAGO, "remote", [-0.10, 0.10], 135.0, 0.02, 0.0),
    # Grasps raised as far as they go (motion.grasp.highest_raise: MIN_RAISED_PINCH left on
    # the grip box's side), over a fork lying against the object.
    (UR3, "book", [0.0, -0.12], 90.0, 0.0, "highest"),
    (TIAGO, "mouse", [-0.10, 0.10], 135.0, 0.0, "highest"),
    (UR3, "banana", [0.0, -0.12], 60.0, 0.0, "highest"),
], ids=["ur3-fork", "ur3-cell_phone", "tiago-apple", "tiago-remote", "ur3-spoon", "ur3-knife",
        "tiago-spoon", "ur3-book", "ur3-fork-slid", "ur3-cell_phone-slid", "tiago-remote-slid",
        "ur3-book-raised", "tiago-mouse-raised", "ur3-banana-raised"])
@pytest.mark.slow
def test_gripper_lifts_object_without_slip(robot, label, xy, yaw_deg, slide, raised):
    if raised == "highest":
        raised = highest_raise(load_catalogue()[label], slide)
        assert raised > 0.01
    station, spec, arm, cls, yaw, grasp, above, q_above = _one_object(robot, label, xy, yaw_deg,
                                                                      slide, raised)
    assert slide in grasp_slides(cls)
    lifted = [grasp[0], grasp[1], grasp[2] + LIFT]
    down = _waypoints(arm, above, grasp, closing_yaw(yaw), q_above)
    up = _waypoints(arm, grasp, lifted, closing_yaw(yaw), down[-1])

    # Timeline (s): home -> above (2), down (1.5), close and settle (1.2), lift (1.5), hold (0.8).
    times = [0.0, 2.0] + list(2.0 + np.linspace(0, 1.5, len(down) + 1)[1:])
    t_close = times[-1]
    times += [t_close + 1.2]
    t_lift0 = times[-1]
    times += list(t_lift0 + np.linspace(0, 1.5, len(up) + 1)[1:])
    t_end = times[-1] + 0.8
    times += [t_end]
    qs = [arm.home, q_above] + down + [down[-1]] + up + [up[-1]]
    q_traj = PiecewisePolynomial.FirstOrderHold(times, np.array(qs).T)
    # The jaws as the executor drives them (motion.schedule): open to the pick's opening, then
    # closed over JAW_MOVE_TIME; a jump shut from the full stroke throws a book out of them.
    opening = jaw_opening(label, (xy[0], xy[1], yaw), slide=slide)
    width = PiecewisePolynomial.FirstOrderHold([0.0, t_close, t_close + JAW_MOVE_TIME, t_end + 1],
                                               np.array([[opening, opening, 0.0, 0.0]]))

    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    q_source = builder.AddSystem(TrajectorySource(q_traj))
    w_source = builder.AddSystem(TrajectorySource(width))
    builder.Connect(q_source.get_output_port(), station.diagram.GetInputPort(f"{spec.name}.position"))
    builder.Connect(w_source.get_output_port(),
                    station.diagram.GetInputPort(f"{spec.name}.gripper_width"))
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    body = station.object_body(next(iter(station.objects)))
    tip = plant.GetFrameByName("grasp_frame", station.arms[spec.name].gripper)

    def object_in_tip() -> RigidTransform:
        return tip.CalcPoseInWorld(plant_context).inverse() @ plant.EvalBodyPoseInWorld(
            plant_context, body)

    simulator.Initialize()
    simulator.AdvanceTo(t_lift0)
    z0 = plant.EvalBodyPoseInWorld(plant_context, body).translation()[2]
    held0 = object_in_tip()
    simulator.AdvanceTo(t_end)
    z1 = plant.EvalBodyPoseInWorld(plant_context, body).translation()[2]
    slip = np.linalg.norm((held0.inverse() @ object_in_tip()).translation())
    jaw = station.diagram.GetOutputPort(f"{spec.name}.gripper_state").Eval(
        station.diagram.GetMyContextFromRoot(context))[0]
    assert z1 - z0 == pytest.approx(LIFT, abs=0.01), f"lifted {z1 - z0:.3f} m"
    assert slip < 0.002, f"slipped {slip * 1000:.1f} mm in the gripper"
    assert jaw == pytest.approx(grip_width(cls, slide), abs=0.01)  # closed on it, not empty


@pytest.mark.parametrize("robot,label,xy,yaw_deg", [
    (UR3, "cell phone", [0.10, -0.10], 90.0),
    (TIAGO, "apple", [0.0, 0.12], 0.0),
], ids=["ur3-cell_phone", "tiago-apple"])
@pytest.mark.slow
def test_jaws_let_go_without_opening_past_the_release_width(robot, label, xy, yaw_deg):
    """A move's jaw command (MoveSchedule.width_trajectory) closes on the object and lets go:
    the fingers must not fly past the release width (a neighbour may stand a few mm beyond it).
    With a jump in the command they went 3 mm past, to the full stroke."""
    from rearrange_drake.motion.grasp import RELEASE_MARGIN
    from rearrange_drake.motion.schedule import JAW_MOVE_TIME, MoveSchedule
    station, spec, arm, cls, yaw, grasp, above, q_above = _one_object(robot, label, xy, yaw_deg)
    down = _waypoints(arm, above, grasp, closing_yaw(yaw), q_above)
    times = [0.0, 2.0] + list(2.0 + np.linspace(0, 1.5, len(down) + 1)[1:])
    t_close = times[-1]
    t_open = t_close + 1.2
    t_end = t_open + 1.0
    times.append(t_end)
    q_traj = PiecewisePolynomial.FirstOrderHold(
        times, np.array([arm.home, q_above] + down + [down[-1]]).T)
    release = cls.grasp.width + RELEASE_MARGIN
    schedule = MoveSchedule([0.0, t_end], [RigidTransform()] * 2, [0.0, t_close, t_open],
                            [cls.grasp.width + 0.03, 0.0, release], np.zeros((2, 2)), t_open,
                            np.asarray(q_above))
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    q_source = builder.AddSystem(TrajectorySource(q_traj))
    w_source = builder.AddSystem(TrajectorySource(schedule.width_trajectory()))
    builder.Connect(q_source.get_output_port(), station.diagram.GetInputPort(f"{spec.name}.position"))
    builder.Connect(w_source.get_output_port(),
                    station.diagram.GetInputPort(f"{spec.name}.gripper_width"))
    contacts = builder.AddSystem(make_contact_log(station))
    for port in ("contact_results", "query_object", "body_poses"):
        builder.Connect(station.diagram.GetOutputPort(port), contacts.GetInputPort(port))
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    jaws = station.diagram.GetOutputPort(f"{spec.name}.gripper_state")
    station_context = station.diagram.GetMyContextFromRoot(context)
    simulator.Initialize()
    simulator.AdvanceTo(t_open)
    assert jaws.Eval(station_context)[0] == pytest.approx(cls.grasp.width, abs=0.005)  # held
    widest = 0.0
    for t in np.arange(t_open, t_end, 0.005):
        simulator.AdvanceTo(t)
        widest = max(widest, jaws.Eval(station_context)[0])
    assert widest - release < 0.0015, f"jaws opened {1000 * (widest - release):.1f} mm past"
    assert jaws.Eval(station_context)[0] == pytest.approx(release, abs=0.001)
    assert t_open + JAW_MOVE_TIME < t_end
    # The contact log saw the grasp, and where the object stood just before it and just after
    # the jaws let go (its edges), which is where it was put: the jaws pushed it nowhere.
    log_context = contacts.GetMyContextFromRoot(context)
    touched = [s for s in contacts.samples(log_context) if s[1] == spec.name]
    edges = [e for e in contacts.edges(log_context) if e[1] == spec.name]
    assert touched and len(edges) == 2
    assert edges[0][0] < touched[0][0] <= touched[-1][0] < edges[1][0] < t_end
    for edge in edges:
        assert np.hypot(edge[3] - xy[0], edge[4] - xy[1]) < 0.003


def test_grasp_slides_keep_the_fingers_on_a_box_near_the_centre_of_mass():
    catalogue = load_catalogue()
    for label in ("cup", "apple", "orange"):  # no box to slide along
        assert grasp_slides(catalogue[label]) == (0.0,)
    phone = grasp_slides(catalogue["cell phone"])
    assert phone == (0.0, 0.01, -0.01, 0.02, -0.02)  # nearest first, 2 cm at most
    assert grip_width(catalogue["cell phone"], 0.02) == catalogue["cell phone"].grasp.width
    for label, cls in catalogue.items():
        com = centre_of_mass_x(cls)
        limit = max(MAX_COM_OFFSET, abs(cls.grasp.xy[0] - com)) + 1e-9
        assert all(abs(cls.grasp.xy[0] + s - com) <= limit for s in grasp_slides(cls)), label
    # A knife's blade (4 mm) is too thin to pinch: never slid onto it.
    knife = catalogue["knife"]
    assert all(knife.grasp.xy[0] + s + GRIPPER.finger_size[0] / 2 <= -0.005
               for s in grasp_slides(knife))


@pytest.mark.parametrize("folded", [True, False], ids=["folded", "clear"])
def test_the_contact_log_sees_an_arm_touching_itself(folded):
    # random_both_0: TIAGo parked with its gripper pressed into its own torso lift link for the
    # whole run; the log saw only arm-object pairs, so no report showed it.
    from pydrake.systems.primitives import ConstantVectorSource
    from rearrange_drake.report import arm_self_contacts
    scenario = scenario_from_dict({"robots": [TIAGO], "objects": [
        {"label": "apple", "xy": [0.2, -0.1], "yaw_deg": 0.0}]})
    station = make_station(scenario)
    name = scenario.robots[0].name
    q = np.array([0.316, 2.442, 1.021, -2.45, 2.249, -1.92, 1.344, 1.907] if folded else
                 [0.236, 1.643, 1.021, -2.26, 2.248, -2.002, 1.291, 0.966])
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    hold = builder.AddSystem(ConstantVectorSource(q))
    builder.Connect(hold.get_output_port(), station.diagram.GetInputPort(f"{name}.position"))
    width = builder.AddSystem(ConstantVectorSource([0.05]))
    builder.Connect(width.get_output_port(), station.diagram.GetInputPort(f"{name}.gripper_width"))
    contacts = builder.AddSystem(make_contact_log(station))
    for port in ("contact_results", "query_object", "body_poses"):
        builder.Connect(station.diagram.GetOutputPort(port), contacts.GetInputPort(port))
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    plant = station.plant
    plant.SetPositions(plant.GetMyContextFromRoot(context), station.arms[name].model, q)
    simulator.AdvanceTo(0.12)
    episodes = arm_self_contacts(contacts.arm_pairs(contacts.GetMyContextFromRoot(context)))
    if not folded:
        assert episodes == []
        return
    pairs = {tuple(sorted(e["bodies"])) for e in episodes}
    torso, gripper = f"{name}::torso_lift_link", f"{name}_gripper::body"
    assert (torso, gripper) in pairs  # the gripper's body on the torso's link
    assert all(torso in p for p in pairs) and all(e["arms"] == [name, name] for e in episodes)
    body = next(e for e in episodes if sorted(e["bodies"]) == [torso, gripper])
    assert body["episodes"] == 1 and body["samples"] >= 2  # 0.05 s apart: one contact
