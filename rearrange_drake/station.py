"""The world of a Scenario as a Drake Diagram: plant, scene graph, table, arms, grippers,
objects, a top-down RGB-D camera and (optionally) Meshcat.

Shaped after the `manipulation` package's HardwareStation: `make_station` returns a `Station`
whose `diagram` exports named ports, so the rest of the package (and a user's own simulation)
only ever talks to ports:

  inputs   <arm>.position            desired joint positions (nq of the arm)
           <arm>.gripper_width       desired jaw opening (m)
  outputs  <arm>.state_estimated     [q, v] of the arm
           <arm>.gripper_state       [width, width rate] of the jaws
           camera.color_image, camera.depth_image (32F, m; 0 invalid), camera.label_image,
           camera.pose               (RigidTransform X_WC, as the robot believes it)
           camera.rendered_color_image  the renderer's colour image, before the sensor model
           plant.state, body_poses, query_object, contact_results

The camera is the scenario's camera model (`camera.noise`, systems/sensor.py) over the
renderer; with the `none` preset the renderer's images are the camera's. The world may differ
from the catalogue (`world`: masses, centres of mass, sizes, frictions, the table's height;
Station.truth records what was drawn), while everything the robot knows stays nominal.

Each arm is position-controlled by the plant's implicit PD (SAP) with gravity feed-forward from
`InverseDynamics` in gravity-compensation mode; each gripper by `SchunkWsgPositionController`.
The camera renders only when one of its ports is evaluated.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import (Cylinder, MakeRenderEngineVtk, Meshcat, MeshcatVisualizer,
                              MeshcatVisualizerParams, RenderEngineVtkParams, Rgba, Role,
                              SceneGraph)
from pydrake.manipulation import (MakeMultibodyStateToWsgStateSystem,
                                  SchunkWsgPositionController)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import ModelInstanceIndex, PdControllerGains
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (ConstantVectorSource, MatrixGain,
                                        StateInterpolatorWithDiscreteDerivative)
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from rearrange_drake.models import TABLE_HEIGHT, TABLE_URL, load_catalogue
from rearrange_drake.models.parsing import new_parser, read_package_file
from rearrange_drake.models.variation import draw_variation, vary_sdf
from rearrange_drake.robots import ARM_KINDS, GRIPPER, ArmKind
from rearrange_drake.scenario import Scenario
from rearrange_drake.scene import CameraModel
from rearrange_drake.sensor_noise import run_draws
from rearrange_drake.systems.camera_scene import add_camera_scene
from rearrange_drake.systems.sensor import SensorModel

OBJECT_DROP_CLEARANCE = 5e-4  # objects start this far above the table, never inside it
WORLD_STREAM = 0x3D7A1E  # the world's draws' stream key beside the scenario's seed


@dc.dataclass(frozen=True)
class WorldTruth:
    """What the uncertain world drew (scenario key `world`): the table top's true height and
    each object's variation (object name -> ObjectVariation)."""
    table_height: float = TABLE_HEIGHT
    variations: dict = dc.field(default_factory=dict)


@dc.dataclass
class Arm:
    """One arm and its gripper inside the station."""
    name: str
    kind: ArmKind
    model: ModelInstanceIndex
    gripper: ModelInstanceIndex
    X_WB: RigidTransform  # base pose in the world
    home: np.ndarray


@dc.dataclass
class Station:
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    scenario: Scenario
    arms: dict[str, Arm]
    objects: dict[str, ModelInstanceIndex]  # object name -> its model instance
    object_labels: dict[str, str]  # object name -> catalogue class
    camera: RgbdSensor
    X_WC: RigidTransform  # camera pose, as calibrated (what the robot believes)
    meshcat: Meshcat | None
    visualizer: MeshcatVisualizer | None
    truth: WorldTruth = dc.field(default_factory=WorldTruth)
    X_WC_true: RigidTransform | None = None  # where the camera really is

    def object_body(self, name: str):
        return self.plant.GetBodyByName("body", self.objects[name])

    def camera_model(self) -> CameraModel:
        """The camera's intrinsics and pose as perception's pure-numpy CameraModel."""
        info = self.camera.default_color_render_camera().core().intrinsics()
        return CameraModel(info.width(), info.height(), info.focal_x(), info.focal_y(),
                           info.center_x(), info.center_y(), self.X_WC.GetAsMatrix4())

    def label_classes(self) -> dict[int, str]:
        """Render label -> catalogue class for every object (labels are body indices)."""
        return {int(self.object_body(name).index()): label
                for name, label in self.object_labels.items()}


