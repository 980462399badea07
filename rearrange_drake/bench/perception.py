"""bench perception: the geometric segmenter against ground truth on seeded random tables.

Each table holds 3-8 catalogue objects at arbitrary yaws, about a third of them pushed against
another until their footprints touch. No arm is in view. Truth is the plant's poses and the
renderer's label image. Detections are matched to objects by an optimal assignment on centroid
distance (gated at 3 cm); yaw errors are taken modulo each class's symmetry; direction is right
when the heading is within 90 degrees of the truth (the 180-degree ambiguity resolved).

`--noise PRESET` puts the scenario camera model (sensor_noise.py: none, kinect, d435) between
the renderer and perception, seeded per table; a capture then fuses `--frames` successive
frames (0: as the closed loop does, perception.fusion.FUSED_FRAMES for a noisy camera, one
for a noise-free one). ms_per_capture: everything perception spends on one capture (fusing
the frames and perceiving the result); ms_per_frame: perceiving the fused frame alone. The
camera model's own cost (the simulated camera's, not the robot's) is reported apart.
"""

import math
import statistics
import time

import numpy as np

from rearrange_drake.bench import BenchArgumentError, count, positive_int, result, steps, target

MATCH_GATE = 0.03  # m
TOUCH_SHARE = 0.35


def add_arguments(parser) -> None:
    parser.add_argument("--tables", type=positive_int, default=50, help="random tables")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random tables")
    parser.add_argument("--backend", default="geometric", choices=("geometric", "ground_truth"),
                        help="segmenter judged against the truth")
    parser.add_argument("--noise", default="none",
                        help="camera model preset: none, kinect, d435")
    parser.add_argument("--frames", type=count, default=0,
                        help="frames fused per capture (0: as the closed loop does: one from a "
                             "noise-free camera, perception.fusion.FUSED_FRAMES otherwise)")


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
    from rearrange_drake.perception.fusion import FUSED_FRAMES, fuse
    from rearrange_drake.perception.observe import observe
    from rearrange_drake.perception.segmenters import GeometricSegmenter, GroundTruthSegmenter
    from rearrange_drake.scenario import CameraNoiseSpec, CameraSpec, Scenario
    from rearrange_drake.sensor_noise import PRESETS
    from rearrange_drake.station import make_station
    from rearrange_drake.systems.sensor import FRAME_RATE

    if args.noise not in PRESETS:
        raise BenchArgumentError(f"--noise: unknown preset {args.noise!r} "
                                 f"(known: {', '.join(PRESETS)})")
    if not 0 <= args.frames <= 30:
        raise BenchArgumentError(f"--frames: must lie in 0..30, got {args.frames}")
    frames = args.frames or (1 if PRESETS[args.noise].is_none else FUSED_FRAMES)
    camera_spec = CameraSpec(noise=CameraNoiseSpec(preset=args.noise))
    catalogue = load_catalogue()
    rng = np.random.default_rng(args.seed)
    geometric = GeometricSegmenter()
    cases = []
    n_truth = n_obs = n_match = n_class = 0
    centroid_mm, yaw_deg, direction_ok, frame_ms, capture_ms, camera_ms = [], [], [], [], [], []
    for k in steps(range(args.tables), args.tables, args, "tables"):
        specs = random_table(rng, catalogue, int(rng.integers(3, 9)))
        station = make_station(Scenario(name=f"table{k}", seed=args.seed * 1000 + k,
                                        robots=[], objects=specs, camera=camera_spec))
        context = station.diagram.CreateDefaultContext()
        port = lambda n: np.array(station.diagram.GetOutputPort(n).Eval(context).data)
        labels = port("camera.label_image")
        shots = []
        for f in range(frames):  # successive frames of the still table
            context.SetTime(f / FRAME_RATE)
            port("camera.rendered_color_image")  # rendered here, not inside the camera model's time
            start = time.perf_counter()
            shots.append((port("camera.color_image"), port("camera.depth_image")[..., 0]))
            camera_ms.append((time.perf_counter() - start) * 1e3)
        segmenter = geometric if args.backend == "geometric" else \
            GroundTruthSegmenter(station.label_classes())
        start = time.perf_counter()
        rgb, depth = fuse(shots)
        fused = time.perf_counter()
        obs = observe(rgb, depth, station.camera_model(), segmenter, labels, keep_masks=False)
        frame_ms.append((time.perf_counter() - fused) * 1e3)
        capture_ms.append((time.perf_counter() - start) * 1e3)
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
                      "capture_ms": round(capture_ms[-1], 2),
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
        "ms_per_capture_median": statistics.median(capture_ms),
        "camera_model_ms_per_frame_median": statistics.median(camera_ms),
        "frames_per_capture": frames,
        "objects": n_truth,
    }
    return result("perception", metrics, targets_for(args.noise, metrics), cases)


def targets_for(noise: str, m: dict) -> dict:
    """Per camera model: `none` the figures perception met before the camera model existed,
    kinect the same with precision and recall 0.99 (issue 15), d435 issue 15's looser recall,
    yaw p95 and centroid p95; every model the time per frame and per capture."""
    times = {"ms_per_frame_median": target(m["ms_per_frame_median"], "<=", 50.0),
             "ms_per_capture_median": target(m["ms_per_capture_median"], "<=", 250.0)}
    if noise == "d435":
        return {"recall": target(m["recall"], ">=", 0.97),
                "centroid_error_mm_p95": target(m["centroid_error_mm_p95"], "<=", 6.0),
                "yaw_error_deg_p95": target(m["yaw_error_deg_p95"], "<=", 5.0), **times}
    found = 0.99 if noise == "kinect" else 0.98
    return {
        "precision": target(m["precision"], ">=", found),
        "recall": target(m["recall"], ">=", found),
        "class_accuracy": target(m["class_accuracy"], ">=", 0.98),
        "centroid_error_mm_median": target(m["centroid_error_mm_median"], "<=", 2.0),
        "centroid_error_mm_p95": target(m["centroid_error_mm_p95"], "<=", 5.0),
        "yaw_error_deg_median": target(m["yaw_error_deg_median"], "<=", 1.0),
        "yaw_error_deg_p95": target(m["yaw_error_deg_p95"], "<=", 3.0),
        "direction_accuracy": target(m["direction_accuracy"], ">=", 0.97), **times}
