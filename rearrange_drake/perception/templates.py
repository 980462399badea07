"""Top-down templates of the catalogue classes: height maps drawn from their primitive parts.

A template is the class's height above the table on a 1 mm grid in the object frame. Perception
uses it to resolve the 180-degree ambiguity of an oriented box (which end is the handle, the
nose, the blade) and to refine the yaw, and the imaginer draws its layouts with the same parts.
"""

import dataclasses as dc
import functools
import math

import numpy as np

from rearrange_drake.geometry import rotation_2d
from rearrange_drake.models import ObjectClass, Part, load_catalogue

RESOLUTION = 0.001  # m per template cell
COARSE_STEP_DEG = 10.0  # whole-circle yaw search for round-ish footprints
SEARCH_POINTS = 400  # points scored per candidate yaw
RESIDUAL_CAP = 0.008  # m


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
    rect_angle: float  # the footprint's principal (long) axis in the object frame (mod pi)
    box_centre: tuple[float, float]  # centre of the footprint's bounding box, object frame
    length: float  # footprint extent along x and y of the object frame (m)
    width: float
    max_height: float
    # heights with a border of zeros: a point outside the grid reads the border (clipped
    # indices), one gather and no masks (height_at is perception's hottest call)
    padded: np.ndarray = dc.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "padded", np.pad(self.heights, 1))

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Template height at object-frame points (0 outside the grid), any array shape."""
        ny, nx = self.heights.shape
        i = np.floor((y - self.origin[1]) * (1 / RESOLUTION) + 1.5)
        j = np.floor((x - self.origin[0]) * (1 / RESOLUTION) + 1.5)
        return self.padded[np.clip(i, 0, ny + 1).astype(np.intp),
                           np.clip(j, 0, nx + 1).astype(np.intp)]


def principal_axis(xy: np.ndarray) -> float:
    """Angle (mod pi) of the long principal axis of a point set: stable where a min-area
    rectangle of a symmetric shape (a spoon) can tilt by degrees."""
    centred = xy - xy.mean(axis=0)
    cov = centred.T @ centred
    evals, evecs = np.linalg.eigh(cov)
    v = evecs[:, 1]
    return math.atan2(v[1], v[0]) % math.pi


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
    rect_angle = principal_axis(np.column_stack([x[inside], y[inside]]))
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
    origin, residual = _residuals(template, xy, h, yaw)
    return origin, float(np.mean(residual))


def _residuals(template: Template, xy: np.ndarray, h: np.ndarray, yaw: float):
    """fit_pose's origin, and each point's truncated height mismatch (m)."""
    local = xy @ rotation_2d(yaw)  # world -> object axes (rotation by -yaw)
    lo, hi = local.min(axis=0), local.max(axis=0)
    origin_local = (lo + hi) / 2 - np.asarray(template.box_centre)
    pts = local - origin_local
    residual = np.abs(template.height_at(pts[:, 0], pts[:, 1]) - h)
    # Truncated: a tall object's side walls, seen in perspective, must not outvote its top.
    return rotation_2d(yaw) @ origin_local, np.minimum(residual, RESIDUAL_CAP)


REFINE_EVIDENCE = 4.0  # standard errors by which a noisy frame's refinement must win


def _refinement_holds(template: Template, xy, h, axis_yaw: float, refined: float) -> bool:
    """Whether the refined yaw explains the heights better than the principal axis's, by
    more than REFINE_EVIDENCE standard errors of the points' paired mismatch differences: on
    a noisy frame the height match is nearly flat near the truth, and its minimum wanders
    farther than the axis does (test_perception: test_perception_under_a_kinect_...)."""
    d = _residuals(template, xy, h, refined)[1] - _residuals(template, xy, h, axis_yaw)[1]
    return float(np.mean(d)) < -REFINE_EVIDENCE * float(np.std(d)) / math.sqrt(len(d))


AXIS_TOP_SHARE = 0.5  # the principal axis is taken from points this high of the object's top


def _upper(xy: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The points at least AXIS_TOP_SHARE of the top height up (all when fewer than half of
    them are): a tall object's side walls, seen in perspective and smeared by a noisy camera,
    tilt the axis of all its points."""
    upper = xy[h >= AXIS_TOP_SHARE * float(np.max(h))]
    return upper if len(upper) >= len(xy) / 2 else xy


