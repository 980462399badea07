"""Writes the robot, gripper, table and object models into rearrange_drake/models/.

The numbers come from shared/facts/robots.md (UR3 and TIAGo kinematics, limits, masses) and from
rearrange_drake/models/catalogue.yaml (objects). Geometry is primitive: one cylinder per link
segment, from the link's origin to the next joint. Run after editing either source:

    python tools/generate_models.py          # rewrite the files
    python tools/generate_models.py --check  # exit 1 if a shipped file differs

tests/test_models.py runs the check, so a model and its source cannot drift apart.
"""

import argparse
import math
import sys
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rearrange_drake.models import (  # noqa: E402
    MODELS_DIR, TABLE_HEIGHT, TABLE_SIZE, TABLE_THICKNESS, load_catalogue)
from rearrange_drake.robots import GRIPPER as GRIPPER_SPEC  # noqa: E402

DEG = math.pi / 180
PI = math.pi


# ---------------------------------------------------------------- helpers

def _fmt(values) -> str:
    return " ".join(f"{v:.9g}" if abs(v) > 1e-12 else "0" for v in values)


def _moments(inertia) -> list[tuple[str, str]]:
    """The six inertia entries (name, text); round-off (a product of inertia that is zero by
    symmetry comes out 1e-22 or 0 depending on the BLAS) written as 0, so the check is
    machine-independent (test_models: test_generated_models_match_their_sources)."""
    return [(name, f"{v:.6g}" if abs(v) > 1e-15 else "0")
            for name, v in (("ixx", inertia[0, 0]), ("ixy", inertia[0, 1]),
                            ("ixz", inertia[0, 2]), ("iyy", inertia[1, 1]),
                            ("iyz", inertia[1, 2]), ("izz", inertia[2, 2]))]


def _rpy_z_to(direction) -> tuple[float, float, float]:
    """Roll-pitch-yaw of a frame whose z axis points along `direction`."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    pitch = math.atan2(math.hypot(d[0], d[1]), d[2])
    yaw = math.atan2(d[1], d[0])
    # R = Rz(yaw) Ry(pitch): its z column is (cos yaw sin pitch, sin yaw sin pitch, cos pitch).
    return (0.0, pitch, yaw)


def _rot_rpy(rpy) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _rpy_of(r: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (URDF convention, R = Rz Ry Rx) of a rotation matrix."""
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    return (math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0]))


def _cylinder_inertia(mass, radius, length, rpy) -> np.ndarray:
    ixx = mass * (3 * radius**2 + length**2) / 12
    izz = mass * radius**2 / 2
    r = _rot_rpy(rpy)
    return r @ np.diag([ixx, ixx, izz]) @ r.T


def _box_inertia(mass, size) -> np.ndarray:
    lx, ly, lz = size
    return np.diag([mass * (ly**2 + lz**2), mass * (lx**2 + lz**2), mass * (lx**2 + ly**2)]) / 12


# ---------------------------------------------------------------- robots (URDF)

class Segment:
    """A cylinder from p0 to p1 in the link frame, used for visual and collision."""

    def __init__(self, p0, p1, radius):
        self.p0, self.p1, self.radius = np.array(p0, float), np.array(p1, float), radius

    @property
    def length(self) -> float:
        return max(float(np.linalg.norm(self.p1 - self.p0)), 1e-3)

    @property
    def centre(self):
        return (self.p0 + self.p1) / 2

    @property
    def rpy(self):
        d = self.p1 - self.p0
        return _rpy_z_to(d) if np.linalg.norm(d) > 1e-9 else (0.0, 0.0, 0.0)


class Link:
    def __init__(self, name, mass, segments, rgba, com=None, inertia_diag=None):
        self.name, self.mass, self.segments, self.rgba = name, mass, segments, rgba
        self.com, self.inertia_diag = com, inertia_diag

    def inertia(self):
        """(com, 3x3 inertia about com): given, or from the segments as solid cylinders."""
        if self.inertia_diag is not None:
            ixx, izz = self.inertia_diag
            return np.array(self.com, float), np.diag([ixx, ixx, izz])
        lengths = np.array([s.length for s in self.segments])
        masses = self.mass * lengths / lengths.sum()
        com = sum(m * s.centre for m, s in zip(masses, self.segments)) / self.mass
        inertia = np.zeros((3, 3))
        for m, s in zip(masses, self.segments):
            d = s.centre - com
            inertia += _cylinder_inertia(m, s.radius, s.length, s.rpy)
            inertia += m * (d @ d * np.eye(3) - np.outer(d, d))
        return com, inertia


