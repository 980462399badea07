"""The robots: arm kinds (models, joints, home postures, PD gains, rough reach) and the
parallel gripper every arm carries. The one home of every robot and gripper constant.

Pure data and arithmetic (no Drake): the scenario validates against it, the station builds from
it, motion plans with it.
"""

import dataclasses as dc
import math

import numpy as np


@dc.dataclass(frozen=True)
class ArmKind:
    kind: str
    url: str
    base_frame: str  # welded to the world at the scenario's base pose
    tool_frame: str  # the flange the gripper is mounted on
    joints: tuple[str, ...]
    home: tuple[float, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    # Gripper mount on the tool frame: rotation as roll-pitch-yaw (rad), the gripper's z axis
    # (its approach direction) along the tool's outward axis.
    gripper_rpy: tuple[float, float, float]
    # Where the shoulder sits in the base frame, and the horizontal distance band from it in
    # which a top-down grasp at table height is comfortably reachable. A cheap filter for
    # placing objects; the planner checks real reachability with IK.
    shoulder_xyz: tuple[float, float, float]
    reach: tuple[float, float]
    # Narrower ranges than the model's for some joints, (joint, lower, upper): IK and
    # differential IK keep inside them.
    working_limits: tuple[tuple[str, float, float], ...] = ()
    # A prismatic joint that raises the whole arm (TIAGo's torso), or "".
    lift_joint: str = ""
    # s a joint takes to reach its rated speed from rest: the acceleration every command keeps
    # to (shared/facts gives none; a quarter of a second is within what both arms' drives do).
    acceleration_time: float = 0.25

    def rated_accelerations(self, rated_speeds):
        """Per joint, the acceleration limit (rad/s^2 or m/s^2) from its rated speed."""
        return [v / self.acceleration_time for v in rated_speeds]


UR3 = ArmKind(
    kind="ur3",
    url="package://rearrange_drake/ur3/ur3.urdf",
    base_frame="base_link",
    tool_frame="tool0",
    joints=("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
            "wrist_2_joint", "wrist_3_joint"),
    home=(0.0, -1.9, 1.9, -1.57, -1.57, 0.0),
    kp=(2000.0, 2000.0, 1000.0, 300.0, 300.0, 100.0),
    kd=(60.0, 60.0, 30.0, 8.0, 8.0, 4.0),
    gripper_rpy=(0.0, 0.0, 0.0),
    shoulder_xyz=(0.0, 0.0, 0.1519),
    # Inner edge measured with the planner (lift and carry, the object's box 1 cm clear of the
    # arm's own links): at 0.15 m from the shoulder 1 of 20 pick/object pairs (orange, cup,
    # book, cell phone; five directions) could be lifted, at 0.18 m 15, from 0.21 m all.
    reach=(0.20, 0.42),
)

TIAGO = ArmKind(
    kind="tiago",
    url="package://rearrange_drake/tiago/tiago_arm.urdf",
    base_frame="base_footprint",
    tool_frame="arm_tool_link",
    joints=("torso_lift_joint", "arm_1_joint", "arm_2_joint", "arm_3_joint", "arm_4_joint",
            "arm_5_joint", "arm_6_joint", "arm_7_joint"),
    # Raised, gripper down above the table's far edge and outside the camera's view. (PAL's
    # tucked home, 0.15 / [0.20, -1.34, -0.20, 1.94, -1.57, 1.37, 0.0], holds the gripper
    # below the table top, where no path to the table starts well.)
    home=(0.236, 1.643, 1.021, -2.26, 2.248, -2.002, 1.291, 0.966),
    kp=(2.0e4, 1000.0, 1000.0, 500.0, 500.0, 100.0, 100.0, 50.0),
    kd=(2.0e3, 40.0, 40.0, 20.0, 20.0, 5.0, 5.0, 3.0),
    gripper_rpy=(0.0, math.pi / 2, 0.0),
    shoulder_xyz=(0.093, 0.014, 0.8875),
    # Measured with the planner's IK (top-down, any of two yaws, torso in its working range):
    # below 0.35 m from the shoulder 3 of 11 table points reach, 0.40-0.70 m all but 2 of 130.
    reach=(0.38, 0.65),
    # The torso stays up: lowered below about 0.1 m, the shoulder's link (arm_2) comes down
    # onto the top of a 0.75 m table when the arm reaches across it.
    working_limits=(("torso_lift_joint", 0.06, 0.35),),
    lift_joint="torso_lift_joint",
)

ARM_KINDS = {arm.kind: arm for arm in (UR3, TIAGO)}


def shoulder_xy(kind: ArmKind, base_xyz, base_yaw_deg: float) -> np.ndarray:
    """World xy of the shoulder of an arm of `kind` mounted at base_xyz, turned base_yaw_deg."""
    yaw = math.radians(base_yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    sx, sy, _ = kind.shoulder_xyz
    return np.array([base_xyz[0] + c * sx - s * sy, base_xyz[1] + s * sx + c * sy])


def arms_reaching(robots, xy) -> list[str]:
    """Names of the robots (each with .kind, .name, .base_xyz, .base_yaw_deg, as a scenario's
    RobotSpec) whose rough reach band (ArmKind.reach) holds the table point xy."""
    names = []
    for robot in robots:
        kind = ARM_KINDS[robot.kind]
        lo, hi = kind.reach
        d = float(np.linalg.norm(np.asarray(xy[:2]) - shoulder_xy(kind, robot.base_xyz,
                                                                   robot.base_yaw_deg)))
        if lo <= d <= hi:
            names.append(robot.name)
    return names


def one_arm_reaches(robots, a, b) -> bool:
    """Whether some robot's rough reach band holds both table points (a pick and a place)."""
    return bool(set(arms_reaching(robots, a)) & set(arms_reaching(robots, b)))


@dc.dataclass(frozen=True)
class Gripper:
    """The parallel-jaw gripper every arm carries (its model, models/grippers/
    parallel_gripper.sdf, is generated from these figures by tools/generate_models.py)."""
    url: str
    stroke: float  # m: the jaws' full opening
    force_limit: float  # N the jaws' controller squeezes with at most
    palm_size: tuple[float, float, float]  # m: across and along the closing axis, thickness
    finger_size: tuple[float, float, float]  # m: across and along the closing axis, length

    @property
    def palm_above_fingertips(self) -> float:
        """How high the palm's underside is above the fingertips (m): the fingers' length."""
        return self.finger_size[2]


GRIPPER = Gripper(
    url="package://rearrange_drake/grippers/parallel_gripper.sdf",
    stroke=0.085,
    force_limit=40.0,  # Drake's SchunkWsgPositionController default
    palm_size=(0.05, 0.125, 0.04),
    finger_size=(0.022, 0.010, 0.060),
)
