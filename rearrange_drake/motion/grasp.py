"""Where the fingertips go for a top-down grasp of a catalogue object."""

import math

import numpy as np

from rearrange_drake.geometry import rotation_2d
from rearrange_drake.models import ObjectClass

FINGERTIP_CLEARANCE = 0.003  # fingertips stop this far above the table (m)
FINGER_REACH_BELOW_GRASP = 0.02  # fingertips go this far below the grasp height on tall objects


def fingertip_height(cls: ObjectClass) -> float:
    """Height of the fingertips above the table: low enough to pinch flat objects, high enough
    that the palm clears tall ones."""
    return max(FINGERTIP_CLEARANCE, cls.grasp.height - FINGER_REACH_BELOW_GRASP)


def grasp_point_xy(cls: ObjectClass, xy, yaw: float) -> np.ndarray:
    """World xy of the class's grasp point for an object at (xy, yaw)."""
    return np.asarray(xy, float)[:2] + rotation_2d(yaw) @ np.asarray(cls.grasp.xy, float)


def closing_yaw(yaw: float) -> float:
    """World direction the jaws close along: across the object, i.e. its y axis."""
    return yaw + math.pi / 2
