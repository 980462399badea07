"""Top-down templates of the catalogue classes: height maps drawn from their primitive parts.

A template is the class's height above the table on a 1 mm grid in the object frame. Perception
uses it to resolve the 180-degree ambiguity of an oriented box (which end is the handle, the
nose, the blade) and to refine the yaw, and the imaginer draws its layouts with the same parts.
"""

import dataclasses as dc
import functools
import math

import cv2
import numpy as np

from rearrange_drake.geometry import rotation_2d
from rearrange_drake.models import ObjectClass, Part, load_catalogue

RESOLUTION = 0.001  # m per template cell
COARSE_STEP_DEG = 5.0  # whole-circle yaw search for round-ish footprints
SEARCH_POINTS = 500  # points scored per candidate yaw


def part_top_height(part: Part, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height of a part's top surface over object-frame points (nan outside the part)."""
    c, s = math.cos(part.yaw), math.sin(part.yaw)
    dx, dy = x - part.xyz[0], y - part.xyz[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    if part.shape == "box":
        inside = (np.abs(lx) <= part.size[0] / 2) & (np.abs(ly) <= part.size[1] / 2)
        top = np.full(x.shape, part.xyz[2] + part.size[2] / 2)
    elif part.shape == "cylinder":
        inside = lx**2 + ly**2 <= part.size[0] ** 2
        top = np.full(x.shape, part.xyz[2] + part.size[1] / 2)
    else:  # ellipsoid
        r2 = (lx / part.size[0]) ** 2 + (ly / part.size[1]) ** 2
        inside = r2 <= 1
        top = part.xyz[2] + part.size[2] * np.sqrt(np.clip(1 - r2, 0, 1))
    return np.where(inside, top, np.nan)


@dc.dataclass(frozen=True)
class Template:
    label: str
    heights: np.ndarray  # (ny, nx) height above the table, 0 outside the footprint
    origin: tuple[float, float]  # object-frame (x, y) of cell [0, 0]
    rect_angle: float  # the footprint's min-area-rectangle long axis in the object frame (mod pi)
    box_centre: tuple[float, float]  # centre of the footprint's bounding box, object frame
    length: float  # footprint extent along x and y of the object frame (m)
    width: float
    max_height: float

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Template height at object-frame points (0 outside the grid)."""
        i = np.round((y - self.origin[1]) / RESOLUTION).astype(int)
        j = np.round((x - self.origin[0]) / RESOLUTION).astype(int)
        ny, nx = self.heights.shape
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        out = np.zeros(x.shape)
        out[ok] = self.heights[i[ok], j[ok]]
        return out


def is_roundish(template: Template) -> bool:
    """Footprints this close to round (a cup with its handle) give no reliable axis from the
    min-area rectangle: their yaw is searched around the whole circle instead."""
    return template.length < 1.6 * template.width


def make_template(cls: ObjectClass) -> Template:
    length, width = cls.footprint()
    half = max(length, width) / 2 + 0.005
    axis = np.arange(-half, half + RESOLUTION / 2, RESOLUTION)
    x, y = np.meshgrid(axis, axis)
    tops = np.stack([part_top_height(p, x, y) for p in cls.parts])
    heights = np.nan_to_num(np.nanmax(np.where(np.isnan(tops), -np.inf, tops), axis=0),
                            neginf=0.0)
    heights = np.maximum(heights, 0.0)
    inside = heights > 0
    pts = np.column_stack([x[inside], y[inside]]).astype(np.float32)
    (_, _), (w, h), angle = cv2.minAreaRect(pts)
    rect_angle = math.radians(angle if w >= h else angle + 90.0) % math.pi
    box_centre = ((x[inside].min() + x[inside].max()) / 2, (y[inside].min() + y[inside].max()) / 2)
    return Template(cls.name, heights, (float(axis[0]), float(axis[0])), rect_angle,
                    (float(box_centre[0]), float(box_centre[1])), length, width,
                    float(heights.max()))



@functools.cache
def templates() -> dict[str, Template]:
    return {name: make_template(cls) for name, cls in load_catalogue().items()}


def fit_pose(template: Template, xy: np.ndarray, h: np.ndarray, yaw: float):
    """Origin (x, y) and matching cost of a template placed at `yaw` over observed points.

    The origin is the centre of the points' bounding box in the object's axes (the footprint's
    centre, by the catalogue's convention); the cost is the mean height mismatch (m), with
    points outside the template counting their whole height.
    """
    local = xy @ rotation_2d(yaw)  # world -> object axes (rotation by -yaw)
    lo, hi = local.min(axis=0), local.max(axis=0)
    origin_local = (lo + hi) / 2 - np.asarray(template.box_centre)
    pts = local - origin_local
    cost = float(np.mean(np.abs(template.height_at(pts[:, 0], pts[:, 1]) - h)))
    return rotation_2d(yaw) @ origin_local, cost


def estimate_yaw(template: Template, symmetry: str, xy: np.ndarray, h: np.ndarray,
                 rect_axis: float, refine_deg: float = 2.0, step_deg: float = 0.25):
    """Heading of the object's +x axis from its points: the min-area rectangle's axis, turned by
    the class's rectangle offset, the end chosen by matching the template's heights, then
    refined on a bounded grid. Returns (yaw in [0, 2pi), origin xy, cost).

    The search scores a fixed subsample of the points (with the extreme ones kept, since the
    bounding box needs them); the final pose is scored on all of them."""
    full_xy, full_h = xy, h
    if len(xy) > SEARCH_POINTS:
        keep = np.unique(np.r_[np.linspace(0, len(xy) - 1, SEARCH_POINTS).astype(int),
                               np.argmin(xy, axis=0), np.argmax(xy, axis=0)])
        xy, h = xy[keep], h[keep]
    base = rect_axis - template.rect_angle
    candidates = [base] if symmetry != "none" else [base, base + math.pi]
    if symmetry == "none" and is_roundish(template):
        candidates += list(np.radians(np.arange(0.0, 360.0, COARSE_STEP_DEG)))
    best = None
    for c in candidates:
        origin, cost = fit_pose(template, xy, h, c)
        if best is None or cost < best[2]:
            best = (c, origin, cost)
    if symmetry == "full":
        origin, cost = fit_pose(template, full_xy, full_h, 0.0)
        return 0.0, origin, cost
    centre = best[0]
    if symmetry == "none" and is_roundish(template):
        refine_deg = max(refine_deg, COARSE_STEP_DEG / 2)
    for d in np.radians(np.arange(-refine_deg, refine_deg + 1e-9, step_deg)):
        origin, cost = fit_pose(template, xy, h, centre + d)
        if cost < best[2] - 1e-12:
            best = (centre + d, origin, cost)
    origin, cost = fit_pose(template, full_xy, full_h, best[0])
    return best[0] % (2 * math.pi), origin, cost