def base_pose(robot) -> RigidTransform:
    return RigidTransform(RollPitchYaw(0, 0, math.radians(robot.base_yaw_deg)),
                          np.asarray(robot.base_xyz, float))


def camera_pose(scenario: Scenario) -> RigidTransform:
    """Straight down over the table centre; image u grows with world x, v with world -y."""
    z = TABLE_HEIGHT + scenario.camera.height_above_table
    return RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.0, 0.0, z])


def camera_config(scenario: Scenario) -> CameraConfig:
    cam = scenario.camera
    config = CameraConfig(width=cam.width, height=cam.height, name="camera", rgb=True,
                          depth=True, label=True, renderer_name="vtk",
                          background=_rgba(0.2, 0.2, 0.22))
    config.focal = CameraConfig.FovDegrees(y=cam.fov_y_deg)
    config.z_near = 0.05
    config.z_far = cam.height_above_table + TABLE_HEIGHT + 0.5
    config.clipping_near = 0.01
    config.clipping_far = config.z_far + 0.5
    return config


def _rgba(r, g, b):
    return Rgba(r, g, b, 1.0)


def add_world(plant: MultibodyPlant, scenario: Scenario) -> tuple[dict, dict, dict, WorldTruth]:
    """Adds table, arms, grippers and objects to a plant (not finalized), the table and the
    objects varied as the scenario's `world` asks (seeded by its seed).

    Returns (arms, objects, labels, truth) as in `Station`.
    """
    parser = new_parser(plant)
    rng = np.random.default_rng([scenario.seed, WORLD_STREAM])
    dz = scenario.world.table_height
    table_height = TABLE_HEIGHT + (float(rng.uniform(-dz, dz)) if dz > 0 else 0.0)
    table = parser.AddModels(url=TABLE_URL)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_top", table),
                     RigidTransform([0.0, 0.0, table_height]))
    arms = {}
    for robot in scenario.robots:
        kind = ARM_KINDS[robot.kind]
        parser.SetAutoRenaming(True)
        model = parser.AddModels(url=kind.url)[0]
        plant.RenameModelInstance(model, robot.name)
        X_WB = base_pose(robot)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(kind.base_frame, model), X_WB)
        gripper = parser.AddModels(url=GRIPPER.url)[0]
        plant.RenameModelInstance(gripper, f"{robot.name}_gripper")
        plant.WeldFrames(plant.GetFrameByName(kind.tool_frame, model),
                         plant.GetFrameByName("mount", gripper),
                         RigidTransform(RollPitchYaw(*kind.gripper_rpy), [0.0, 0.0, 0.0]))
        home = np.asarray(robot.home or kind.home, float)
        for joint_name, q, kp, kd in zip(kind.joints, home, kind.kp, kind.kd):
            joint = plant.GetJointByName(joint_name, model)
            joint.set_default_positions([q])
            plant.get_joint_actuator(_actuator_of(plant, joint)).set_controller_gains(
                PdControllerGains(p=kp, d=kd))
        for side, q in (("left", -GRIPPER.stroke / 2), ("right", GRIPPER.stroke / 2)):
            plant.GetJointByName(f"{side}_finger_sliding_joint", gripper).set_default_positions([q])
        arms[robot.name] = Arm(robot.name, kind, model, gripper, X_WB, home)
        if X_WB.translation()[2] > 0.05:  # a visual-only pedestal under a raised base
            pedestal = Cylinder(0.08, X_WB.translation()[2])
            plant.RegisterVisualGeometry(
                plant.world_body(), RigidTransform(X_WB.translation() * [1, 1, 0.5]), pedestal,
                f"{robot.name}_pedestal", np.array([0.3, 0.3, 0.32, 1.0]))

    catalogue = load_catalogue()
    objects, labels, variations = {}, {}, {}
    for spec in scenario.objects:
        cls = catalogue[spec.label]
        variation = draw_variation(scenario.world, rng)
        text = vary_sdf(read_package_file(parser, cls.url).replace(
            f'<model name="{cls.model_name}">', f'<model name="{spec.name}">', 1), variation)
        model = parser.AddModelsFromString(text, "sdf")[0]
        body = plant.GetBodyByName("body", model)
        X_WO = RigidTransform(RollPitchYaw(0, 0, math.radians(spec.yaw_deg)),
                              [spec.xy[0], spec.xy[1], table_height + OBJECT_DROP_CLEARANCE])
        plant.SetDefaultFloatingBaseBodyPose(body, X_WO)
        objects[spec.name] = model
        labels[spec.name] = spec.label
        variations[spec.name] = variation
    return arms, objects, labels, WorldTruth(table_height, variations)