class Joint:
    def __init__(self, name, kind, parent, child, xyz, rpy, lower=None, upper=None,
                 velocity=None, effort=None, rotor=(1e-5, 100.0)):
        self.name, self.kind, self.parent, self.child = name, kind, parent, child
        self.xyz, self.rpy = xyz, rpy
        self.lower, self.upper, self.velocity, self.effort = lower, upper, velocity, effort
        self.rotor = rotor


def _urdf(robot_name, links, joints, collision_group) -> str:
    out = ['<?xml version="1.0"?>',
           "<!-- Generated by tools/generate_models.py from shared/facts/robots.md. Do not edit. -->",
           f'<robot name="{robot_name}" xmlns:drake="http://drake.mit.edu">']
    for link in links:
        com, inertia = link.inertia()
        out.append(f'  <link name="{link.name}">')
        out.append("    <inertial>")
        out.append(f'      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>')
        out.append(f'      <mass value="{link.mass:.6g}"/>')
        out.append("      <inertia " + " ".join(f'{name}="{text}"'
                                                 for name, text in _moments(inertia)) + "/>")
        out.append("    </inertial>")
        for k, seg in enumerate(link.segments):
            geometry = f'<cylinder radius="{seg.radius:.6g}" length="{seg.length:.6g}"/>'
            origin = f'<origin xyz="{_fmt(seg.centre)}" rpy="{_fmt(seg.rpy)}"/>'
            out.append(f'    <visual name="{link.name}_visual_{k}">{origin}<geometry>{geometry}'
                       f'</geometry><material><color rgba="{_fmt(link.rgba)}"/></material></visual>')
            out.append(f'    <collision name="{link.name}_collision_{k}">{origin}'
                       f"<geometry>{geometry}</geometry></collision>")
        out.append("  </link>")
    for j in joints:
        out.append(f'  <joint name="{j.name}" type="{j.kind}">')
        out.append(f'    <parent link="{j.parent}"/><child link="{j.child}"/>')
        out.append(f'    <origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/>')
        if j.kind != "fixed":
            out.append('    <axis xyz="0 0 1"/>')
            out.append(f'    <limit lower="{j.lower:.9g}" upper="{j.upper:.9g}" '
                       f'velocity="{j.velocity:.6g}" effort="{j.effort:.6g}"/>')
            out.append('    <dynamics damping="0.1"/>')
        out.append("  </joint>")
    for j in joints:
        if j.kind == "fixed":
            continue
        rotor_inertia, gear_ratio = j.rotor
        out.append(f'  <transmission name="{j.name}_transmission">'
                   f"<type>transmission_interface/SimpleTransmission</type>"
                   f'<joint name="{j.name}"><hardwareInterface>PositionJointInterface'
                   f'</hardwareInterface></joint><actuator name="{j.name}_motor">'
                   f'<drake:rotor_inertia value="{rotor_inertia:.6g}"/>'
                   f'<drake:gear_ratio value="{gear_ratio:.6g}"/>'
                   f"<mechanicalReduction>1</mechanicalReduction></actuator></transmission>")
    # The arm's own links never collide with each other: primitive cylinders overlap at joints.
    out.append(f'  <drake:collision_filter_group name="{collision_group}">')
    for link in links:
        out.append(f'    <drake:member link="{link.name}"/>')
    out.append(f'    <drake:ignored_collision_filter_group name="{collision_group}"/>')
    out.append("  </drake:collision_filter_group>")
    out.append("</robot>")
    return "\n".join(out) + "\n"


