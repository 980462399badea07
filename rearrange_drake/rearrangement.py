"""add_rearrangement: wires perception, imagination, planning and LfD execution to a station.

    station = make_station(scenario)
    builder.AddSystem(station.diagram)
    rearrangement = add_rearrangement(builder, station)
    simulator = Simulator(builder.Build())

The one place the diagram of shared/DESIGN.md is built; a user's larger simulation calls it the
same way, around its own systems. It builds each system from the scenario and connects ports;
what the systems do lives in the algorithm packages they wrap.
"""

import dataclasses as dc
import functools

from rearrange_drake.execution.parking import park_candidates, table_hider
from rearrange_drake.imagination.imagine import make_imaginer
from rearrange_drake.motion.arm_model import make_arm_model
from rearrange_drake.motion.reach import Reach
from rearrange_drake.perception.fusion import FUSED_FRAMES
from rearrange_drake.perception.observe import make_segmenter, scene_reader
from rearrange_drake.planning.planner import palm_fits
from rearrange_drake.rendering import layout_renderer
from rearrange_drake.robots import one_arm_reaches
from rearrange_drake.station import Station, base_pose
from rearrange_drake.systems.imagination import ImaginationSystem
from rearrange_drake.systems.lfd_source import LfdTrajectorySource
from rearrange_drake.systems.perception import PerceptionSystem
from rearrange_drake.systems.planner import PlannerSystem
from rearrange_drake.systems.sensor import FRAME_RATE
from rearrange_drake.timing import StageTimer


@dc.dataclass
class Rearrangement:
    perception: PerceptionSystem
    imagination: ImaginationSystem
    planner: PlannerSystem
    source: LfdTrajectorySource
    arms: dict  # arm name -> ArmModel
    timer: StageTimer  # wall seconds per stage, for reports


def add_rearrangement(builder, station: Station, scenario=None,
                      timer: StageTimer | None = None) -> Rearrangement:
    """Adds the rearrangement systems around `station` (already added to `builder`) and
    connects them to its ports; scenario defaults to the station's own."""
    scenario = scenario or station.scenario
    timer = timer or StageTimer()
    arms = {spec.name: make_arm_model(spec.name, spec.kind, base_pose(spec), spec.home or None)
            for spec in scenario.robots}
    camera = station.camera_model()
    segmenter = make_segmenter(scenario.perception, station.label_classes())
    reach = Reach(arms.values())  # memoised IK, shared by imagination and the planner

    perception = _add(builder, "perception", PerceptionSystem(
        camera, segmenter, timer=timer, frames=capture_frames(scenario),
        frame_period=1.0 / FRAME_RATE))
    imagination = _add(builder, "imagination", _imagination_system(scenario, segmenter, reach,
                                                                   timer))
    ex = scenario.execution
    planner = _add(builder, "planner", PlannerSystem(reach, ex.planning_tolerance(), timer=timer))
    parks = {name: park_candidates(arm, camera) for name, arm in arms.items()}
    source = _add(builder, "lfd_trajectory_source", LfdTrajectorySource(
        arms, parks, ex.max_rounds, hides_table=table_hider(camera), timer=timer))

    _connect_observation_loop(builder, station, perception, imagination, planner, source)
    for name in arms:
        _connect_arm_command(builder, station, source, name)
    return Rearrangement(perception, imagination, planner, source, arms, timer)


def capture_frames(scenario) -> int:
    """Frames a capture fuses: the scenario's perception.frames, or by default one from a
    noise-free camera and perception.fusion.FUSED_FRAMES from a noisy one."""
    if scenario.perception.frames:
        return scenario.perception.frames
    return 1 if scenario.camera.sensor_noise().is_none else FUSED_FRAMES


def _add(builder, name: str, system):
    system = builder.AddSystem(system)
    system.set_name(name)
    return system


def _imagination_system(scenario, segmenter, reach: Reach, timer) -> ImaginationSystem:
    """Imagination with the scene's renderer and perception handed in; reach: the arms' rough
    bands (a quick filter), doable: IK along the whole move, fits: the palm's room."""
    imaginer = make_imaginer(scenario.imagination, scenario.camera,
                             functools.partial(layout_renderer, camera=scenario.camera))
    band = lambda a, b: one_arm_reaches(scenario.robots, a, b)
    doable = lambda label, pick, place: bool(reach.carriers(label, pick, place))
    return ImaginationSystem(imaginer, scene_reader(segmenter), scenario.imagination,
                             seed=scenario.seed, reach=band, doable=doable, fits=palm_fits,
                             timer=timer)


def _connect_observation_loop(builder, station, perception, imagination, planner, source):
    """camera -> perception -> imagination -> planner -> source -> capture_request."""
    d = station.diagram
    for port in ("color_image", "depth_image", "label_image"):
        builder.Connect(d.GetOutputPort(f"camera.{port}"), perception.GetInputPort(port))
    builder.Connect(d.GetOutputPort("camera.pose"), perception.GetInputPort("camera_pose"))
    builder.Connect(perception.GetOutputPort("observation"),
                    imagination.GetInputPort("observation"))
    builder.Connect(perception.GetOutputPort("observation"), planner.GetInputPort("observation"))
    builder.Connect(imagination.GetOutputPort("goal"), planner.GetInputPort("goal"))
    builder.Connect(planner.GetOutputPort("plan"), source.GetInputPort("plan"))
    builder.Connect(source.GetOutputPort("capture_request"),
                    perception.GetInputPort("capture_request"))


def _connect_arm_command(builder, station, source, name: str) -> None:
    """One arm's command path: the source's joint command (transits, and each move's
    differential IK rolled out along its poses) into the station's <arm>.position, the jaws'
    width into <arm>.gripper_width; the arm's state back."""
    d = station.diagram
    builder.Connect(source.GetOutputPort(f"{name}.joint_command"),
                    d.GetInputPort(f"{name}.position"))
    builder.Connect(source.GetOutputPort(f"{name}.gripper_width"),
                    d.GetInputPort(f"{name}.gripper_width"))
    builder.Connect(d.GetOutputPort(f"{name}.gripper_state"),
                    source.GetInputPort(f"{name}.gripper_state"))
    builder.Connect(d.GetOutputPort(f"{name}.state_estimated"),
                    source.GetInputPort(f"{name}.state"))
