"""Value types that flow between the systems. No Drake imports: plain frozen dataclasses.

Poses are in the world frame, metres, yaw in radians. Pixels appear only in perception's own
fields (obb, grasp_px, mask) and stop there.
"""

import dataclasses as dc

import numpy as np


class SharedValue:
    """Drake deep-copies a Python value whenever it clones an abstract state or output (every
    periodic update). These values are never changed after construction (frozen dataclasses,
    arrays treated as read-only), so copies share them: copying an observation's images or
    an execution's trajectories each tick cost a fifth of the simulation's wall time."""

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


@dc.dataclass(frozen=True)
class Tolerance:
    """When an object counts as at its goal: within `position` (m) and `yaw` (rad, modulo the
    class's symmetry). The one home of the defaults (scenario key execution.*_tolerance)."""
    position: float = 0.005
    yaw: float = 0.02


DEFAULT_TOLERANCE = Tolerance()


@dc.dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics and the camera's world pose (4x4, X_WC; camera z looks forward)."""
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    X_WC: np.ndarray

    def deproject(self, u, v, depth) -> np.ndarray:
        """World points (..., 3) of pixels (u, v) at depth (m along the camera's z)."""
        u, v, depth = np.asarray(u, float), np.asarray(v, float), np.asarray(depth, float)
        p_c = np.stack([(u - self.cx) * depth / self.fx, (v - self.cy) * depth / self.fy, depth],
                       axis=-1)
        return p_c @ self.X_WC[:3, :3].T + self.X_WC[:3, 3]

    def project(self, points_w) -> np.ndarray:
        """Pixel coordinates (..., 2) of world points (..., 3)."""
        p = (np.asarray(points_w, float) - self.X_WC[:3, 3]) @ self.X_WC[:3, :3]
        return np.stack([self.fx * p[..., 0] / p[..., 2] + self.cx,
                         self.fy * p[..., 1] / p[..., 2] + self.cy], axis=-1)


@dc.dataclass(frozen=True)
class OrientedBox:
    """cv2.minAreaRect's box in pixels: centre (u, v), size (long, short), angle (deg)."""
    center: tuple[float, float]
    size: tuple[float, float]
    angle: float


@dc.dataclass(frozen=True)
class ObjectObservation:
    label: str  # catalogue class (COCO name)
    instance: int  # index within this observation
    mask: np.ndarray | None  # bool image (H, W), or None when not kept
    obb: OrientedBox  # in the image
    grasp_px: tuple[float, float]  # where the gripper closes, in the image
    direction: str  # "up" | "down": the functional end points up or down the image (Alg. 1)
    xy: tuple[float, float]  # object frame origin (its footprint's centre) in the world, m
    z: float  # height of the grasp point above the world origin, m
    yaw: float  # heading of the object's +x axis (towards its functional end), rad in [0, 2pi)
    grasp_xy: tuple[float, float]  # grasp point in the world, m
    grasp_yaw: float  # the jaws' closing direction (manipulation angle), rad
    size: tuple[float, float]  # footprint length and width, m
    height: float  # above the table, m
    has_handle: bool
    score: float  # classification confidence in [0, 1]


@dc.dataclass(frozen=True)
class SceneObservation(SharedValue):
    """What one capture saw. capture_id 0 with no objects means nothing was captured yet."""
    objects: tuple[ObjectObservation, ...]
    capture_id: int
    time: float
    camera: CameraModel
    table_height: float  # the table plane's height under the camera's centre, m
    image: np.ndarray | None = None  # the RGB image it came from (H, W, 3), for reports
    error: str = ""  # why perception could not read this frame (then objects is empty)

    def labels(self) -> list[str]:
        return [o.label for o in self.objects]


@dc.dataclass(frozen=True)
class GoalSlot:
    label: str
    xy: tuple[float, float]
    yaw: float


@dc.dataclass(frozen=True)
class CandidateRecord:
    """One imagined scene, as selection judged it."""
    index: int
    category: str  # exact | approx | invalid; as_found: the table as it was, but for a few
    # objects re-slotted into its pattern (imagination.effort: least effort)
    extra: int  # objects beyond the observed ones (approx)
    seen: tuple[str, ...]  # classes perception found in it
    tidiness: float
    reachable: bool


@dc.dataclass(frozen=True)
class GoalScene(SharedValue):
    """The imagined tidy layout and which observed object goes to which slot."""
    slots: tuple[GoalSlot, ...]
    assignment: tuple[int, ...]  # per observed object (observation order): slot index or -1
    capture_id: int  # the observation this assignment was made for
    prompt: str
    negative_prompt: str
    candidates: tuple[CandidateRecord, ...]
    chosen: int  # index of the chosen candidate; -1 when none was valid
    tidiness: float
    image: np.ndarray | None = None  # the chosen scene after inpainting
    reason: str = ""  # why there is no goal, when chosen == -1

    @property
    def valid(self) -> bool:
        return self.chosen >= 0


@dc.dataclass(frozen=True)
class Move:
    object_index: int  # in the observation the plan was made from
    label: str
    arm: str
    pick: tuple[float, float, float]  # object pose (x, y, yaw) where it stands
    place: tuple[float, float, float]  # where it goes
    buffer: bool  # a temporary spot that breaks a cycle; the object moves on later
    opening: float | None = None  # jaw opening at the pick (m), narrowed beside neighbours;
    # None: the class's default (motion.jaws.jaw_opening)
    release: float | None = None  # jaw opening to let go at the place (m), narrowed beside
    # the neighbours standing there then; None: the class's default (motion.jaws)
    table_height: float | None = None  # m: the table top as observed; None: the nominal one
    neighbours: tuple = ()  # ((label, (x, y, yaw)), ...): the others where they stand then
    grasp_slide: float = 0.0  # m the grasp point is slid along the object's x axis from the
    # class's (motion.grasp.grasp_slides): where a neighbour stands in a finger's way
    grasp_raise: float = 0.0  # m the fingertips close above their height on the object
    # (motion.grasp.highest_raise): over a lower neighbour in a finger's way
    push: bool = False  # not a grasp: the closed jaws push the object from pick to place
    # along its length (motion.push), freeing a grasp its neighbour blocks (buffer is True)


@dc.dataclass(frozen=True)
class Plan(SharedValue):
    moves: tuple[Move, ...]
    plan_id: int  # the observation's capture id
    unmovable: tuple[tuple[int, str, str], ...] = ()  # (object index, label, why)

    @property
    def done(self) -> bool:
        """Nothing left that can be moved."""
        return not self.moves