def _actuator_of(plant: MultibodyPlant, joint):
    for index in plant.GetJointActuatorIndices():
        if plant.get_joint_actuator(index).joint().index() == joint.index():
            return index
    raise RuntimeError(f"joint {joint.name()} has no actuator")  # a model bug, not user input


def _dof_selector(plant: MultibodyPlant, model: ModelInstanceIndex) -> np.ndarray:
    """Rows pick, for each actuator of `model` in order, its joint's entry of a length-nv vector."""
    rows = []
    for index in plant.GetJointActuatorIndices(model):
        row = np.zeros(plant.num_velocities())
        row[plant.get_joint_actuator(index).joint().velocity_start()] = 1.0
        rows.append(row)
    return np.array(rows)


def make_station(scenario: Scenario, meshcat: Meshcat | None = None) -> Station:
    """Builds the station Diagram for a validated scenario. Pass a Meshcat to visualise."""
    builder = DiagramBuilder()
    plant_config = MultibodyPlantConfig(time_step=scenario.simulation.time_step,
                                        discrete_contact_approximation="sap",
                                        contact_model=scenario.simulation.contact_model)
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    plant.set_name("plant")
    arms, objects, labels, truth = add_world(plant, scenario)
    plant.Finalize()
    _add_arm_drivers(builder, plant, arms, scenario.simulation.time_step)
    camera, X_WC, X_WC_true = _add_camera(builder, add_camera_scene(builder, plant, scene_graph),
                                          scenario)
    _export_world_ports(builder, plant, scene_graph)
    visualizer = None
    if meshcat is not None:
        params = MeshcatVisualizerParams(publish_period=scenario.simulation.publish_period,
                                         role=Role.kIllustration)
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram, plant, scene_graph, scenario, arms, objects, labels, camera, X_WC,
                   meshcat, visualizer, truth, X_WC_true)


def _add_arm_drivers(builder, plant: MultibodyPlant, arms: dict, dt: float) -> None:
    """Per arm: the plant's implicit PD on a desired state interpolated from <arm>.position,
    gravity feed-forward (one InverseDynamics over the whole plant, each arm's rows picked
    out), and the gripper's SchunkWsgPositionController on <arm>.gripper_width."""
    gravity = builder.AddSystem(InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    gravity.set_name("gravity_compensation")
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port_estimated_state())
    for arm in arms.values():
        nq = plant.num_positions(arm.model)
        select = builder.AddSystem(MatrixGain(_dof_selector(plant, arm.model)))
        select.set_name(f"{arm.name}.gravity_selector")
        builder.Connect(gravity.get_output_port_generalized_force(), select.get_input_port())
        builder.Connect(select.get_output_port(), plant.get_actuation_input_port(arm.model))
        interpolator = builder.AddSystem(StateInterpolatorWithDiscreteDerivative(
            nq, dt, suppress_initial_transient=True))
        interpolator.set_name(f"{arm.name}.desired_state_from_position")
        builder.Connect(interpolator.get_output_port(),
                        plant.get_desired_state_input_port(arm.model))
        builder.ExportInput(interpolator.get_input_port(), f"{arm.name}.position")
        builder.ExportOutput(plant.get_state_output_port(arm.model),
                             f"{arm.name}.state_estimated")
        _add_gripper_driver(builder, plant, arm, dt)


