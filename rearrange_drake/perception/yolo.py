"""YOLOv8-seg (COCO) instance segmentation from a local ONNX export, run with onnxruntime.

No torch, torchvision or Ultralytics at run time: export once elsewhere with
`yolo export model=yolov8x-seg.pt format=onnx` and point the scenario at the .onnx file
(`perception: {backend: yolo, weights: /path/yolov8x-seg.onnx}`). Nothing is downloaded.

The export's outputs: `output0` (1, 4 + 80 + 32, N) holds per anchor the box (cx, cy, w, h in
input pixels), 80 class scores and 32 mask coefficients; `output1` (1, 32, H/4, W/4) holds the
mask prototypes. `decode` is the pure-numpy post-processing (score filter, NMS, masks).
"""

import dataclasses as dc
from pathlib import Path

import cv2
import numpy as np

from rearrange_drake.models import load_catalogue
from rearrange_drake.perception.segmenters import MIN_AREA_PX, Detection

COCO_CLASSES = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich",
    "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch",
    "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote",
    "keyboard", "cell phone", "microwave", "oven", "toaster", "sink", "refrigerator", "book",
    "clock", "vase", "scissors", "teddy bear", "hair drier", "toothbrush")
N_MASK_COEFFS = 32
LETTERBOX_FILL = 114


class YoloError(ValueError):
    pass


@dc.dataclass
class RawDetection:
    box: np.ndarray  # x1, y1, x2, y2 in the original image
    class_id: int
    score: float
    mask: np.ndarray  # bool (H, W) in the original image


@dc.dataclass(frozen=True)
class Letterbox:
    scale: float
    pad_x: int
    pad_y: int
    size: int


def letterbox(rgb: np.ndarray, size: int) -> tuple[np.ndarray, Letterbox]:
    """Resize keeping aspect into a size x size square, padded grey (as Ultralytics does)."""
    h, w = rgb.shape[:2]
    scale = min(size / h, size / w)
    nh, nw = int(round(h * scale)), int(round(w * scale))
    resized = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    out = np.full((size, size, 3), LETTERBOX_FILL, np.uint8)
    py, px = (size - nh) // 2, (size - nw) // 2
    out[py:py + nh, px:px + nw] = resized
    return out, Letterbox(scale, px, py, size)


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    x1 = np.maximum(box[0], boxes[:, 0])
    y1 = np.maximum(box[1], boxes[:, 1])
    x2 = np.minimum(box[2], boxes[:, 2])
    y2 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = lambda b: (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    return inter / np.maximum(area(box) + area(boxes) - inter, 1e-12)


def nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou: float) -> list[int]:
    """Greedy per-class non-maximum suppression; bounded by the number of boxes."""
    keep = []
    order = list(np.argsort(-scores))
    while order:
        i = order.pop(0)
        keep.append(int(i))
        if not order:
            break
        rest = np.array(order)
        same = classes[rest] == classes[i]
        overlap = _iou(boxes[i], boxes[rest]) > iou
        order = [int(r) for r, drop in zip(rest, same & overlap) if not drop]
    return keep