def ur3_urdf() -> str:
    grey, blue = (0.72, 0.74, 0.78, 1), (0.25, 0.45, 0.75, 1)
    links = [
        Link("base_link", 0.2, [Segment((0, 0, 0), (0, 0, 0.01), 0.08)], grey),
        Link("base_link_inertia", 2.0, [Segment((0, 0, 0), (0, 0, 0.038), 0.075)], grey,
             com=(0, 0, 0.019), inertia_diag=(0.0030531654, 0.005625)),
        Link("shoulder_link", 2.0, [Segment((0, 0, -0.11), (0, 0, 0.02), 0.060),
                                    Segment((0, 0, 0), (0, -0.06, 0), 0.060)], blue,
             com=(0, 0, -0.02), inertia_diag=(0.0080932, 0.005625)),
        Link("upper_arm_link", 3.42, [Segment((0, 0, 0.06), (0, 0, 0.17), 0.060),
                                      Segment((0, 0, 0.12), (-0.24365, 0, 0.12), 0.054),
                                      Segment((-0.24365, 0, 0.17), (-0.24365, 0, 0.08), 0.060)],
             grey, com=(-0.11365, 0, 0.1157), inertia_diag=(0.0217285, 0.0096188)),
        Link("forearm_link", 1.26, [Segment((0, 0, 0.0275), (-0.21325, 0, 0.0275), 0.040),
                                    Segment((-0.21325, 0, 0.0275), (-0.21325, 0, 0.07), 0.040)],
             grey, com=(-0.16325, 0, 0.0238), inertia_diag=(0.0065468, 0.0035438)),
        Link("wrist_1_link", 0.8, [Segment((0, 0, -0.02), (0, -0.06, 0), 0.045)], blue,
             com=(0, -0.01, 0), inertia_diag=(0.0016106, 0.00225)),
        Link("wrist_2_link", 0.8, [Segment((0, 0, -0.02), (0, 0.06, 0), 0.045)], blue,
             com=(0, 0.01, 0), inertia_diag=(0.0015722, 0.00225)),
        Link("wrist_3_link", 0.35, [Segment((0, 0, -0.04), (0, 0, 0), 0.040)], grey,
             com=(0, 0, -0.02), inertia_diag=(0.00013627, 0.0001792)),
    ]
    big, small = (1e-5, 100.0), (5e-6, 100.0)
    joints = [
        Joint("base_link-base_link_inertia", "fixed", "base_link", "base_link_inertia",
              (0, 0, 0), (0, 0, PI)),
        Joint("shoulder_pan_joint", "revolute", "base_link_inertia", "shoulder_link",
              (0, 0, 0.1519), (0, 0, 0), -2 * PI, 2 * PI, PI, 56, big),
        Joint("shoulder_lift_joint", "revolute", "shoulder_link", "upper_arm_link",
              (0, 0, 0), (PI / 2, 0, 0), -2 * PI, 2 * PI, PI, 56, big),
        Joint("elbow_joint", "revolute", "upper_arm_link", "forearm_link",
              (-0.24365, 0, 0), (0, 0, 0), -PI, PI, PI, 28, big),
        Joint("wrist_1_joint", "revolute", "forearm_link", "wrist_1_link",
              (-0.21325, 0, 0.11235), (0, 0, 0), -2 * PI, 2 * PI, 2 * PI, 12, small),
        Joint("wrist_2_joint", "revolute", "wrist_1_link", "wrist_2_link",
              (0, -0.08535, 0), (PI / 2, 0, 0), -2 * PI, 2 * PI, 2 * PI, 12, small),
        Joint("wrist_3_joint", "revolute", "wrist_2_link", "wrist_3_link",
              (0, 0.0819, 0), (PI / 2, PI, PI), -2 * PI, 2 * PI, 2 * PI, 12, small),
    ]
    text = _urdf("ur3", links, joints, "ur3_links")
    # Frames without bodies: the flange and tool0 (ROS-Industrial convention). URDF frames
    # attach to links only, so tool0's rotation is composed here.
    flange_rpy, tool0_in_flange_rpy = (0, -PI / 2, -PI / 2), (PI / 2, 0, PI / 2)
    tool0_rpy = _rpy_of(_rot_rpy(flange_rpy) @ _rot_rpy(tool0_in_flange_rpy))
    frames = (f'  <frame name="flange" link="wrist_3_link" xyz="0 0 0" rpy="{_fmt(flange_rpy)}"/>\n'
              f'  <frame name="tool0" link="wrist_3_link" xyz="0 0 0" rpy="{_fmt(tool0_rpy)}"/>\n')
    return text.replace("</robot>\n", frames + "</robot>\n")


