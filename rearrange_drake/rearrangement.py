"""add_rearrangement: wires perception, imagination, planning and LfD execution to a station.

    station = make_station(scenario)
    builder.AddSystem(station.diagram)
    rearrangement = add_rearrangement(builder, station)
    simulator = Simulator(builder.Build())
    rearrangement.initialize(simulator.get_mutable_context())

The one place the diagram of shared/DESIGN.md is built; a user's larger simulation calls it the
same way, around its own systems.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import DifferentialInverseKinematicsIntegrator
from pydrake.systems.framework import LeafSystem

from rearrange_drake.imagination.imagine import make_imaginer
from rearrange_drake.models import TABLE_HEIGHT
from rearrange_drake.perception.observe import make_segmenter
from rearrange_drake.planning.arm_model import (DIFF_IK_PERIOD, ArmModel, diff_ik_parameters,
                                                make_arm_model, solve_top_down)
from rearrange_drake.planning.planner import Reach, Tolerance, palm_fits
from rearrange_drake.scenario import one_arm_reaches
from rearrange_drake.station import Station, base_pose
from rearrange_drake.systems.imagination import ImaginationSystem
from rearrange_drake.systems.lfd_source import LfdTrajectorySource
from rearrange_drake.systems.perception import PerceptionSystem
from rearrange_drake.systems.planner import PlannerSystem
from rearrange_drake.timing import StageTimer

PARK_HEIGHT = 0.35  # m above the table


class JointCommandSelector(LeafSystem):
    """position = joint_command while use_joint_command, else differential IK's output."""

    def __init__(self, n: int):
        super().__init__()
        self._ik = self.DeclareVectorInputPort("diff_ik", n)
        self._joint = self.DeclareVectorInputPort("joint_command", n)
        self._use = self.DeclareAbstractInputPort("use_joint_command", AbstractValue.Make(False))
        self.DeclareVectorOutputPort("position", n, self._calc)

    def _calc(self, context, output) -> None:
        use = self._use.Eval(context)
        output.SetFromVector((self._joint if use else self._ik).Eval(context))


@dc.dataclass
class Rearrangement:
    perception: PerceptionSystem
    imagination: ImaginationSystem
    planner: PlannerSystem
    source: LfdTrajectorySource
    diff_ik: dict  # arm name -> DifferentialInverseKinematicsIntegrator
    arms: dict  # arm name -> ArmModel
    timer: StageTimer  # wall seconds per stage, for reports

    def initialize(self, root_context) -> None:
        """Starts every differential IK at its arm's home posture."""
        for name, ik in self.diff_ik.items():
            ik.SetPositions(ik.GetMyMutableContextFromRoot(root_context), self.arms[name].home)


def _visible_points(arm: ArmModel, q, camera, table_half) -> int:
    """How many samples of the arm's surface hide some of the table from the camera: points
    whose line of sight lands on the table top."""
    seen = 0
    eye = camera.X_WC[:3, 3]
    for p in arm.surface_samples(q):
        if p[2] <= TABLE_HEIGHT:
            continue
        s = (eye[2] - TABLE_HEIGHT) / (eye[2] - p[2])  # the ray from the camera through p ...
        hit = eye + s * (p - eye)  # ... meets the table plane here
        if abs(hit[0]) <= table_half[0] and abs(hit[1]) <= table_half[1]:
            seen += 1
    return seen


def make_diff_ik(arm: ArmModel) -> DifferentialInverseKinematicsIntegrator:
    """Drake's differential IK for an arm's grasp frame: its working joint limits, a share of
    its rated joint speeds, and no joint centering: TIAGo's top-down postures lie against the
    limits of its shoulder and wrist, and pulled in the null space towards a fixed posture it
    drove joints into them until it stuck (36 times in one run, 13 cm off its command); with
    none it keeps to the branch the move was planned on."""
    return DifferentialInverseKinematicsIntegrator(
        arm.plant, arm.plant.world_frame(), arm.grasp_frame, DIFF_IK_PERIOD,
        diff_ik_parameters(arm))


def park_candidates(arm: ArmModel, camera) -> list[RigidTransform]:
    """Gripper poses beside the arm's base that the camera does not see and the arm can reach
    (IK-checked, bounded): LfdTrajectorySource picks among them at each park, from where the
    arm is, the one that hides least of the table."""
    base = arm.X_WB.translation()
    outward = np.array([base[0], base[1]]) / max(np.linalg.norm(base[:2]), 1e-9)
    lateral = np.array([-outward[1], outward[0]])
    out = []
    for height in (PARK_HEIGHT, PARK_HEIGHT + 0.1):
        z = TABLE_HEIGHT + height
        for back in (0.05, 0.15, 0.0, 0.1):
            for side in (0.15, -0.15, 0.25, -0.25, 0.0):
                xy = base[:2] + back * outward + side * lateral
                u, v = camera.project(np.array([xy[0], xy[1], z]))
                if 0 <= u < camera.width and 0 <= v < camera.height:
                    continue  # the gripper itself in view
                yaw = math.atan2(lateral[1], lateral[0])
                q = solve_top_down(arm, [xy[0], xy[1], z], yaw, arm.home)
                if q is not None:
                    out.append(arm.grasp_pose(q))
    return out or [arm.grasp_pose(arm.home)]


