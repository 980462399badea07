"""bench perception: the geometric segmenter against ground truth on seeded random tables.

Each table holds 3-8 catalogue objects at arbitrary yaws, about a third of them pushed against
another until their footprints touch. No arm is in view. Truth is the plant's poses and the
renderer's label image. Detections are matched to objects by an optimal assignment on centroid
distance (gated at 3 cm); yaw errors are taken modulo each class's symmetry; direction is right
when the heading is within 90 degrees of the truth (the 180-degree ambiguity resolved).
"""

import math
import statistics
import time

import numpy as np

from rearrange_drake.bench import positive_int, result, target

MATCH_GATE = 0.03  # m
TOUCH_SHARE = 0.35


def add_arguments(parser) -> None:
    parser.add_argument("--tables", type=positive_int, default=50, help="random tables")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random tables")
    parser.add_argument("--backend", default="geometric", choices=("geometric", "ground_truth"),
                        help="segmenter judged against the truth")


def random_table(rng, catalogue, n_objects: int, max_tries: int = 400):
    """Object specs on the table: no overlap, some touching (bounded rejection sampling)."""
    from rearrange_drake.geometry import inside_rectangle, obbs_overlap
    from rearrange_drake.models import TABLE_SIZE
    from rearrange_drake.scenario import ObjectSpec, object_corners

    half = (TABLE_SIZE[0] / 2 - 0.03, TABLE_SIZE[1] / 2 - 0.03)
    labels = list(catalogue)
    placed: list = []
    for k in range(n_objects):
        label = labels[rng.integers(len(labels))]
        for _ in range(max_tries):
            spec = ObjectSpec(label=label, yaw_deg=float(rng.uniform(0, 360)), name=f"o{k}",
                              xy=[float(v) for v in rng.uniform([-0.4, -0.27], [0.4, 0.27])])
            if placed and rng.random() < TOUCH_SHARE:
                _push_against(spec, placed[rng.integers(len(placed))], placed)
            corners = object_corners(spec)
            if not inside_rectangle(corners, half):
                continue
            if any(obbs_overlap(corners, object_corners(o)) for o in placed):
                continue
            placed.append(spec)
            break
    return placed


def _push_against(spec, anchor, placed, iterations: int = 30) -> None:
    """Slides spec towards anchor until their footprints just touch (bisection, bounded)."""
    from rearrange_drake.geometry import obbs_overlap
    from rearrange_drake.scenario import object_corners

    start = np.array(spec.xy)
    goal = np.array(anchor.xy)
    lo, hi = 0.0, 1.0  # fraction of the way towards the anchor
    spec.xy = list(start)
    if obbs_overlap(object_corners(spec), object_corners(anchor)):
        return
    for _ in range(iterations):
        mid = (lo + hi) / 2
        spec.xy = [float(v) for v in start + mid * (goal - start)]
        if obbs_overlap(object_corners(spec), object_corners(anchor), gap=2e-4):
            hi = mid
        else:
            lo = mid
    spec.xy = [float(v) for v in start + lo * (goal - start)]


def _match(observed, truth):
    from scipy.optimize import linear_sum_assignment
    if not observed or not truth:
        return []
    cost = np.array([[math.hypot(o.xy[0] - t.xy[0], o.xy[1] - t.xy[1]) for t in truth]
                     for o in observed])
    rows, cols = linear_sum_assignment(cost)
    return [(r, c) for r, c in zip(rows, cols) if cost[r, c] <= MATCH_GATE]