def tiago_urdf() -> str:
    white, grey, dark = (0.92, 0.92, 0.92, 1), (0.6, 0.6, 0.62, 1), (0.2, 0.2, 0.22, 1)
    arm = [  # name, xyz of this joint in parent, rpy (deg), lower, upper (deg), vel, effort, mass
        ("arm_1", (0.15505, 0.014, -0.151), (0, 0, -90), 0, 157.5, 1.95, 43, 1.563428),
        ("arm_2", (0.125, 0.0195, -0.031), (90, 0, 0), -90, 62.5, 1.95, 43, 1.800397),
        ("arm_3", (0.0895, 0, -0.0015), (-90, 0, 90), -202.5, 90, 2.35, 26, 1.8),
        ("arm_4", (-0.02, -0.027, -0.222), (-90, -90, 0), -22.5, 135, 2.35, 26, 1.432697),
        ("arm_5", (-0.162, 0.02, 0.027), (90, -90, -90), -120, 120, 1.95, 3, 1.655819),
        ("arm_6", (0, 0, 0.15), (0, -90, -90), -81, 81, 1.76, 6.6, 0.370063),
        ("arm_7", (0, 0, 0), (90, 0, 90), -120, 120, 1.76, 6.6, 0.234252),
    ]
    tool_xyz, tool_rpy = (0, 0, 0.046), (90 * DEG, -90 * DEG, 180 * DEG)
    radii = [0.055, 0.05, 0.05, 0.045, 0.045, 0.04, 0.035]
    links = [
        Link("base_footprint", 0.1, [Segment((0, 0, 0), (0, 0, 0.01), 0.05)], dark),
        Link("base_link", 28.0, [Segment((0, 0, -0.09), (0, 0, 0.19), 0.27)], white),
        Link("torso_fixed_link", 14.0136, [Segment((0, 0, 0), (0, 0, 0.55), 0.12)], grey),
        Link("torso_lift_link", 6.93198, [Segment((-0.02, 0, -0.2), (-0.02, 0, 0.05), 0.13)],
             white),
    ]
    joints = [
        Joint("base_footprint_joint", "fixed", "base_footprint", "base_link", (0, 0, 0.0985),
              (0, 0, 0)),
        Joint("torso_fixed_joint", "fixed", "base_link", "torso_fixed_link", (-0.062, 0, 0.193),
              (0, 0, 0)),
        Joint("torso_lift_joint", "prismatic", "torso_fixed_link", "torso_lift_link",
              (0, 0, 0.597), (0, 0, 0), 0.0, 0.35, 0.07, 2000, (1e-4, 100.0)),
    ]
    parent = "torso_lift_link"
    for k, (name, xyz, rpy, lo, hi, vel, effort, mass) in enumerate(arm):
        link = f"{name}_link"
        next_xyz = arm[k + 1][1] if k + 1 < len(arm) else tool_xyz
        seg = (Segment((0, 0, -0.03), (0, 0, 0.03), radii[k]) if np.linalg.norm(next_xyz) < 1e-9
               else Segment((0, 0, 0), next_xyz, radii[k]))
        links.append(Link(link, mass, [seg], white if k % 2 == 0 else dark))
        rotor = (1e-5, 100.0) if k < 4 else (5e-6, 100.0)
        joints.append(Joint(f"{name}_joint", "revolute", parent, link, xyz,
                            tuple(a * DEG for a in rpy), lo * DEG, hi * DEG, vel, effort, rotor))
        parent = link
    links.append(Link("arm_tool_link", 0.1, [Segment((0, 0, -0.01), (0, 0, 0.0), 0.03)], dark))
    joints.append(Joint("arm_tool_joint", "fixed", "arm_7_link", "arm_tool_link", tool_xyz,
                        tool_rpy))
    return _urdf("tiago", links, joints, "tiago_links")


# ---------------------------------------------------------------- SDF helpers

