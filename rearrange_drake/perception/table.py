"""The table plane from depth, and what stands above it.

Works on any registered RGB-D frame from a camera looking down at a table: every pixel is
deprojected into the world; the table is the dominant horizontal plane; objects are what stands
between MIN_HEIGHT and MAX_HEIGHT above it, inside the table's outline.
"""

import dataclasses as dc

import cv2
import numpy as np

from rearrange_drake.scene import CameraModel

MIN_HEIGHT = 0.0015  # m: cutlery tines stand 4 mm tall
MAX_HEIGHT = 0.15  # m: taller things over the table (an arm passing) are not objects
PLANE_BAND = 0.003  # m: table inliers lie this close to the plane (PLANE_SIGMAS sigma if more)
PLANE_SIGMAS = 3.0
MIN_TABLE_SHARE = 0.15  # of the image's valid pixels
# A noisy depth camera: the table's own height noise, measured on its inliers, sets how high a
# pixel must stand to be an object. Below NOISE_FLOOR (a rendered frame) nothing changes.
NOISE_FLOOR = 2e-4  # m
SMOOTHING_KERNEL = 5  # px: median filter of the height map of a noisy frame
STRONG_SIGMAS = 4.0  # a pixel this many sigma above the table seeds an object ...
WEAK_SIGMAS = 2.0  # ... and its neighbours this high belong to it (hysteresis)


class PerceptionError(ValueError):
    """A frame perception cannot work with (the table is not in view, say)."""


@dc.dataclass
class TableView:
    depth: np.ndarray  # (H, W) m along the camera axis, nan where invalid
    camera: CameraModel
    height: np.ndarray  # (H, W) height above the table plane (nan where invalid)
    table_mask: np.ndarray  # (H, W) bool: the table's outline, objects included
    foreground: np.ndarray  # (H, W) bool: object pixels
    plane: np.ndarray  # (a, b, c): table z = a x + b y + c
    noise: float = 0.0  # m: the table's height noise (robust sigma of its inliers' heights)

    def pixels(self, mask: np.ndarray, *images: np.ndarray):
        """World points, heights and the given images' values under a mask. Points are
        deprojected here, for the mask's bounding box only: a whole-image deprojection or a
        full-size boolean index per object costs milliseconds."""
        x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
        box = (slice(y, y + h), slice(x, x + w))
        crop = mask[box]
        points = pixel_rays(self.camera)[box][crop] * self.depth[box][crop][:, None] + \
            self.camera.X_WC[:3, 3]
        out = [points, self.height[box][crop]]
        return out + [im[box][crop] for im in images]

    @property
    def points(self) -> np.ndarray:
        """Every pixel's world point (H, W, 3); for inspection, not for the hot path."""
        return pixel_rays(self.camera) * self.depth[..., None] + self.camera.X_WC[:3, 3]

    @property
    def noisy(self) -> bool:
        """Whether the frame came from a noisy camera (the table's noise above NOISE_FLOOR)."""
        return self.noise > NOISE_FLOOR

    def table_height_at(self, x: float, y: float) -> float:
        a, b, c = self.plane
        return float(a * x + b * y + c)


# Where pixel (u, v) of a rendered image samples the scene, relative to the intrinsics' principal
# point. Drake reports c = size/2 - 0.5 (pixel centres at integer indices), but VTK's images
# land half a pixel further: measured here as a consistent -0.5 px bias on every object, gone
# with this offset (tests/test_perception.py checks the mean bias stays under 0.5 mm).
PIXEL_CENTRE_OFFSET = 0.5


def _ray_entry(camera: CameraModel):
    """(rays (H, W, 3), (rx, ry, rz)) for a camera, cached: per pixel, the world displacement
    per metre of depth, and each axis contiguous too (whole-image arithmetic on a strided view
    is ~3x slower)."""
    key = (camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy,
           camera.X_WC.tobytes())
    if key not in _RAY_CACHE:
        v, u = np.mgrid[0:camera.height, 0:camera.width] + PIXEL_CENTRE_OFFSET
        p_c = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy,
                        np.ones(u.shape)], axis=-1)
        _RAY_CACHE.clear()  # one camera at a time is the common case
        rays = np.ascontiguousarray(p_c @ camera.X_WC[:3, :3].T, dtype=np.float32)
        _RAY_CACHE[key] = (rays, tuple(np.ascontiguousarray(rays[..., k]) for k in range(3)))
    return _RAY_CACHE[key]


def pixel_rays(camera: CameraModel) -> np.ndarray:
    return _ray_entry(camera)[0]


def _ray_axes(camera: CameraModel):
    return _ray_entry(camera)[1]


_RAY_CACHE: dict = {}