def run(args) -> dict:
    from rearrange_drake.geometry import yaw_error
    from rearrange_drake.models import load_catalogue
    from rearrange_drake.perception.observe import observe
    from rearrange_drake.perception.segmenters import GeometricSegmenter, GroundTruthSegmenter
    from rearrange_drake.scenario import Scenario
    from rearrange_drake.station import make_station

    catalogue = load_catalogue()
    rng = np.random.default_rng(args.seed)
    geometric = GeometricSegmenter()
    cases = []
    n_truth = n_obs = n_match = n_class = 0
    centroid_mm, yaw_deg, direction_ok, frame_ms = [], [], [], []
    for k in range(args.tables):
        specs = random_table(rng, catalogue, int(rng.integers(3, 9)))
        station = make_station(Scenario(name=f"table{k}", robots=[], objects=specs))
        context = station.diagram.CreateDefaultContext()
        port = lambda n: np.array(station.diagram.GetOutputPort(n).Eval(context).data)
        rgb, depth, labels = port("camera.color_image"), port("camera.depth_image"), \
            port("camera.label_image")
        segmenter = geometric if args.backend == "geometric" else \
            GroundTruthSegmenter(station.label_classes())
        start = time.perf_counter()
        obs = observe(rgb, depth, station.camera_model(), segmenter, labels, keep_masks=False)
        frame_ms.append((time.perf_counter() - start) * 1e3)
        matches = _match(list(obs.objects), specs)
        n_truth += len(specs)
        n_obs += len(obs.objects)
        n_match += len(matches)
        per_object = []
        for r, c in matches:
            o, t = obs.objects[r], specs[c]
            cls = catalogue[t.label]
            n_class += o.label == t.label
            centroid_mm.append(1000 * math.hypot(o.xy[0] - t.xy[0], o.xy[1] - t.xy[1]))
            true_yaw = math.radians(t.yaw_deg)
            if cls.symmetry != "full" and o.label == t.label:
                yaw_deg.append(math.degrees(yaw_error(o.yaw, true_yaw, cls.symmetry_period())))
            if cls.symmetry == "none" and o.label == t.label:
                direction_ok.append(yaw_error(o.yaw, true_yaw) < math.pi / 2)
            per_object.append({"class": t.label, "observed_class": o.label,
                               "centroid_error_mm": round(centroid_mm[-1], 3),
                               "yaw_error_deg": round(math.degrees(yaw_error(
                                   o.yaw, true_yaw, cls.symmetry_period())), 3)})
        cases.append({"table": k, "objects": len(specs), "detected": len(obs.objects),
                      "matched": len(matches), "ms": round(frame_ms[-1], 2),
                      "truth": [t.label for t in specs], "observed": obs.labels(),
                      "matches": per_object})
    pct = lambda v, q: float(np.percentile(v, q)) if v else float("nan")
    metrics = {
        "precision": n_match / max(n_obs, 1),
        "recall": n_match / max(n_truth, 1),
        "class_accuracy": n_class / max(n_match, 1),
        "centroid_error_mm_median": pct(centroid_mm, 50),
        "centroid_error_mm_p95": pct(centroid_mm, 95),
        "yaw_error_deg_median": pct(yaw_deg, 50),
        "yaw_error_deg_p95": pct(yaw_deg, 95),
        "direction_accuracy": float(np.mean(direction_ok)) if direction_ok else float("nan"),
        "ms_per_frame_median": statistics.median(frame_ms),
        "objects": n_truth,
    }
    targets = {
        "precision": target(metrics["precision"], ">=", 0.98),
        "recall": target(metrics["recall"], ">=", 0.98),
        "class_accuracy": target(metrics["class_accuracy"], ">=", 0.98),
        "centroid_error_mm_median": target(metrics["centroid_error_mm_median"], "<=", 2.0),
        "centroid_error_mm_p95": target(metrics["centroid_error_mm_p95"], "<=", 5.0),
        "yaw_error_deg_median": target(metrics["yaw_error_deg_median"], "<=", 1.0),
        "yaw_error_deg_p95": target(metrics["yaw_error_deg_p95"], "<=", 3.0),
        "direction_accuracy": target(metrics["direction_accuracy"], ">=", 0.97),
        "ms_per_frame_median": target(metrics["ms_per_frame_median"], "<=", 50.0),
    }
    return result("perception", metrics, targets, cases)
