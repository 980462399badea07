"""The station diagram: ports, gravity-compensated arms that hold home, the camera's view."""

import numpy as np
import pytest

from rearrange_drake.scenario import load_scenario
from rearrange_drake.station import home_simulator, make_station

from conftest import ROOT


@pytest.fixture(scope="module")
def mixed():
    scenario = load_scenario(ROOT / "scenarios" / "mixed_two_arms.yaml")
    station = make_station(scenario)
    return scenario, station, home_simulator(station)


def test_ports(mixed):
    _, station, _ = mixed
    d = station.diagram
    for arm in ("ur3", "tiago"):
        assert d.GetInputPort(f"{arm}.position").size() == len(station.arms[arm].home)
        assert d.GetInputPort(f"{arm}.gripper_width").size() == 1
        d.GetOutputPort(f"{arm}.state_estimated")
        assert d.GetOutputPort(f"{arm}.gripper_state").size() == 2
    for name in ("camera.color_image", "camera.depth_image", "camera.label_image", "camera.pose",
                 "plant.state", "body_poses", "query_object", "contact_results"):
        d.GetOutputPort(name)


def test_gravity_feed_forward_cancels_gravity(mixed):
    _, station, simulator = mixed
    context = simulator.get_mutable_context()
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    tau_g = plant.CalcGravityGeneralizedForces(plant_context)
    for arm in station.arms.values():
        selector = station.diagram.GetSubsystemByName(f"{arm.name}.gravity_selector")
        ff = selector.get_output_port().Eval(selector.GetMyContextFromRoot(context))
        expected = [-tau_g[plant.GetJointByName(j, arm.model).velocity_start()]
                    for j in arm.kind.joints]
        np.testing.assert_allclose(ff, expected, atol=1e-9)
        assert np.abs(ff).max() > 1.0  # gravity really loads these arms


@pytest.mark.slow
def test_arms_hold_home_under_gravity(mixed):
    _, station, simulator = mixed
    context = simulator.get_mutable_context()
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)

    def tips():
        return {a.name: plant.GetFrameByName("grasp_frame", a.gripper)
                .CalcPoseInWorld(plant_context).translation() for a in station.arms.values()}

    start = tips()
    simulator.Initialize()
    worst = {name: 0.0 for name in start}
    for k in range(1, 21):
        simulator.AdvanceTo(0.1 * k)
        for name, p in tips().items():
            worst[name] = max(worst[name], float(np.linalg.norm(p - start[name])))
    for name, drift in worst.items():
        assert drift < 0.002, f"{name} drifted {drift * 1000:.2f} mm"
    # Objects rest where they were put.
    for obj in station.scenario.objects:
        X = plant.EvalBodyPoseInWorld(plant_context, station.object_body(obj.name))
        assert np.linalg.norm(X.translation()[:2] - obj.xy) < 0.002, obj.name


def test_camera_sees_table_and_every_object():
    scenario = load_scenario(ROOT / "scenarios" / "fruit_desk_tiago.yaml")
    station = make_station(scenario)
    context = station.diagram.CreateDefaultContext()
    color = np.array(station.diagram.GetOutputPort("camera.color_image").Eval(context).data)
    depth = np.array(station.diagram.GetOutputPort("camera.depth_image").Eval(context).data)[..., 0]
    labels = np.array(station.diagram.GetOutputPort("camera.label_image").Eval(context).data)[..., 0]
    assert color.shape == (480, 640, 4)
    # The table top fills the middle of the view at the camera's height above it.
    assert depth[240, 320] == pytest.approx(scenario.camera.height_above_table, abs=0.05)
    # Every object shows up: the plant labels each body's pixels with the body's index.
    seen = set(np.unique(labels).tolist())
    for name in station.objects:
        body_index = int(station.object_body(name).index())
        assert body_index in seen, f"{name} not visible"
    X_WC = station.diagram.GetOutputPort("camera.pose").Eval(context)
    np.testing.assert_allclose(X_WC.rotation().col(2), [0, 0, -1], atol=1e-9)  # looks down


@pytest.mark.slow
def test_every_catalogue_object_rests_where_it_is_put():
    from rearrange_drake.models import load_catalogue
    from rearrange_drake.scenario import scenario_from_dict
    from pydrake.math import RollPitchYaw
    objects = [{"label": name, "xy": [-0.375 + 0.25 * (k % 4), -0.22 + 0.22 * (k // 4)],
                "yaw_deg": 5.0 * k} for k, name in enumerate(load_catalogue())]
    scenario = scenario_from_dict({"robots": [{"kind": "ur3", "base_xyz": [0, -0.42, 0.75],
                                               "base_yaw_deg": 90}], "objects": objects})
    station = make_station(scenario)
    simulator = home_simulator(station)
    simulator.AdvanceTo(1.0)
    plant_context = station.plant.GetMyContextFromRoot(simulator.get_context())
    for spec in scenario.objects:
        X = station.plant.EvalBodyPoseInWorld(plant_context, station.object_body(spec.name))
        rpy = RollPitchYaw(X.rotation())
        assert np.linalg.norm(X.translation() - [*spec.xy, 0.75]) < 5e-4, spec.name
        assert abs(rpy.roll_angle()) < 0.01 and abs(rpy.pitch_angle()) < 0.01, spec.name