def _sdf_geometry(shape, size) -> str:
    if shape == "box":
        return f"<box><size>{_fmt(size)}</size></box>"
    if shape == "cylinder":
        return f"<cylinder><radius>{size[0]:.6g}</radius><length>{size[1]:.6g}</length></cylinder>"
    if shape == "ellipsoid":
        return f"<ellipsoid><radii>{_fmt(size)}</radii></ellipsoid>"
    raise ValueError(f"unknown shape {shape!r}")


def _sdf_inertial(mass, com, inertia) -> str:
    return (f"<inertial><pose>{_fmt(com)} 0 0 0</pose><mass>{mass:.6g}</mass><inertia>"
            + "".join(f"<{name}>{text}</{name}>" for name, text in _moments(inertia))
            + "</inertia></inertial>")


# Rigid-rigid pairs (objects on the table) fall back to point contact. SAP damps point contact
# through the relaxation time; its default lets a resting phone creep ~8 mm into the table
# over 0.5 s, 1 ms keeps that under 0.1 mm.
POINT_STIFFNESS = 2e4  # N/m
RELAXATION_TIME = 1e-3  # s


def _hydro(modulus, mu, compliant=True, resolution=None) -> str:
    kind = "<drake:compliant_hydroelastic/>" if compliant else "<drake:rigid_hydroelastic/>"
    res = f"<drake:mesh_resolution_hint>{resolution:.6g}</drake:mesh_resolution_hint>" \
        if resolution else ""
    modulus_tag = (f"<drake:hydroelastic_modulus>{modulus:.6g}</drake:hydroelastic_modulus>"
                   if compliant else "")
    return (f"<drake:proximity_properties>{kind}{modulus_tag}{res}"
            f"<drake:mu_dynamic>{mu}</drake:mu_dynamic><drake:mu_static>{mu}</drake:mu_static>"
            f"<drake:hunt_crossley_dissipation>3.0</drake:hunt_crossley_dissipation>"
            f"<drake:point_contact_stiffness>{POINT_STIFFNESS:.6g}</drake:point_contact_stiffness>"
            f"<drake:relaxation_time>{RELAXATION_TIME:.6g}</drake:relaxation_time>"
            f"</drake:proximity_properties>")


def _sdf(model_name, body) -> str:
    return ('<?xml version="1.0"?>\n'
            "<!-- Generated by tools/generate_models.py. Do not edit. -->\n"
            f'<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
            f'<model name="{escape(model_name)}">\n{body}</model>\n</sdf>\n')


# ---------------------------------------------------------------- gripper

# Sizes and stroke from robots.GRIPPER (planning uses the same figures); masses and the joints'
# effort limit are the model's alone.
GRIPPER = dict(palm=GRIPPER_SPEC.palm_size, palm_mass=0.6, finger=GRIPPER_SPEC.finger_size,
               finger_mass=0.05, stroke=GRIPPER_SPEC.stroke, effort=80.0)


