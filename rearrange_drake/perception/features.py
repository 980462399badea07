"""Per-object features on any mask (paper Sect. III-D, Alg. 1).

Oriented box (cv2.minAreaRect), handle detection (K-means on the H and S channels), direction,
orientation in [0, 2pi), manipulation angle, grasp point, and the 3-D position from depth
deprojected through the camera into the world.
"""

import math

import cv2
import numpy as np

from rearrange_drake.geometry import rotation_2d
from rearrange_drake.models import ObjectClass
from rearrange_drake.perception.table import TableView
from rearrange_drake.perception.templates import Template, estimate_yaw
from rearrange_drake.scene import CameraModel, ObjectObservation, OrientedBox

HANDLE_MIN_SHARE = 0.15  # the smaller colour cluster must hold this share of the mask
HANDLE_MIN_SEPARATION = 40.0  # distance between the clusters' HSV centres (0-255 units)
KMEANS_ATTEMPTS = 3


def image_obb(mask: np.ndarray) -> OrientedBox:
    x0, y0, w, h = cv2.boundingRect(mask.astype(np.uint8))
    ys, xs = np.nonzero(mask[y0:y0 + h, x0:x0 + w])
    pts = np.column_stack([xs + x0, ys + y0]).astype(np.float32)
    (cx, cy), (w, h), angle = cv2.minAreaRect(pts)
    if w < h:
        w, h, angle = h, w, angle + 90.0
    return OrientedBox((float(cx), float(cy)), (float(w), float(h)), float(angle % 180.0))


def detect_handle(rgb_pixels: np.ndarray, handle_rgb=None):
    """Two-tone test by K-means (k = 2) on H and S, with V as a weaker third channel (a black
    handle and a steel blade differ in value only). Returns (is_two_tone, labels, handle_label).

    The handle is the cluster nearest the class's handle colour when that is known, else the
    more saturated one (the authors' rule).
    """
    hsv = cv2.cvtColor(rgb_pixels.reshape(-1, 1, 3).astype(np.uint8),
                       cv2.COLOR_RGB2HSV)[:, 0].astype(np.float32)
    if len(hsv) < 10:
        return False, np.zeros(len(hsv), int), 0
    # Hue is circular; with low saturation it is noise, so weigh it by saturation.
    angle = hsv[:, 0] * (2 * math.pi / 180.0)
    sat = hsv[:, 1] / 255.0
    feats = np.column_stack([np.cos(angle) * sat * 128, np.sin(angle) * sat * 128,
                             hsv[:, 1], 0.5 * hsv[:, 2]]).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    cv2.setRNGSeed(0)
    _, labels, centres = cv2.kmeans(feats, 2, None, criteria, KMEANS_ATTEMPTS,
                                    cv2.KMEANS_PP_CENTERS)
    labels = labels.ravel()
    share = min(np.mean(labels == 0), np.mean(labels == 1))
    separation = float(np.linalg.norm(centres[0] - centres[1]))
    two_tone = share >= HANDLE_MIN_SHARE and separation >= HANDLE_MIN_SEPARATION
    if handle_rgb is not None:
        means = [rgb_pixels[labels == k].mean(axis=0) if np.any(labels == k) else np.full(3, 1e9)
                 for k in (0, 1)]
        handle = int(np.argmin([np.linalg.norm(m - handle_rgb) for m in means]))
    else:
        handle = int(np.argmax(centres[:, 2]))
    return bool(two_tone), labels, handle


def direction_in_image(yaw: float) -> str:
    """Alg. 1's up/down: does the functional end point up the image (world +y here)?"""
    return "up" if math.sin(yaw) >= 0 else "down"


def observe_object(mask: np.ndarray, rgb: np.ndarray, view: TableView, camera: CameraModel,
                   cls: ObjectClass, template: Template, instance: int, score: float,
                   keep_mask: bool = True) -> ObjectObservation:
    pts, h, rgb_pixels = view.pixels(mask, rgb)
    pts, h = pts.astype(np.float64), h.astype(np.float64)
    xy = pts[:, :2]
    yaw, origin, _ = estimate_yaw(template, cls.symmetry, xy, h, noisy=view.noisy)
    if cls.symmetry == "full":
        # Round fruit: seen off-axis, a dome hides its far side below the equator, which biases
        # the box; its top is right above the centre whatever the view.
        top = h >= 0.85 * h.max()
        origin = xy[top].mean(axis=0)

    has_handle = False
    if cls.has_handle:
        handle_rgb = 255 * np.asarray(next(p.rgba for p in cls.parts if p.role == "handle"))[:3]
        two_tone, labels, handle = detect_handle(rgb_pixels, handle_rgb)
        if two_tone:
            has_handle = True
            # Alg. 1: the handle lies at the back of the object; if the template put it in
            # front, the heading flips.
            handle_xy = xy[labels == handle].mean(axis=0)
            forward = np.array([math.cos(yaw), math.sin(yaw)])
            if float((handle_xy - origin) @ forward) > 0:
                yaw = (yaw + math.pi) % (2 * math.pi)
                local = xy @ rotation_2d(yaw)
                origin = rotation_2d(yaw) @ ((local.min(axis=0) + local.max(axis=0)) / 2)

    grasp_xy = origin + rotation_2d(yaw) @ np.asarray(cls.grasp.xy, float)
    near = np.linalg.norm(xy - grasp_xy, axis=1) < 0.006
    grasp_z = float(np.median(pts[near, 2])) if near.any() else \
        view.table_height_at(*grasp_xy) + cls.grasp.height
    grasp_px = camera.project(np.array([grasp_xy[0], grasp_xy[1], grasp_z]))
    local = xy @ rotation_2d(yaw)
    extent = local.max(axis=0) - local.min(axis=0)
    return ObjectObservation(
        label=cls.name, instance=instance, mask=mask if keep_mask else None,
        obb=image_obb(mask), grasp_px=(float(grasp_px[0]), float(grasp_px[1])),
        direction=direction_in_image(yaw), xy=(float(origin[0]), float(origin[1])),
        z=grasp_z, yaw=float(yaw), grasp_xy=(float(grasp_xy[0]), float(grasp_xy[1])),
        grasp_yaw=float((yaw + math.pi / 2) % math.pi), size=(float(extent[0]),
                                                             float(extent[1])),
        height=float(np.percentile(h, 95)), has_handle=has_handle, score=float(score))
