"""Per-arm control plants and inverse kinematics for top-down grasps.

A control plant holds one arm welded at its base pose, without gripper joints or objects, and a
`grasp_frame` fixed where the station's gripper has its fingertip centre. Differential IK and
reachability checks run on it, never on the simulation plant.
"""

import dataclasses as dc
import functools
import math

import numpy as np
from pydrake.geometry import Cylinder, SceneGraph
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import (DifferentialInverseKinematicsParameters,
                                                  DifferentialInverseKinematicsStatus,
                                                  DoDifferentialInverseKinematics,
                                                  InverseKinematics)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (FixedOffsetFrame, Frame, JacobianWrtVariable,
                                    ModelInstanceIndex)
from pydrake.solvers import Solve

from rearrange_drake.geometry import distance_to_box
from rearrange_drake.models import TABLE_HEIGHT, TABLE_SIZE, TABLE_THICKNESS
from rearrange_drake.models.parsing import new_parser
from rearrange_drake.robots import ARM_KINDS, GRIPPER, ArmKind


@dc.dataclass
class ArmModel:
    name: str
    kind: ArmKind
    plant: MultibodyPlant
    model: ModelInstanceIndex
    grasp_frame: Frame
    X_WB: RigidTransform
    home: np.ndarray
    samples_in_body: dict  # body name -> points (n, 3) in the body frame on its collision shapes
    # body name -> points (n, 3) in the body frame, SURFACE_STEP apart, of the links that move
    # relative to the grasp frame (what a carried object may run into)
    surface_in_body: dict
    # Bodies that move with more than the first joint: the ones that can come down on the table
    # (the others are the arm's mount, which may stand on it).
    table_bodies: frozenset
    limits: tuple  # (lower, upper): the model's joint limits narrowed by the kind's working_limits
    margins: np.ndarray  # per joint, how far inside `limits` IK keeps (joint_margins)
    # Bodies of surface_in_body that can swing into the gripper: all but the two next to it
    # (moved by the last two joints only, they stay beside its mount whatever the joints)
    gripper_reach_bodies: frozenset = frozenset()
    fk_context: object = dc.field(default=None, repr=False, compare=False)  # made on first use
    surface_cells: object = dc.field(default=None, repr=False, compare=False)  # likewise
    ik_program: object = dc.field(default=None, repr=False, compare=False)  # IkProgram, likewise

    @property
    def lower(self) -> np.ndarray:
        return self.limits[0]

    @property
    def upper(self) -> np.ndarray:
        return self.limits[1]

    @property
    def rated_speeds(self) -> np.ndarray:
        """Per joint, its rated speed (the model's velocity limit; rad/s or m/s)."""
        return self.plant.GetVelocityUpperLimits()

    @property
    def rated_accelerations(self) -> np.ndarray:
        return np.asarray(self.kind.rated_accelerations(self.rated_speeds), float)

    def table_clearance(self, q) -> float:
        """How far above the table top the lowest surface sample over it, of the bodies in
        table_bodies, is (inf when none is over it; parts under the top do not count)."""
        p = self.surface_samples(q, self.table_bodies)
        if not len(p):
            return math.inf
        over = ((np.abs(p[:, 0]) <= TABLE_SIZE[0] / 2) & (np.abs(p[:, 1]) <= TABLE_SIZE[1] / 2)
                & (p[:, 2] > TABLE_HEIGHT - TABLE_THICKNESS))
        return float(np.min(p[over, 2]) - TABLE_HEIGHT) if over.any() else math.inf

    def surface_samples(self, q, bodies=None) -> np.ndarray:
        """World points (n, 3) on the arm's collision cylinders (axis and rim, at both ends and
        the middle of each), of every body or of the named ones: where the arm is, for
        visibility and clearance checks."""
        return self._in_world(q, {b: p for b, p in self.samples_in_body.items()
                                  if bodies is None or b in bodies})

    def dense_surface(self, q, bodies=None) -> np.ndarray:
        """World points (n, 3) covering the links in surface_in_body (or those of them named
        in bodies), SURFACE_STEP apart."""
        return self._in_world(q, {b: p for b, p in self.surface_in_body.items()
                                  if bodies is None or b in bodies})

    def gripper_clearance(self, q, cap: float = math.inf) -> float:
        """How far (m) the arm's own links (gripper_reach_bodies) keep from the gripper's box
        (palm and open fingers, from the fingertips up to the mount) at q: a joint-space
        transit that folds the arm back can swing the fingers into its upper arm, where they
        jam (random_both_2 of the dense tables: the UR3's fingers closed on its forearm and
        the grasp below came to nothing; test_motion:
        test_a_transit_that_folds_the_fingers_into_the_arm_is_not_preferred). cap: as
        surface_distance takes it."""
        return self.surface_distance(q, [(self.grasp_pose(q).inverse(), *GRIPPER_BOX)],
                                     self.gripper_reach_bodies, cap)

    def surface_distance(self, q, boxes, bodies=None, cap: float = math.inf) -> float:
        """The least distance (m) from the dense surface (of surface_in_body's links, or those
        of them named in bodies) at q to any of boxes ((X_FW, lo, hi): the axis-aligned box
        [lo, hi] in a frame F, X_FW the world's pose in F): distance_to_box of every point,
        but a cell of points (surface_cells) whose bounding sphere lies farther from the box
        than the best found so far is not looked at, which leaves most of a link far from the
        box unread (test_motion: test_the_surface_distance_skips_only_what_cannot_be_nearer).
        inf without points or boxes. With a cap, min(that distance, cap): where every cell's
        bound clears the cap no point is read at all (a caller that only compares the
        distance with a threshold passes it; most of a run's checks end there)."""
        chosen = self._surface_cells().of(bodies)
        if not chosen.bodies or not len(boxes):
            return cap  # min(inf, cap)
        context = self._scratch_context()
        self.plant.SetPositions(context, q)
        X_WB = [self.plant.EvalBodyPoseInWorld(context, body) for _, body in chosen.bodies]
        # Every cell's centre in every box's frame at once: (boxes, cells, 3).
        W = np.array([X.GetAsMatrix4() for X in X_WB])
        F = np.array([X_FW.GetAsMatrix4()[:3] for X_FW, _, _ in boxes])
        M = np.einsum("kij,bjl->kbil", F, W)[:, chosen.owner]  # (boxes, cells, 3, 4)
        centres = np.einsum("knij,nj->kni", M[..., :3], chosen.centres) + M[..., 3]
        lo = np.array([box[1] for box in boxes], float)[:, None, :]
        hi = np.array([box[2] for box in boxes], float)[:, None, :]
        outside = np.maximum(np.maximum(lo - centres, centres - hi), 0.0)
        # (less a hair: the points are transformed otherwise below)
        lower = (np.sqrt(np.einsum("kni,kni->kn", outside, outside)) - chosen.radii
                 - 1e-9).ravel()
        if lower.min() >= cap:
            return cap  # no point can lie nearer than the cap
        n = len(chosen.radii)

        def distance(k: int, cells_at: np.ndarray) -> float:  # of some cells of one body
            b = chosen.owner[cells_at[0]]
            X_FW, box_lo, box_hi = boxes[k]
            points = np.vstack([chosen.points[c] for c in cells_at])
            return distance_to_box(X_FW.multiply(X_WB[b].multiply(points.T)).T, box_lo, box_hi)

        # The nearest-looking cell first; then, at once per box and body, every cell that
        # could still be nearer than it (one that cannot is never read).
        i = int(np.argmin(lower))
        best = min(distance(i // n, np.array([i % n])), cap)  # nothing past the cap matters
        nearer = np.flatnonzero(lower < best)
        nearer = nearer[nearer != i]
        group = (nearer // n) * len(chosen.bodies) + chosen.owner[nearer % n]
        for g in np.unique(group):
            at = nearer[group == g]
            best = min(best, distance(int(at[0] // n), at % n))
        return best

    def _surface_cells(self) -> "SurfaceCells":
        if self.surface_cells is None:
            self.surface_cells = surface_cells(self.plant, self.model, self.surface_in_body)
        return self.surface_cells

    def _in_world(self, q, points_in_body: dict) -> np.ndarray:
        """The points (body name -> (n, 3) in the body frame) in the world at q, stacked."""
        context = self._scratch_context()
        self.plant.SetPositions(context, q)
        points = [np.zeros((0, 3))]
        for body_index in self.plant.GetBodyIndices(self.model):
            body = self.plant.get_body(body_index)
            if body.name() in points_in_body:
                X_WB = self.plant.EvalBodyPoseInWorld(context, body)
                points.append(X_WB.multiply(points_in_body[body.name()].T).T)
        return np.vstack(points)

    def grasp_pose(self, q) -> RigidTransform:
        context = self._scratch_context()
        self.plant.SetPositions(context, q)
        return self.grasp_frame.CalcPoseInWorld(context)

    def diff_ik_step(self, q, X_WG: RigidTransform, parameters) -> np.ndarray | None:
        """One step of Drake's differential IK from q towards X_WG: the next joints, or None
        when it finds no solution or is stuck (a joint at its limit in the way; Drake's
        DifferentialInverseKinematicsIntegrator would still apply a stuck step's small
        velocities, the rollout holds)."""
        context = self._scratch_context()
        self.plant.SetPositions(context, q)
        result = DoDifferentialInverseKinematics(self.plant, context, X_WG, self.grasp_frame,
                                                 parameters)
        if result.status != DifferentialInverseKinematicsStatus.kSolutionFound:
            return None
        return np.asarray(q, float) + result.joint_velocities * parameters.get_time_step()

    def _scratch_context(self):
        """One context for forward kinematics, made on first use (making one per call costs
        more than the kinematics)."""
        if self.fk_context is None:
            self.fk_context = self.plant.CreateDefaultContext()
        return self.fk_context


SURFACE_CELL = 0.04  # m: the side of the cubes the dense surface of a link is cut into


@dc.dataclass(frozen=True)
class SurfaceCells:
    """The dense surface of some of an arm's links cut into cells SURFACE_CELL a side (in
    each body's frame), each with its points and the sphere around them, all cells in one
    array (ArmModel.surface_distance)."""
    bodies: tuple  # (body name, Body) in the plant's order
    points: list  # per cell, its points (n, 3) in its body's frame
    centres: np.ndarray  # (cells, 3)
    radii: np.ndarray  # (cells,)
    owner: np.ndarray  # (cells,): the index in bodies of each cell's body
    subsets: dict = dc.field(default_factory=dict, compare=False)  # memo of `of`

    def of(self, names) -> "SurfaceCells":
        """The cells of the bodies named (all for None)."""
        if names is None:
            return self
        key = frozenset(names)
        if key not in self.subsets:
            keep = [k for k, (name, _) in enumerate(self.bodies) if name in key]
            cells = np.flatnonzero(np.isin(self.owner, keep))
            self.subsets[key] = SurfaceCells(
                tuple(self.bodies[k] for k in keep), [self.points[c] for c in cells],
                self.centres[cells], self.radii[cells],
                np.searchsorted(np.array(keep, int), self.owner[cells]))
        return self.subsets[key]


def surface_cells(plant, model, surface_in_body: dict) -> SurfaceCells:
    bodies, points, centres, radii, owner = [], [], [], [], []
    for body_index in plant.GetBodyIndices(model):
        body = plant.get_body(body_index)
        p = surface_in_body.get(body.name())
        if p is None or not len(p):
            continue
        _, cell_of = np.unique(np.floor(p / SURFACE_CELL).astype(int), axis=0,
                               return_inverse=True)
        cell_of = cell_of.ravel()
        for c in range(cell_of.max() + 1):
            group = p[cell_of == c]
            mid = group.mean(axis=0)
            points.append(group)
            centres.append(mid)
            radii.append(np.max(np.linalg.norm(group - mid, axis=1)) + 1e-9)
            owner.append(len(bodies))
        bodies.append((body.name(), body))
    return SurfaceCells(tuple(bodies), points, np.array(centres).reshape(-1, 3),
                        np.array(radii), np.array(owner, int))


# The gripper's box in its grasp frame (the fingertip centre; the mount GRIPPER.finger_size[2]
# + palm thickness away along -z): the palm's footprint, which the open fingers lie inside.
GRIPPER_BOX = (np.array([-GRIPPER.palm_size[0] / 2, -GRIPPER.palm_size[1] / 2,
                         -(GRIPPER.finger_size[2] + GRIPPER.palm_size[2])]),
               np.array([GRIPPER.palm_size[0] / 2, GRIPPER.palm_size[1] / 2, 0.0]))

DIFF_IK_PERIOD = 0.005  # s
VELOCITY_SHARE = 0.8  # of each joint's rated velocity that differential IK may use


def diff_ik_parameters(arm: ArmModel) -> DifferentialInverseKinematicsParameters:
    """Drake's differential IK parameters for the arm, as each move's rollout runs it
    (motion.schedule.follow: the joints the arm is then commanded): DIFF_IK_PERIOD, its
    working joint limits, VELOCITY_SHARE of its rated joint speeds, and no joint centering:
    TIAGo's top-down postures lie against the limits of its shoulder and wrist, and a pull
    towards a fixed posture drives joints into them until it sticks; with none it keeps to
    the branch the move was planned on (test_motion:
    test_tiagos_differential_ik_follows_a_move_near_its_joint_limits)."""
    params = DifferentialInverseKinematicsParameters(arm.plant.num_positions(),
                                                     arm.plant.num_velocities())
    params.set_time_step(DIFF_IK_PERIOD)
    params.set_joint_position_limits((arm.lower, arm.upper))
    v_max = VELOCITY_SHARE * arm.plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-v_max, v_max))
    return params


@functools.cache
def mount_to_grasp() -> RigidTransform:
    """Pose of the gripper's grasp_frame in its mount frame, read from the gripper model."""
    plant = MultibodyPlant(0.0)
    gripper = new_parser(plant).AddModels(url=GRIPPER.url)[0]
    plant.Finalize()
    context = plant.CreateDefaultContext()
    return plant.CalcRelativeTransform(context, plant.GetFrameByName("mount", gripper),
                                       plant.GetFrameByName("grasp_frame", gripper))


def make_arm_model(name: str, kind: ArmKind | str, X_WB: RigidTransform,
                   home=None) -> ArmModel:
    """The control plant of an arm of `kind` welded at X_WB, with a grasp_frame where the
    station's gripper has its fingertip centre."""
    kind = ARM_KINDS[kind] if isinstance(kind, str) else kind
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    model = new_parser(plant).AddModels(url=kind.url)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(kind.base_frame, model), X_WB)
    X_TM = RigidTransform(RollPitchYaw(*kind.gripper_rpy), [0.0, 0.0, 0.0])
    grasp = plant.AddFrame(FixedOffsetFrame("grasp_frame", plant.GetFrameByName(kind.tool_frame,
                                                                                  model),
                                            X_TM @ mount_to_grasp()))
    plant.Finalize()
    home = np.asarray(home if home is not None and len(home) else kind.home, float)
    moving = plant.GetBodiesKinematicallyAffectedBy(
        [plant.GetJointByName(j, model).index() for j in kind.joints[1:]])
    # The links welded to the gripper mount keep one place around what it holds: not checked.
    with_grasp = {b.name() for b in plant.GetBodiesWeldedTo(grasp.body())}
    surfaces = {b: p for b, p in _cylinder_surfaces(plant, scene_graph, model).items()
                if b not in with_grasp}
    limits = _working_limits(plant, model, kind)
    beside_gripper = {plant.GetJointByName(j, model).parent_body().name()
                      for j in kind.joints[-2:]}
    return ArmModel(name, kind, plant, model, grasp, X_WB, home,
                    _cylinder_samples(plant, scene_graph, model), surfaces,
                    frozenset(plant.get_body(b).name() for b in moving),
                    limits, joint_margins(plant, model, kind, limits),
                    gripper_reach_bodies=frozenset(surfaces) - beside_gripper)


def _working_limits(plant, model, kind: ArmKind) -> tuple[np.ndarray, np.ndarray]:
    """The model's joint limits, narrowed by the kind's working_limits."""
    lower = plant.GetPositionLowerLimits().copy()
    upper = plant.GetPositionUpperLimits().copy()
    for name, lo, hi in kind.working_limits:
        k = plant.GetJointByName(name, model).position_start()
        lower[k], upper[k] = max(lower[k], lo), min(upper[k], hi)
    return lower, upper


JOINT_MARGIN = 0.07  # rad: IK stays this far inside a revolute joint's limits
PRISMATIC_MARGIN = 0.01  # m: and this far inside a prismatic joint's


def joint_margins(plant, model, kind: ArmKind, limits) -> np.ndarray:
    """Per joint, how far inside its limits IK keeps: JOINT_MARGIN for revolute joints
    (TIAGo's soft limits sit 0.07 rad inside the hard ones; differential IK needs room to
    track), PRISMATIC_MARGIN for prismatic ones (TIAGo's torso does the lifting near its
    shoulder: test_motion: test_tiago_lifts_a_remote_close_to_its_shoulder), never more than a
    quarter of the range (limits: the working limits, (lower, upper))."""
    lower, upper = limits
    margins = np.empty(len(lower))
    for name in kind.joints:
        joint = plant.GetJointByName(name, model)
        k = joint.position_start()
        prismatic = joint.type_name() == "prismatic"
        margins[k] = min(PRISMATIC_MARGIN if prismatic else JOINT_MARGIN,
                         (upper[k] - lower[k]) / 4)
    return margins


def _cylinders(plant, scene_graph, model):
    """(body name, X_BG, radius, half length) of each collision shape of the arm's bodies (a
    shape other than a cylinder counts as a point at its origin)."""
    inspector = scene_graph.model_inspector()
    for body_index in plant.GetBodyIndices(model):
        body = plant.get_body(body_index)
        for gid in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(gid)
            cylinder = isinstance(shape, Cylinder)
            yield (body.name(), inspector.GetPoseInFrame(gid),
                   shape.radius() if cylinder else 0.0, shape.length() / 2 if cylinder else 0.0)


SURFACE_STEP = 0.01  # m between the dense surface points of a link (distance checks)


def _cylinder_surfaces(plant, scene_graph, model) -> dict:
    """body name -> points (n, 3) in the body frame covering its collision cylinders' sides
    and end caps, at most about SURFACE_STEP apart: whatever comes into a link comes within
    SURFACE_STEP of one of them."""
    out = {}
    for name, X_BG, r, half in _cylinders(plant, scene_graph, model):
        rings = np.linspace(-half, half, max(1, math.ceil(2 * half / SURFACE_STEP)) + 1)
        points = [[0.0, 0.0, z] for z in rings]
        for rho in np.linspace(0.0, r, max(1, math.ceil(r / SURFACE_STEP)) + 1)[1:]:
            around = np.linspace(0.0, 2 * math.pi, max(3, math.ceil(2 * math.pi * rho
                                                                    / SURFACE_STEP)),
                                 endpoint=False)
            ring = [[rho * math.cos(a), rho * math.sin(a)] for a in around]
            heights = rings if rho == r else (-half, half)  # the side, or the caps inside it
            points += [[x, y, z] for z in heights for x, y in ring]
        p = X_BG.multiply(np.array(points, float).T).T
        out[name] = np.vstack([out[name], p]) if name in out else p
    return out


def _cylinder_samples(plant, scene_graph, model) -> dict:
    out = {}
    for name, X_BG, r, half in _cylinders(plant, scene_graph, model):
        pts = out.setdefault(name, [])
        for z in (-half, 0.0, half):  # the axis and 8 points around the rim
            pts.append(X_BG.multiply(np.array([0.0, 0.0, z])))
            for a in np.arange(8) * np.pi / 4:
                pts.append(X_BG.multiply(np.array([r * np.cos(a), r * np.sin(a), z])))
    return {name: np.array(pts) for name, pts in out.items()}


def top_down_rotation(closing_yaw: float) -> RotationMatrix:
    """Gripper pointing straight down, its jaws closing along the world direction `closing_yaw`.

    The gripper's y axis is its closing axis, z its approach axis.
    """
    c, s = math.cos(closing_yaw), math.sin(closing_yaw)
    y = np.array([c, s, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return RotationMatrix(np.column_stack([np.cross(y, z), y, z]))


def motion_weights(arm: ArmModel) -> np.ndarray:
    """Per joint, how much IK's pull towards its seed weighs moving it: the square of the time
    a unit of it takes at its rated speed, relative to the fastest joint's, so of the postures
    that reach a pose IK prefers the one the arm gets to soonest (TIAGo's torso, 0.07 m/s,
    moves only where the arm needs it: test_motion: test_ik_keeps_tiagos_slow_torso_where_...)."""
    v = np.asarray(arm.rated_speeds, float)
    return (float(np.max(v)) / v) ** 2


class IkProgram:
    """One arm's IK program, built once and re-posed for each solve: building Drake's
    InverseKinematics costs a sixth of a solve. Each solve's program is the one a fresh build
    makes (the position constraint's bounds set, the orientation constraint and the seed's
    cost replaced, in the same order), so the solutions are identical, bit for bit
    (test_motion: test_a_reused_ik_program_solves_as_a_fresh_one)."""

    def __init__(self, arm: ArmModel):
        self.arm = arm
        self._ik = InverseKinematics(arm.plant)
        self._position = self._ik.AddPositionConstraint(
            arm.grasp_frame, [0, 0, 0], arm.plant.world_frame(), np.zeros(3), np.zeros(3))
        self._orientation = self._cost = None
        self._prog = self._ik.get_mutable_prog()
        self.lower, self.upper = arm.lower + arm.margins, arm.upper - arm.margins
        self._prog.AddBoundingBoxConstraint(self.lower, self.upper, self._ik.q())
        self._weights = np.diag(motion_weights(arm)) * 0.01

    def solve(self, X_WG: RigidTransform, q_seed, position_tol: float,
              angle_tol: float) -> np.ndarray | None:
        q, prog = self._ik.q(), self._prog
        p = X_WG.translation()
        self._position.evaluator().set_bounds(p - position_tol, p + position_tol)
        if self._orientation is not None:
            prog.RemoveConstraint(self._orientation)
        self._orientation = self._ik.AddOrientationConstraint(
            self.arm.grasp_frame, RotationMatrix(), self.arm.plant.world_frame(),
            X_WG.rotation(), angle_tol)
        if self._cost is not None:
            prog.RemoveCost(self._cost)
        seed = np.clip(np.asarray(q_seed, float), self.lower, self.upper)
        self._cost = prog.AddQuadraticErrorCost(self._weights, seed, q)
        prog.SetInitialGuess(q, seed)
        result = Solve(prog)
        return result.GetSolution(q) if result.is_success() else None


def solve_ik(arm: ArmModel, X_WG: RigidTransform, q_seed, position_tol: float = 1e-4,
             angle_tol: float = 2e-3) -> np.ndarray | None:
    """Joint positions putting the grasp frame at X_WG within tolerance, or None: of those,
    the nearest the seed (weighted by motion_weights).

    Joints stay arm.margins inside their limits.
    """
    if arm.ik_program is None or arm.ik_program.arm is not arm:  # (a dc.replace'd copy)
        arm.ik_program = IkProgram(arm)
    return arm.ik_program.solve(X_WG, q_seed, position_tol, angle_tol)


FOLLOW_ITERATIONS = 6  # Gauss-Newton iterations follow_ik tries before it hands over to SNOPT


def follow_ik(arm: ArmModel, X_WG: RigidTransform, q_near) -> np.ndarray | None:
    """solve_ik for a pose a step (a few centimetres, a few tenths of a radian) from the grasp
    pose at q_near, as along a move's chain of checked poses: the same problem (the solution
    nearest q_near, weighted by motion_weights, joints inside their limits less margins)
    solved by Gauss-Newton from q_near, each step the weighted least-distance one onto the
    linearised pose constraint, joints that would leave their limits held there. It converges
    in 2-3 iterations to the exact pose at a third of SNOPT's cost; where it does not (a
    singularity, too few free joints) it is solve_ik. Its joints lie within solve_ik's
    tolerance box of SNOPT's (0.004 rad apart, median: test_motion:
    test_follow_ik_solves_a_chain_as_solve_ik_does)."""
    lower, upper = arm.lower + arm.margins, arm.upper - arm.margins
    seed = np.clip(np.asarray(q_near, float), lower, upper)
    w_inv = 1.0 / motion_weights(arm)
    plant, context, frame = arm.plant, arm._scratch_context(), arm.grasp_frame
    world = plant.world_frame()
    p_goal, R_goal = X_WG.translation(), X_WG.rotation().matrix()

    def error(q):  # [rotation vector, position] from the pose at q to the goal, and the angle
        plant.SetPositions(context, q)
        X = frame.CalcPoseInWorld(context)
        R = R_goal @ X.rotation().matrix().T
        angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
        axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        sin = math.sin(angle)
        e = np.r_[axis * (angle / (2.0 * sin)) if sin > 1e-9 else axis / 2.0,
                  p_goal - X.translation()]
        return e, angle

    def jacobian():  # at the positions error() last set
        return plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kQDot, frame,
                                                 [0.0, 0.0, 0.0], world, world)

    q, free = seed.copy(), np.ones(len(seed), bool)
    for _ in range(FOLLOW_ITERATIONS):  # bounded
        e, angle = error(q)
        if np.max(np.abs(e[3:])) < 1e-6 and angle < 2e-5:
            return q  # (converged: no Jacobian needed)
        J = jacobian()
        for _ in range(len(q)):  # bounded: each pass holds one more joint at a limit
            w = np.where(free, w_inv, 0.0)
            d = np.where(free, q - seed, 0.0)
            try:
                lam = np.linalg.solve((J * w) @ J.T, e + J @ d)
            except np.linalg.LinAlgError:
                return solve_ik(arm, X_WG, q_near)
            q_next = q - d + w * (J.T @ lam)
            out = free & ((q_next < lower) | (q_next > upper))
            if not out.any():
                break
            q = np.where(out, np.clip(q_next, lower, upper), q)
            free &= ~out
            if np.count_nonzero(free) < len(e):
                return solve_ik(arm, X_WG, q_near)
            e, angle = error(q)
            J = jacobian()
        q = q_next
    return solve_ik(arm, X_WG, q_near)


IK_RESTARTS = 8  # extra seeds tried (deterministically) when the given ones fail


def _ik_seeds(arm: ArmModel, q_seed) -> list[np.ndarray]:
    """The seed, home (unless the seed is home: the same solve again gives the same answer,
    and an unreachable pose asked from home cost two SNOPT failures a yaw for nothing), then
    IK_RESTARTS reproducible seeds inside the joint limits (SNOPT is local: a far seed can
    fail where the pose is fine; test_motion: test_ik_from_home_is_not_solved_twice)."""
    rng = np.random.default_rng(0)
    seeds = [np.asarray(q_seed, float)]
    if not np.array_equal(seeds[0], arm.home):
        seeds.append(np.asarray(arm.home, float))
    return seeds + [rng.uniform(arm.lower + arm.margins, arm.upper - arm.margins)
                    for _ in range(IK_RESTARTS)]


def solve_ik_seeds(arm: ArmModel, X_WG: RigidTransform, q_seed) -> np.ndarray | None:
    """solve_ik from each of _ik_seeds in turn; the first solution."""
    return next(ik_branches(arm, X_WG, q_seed), None)


def nearest_turn(arm: ArmModel, q, reference) -> np.ndarray:
    """q with each joint turned by whole turns (2 pi) to lie nearest reference, where that
    stays inside its limits less its margin: the same pose. A UR3 joint spans two turns, and
    IK from a restart's random seed may land a whole turn away from where the arm is; a
    transit there swung the gripper through the table (a joint whose range is under a turn,
    TIAGo's or a prismatic one, is never moved: test_motion:
    test_ik_gives_the_turn_of_a_joint_nearest_the_seed)."""
    q = np.array(q, float)
    lower, upper = arm.lower + arm.margins, arm.upper - arm.margins
    for k in range(len(q)):
        turned = q[k] + 2 * math.pi * round((reference[k] - q[k]) / (2 * math.pi))
        if lower[k] <= turned <= upper[k]:
            q[k] = turned
    return q


def ik_branches(arm: ArmModel, X_WG: RigidTransform, q_seed, apart: float = 1.0):
    """IK solutions from each of _ik_seeds in turn, each turned to lie nearest q_seed
    (nearest_turn), skipping any within `apart` rad (every joint) of one already given: the
    seed's own branch first, then others (at most len(_ik_seeds) solves)."""
    found = []
    for seed in _ik_seeds(arm, q_seed):  # bounded
        q = solve_ik(arm, X_WG, seed)
        q = None if q is None else nearest_turn(arm, q, q_seed)
        if q is not None and all(np.max(np.abs(q - f)) > apart for f in found):
            found.append(q)
            yield q


def solve_top_down(arm: ArmModel, xyz, closing_yaw: float, q_seed) -> np.ndarray | None:
    """IK for a top-down grasp, or None when the arm cannot reach it.

    The jaws are symmetric, so closing_yaw and closing_yaw + pi both work: the solution nearest
    the seed wins. SNOPT is local, so when the seed and home fail, a bounded number of
    reproducible restarts inside the joint limits is tried.
    """
    q_seed = np.asarray(q_seed, float)
    for seed in _ik_seeds(arm, q_seed):  # bounded
        best = None
        for yaw in (closing_yaw, closing_yaw + math.pi):
            X = RigidTransform(top_down_rotation(yaw), np.asarray(xyz, float))
            q = solve_ik(arm, X, seed)
            q = None if q is None else nearest_turn(arm, q, q_seed)
            if q is not None and (best is None or
                                  np.linalg.norm(q - q_seed) < np.linalg.norm(best - q_seed)):
                best = q
        if best is not None:
            return best
    return None
