"""Small pure functions on planar poses, angles and oriented boxes (metres, radians)."""

import math

import numpy as np

TWO_PI = 2 * math.pi


def yaw_error(yaw: float, target: float, period: float = TWO_PI) -> float:
    """Smallest |yaw - target| modulo a symmetry period (2*pi none, pi for 180 deg, 0 full)."""
    if period <= 0:
        return 0.0
    d = (yaw - target) % period
    return min(d, period - d)


def rotation_2d(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def obb_corners(center, size, yaw: float) -> np.ndarray:
    """The 4 corners (4x2) of a box of `size` (x, y) centred at `center`, rotated by `yaw`."""
    hx, hy = size[0] / 2, size[1] / 2
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ rotation_2d(yaw).T + np.asarray(center, float)[:2]


def obbs_overlap(a_corners: np.ndarray, b_corners: np.ndarray, gap: float = 0.0) -> bool:
    """Whether two convex quadrilaterals come closer than `gap` (separating-axis test).

    Full containment counts as overlap: no axis separates a box from one inside it.
    """
    for poly in (a_corners, b_corners):
        for k in range(4):
            edge = poly[(k + 1) % 4] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            norm = np.linalg.norm(axis)
            if norm < 1e-12:
                continue
            axis /= norm
            pa, pb = a_corners @ axis, b_corners @ axis
            if pa.max() + gap <= pb.min() or pb.max() + gap <= pa.min():
                return False
    return True


def inside_rectangle(points: np.ndarray, half_extent, margin: float = 0.0) -> bool:
    """Whether every point lies in the axis-aligned rectangle |x| <= hx - margin, |y| <= ..."""
    p = np.atleast_2d(points)
    return bool(np.all(np.abs(p[:, 0]) <= half_extent[0] - margin)
                and np.all(np.abs(p[:, 1]) <= half_extent[1] - margin))


def distance_to_box(points: np.ndarray, lo, hi) -> float:
    """The least distance from points (n, 3) to the axis-aligned box [lo, hi] (0 for a point
    inside it; inf without points)."""
    if not len(points):
        return math.inf
    outside = np.maximum(np.maximum(np.asarray(lo) - points, points - np.asarray(hi)), 0.0)
    return float(np.min(np.linalg.norm(outside, axis=1)))
