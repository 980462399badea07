"""One frame in, one SceneObservation out: table, segmentation, per-object features."""

import cv2
import numpy as np

from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.perception.features import observe_object
from rearrange_drake.perception.segmenters import GeometricSegmenter, GroundTruthSegmenter
from rearrange_drake.perception.table import PerceptionError, find_table, pixel_rays
from rearrange_drake.perception.templates import templates
from rearrange_drake.perception.yolo import YoloSegmenter
from rearrange_drake.scene import CameraModel, SceneObservation

BACKENDS = ("geometric", "ground_truth", "yolo")


def make_segmenter(spec, label_classes: dict[int, str] | None = None):
    """The segmenter a scenario's `perception` section asks for. ground_truth needs the
    renderer's label -> class map (Station.label_classes())."""
    if spec.backend == "geometric":
        return GeometricSegmenter()
    if spec.backend == "ground_truth":
        if label_classes is None:
            raise ValueError("the ground_truth backend needs the label -> class map")
        return GroundTruthSegmenter(label_classes)
    if spec.backend == "yolo":
        return YoloSegmenter(spec.weights, conf=spec.confidence)
    raise ValueError(f"unknown perception backend {spec.backend!r}")


def flat_table_depth(camera: CameraModel, table_height: float = TABLE_HEIGHT) -> np.ndarray:
    """The depth image of a bare table at `table_height`: what a generated picture, which has
    no depth, is taken to show."""
    rays = pixel_rays(camera)
    return ((table_height - camera.X_WC[2, 3]) / rays[..., 2]).astype(np.float32)


def observe(rgb: np.ndarray, depth: np.ndarray | None, camera: CameraModel, segmenter,
            label_image: np.ndarray | None = None, capture_id: int = 0, time: float = 0.0,
            keep_masks: bool = True) -> SceneObservation:
    """Segments a registered RGB-D frame and measures every object in the world frame.

    An empty table gives an empty observation; a frame without a table raises PerceptionError.
    depth=None (a generated image) reads the picture as a flat table: only a segmenter that
    needs no depth (yolo) finds objects in it, and their heights are their class's.
    """
    rgb = np.ascontiguousarray(rgb[..., :3])
    flat = depth is None
    if flat:
        depth = flat_table_depth(camera)
    depth = depth[..., 0] if depth.ndim == 3 else depth
    view = find_table(depth, camera)
    if isinstance(segmenter, GroundTruthSegmenter):
        if label_image is None:
            raise ValueError("the ground_truth backend needs the label image")
        detections = segmenter.segment(label_image, view)
    else:
        detections = segmenter.segment(rgb, view)
    catalogue, tmpl = load_catalogue(), templates()
    if flat:
        for det in detections:
            view.height[det.mask] = tmpl[det.label].max_height
    objects = []
    for k, det in enumerate(sorted(detections, key=lambda d: _first_pixel(d.mask))):
        objects.append(observe_object(det.mask, rgb, view, camera, catalogue[det.label],
                                      tmpl[det.label], k, det.score, keep_masks))
    centre = camera.X_WC[:2, 3]
    return SceneObservation(tuple(objects), capture_id, time, camera,
                            view.table_height_at(*centre), rgb)


def _first_pixel(mask: np.ndarray) -> tuple[int, int]:
    """Detection order as YOLO would list them: top to bottom, left to right."""
    x, y, _, _ = cv2.boundingRect(mask.astype(np.uint8))
    return y, x


def scene_reader(segmenter, keep_masks: bool = True):
    """read(rgb, depth, camera) -> SceneObservation of a frame, or None when it shows no table:
    perception as imagination reads its candidates with it (depth None: a generated image)."""
    def read(rgb, depth, camera):
        try:
            return observe(rgb, depth, camera, segmenter, keep_masks=keep_masks)
        except PerceptionError:
            return None
    return read