def gripper_sdf() -> str:
    lx, ly, lz = GRIPPER["palm"]
    fx, fy, fz = GRIPPER["finger"]
    half = GRIPPER["stroke"] / 2
    palm = (f'<link name="body"><pose>0 0 0 0 0 0</pose>'
            f'{_sdf_inertial(GRIPPER["palm_mass"], (0, 0, lz / 2), _box_inertia(GRIPPER["palm_mass"], GRIPPER["palm"]))}'
            f'<visual name="palm"><pose>0 0 {lz / 2:.6g} 0 0 0</pose><geometry>'
            f'{_sdf_geometry("box", GRIPPER["palm"])}</geometry><material><diffuse>0.15 0.15 0.17 1'
            f"</diffuse></material></visual>"
            f'<collision name="palm"><pose>0 0 {lz / 2:.6g} 0 0 0</pose><geometry>'
            f'{_sdf_geometry("box", GRIPPER["palm"])}</geometry>{_hydro(1e6, 1.0)}</collision>'
            f"</link>\n")
    body = palm
    for side, sign, lower, upper in (("left", -1, -half, 0.0), ("right", 1, 0.0, half)):
        centre = (0, sign * fy / 2, lz + fz / 2)
        body += (f'<link name="{side}_finger"><pose>0 0 0 0 0 0</pose>'
                 f'{_sdf_inertial(GRIPPER["finger_mass"], centre, _box_inertia(GRIPPER["finger_mass"], GRIPPER["finger"]))}'
                 f'<visual name="{side}_finger"><pose>{_fmt(centre)} 0 0 0</pose><geometry>'
                 f'{_sdf_geometry("box", GRIPPER["finger"])}</geometry><material><diffuse>'
                 f"0.55 0.55 0.6 1</diffuse></material></visual>"
                 f'<collision name="{side}_finger"><pose>{_fmt(centre)} 0 0 0</pose><geometry>'
                 f'{_sdf_geometry("box", GRIPPER["finger"])}</geometry>{_hydro(1e6, 1.0)}'
                 f"</collision></link>\n"
                 f'<joint name="{side}_finger_sliding_joint" type="prismatic"><parent>body</parent>'
                 f"<child>{side}_finger</child><axis><xyz>0 1 0</xyz><limit><lower>{lower:.6g}"
                 f"</lower><upper>{upper:.6g}</upper><effort>{GRIPPER['effort']:.6g}</effort>"
                 f"<velocity>0.5</velocity></limit><dynamics><damping>0.5</damping></dynamics>"
                 f"</axis></joint>\n")
    tip = lz + fz
    body += (f'<frame name="mount" attached_to="body"><pose>0 0 0 0 0 0</pose></frame>\n'
             f"<!-- grasp_frame: between the fingertips, at their lower end. -->\n"
             f'<frame name="grasp_frame" attached_to="body"><pose>0 0 {tip:.6g} 0 0 0</pose></frame>\n')
    return _sdf("parallel_gripper", body)


# ---------------------------------------------------------------- table

def table_sdf() -> str:
    sx, sy = TABLE_SIZE
    t = TABLE_THICKNESS
    top = (f'<visual name="top"><pose>0 0 {-t / 2:.6g} 0 0 0</pose><geometry>'
           f"{_sdf_geometry('box', (sx, sy, t))}</geometry><material><diffuse>0.93 0.92 0.88 1"
           f"</diffuse></material></visual>"
           f'<collision name="top"><pose>0 0 {-t / 2:.6g} 0 0 0</pose><geometry>'
           f"{_sdf_geometry('box', (sx, sy, t))}</geometry>{_hydro(0, 0.8, compliant=False)}"
           f"</collision>")
    legs = ""
    leg_h = TABLE_HEIGHT - t
    for k, (x, y) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        pose = f"{x * (sx / 2 - 0.05):.6g} {y * (sy / 2 - 0.05):.6g} {-t - leg_h / 2:.6g} 0 0 0"
        legs += (f'<visual name="leg_{k}"><pose>{pose}</pose><geometry>'
                 f"{_sdf_geometry('box', (0.05, 0.05, leg_h))}</geometry><material><diffuse>"
                 f"0.45 0.32 0.2 1</diffuse></material></visual>")
    inertial = _sdf_inertial(20.0, (0, 0, -t / 2), _box_inertia(20.0, (sx, sy, t)))
    body = (f"<!-- Origin at the centre of the top surface. -->\n"
            f'<link name="table_top">{inertial}{top}{legs}</link>\n')
    return _sdf("table", body)


# ---------------------------------------------------------------- objects

def _part_inertia(part, mass) -> np.ndarray:
    if part.shape == "box":
        local = _box_inertia(mass, part.size)
    elif part.shape == "cylinder":
        return _cylinder_inertia(mass, part.size[0], part.size[1], (0, 0, part.yaw))
    else:
        a, b, c = part.size
        local = mass / 5 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    r = _rot_rpy((0, 0, part.yaw))
    return r @ local @ r.T


def _part_volume(part) -> float:
    if part.shape == "box":
        return float(np.prod(part.size))
    if part.shape == "cylinder":
        return math.pi * part.size[0] ** 2 * part.size[1]
    return 4 / 3 * math.pi * float(np.prod(part.size))


FOOT_RADIUS = 1e-3  # m
FOOT_LIFT = 1.5e-3  # resting collision shapes start this far above their feet's bottom