# Coarse-to-fine yaw refinement around the best candidate: (half range, step) in degrees.
REFINE_LEVELS = ((2.0, 1.0), (0.75, 0.25), (0.2, 0.05))
ROUNDISH_LEVELS = ((6.0, 2.0),) + REFINE_LEVELS


def estimate_yaw(template: Template, symmetry: str, xy: np.ndarray, h: np.ndarray,
                 noisy: bool = False):
    """Heading of the object's +x axis from its points: their principal axis, turned by the
    class's own, the end chosen by matching the template's heights, then refined coarse to
    fine (bounded; from a noisy camera only where the refinement wins clearly,
    _refinement_holds). Round-ish footprints start from a whole-circle search instead.
    Returns (yaw in [0, 2pi), origin xy, cost).

    The search scores a fixed subsample of the points (with the extreme ones kept, since the
    bounding box needs them); the final pose is scored on all of them."""
    full_xy, full_h = xy, h
    if len(xy) > SEARCH_POINTS:
        keep = np.unique(np.r_[np.linspace(0, len(xy) - 1, SEARCH_POINTS).astype(int),
                               np.argmin(xy, axis=0), np.argmax(xy, axis=0)])
        xy, h = xy[keep], h[keep]
    if symmetry == "full":
        origin, cost = fit_pose(template, full_xy, full_h, 0.0)
        return 0.0, origin, cost
    roundish = symmetry == "none" and is_roundish(template)
    base = principal_axis(_upper(full_xy, full_h)) - template.rect_angle
    candidates = [base] if symmetry != "none" else [base, base + math.pi]
    if roundish:
        candidates += list(np.radians(np.arange(0.0, 360.0, COARSE_STEP_DEG)))
    best_yaw, best_cost = None, math.inf
    for c in candidates:
        cost = fit_pose(template, xy, h, c)[1]
        if cost < best_cost:
            best_yaw, best_cost = c, cost
    axis_yaw = best_yaw
    for half, step in (ROUNDISH_LEVELS if roundish else REFINE_LEVELS):
        centre = best_yaw
        for d in np.radians(np.arange(-half, half + 1e-9, step)):
            cost = fit_pose(template, xy, h, centre + d)[1]
            if cost < best_cost - 1e-12:
                best_yaw, best_cost = centre + d, cost
    if noisy and not roundish and not _refinement_holds(template, full_xy, full_h, axis_yaw,
                                                         best_yaw):
        best_yaw = axis_yaw
    origin, cost = fit_pose(template, full_xy, full_h, best_yaw)
    origin, cost = _robust_origin(template, full_xy, full_h, best_yaw, origin, cost)
    if roundish:
        refined = round_body_yaw(template, full_xy, full_h, best_yaw, origin)
        if refined is not None:
            best_yaw = refined
            origin, cost = fit_pose(template, full_xy, full_h, best_yaw)
            origin, cost = _robust_origin(template, full_xy, full_h, best_yaw, origin, cost)
    return best_yaw % (2 * math.pi), origin, cost


PROTRUSION_MARGIN = 0.008  # m beyond a round body's radius: points there stick out of it (the
# side wall, seen at a grazing angle, deprojects a few millimetres out)
PROTRUSION_WINDOW = math.radians(45.0)  # around the height match's direction of it
MIN_PROTRUSION_POINTS = 8
TOP_FACE_BAND = 0.005  # m around the protruding part's top height
PROTRUSION_BINS = 36  # angular histogram that finds which way the protrusion points


@functools.cache
def _protrusion(label: str):
    """(cylindrical body part, direction of what sticks out of it in the object frame, that
    part's top height) from the class's template, or None: no such body, nothing outside it."""
    cls = load_catalogue()[label]
    body = next((p for p in cls.parts if p.role == "body" and p.shape == "cylinder"), None)
    if body is None:
        return None
    template = templates()[label]
    ny, nx = template.heights.shape
    gx = template.origin[0] + RESOLUTION * np.arange(nx)
    gy = template.origin[1] + RESOLUTION * np.arange(ny)
    heights = template.heights.ravel()
    cells = np.column_stack([c.ravel() for c in np.meshgrid(gx, gy)])
    out = (heights > 0) & \
        (np.linalg.norm(cells - body.xyz[:2], axis=1) > body.size[0] + PROTRUSION_MARGIN)
    if not out.any():
        return None
    own = math.atan2(*(cells[out] - body.xyz[:2]).mean(axis=0)[::-1])
    # Only its top face counts: its side faces, seen at an angle, deproject onto one edge and
    # pull the mean sideways.
    return body, own, float(heights[out].max())


