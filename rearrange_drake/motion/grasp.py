"""Where the fingertips go for a top-down grasp of a catalogue object."""

import functools
import math
from xml.etree import ElementTree

import numpy as np

from rearrange_drake.geometry import rotation_2d
from rearrange_drake.models import MODELS_DIR, ObjectClass
from rearrange_drake.robots import GRIPPER

RELEASE_MARGIN = 0.012  # m: to let go the jaws open only this much wider than the object, so a
# finger does not push the neighbour a tidy layout placed beside it (motion.jaws narrows it
# further beside a closer one)
FINGERTIP_CLEARANCE = 0.003  # fingertips stop this far above the table (m)
FINGER_REACH_BELOW_GRASP = 0.02  # fingertips go this far below the grasp height on tall objects
PALM_MARGIN = 0.005  # m: a neighbour this much lower than the palm's underside, or than the
# fingertips, still counts as in the gripper's way (planning.planner, motion.push)


def fingertip_height(cls: ObjectClass, raised: float = 0.0) -> float:
    """Height of the fingertips above the table: low enough to pinch flat objects, high enough
    that the palm clears tall ones; `raised` m higher for a grasp raised over a lower
    neighbour (highest_raise)."""
    return max(FINGERTIP_CLEARANCE, cls.grasp.height - FINGER_REACH_BELOW_GRASP) + raised


def grasp_point_xy(cls: ObjectClass, xy, yaw: float, slide: float = 0.0) -> np.ndarray:
    """World xy of the class's grasp point for an object at (xy, yaw), slid `slide` m along
    the object's own x axis (grasp_slides)."""
    local = np.asarray(cls.grasp.xy, float) + [slide, 0.0]
    return np.asarray(xy, float)[:2] + rotation_2d(yaw) @ local


def closing_yaw(yaw: float) -> float:
    """World direction the jaws close along: across the object, i.e. its y axis."""
    return yaw + math.pi / 2


SLIDE_STEP = 0.01  # m between the grasp slides tried
MAX_COM_OFFSET = 0.02  # m a slid grasp point stays from the object's centre of mass along it:
# held farther off, a flat object turns about the jaws' axis and drags its far end (measured
# with test_grasp's lift for fork, phone, knife, remote and spoon: every slide up to 2 cm off
# lifts level, none 2.5 cm or more off does: a phone 3 cm off drags its far end)
SLIDE_MARGIN = 0.003  # m the fingers keep inside the end of the box they close on
MIN_PINCH = 0.002  # m of a box's side the fingertips must close on (from 3 mm up: a knife's
# 4 mm blade slips out, cutlery_ur3 with its knife held by the blade fails every grasp)


def grip_boxes(cls: ObjectClass) -> list:
    """The object's collision boxes (its collision shapes, else its colliding parts) that lie
    across its x axis where the grasp closes (the grasp point's y), square to it, and tall
    enough for the fingertips to close on (MIN_PINCH)."""
    gy = cls.grasp.xy[1]
    shapes = cls.collision_shapes or [p for p in cls.parts if p.collision]
    return [p for p in shapes
            if p.shape == "box" and abs(math.remainder(p.yaw, math.pi)) < 1e-6
            and abs(gy - p.xyz[1]) <= p.size[1] / 2
            and p.xyz[2] + p.size[2] / 2 - fingertip_height(cls) >= MIN_PINCH]


def _box_at(cls: ObjectClass, slide: float):
    """The grip box the fingers (GRIPPER.finger_size[0] along x) fully close on at `slide`,
    no wider than the jaws open around it (the grasp width, or the stroke less RELEASE_MARGIN),
    or None."""
    x = cls.grasp.xy[0] + slide
    for box in grip_boxes(cls):
        half = box.size[0] / 2 - GRIPPER.finger_size[0] / 2 - SLIDE_MARGIN
        fits = box.size[1] <= max(cls.grasp.width, GRIPPER.stroke - RELEASE_MARGIN)
        if fits and abs(x - box.xyz[0]) <= half + 1e-9:
            return box
    return None


def centre_of_mass_x(cls: ObjectClass) -> float:
    """Where along its x axis the object's centre of mass lies (m): its model's inertial
    pose."""
    return _model_com_x(cls.model_name)


@functools.cache
def _model_com_x(model_name: str) -> float:
    root = ElementTree.parse(MODELS_DIR / "objects" / f"{model_name}.sdf").getroot()
    pose = root.find(".//inertial/pose")
    return 0.0 if pose is None else float(pose.text.split()[0])


def grasp_slides(cls: ObjectClass) -> tuple[float, ...]:
    """Slides of the grasp point along the object's x axis at which the fingers close fully on
    one of its grip boxes (_box_at) within MAX_COM_OFFSET of its centre of mass (or no
    farther than the class's grasp point is): 0 first, then nearest first, SLIDE_STEP apart.
    Only 0 where none does (a cup, a fruit). A neighbour standing in a finger's way down to a
    phone or a fork is avoided by closing a little further along it (test_planner:
    test_a_grasp_slides_along_a_phone_whose_neighbour_blocks_a_finger)."""
    gx, com = cls.grasp.xy[0], centre_of_mass_x(cls)
    reach = max(MAX_COM_OFFSET, abs(gx - com))
    steps = [k * SLIDE_STEP for k in range(1, math.floor((reach + abs(gx - com)) / SLIDE_STEP
                                                         + 1e-9) + 1)]
    return (0.0, *(s for step in steps for s in (step, -step)
                   if abs(gx + s - com) <= reach + 1e-9 and _box_at(cls, s) is not None))


MIN_RAISED_PINCH = 0.005  # m of its grip box's side a grasp raised over a neighbour still
# closes on: test_grasp's lift of a book held by its top 5 mm and of a banana and a mouse
# raised 12 mm all come up level (a remote held by its top 3 mm turns 0.6 degrees in the jaws)


def highest_raise(cls: ObjectClass, slide: float = 0.0) -> float:
    """How far the fingertips may be raised above fingertip_height(cls) and still close
    MIN_RAISED_PINCH on the side of the grip box at `slide` (0 for an object with none there:
    a cup or a fruit is already grasped high). A grasp raised so lets the fingers pass over a
    neighbour lower than the object: a book's fingers over a fork lying against it (test_planner:
    test_a_grasp_is_raised_over_a_lower_neighbour_against_it)."""
    box = next((b for b in grip_boxes(cls) if abs(cls.grasp.xy[0] + slide - b.xyz[0])
                <= b.size[0] / 2), None)
    if box is None:
        return 0.0
    return max(0.0, box.xyz[2] + box.size[2] / 2 - MIN_RAISED_PINCH - fingertip_height(cls))


def grip_width(cls: ObjectClass, slide: float = 0.0) -> float:
    """How wide the object is where the jaws close at `slide`: the class's grasp width at 0,
    else the width of the grip box there."""
    box = None if slide == 0.0 else _box_at(cls, slide)
    return cls.grasp.width if box is None else float(box.size[1])