def _rests_on_table(part) -> bool:
    half = part.size[2] / 2 if part.shape == "box" else part.size[1] / 2
    return part.shape in ("box", "cylinder") and abs(part.xyz[2] - half) < 1e-6


def _feet(part) -> list[tuple[float, float]]:
    """Foot centres (xy, object frame) at the corners of a resting shape's bottom face."""
    if part.shape == "box":
        hx, hy = part.size[0] / 2 - FOOT_RADIUS, part.size[1] / 2 - FOOT_RADIUS
        local = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
    else:
        r = part.size[0] - FOOT_RADIUS
        local = [(r * math.cos(a), r * math.sin(a)) for a in np.arange(4) * math.pi / 2 + math.pi / 4]
    c, s = math.cos(part.yaw), math.sin(part.yaw)
    return [(part.xyz[0] + c * x - s * y, part.xyz[1] + s * x + c * y) for x, y in local]


def object_sdf(spec) -> str:
    volumes = np.array([_part_volume(p) for p in spec.parts])
    masses = spec.mass * volumes / volumes.sum()
    centres = np.array([p.xyz for p in spec.parts], float)
    com = masses @ centres / spec.mass
    inertia = np.zeros((3, 3))
    for m, p, c in zip(masses, spec.parts, centres):
        d = c - com
        inertia += _part_inertia(p, m) + m * (d @ d * np.eye(3) - np.outer(d, d))
    body = f'<link name="body">{_sdf_inertial(spec.mass, com, inertia)}\n'
    for k, p in enumerate(spec.parts):
        pose = f"{_fmt(p.xyz)} 0 0 {p.yaw:.6g}"
        body += (f'  <visual name="{p.role}_{k}"><pose>{pose}</pose><geometry>'
                 f"{_sdf_geometry(p.shape, p.size)}</geometry><material><diffuse>{_fmt(p.rgba)}"
                 f"</diffuse></material></visual>\n")
    collisions = spec.collision_shapes or [p for p in spec.parts if p.collision]
    feet = []
    for k, p in enumerate(collisions):
        xyz, size = list(p.xyz), list(p.size)
        if _rests_on_table(p):
            # Rest on small spheres at the bottom corners: point contact then gives SAP several
            # support points instead of one box-box point per pair (faster, no rocking).
            feet += _feet(p)
            lift = FOOT_LIFT
            if p.shape == "box":
                size[2] -= lift
            else:
                size[1] -= lift
            xyz[2] += lift / 2
        pose = f"{_fmt(xyz)} 0 0 {p.yaw:.6g}"
        res = 0.01 if p.shape != "box" else None
        body += (f'  <collision name="collision_{k}"><pose>{pose}</pose><geometry>'
                 f"{_sdf_geometry(p.shape, size)}</geometry>{_hydro(1e7, 1.0, compliant=False, resolution=res)}"
                 f"</collision>\n")
    for k, (x, y) in enumerate(feet):
        body += (f'  <collision name="foot_{k}"><pose>{_fmt((x, y, FOOT_RADIUS))} 0 0 0</pose>'
                 f"<geometry><sphere><radius>{FOOT_RADIUS:.6g}</radius></sphere></geometry>"
                 f"{_hydro(0, 1.0, compliant=False, resolution=0.01)}</collision>\n")
    body += "</link>\n"
    return _sdf(spec.model_name, body)


# ---------------------------------------------------------------- main

def generated_files() -> dict[Path, str]:
    files = {
        MODELS_DIR / "ur3" / "ur3.urdf": ur3_urdf(),
        MODELS_DIR / "tiago" / "tiago_arm.urdf": tiago_urdf(),
        MODELS_DIR / "grippers" / "parallel_gripper.sdf": gripper_sdf(),
        MODELS_DIR / "table" / "table.sdf": table_sdf(),
    }
    for spec in load_catalogue().values():
        files[MODELS_DIR / "objects" / f"{spec.model_name}.sdf"] = object_sdf(spec)
    return files


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare, write nothing")
    args = parser.parse_args()
    stale = []
    for path, text in generated_files().items():
        if path.exists() and path.read_text() == text:
            continue
        stale.append(path)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    for path in stale:
        print(("stale: " if args.check else "wrote: ") + str(path.relative_to(ROOT)))
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