def round_body_yaw(template: Template, xy: np.ndarray, h: np.ndarray, yaw: float,
                   origin) -> float | None:
    """A round body with something sticking out (a cup and its handle) has its yaw in the
    direction of what sticks out, seen from the body's centre: the mean of those points, in
    the world and in the template, is precise to a fraction of a pixel where matching heights
    leaves a plateau degrees wide (a cup within 0.02 rad needs better). None for a class
    without a cylindrical body, or too few points outside it."""
    protrusion = _protrusion(template.label)
    if protrusion is None:
        return None
    body, own, top = protrusion
    reach = body.size[0] + PROTRUSION_MARGIN
    # The body's centre: the mean of its top face (a disc, the highest part, never hidden),
    # not the box of all points (a millimetre off there is 0.02 rad at the handle).
    centre = np.asarray(origin, float) + rotation_2d(yaw) @ np.asarray(body.xyz[:2], float)
    body_top = body.xyz[2] + body.size[1] / 2
    disc = (np.abs(h - body_top) <= TOP_FACE_BAND) & \
        (np.linalg.norm(xy - centre, axis=1) <= body.size[0])
    if disc.sum() >= MIN_PROTRUSION_POINTS:
        centre = xy[disc].mean(axis=0)
    d = xy - centre
    candidates = d[(np.linalg.norm(d, axis=1) > reach) & (np.abs(h - top) <= TOP_FACE_BAND)]
    if len(candidates) < MIN_PROTRUSION_POINTS:
        return None
    # Start from where most of them lie (an angular histogram's peak), not from the height
    # match's yaw: a noisy frame's height match can be tens of degrees off
    # (test_perception: test_perception_under_a_kinect_finds_and_localises_every_object).
    angles = np.arctan2(candidates[:, 1], candidates[:, 0])
    counts, edges = np.histogram(angles, bins=PROTRUSION_BINS, range=(-math.pi, math.pi))
    peak = int(np.argmax(counts))
    peak_angle = 0.5 * (edges[peak] + edges[peak + 1])
    if abs(math.remainder(peak_angle - (yaw + own), 2 * math.pi)) > PROTRUSION_WINDOW:
        yaw = peak_angle - own
    for _ in range(2):  # the window follows the yaw
        towards = yaw + own
        off = np.abs(np.remainder(angles - towards + math.pi, 2 * math.pi) - math.pi)
        far = candidates[off <= PROTRUSION_WINDOW]
        if len(far) < MIN_PROTRUSION_POINTS:
            return None
        yaw = math.atan2(*far.mean(axis=0)[::-1]) - own
    return yaw


def _robust_origin(template, xy, h, yaw, origin, cost, slack: float = 0.003):
    """When the points reach farther than the template (pixels of a touching neighbour in the
    mask) or not as far (a part lost to a neighbour, a fork's thin tines), the bounding box is
    off: slide the template along each axis instead, to the offset that explains the heights
    best (bounded 1-D searches, 0.5 mm steps)."""
    rot = rotation_2d(yaw)
    local = xy @ rot
    extent = local.max(axis=0) - local.min(axis=0)
    excess = extent - np.array([template.length, template.width])
    if np.all(np.abs(excess) <= slack):
        return origin, cost
    if len(local) > SEARCH_POINTS:
        keep = np.linspace(0, len(local) - 1, SEARCH_POINTS).astype(int)
        local, h = local[keep], h[keep]
    best_origin = origin @ rot
    best_cost = None
    for axis in (0, 1, 0):
        reach = max(abs(float(excess[axis])), slack)
        offsets = np.arange(-reach, reach + 1e-9, 5e-4)
        trials = np.repeat(best_origin[None], len(offsets), axis=0)
        trials[:, axis] += offsets
        pts = local[None, :, :] - trials[:, None, :]  # (M, N, 2), all offsets at once
        res = np.abs(template.height_at(pts[..., 0], pts[..., 1]) - h[None])
        costs = np.minimum(res, RESIDUAL_CAP).mean(axis=1)
        k = int(np.argmin(costs))
        if best_cost is None or costs[k] < best_cost:
            best_cost, best_origin = float(costs[k]), trials[k]
    if best_cost >= cost:
        return origin, cost
    return rot @ best_origin, best_cost