def _add_gripper_driver(builder, plant: MultibodyPlant, arm: "Arm", dt: float) -> None:
    """The jaws' controller, its desired rate differentiated at the plant's step (Drake's
    default 0.05 s holds a rate long enough to carry the fingers past a release width:
    test_grasp: test_jaws_let_go_without_opening_past_the_release_width)."""
    wsg = builder.AddSystem(SchunkWsgPositionController(
        time_step=dt, default_force_limit=GRIPPER.force_limit))
    wsg.set_name(f"{arm.name}.gripper_controller")
    builder.Connect(plant.get_state_output_port(arm.gripper), wsg.get_state_input_port())
    builder.Connect(wsg.get_generalized_force_output_port(),
                    plant.get_actuation_input_port(arm.gripper))
    force = builder.AddSystem(ConstantVectorSource([GRIPPER.force_limit]))
    builder.Connect(force.get_output_port(), wsg.get_force_limit_input_port())
    builder.ExportInput(wsg.get_desired_position_input_port(), f"{arm.name}.gripper_width")
    jaws = builder.AddSystem(MakeMultibodyStateToWsgStateSystem())
    jaws.set_name(f"{arm.name}.gripper_state")
    builder.Connect(plant.get_state_output_port(arm.gripper), jaws.get_input_port())
    builder.ExportOutput(jaws.get_output_port(), f"{arm.name}.gripper_state")


def _add_camera(builder, scene_graph: SceneGraph, scenario: Scenario):
    """The top-down RgbdSensor (VTK renderer in `scene_graph`, the camera's own: see
    systems/camera_scene.py) where the camera really is, the scenario's
    camera model over it (systems/sensor.py; none for the `none` preset), and the exported
    ports; (sensor, X_WC as calibrated, X_WC true)."""
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    color_camera, depth_camera = camera_config(scenario).MakeCameras()
    noise = scenario.camera.sensor_noise()
    X_WC = camera_pose(scenario)
    draws = run_draws(noise, scenario.seed)
    X_WC_true = X_WC
    if noise.extrinsic_position_sigma > 0 or noise.extrinsic_angle_sigma > 0:
        angle = float(np.linalg.norm(draws.rotation))
        axis = draws.rotation / angle if angle > 0 else np.array([0.0, 0.0, 1.0])
        X_WC_true = X_WC @ RigidTransform(AngleAxis(angle, axis), draws.translation)
    camera = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), X_WC_true, color_camera,
                                          depth_camera))
    camera.set_name("camera")
    builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
    builder.ExportOutput(camera.color_image_output_port(), "camera.rendered_color_image")
    builder.ExportOutput(camera.label_image_output_port(), "camera.label_image")
    if noise.is_none:
        builder.ExportOutput(camera.color_image_output_port(), "camera.color_image")
        builder.ExportOutput(camera.depth_image_32F_output_port(), "camera.depth_image")
        builder.ExportOutput(camera.body_pose_in_world_output_port(), "camera.pose")
        return camera, X_WC, X_WC_true
    intrinsics = color_camera.core().intrinsics()
    sensor = builder.AddSystem(SensorModel(noise, scenario.seed, intrinsics.focal_x(),
                                           intrinsics.width(), intrinsics.height(), X_WC))
    sensor.set_name("camera_model")
    builder.Connect(camera.color_image_output_port(), sensor.GetInputPort("color_image"))
    builder.Connect(camera.depth_image_32F_output_port(), sensor.GetInputPort("depth_image"))
    for port in ("color_image", "depth_image"):
        builder.ExportOutput(sensor.GetOutputPort(port), f"camera.{port}")
    builder.ExportOutput(sensor.GetOutputPort("camera_pose"), "camera.pose")
    return camera, X_WC, X_WC_true


def _export_world_ports(builder, plant: MultibodyPlant, scene_graph: SceneGraph) -> None:
    builder.ExportOutput(plant.get_state_output_port(), "plant.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")


def hold_home(builder: DiagramBuilder, station: Station) -> None:
    """Connects constant commands that hold every arm at home with its gripper open."""
    for arm in station.arms.values():
        home = builder.AddSystem(ConstantVectorSource(arm.home))
        home.set_name(f"{arm.name}.home")
        builder.Connect(home.get_output_port(),
                        station.diagram.GetInputPort(f"{arm.name}.position"))
        width = builder.AddSystem(ConstantVectorSource([GRIPPER.stroke]))
        width.set_name(f"{arm.name}.open")
        builder.Connect(width.get_output_port(),
                        station.diagram.GetInputPort(f"{arm.name}.gripper_width"))


def home_simulator(station: Station) -> Simulator:
    """A Simulator of the station alone, every arm held at home with its gripper open
    (hold_home): what the station's own benches and tests run."""
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    hold_home(builder, station)
    return Simulator(builder.Build())
