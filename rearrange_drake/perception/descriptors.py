"""Class descriptors for nearest-neighbour classification: size, height and colour.

Descriptors are measured on renders of each catalogue model alone on the table, taken with the
scenario camera model and segmented by the same code that segments a scene, so they carry the
renderer's shading. `python -m rearrange_drake.rendering descriptors` re-renders them into
`perception/data/descriptors.json`; a test checks the shipped file against a fresh render.
"""

import dataclasses as dc
import functools
import json
from pathlib import Path

import cv2
import numpy as np

DESCRIPTORS_FILE = Path(__file__).resolve().parent / "data" / "descriptors.json"
HUE_BINS, SAT_BINS, VAL_BINS = 12, 3, 3


@dc.dataclass
class Descriptor:
    label: str
    length: float  # m, min-area rectangle long side
    width: float
    height: float  # m, 95th percentile of heights above the table
    histogram: list[float]  # HSV histogram of the object's pixels, sums to 1

    def as_array(self) -> np.ndarray:
        return np.asarray(self.histogram, float)


def colour_histogram(rgb_pixels: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(rgb_pixels.reshape(-1, 1, 3).astype(np.uint8), cv2.COLOR_RGB2HSV)[:, 0]
    h = np.minimum((hsv[:, 0].astype(int) * HUE_BINS) // 180, HUE_BINS - 1)
    s = np.minimum((hsv[:, 1].astype(int) * SAT_BINS) // 256, SAT_BINS - 1)
    v = np.minimum((hsv[:, 2].astype(int) * VAL_BINS) // 256, VAL_BINS - 1)
    # Low-saturation pixels have no meaningful hue: they all share hue bin 0.
    h = np.where(s == 0, 0, h)
    idx = (h * SAT_BINS + s) * VAL_BINS + v
    hist = np.bincount(idx, minlength=HUE_BINS * SAT_BINS * VAL_BINS).astype(float)
    return hist / max(hist.sum(), 1.0)


def measure(xy: np.ndarray, heights: np.ndarray, rgb_pixels: np.ndarray, label: str = "") -> Descriptor:
    (_, _), (a, b), _ = cv2.minAreaRect(xy.astype(np.float32))
    return Descriptor(label, float(max(a, b)), float(min(a, b)),
                      float(np.percentile(heights, 95)), colour_histogram(rgb_pixels).tolist())


def distance(d: Descriptor, ref: Descriptor) -> float:
    """Dimensionless: ~1 per 1 cm of size, 5 mm of height or a fifth of the colour mass."""
    size = abs(d.length - ref.length) / 0.01 + abs(d.width - ref.width) / 0.01
    height = abs(d.height - ref.height) / 0.005
    bhattacharyya = float(np.sum(np.sqrt(d.as_array() * ref.as_array())))
    colour = 5.0 * (1.0 - bhattacharyya)
    return size + height + colour


@functools.cache
def load_descriptors(path: str | None = None) -> dict[str, Descriptor]:
    data = json.loads(Path(path or DESCRIPTORS_FILE).read_text())
    return {k: Descriptor(**v) for k, v in data["classes"].items()}


def classify(d: Descriptor, refs: dict[str, Descriptor]) -> tuple[str, float, float]:
    """(label, distance, score): the nearest class; score = 1 / (1 + distance)."""
    best = min(refs.values(), key=lambda r: distance(d, r))
    dist = distance(d, best)
    return best.label, dist, 1.0 / (1.0 + dist)