def find_table(depth: np.ndarray, camera: CameraModel) -> TableView:
    """Fits the table plane and segments the foreground, or raises PerceptionError."""
    if depth.ndim == 3:
        depth = depth[..., 0]
    if depth.shape != (camera.height, camera.width):
        raise PerceptionError(f"depth image is {depth.shape[1]}x{depth.shape[0]}, the camera "
                              f"{camera.width}x{camera.height}")
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
    rays = pixel_rays(camera)
    rx, ry, rz = _ray_axes(camera)
    t = camera.X_WC[:3, 3]
    z = rz * d + np.float32(t[2])
    valid = np.isfinite(z)
    if valid.sum() < 100:
        raise PerceptionError("depth image has no valid pixels")
    # The dominant height: a 1 mm histogram's mode, then a least-squares plane on its band.
    zs = z[valid][::7]  # a sample is plenty for the histogram and the plane
    bins = np.arange(zs.min(), zs.max() + 2e-3, 1e-3)
    if len(bins) < 2:
        bins = np.array([zs.min() - 1e-3, zs.max() + 1e-3])
    counts, edges = np.histogram(zs, bins=bins)
    mode = edges[np.argmax(counts)] + 5e-4
    band = valid & (np.abs(z - mode) < PLANE_BAND)
    if band.sum() < MIN_TABLE_SHARE * valid.sum():
        raise PerceptionError(
            f"no table in view: the largest horizontal surface covers "
            f"{100 * band.sum() / valid.sum():.0f}% of the image (needs "
            f"{100 * MIN_TABLE_SHARE:.0f}%)")
    sample = np.flatnonzero(band.ravel())[::23]
    pts = rays.reshape(-1, 3)[sample].astype(np.float64) * d.ravel()[sample, None] + t
    design = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
    plane = np.linalg.solve(design.T @ design, design.T @ pts[:, 2])  # normal equations, 3x3
    if np.hypot(plane[0], plane[1]) > 0.1:
        raise PerceptionError("no table in view: the dominant surface is not horizontal")
    # height = z - (a x + b y + c), with x, y, z linear in depth along each pixel's ray.
    a, b, c = plane
    height = d * (rz - np.float32(a) * rx - np.float32(b) * ry) + \
        np.float32(t[2] - a * t[0] - b * t[1] - c)
    sigma = _robust_sigma(height[band][::7])
    inliers = (valid & (np.abs(height) < max(PLANE_BAND, PLANE_SIGMAS * sigma))).astype(np.uint8)
    table_mask = _outline(inliers)
    if sigma <= NOISE_FLOOR:
        foreground = table_mask & valid & (height > MIN_HEIGHT) & (height < MAX_HEIGHT)
        return TableView(d, camera, height, table_mask, foreground, plane, sigma)
    height, foreground = _denoised(height, valid, table_mask, inliers.astype(bool), sigma)
    return TableView(d, camera, height, table_mask, foreground, plane, sigma)


def _robust_sigma(values: np.ndarray, clip: float = 3.0) -> float:
    """The standard deviation of values near zero (within 5 mm), then of those within `clip`
    of it (one pass of sigma clipping): the median absolute deviation would read a quantised
    camera's heights, mostly on one step, as noise-free."""
    values = values[np.isfinite(values)]
    values = values[np.abs(values) < 0.005]
    if len(values) < 10:
        return 0.0
    sigma = float(np.std(values))
    kept = values[np.abs(values - values.mean()) <= clip * sigma]
    return float(np.std(kept)) if len(kept) >= 10 else sigma


def _denoised(height: np.ndarray, valid: np.ndarray, table_mask: np.ndarray,
              inliers: np.ndarray, sigma_raw: float):
    """A noisy frame's height map median-filtered (invalid pixels read as table), and its
    objects by hysteresis: connected pixels WEAK_SIGMAS above the table (of the smoothed map's
    own noise, and of the raw map's: the filter bleeds a tall object's height a pixel or two
    onto the table) that hold at least one STRONG_SIGMAS above it, never lower than
    MIN_HEIGHT."""
    smooth = cv2.medianBlur(np.where(valid, height, 0.0).astype(np.float32), SMOOTHING_KERNEL)
    smooth = np.where(valid, smooth, np.nan)
    sigma = _robust_sigma(smooth[inliers][::7])
    inside = table_mask & valid & (smooth < MAX_HEIGHT) & (height > MIN_HEIGHT)
    weak = inside & (smooth > max(MIN_HEIGHT, WEAK_SIGMAS * sigma))
    strong = weak & (smooth > max(MIN_HEIGHT, STRONG_SIGMAS * sigma))
    n, labels = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
    seeded = np.zeros(n, bool)
    seeded[np.unique(labels[strong])] = True
    seeded[0] = False
    return smooth, seeded[labels]


def _outline(inliers: np.ndarray) -> np.ndarray:
    """The filled outline of the largest table region (objects on it leave holes)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(inliers, connectivity=8)
    if n <= 1:
        return np.zeros(inliers.shape, bool)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (labels == biggest).astype(np.uint8)
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = np.zeros_like(region)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    return filled.astype(bool)