def decode(output0: np.ndarray, protos: np.ndarray, frame: Letterbox, image_shape,
           conf: float = 0.5, iou: float = 0.7, n_classes: int = 80,
           max_detections: int = 100) -> list[RawDetection]:
    """YOLOv8-seg post-processing on raw outputs -> detections in the original image."""
    pred = np.asarray(output0)[0].T  # (N, 4 + nc + 32)
    if pred.shape[1] != 4 + n_classes + N_MASK_COEFFS:
        raise YoloError(f"output0 has {pred.shape[1]} rows per anchor, expected "
                        f"{4 + n_classes + N_MASK_COEFFS} (4 box + {n_classes} classes + 32)")
    scores_all = pred[:, 4:4 + n_classes]
    class_ids = np.argmax(scores_all, axis=1)
    scores = scores_all[np.arange(len(pred)), class_ids]
    ok = scores >= conf
    pred, class_ids, scores = pred[ok], class_ids[ok], scores[ok]
    if not len(pred):
        return []
    cx, cy, w, h = pred[:, 0], pred[:, 1], pred[:, 2], pred[:, 3]
    boxes = np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
    keep = nms(boxes, scores, class_ids, iou)[:max_detections]
    proto = np.asarray(protos)[0]  # (32, mh, mw)
    _, mh, mw = proto.shape
    coeffs = pred[keep, 4 + n_classes:]
    masks = 1.0 / (1.0 + np.exp(-(coeffs @ proto.reshape(N_MASK_COEFFS, -1))))
    masks = masks.reshape(-1, mh, mw)
    ih, iw = image_shape[:2]
    out = []
    for k, i in enumerate(keep):
        # Crop the prototype mask to the box (in prototype pixels), then undo the letterbox.
        sx, sy = mw / frame.size, mh / frame.size
        x1, y1, x2, y2 = boxes[i]
        crop = np.zeros((mh, mw), bool)
        crop[max(int(y1 * sy), 0):int(np.ceil(y2 * sy)), max(int(x1 * sx), 0):int(np.ceil(x2 * sx))] = True
        full = cv2.resize((masks[k] * crop).astype(np.float32), (frame.size, frame.size),
                          interpolation=cv2.INTER_LINEAR)
        nh, nw = int(round(ih * frame.scale)), int(round(iw * frame.scale))
        full = full[frame.pad_y:frame.pad_y + nh, frame.pad_x:frame.pad_x + nw]
        mask = cv2.resize(full, (iw, ih), interpolation=cv2.INTER_LINEAR) > 0.5
        box = (boxes[i] - [frame.pad_x, frame.pad_y, frame.pad_x, frame.pad_y]) / frame.scale
        out.append(RawDetection(box, int(class_ids[i]), float(scores[i]), mask))
    return out


class YoloSegmenter:
    """Runs a YOLOv8-seg ONNX model; keeps detections of catalogue classes."""

    def __init__(self, weights, conf: float = 0.5, iou: float = 0.7,
                 class_names=COCO_CLASSES, providers=None):
        path = Path(weights)
        if not path.is_file():
            raise YoloError(f"{path}: no such weights file (export yolov8x-seg to ONNX and "
                            f"give its path)")
        try:
            import onnxruntime
        except ImportError:
            raise YoloError("the yolo backend needs onnxruntime: pip install "
                            "'rearrange-drake[yolo]'") from None
        try:
            self.session = onnxruntime.InferenceSession(
                str(path), providers=providers or ["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise YoloError(f"{path}: not a loadable ONNX model ({type(e).__name__})") from None
        inputs = self.session.get_inputs()
        shape = inputs[0].shape
        if len(inputs) != 1 or len(shape) != 4 or shape[1] != 3:
            raise YoloError(f"{path}: expected one input of shape (1, 3, S, S), got {shape}")
        self.input_name = inputs[0].name
        self.size = int(shape[2]) if isinstance(shape[2], int) else 640
        self.conf, self.iou = conf, iou
        self.class_names = tuple(class_names)
        self.catalogue = set(load_catalogue())

    def infer(self, rgb: np.ndarray) -> list[RawDetection]:
        image, frame = letterbox(np.ascontiguousarray(rgb[..., :3]), self.size)
        tensor = (image.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
        output0, protos = self.session.run(None, {self.input_name: tensor})[:2]
        return decode(output0, protos, frame, rgb.shape, self.conf, self.iou,
                      len(self.class_names))

    def segment(self, rgb: np.ndarray, view=None) -> list[Detection]:
        out = []
        for det in self.infer(rgb):
            name = self.class_names[det.class_id]
            if name not in self.catalogue:
                continue
            # Keep what stands above the table; a generated (flat) picture has no such cue.
            use_depth = view is not None and view.foreground.any()
            mask = det.mask & view.foreground if use_depth else det.mask
            if mask.sum() >= MIN_AREA_PX:
                out.append(Detection(mask, name, det.score, 0.0))
        return out
