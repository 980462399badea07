"""Class descriptors for nearest-neighbour classification: size, height and colour.

Descriptors are measured on renders of each catalogue model alone on the table, taken with the
scenario camera model and segmented by the same code that segments a scene, so they carry the
renderer's shading. `python -m rearrange_drake.perception.descriptors` re-renders them into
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


# ---------------------------------------------------------------- rendering them

def render_descriptors() -> dict[str, Descriptor]:
    """Renders every class alone (two yaws, two places each) and measures it."""
    from rearrange_drake.models import load_catalogue
    from rearrange_drake.perception.table import find_table
    from rearrange_drake.scenario import ObjectSpec, Scenario
    from rearrange_drake.station import make_station

    samples: dict[str, list[Descriptor]] = {}
    for label in load_catalogue():
        for xy, yaw in (((0.0, 0.0), 0.0), ((0.25, 0.15), 90.0)):
            scenario = Scenario(name="descriptor", robots=[],
                                objects=[ObjectSpec(label=label, xy=list(xy), yaw_deg=yaw,
                                                    name="object")])
            station = make_station(scenario)
            context = station.diagram.CreateDefaultContext()
            rgb = np.array(station.diagram.GetOutputPort("camera.color_image").Eval(context).data)
            depth = np.array(station.diagram.GetOutputPort("camera.depth_image").Eval(context).data)
            camera = station.camera_model()
            view = find_table(depth[..., 0], camera)
            points, heights, colours = view.pixels(view.foreground, rgb[..., :3])
            samples.setdefault(label, []).append(measure(points[:, :2], heights, colours, label))
    out = {}
    for label, ds in samples.items():
        hist = np.mean([d.as_array() for d in ds], axis=0)
        out[label] = Descriptor(label, float(np.mean([d.length for d in ds])),
                                float(np.mean([d.width for d in ds])),
                                float(np.mean([d.height for d in ds])), hist.tolist())
    return out


def write_descriptors(path=DESCRIPTORS_FILE) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"note": "written by python -m rearrange_drake.perception.descriptors",
            "classes": {k: dc.asdict(v) for k, v in render_descriptors().items()}}
    path.write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    write_descriptors()