def table_hider(camera):
    """f(arm, q) -> how many of the arm's surface samples hide the table from the camera."""
    from rearrange_drake.models import TABLE_SIZE
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    return lambda arm, q: _visible_points(arm, q, camera, half)


def add_rearrangement(builder, station: Station, scenario=None,
                      timer: StageTimer | None = None) -> Rearrangement:
    scenario = scenario or station.scenario
    timer = timer or StageTimer()
    d = station.diagram
    arms = {}
    for spec in scenario.robots:
        arms[spec.name] = make_arm_model(spec.name, spec.kind, base_pose(spec), spec.home or None)
    camera = station.camera_model()
    segmenter = make_segmenter(scenario.perception, station.label_classes())

    perception = builder.AddSystem(PerceptionSystem(camera, segmenter, timer=timer))
    perception.set_name("perception")
    for port in ("color_image", "depth_image", "label_image"):
        builder.Connect(d.GetOutputPort(f"camera.{port}"), perception.GetInputPort(port))
    builder.Connect(d.GetOutputPort("camera.pose"), perception.GetInputPort("camera_pose"))

    band = lambda a, b: one_arm_reaches(scenario, a, b)
    reach = Reach(arms.values())  # memoised IK, shared by imagination and the planner
    doable = lambda label, pick, place: bool(reach.carriers(label, pick, place))
    imagination = builder.AddSystem(ImaginationSystem(
        make_imaginer(scenario.imagination, scenario.camera), segmenter, scenario.imagination,
        seed=scenario.seed, reach=band, doable=doable, fits=palm_fits, timer=timer))
    imagination.set_name("imagination")
    builder.Connect(perception.GetOutputPort("observation"),
                    imagination.GetInputPort("observation"))

    ex = scenario.execution
    planner = builder.AddSystem(PlannerSystem(reach,
                                              Tolerance(ex.position_tolerance, ex.yaw_tolerance),
                                              timer=timer))
    planner.set_name("planner")
    builder.Connect(perception.GetOutputPort("observation"), planner.GetInputPort("observation"))
    builder.Connect(imagination.GetOutputPort("goal"), planner.GetInputPort("goal"))

    parks = {name: park_candidates(arm, camera) for name, arm in arms.items()}
    source = builder.AddSystem(LfdTrajectorySource(arms, parks, ex.max_rounds,
                                                   hides_table=table_hider(camera), timer=timer))
    source.set_name("lfd_trajectory_source")
    builder.Connect(planner.GetOutputPort("plan"), source.GetInputPort("plan"))
    builder.Connect(source.GetOutputPort("capture_request"),
                    perception.GetInputPort("capture_request"))

    diff_ik = {}
    for name, arm in arms.items():
        n = arm.plant.num_positions()
        ik = builder.AddSystem(make_diff_ik(arm))
        ik.set_name(f"{name}.diff_ik")
        builder.Connect(source.GetOutputPort(f"{name}.X_WG_desired"),
                        ik.GetInputPort("X_AE_desired"))
        builder.Connect(d.GetOutputPort(f"{name}.state_estimated"), ik.GetInputPort("robot_state"))
        # Joint-space transits bypass differential IK, which meanwhile follows the robot.
        builder.Connect(source.GetOutputPort(f"{name}.use_joint_command"),
                        ik.GetInputPort("use_robot_state"))
        select = builder.AddSystem(JointCommandSelector(n))
        select.set_name(f"{name}.command_selector")
        builder.Connect(ik.GetOutputPort("joint_positions"), select.GetInputPort("diff_ik"))
        builder.Connect(source.GetOutputPort(f"{name}.joint_command"),
                        select.GetInputPort("joint_command"))
        builder.Connect(source.GetOutputPort(f"{name}.use_joint_command"),
                        select.GetInputPort("use_joint_command"))
        builder.Connect(select.GetOutputPort("position"), d.GetInputPort(f"{name}.position"))
        builder.Connect(source.GetOutputPort(f"{name}.gripper_width"),
                        d.GetInputPort(f"{name}.gripper_width"))
        builder.Connect(d.GetOutputPort(f"{name}.gripper_state"),
                        source.GetInputPort(f"{name}.gripper_state"))
        builder.Connect(d.GetOutputPort(f"{name}.state_estimated"),
                        source.GetInputPort(f"{name}.state"))
        diff_ik[name] = ik
    return Rearrangement(perception, imagination, planner, source, diff_ik, arms, timer)
