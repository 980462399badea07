"""Perception on rendered frames: both backends, features, errors, and the LeafSystem."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from rearrange_drake.geometry import yaw_error
from rearrange_drake.models import load_catalogue
from rearrange_drake.perception.features import detect_handle, direction_in_image
from rearrange_drake.perception.observe import observe
from rearrange_drake.perception.segmenters import GeometricSegmenter, GroundTruthSegmenter
from rearrange_drake.perception.table import PerceptionError, find_table
from rearrange_drake.scenario import CameraSpec, ObjectSpec, Scenario
from rearrange_drake.station import make_station
from rearrange_drake.systems.perception import PerceptionSystem

TABLE = [("fork", (-0.30, -0.15), 30.0), ("knife", (-0.12, -0.18), 100.0),
         ("apple", (0.10, -0.15), 0.0), ("cup", (0.30, -0.12), 200.0),
         ("cell phone", (-0.28, 0.15), 75.0), ("banana", (0.0, 0.12), 320.0),
         ("mouse", (0.25, 0.15), 140.0)]


def render(objects):
    specs = [ObjectSpec(label=l, xy=list(xy), yaw_deg=y, name=f"o{k}")
             for k, (l, xy, y) in enumerate(objects)]
    station = make_station(Scenario(name="test", robots=[], objects=specs,
                                    camera=CameraSpec().noise_free()))
    context = station.diagram.CreateDefaultContext()
    port = lambda n: np.array(station.diagram.GetOutputPort(n).Eval(context).data)
    return (station, specs, port("camera.color_image"), port("camera.depth_image"),
            port("camera.label_image"))


@pytest.fixture(scope="module")
def frame():
    return render(TABLE)


def _check(obs, specs, pos_tol, yaw_tol_deg):
    catalogue = load_catalogue()
    assert sorted(obs.labels()) == sorted(s.label for s in specs)
    for o in obs.objects:
        truth = min((s for s in specs if s.label == o.label),
                    key=lambda s: math.hypot(s.xy[0] - o.xy[0], s.xy[1] - o.xy[1]))
        assert math.hypot(truth.xy[0] - o.xy[0], truth.xy[1] - o.xy[1]) < pos_tol, o.label
        err = yaw_error(o.yaw, math.radians(truth.yaw_deg), catalogue[o.label].symmetry_period())
        assert math.degrees(err) < yaw_tol_deg, (o.label, math.degrees(err))
        assert 0.0 <= o.yaw < 2 * math.pi


def test_geometric_finds_classifies_and_localises(frame):
    station, specs, rgb, depth, _ = frame
    obs = observe(rgb, depth, station.camera_model(), GeometricSegmenter())
    _check(obs, specs, pos_tol=0.003, yaw_tol_deg=2.0)
    fork = next(o for o in obs.objects if o.label == "fork")
    assert fork.has_handle and fork.mask is not None and fork.mask.dtype == bool
    apple = next(o for o in obs.objects if o.label == "apple")
    assert not apple.has_handle
    # Grasp point: the catalogue's, on the fork's handle behind its centre along its heading.
    spec = next(s for s in specs if s.label == "fork")
    yaw = math.radians(spec.yaw_deg)
    behind = -load_catalogue()["fork"].grasp.xy[0]
    assert behind > 0.01
    expected = np.array(spec.xy) - behind * np.array([math.cos(yaw), math.sin(yaw)])
    assert np.linalg.norm(np.array(fork.grasp_xy) - expected) < 0.004
    assert fork.z == pytest.approx(0.75 + 0.012, abs=0.003)  # the handle's top, from depth


def test_a_cups_yaw_is_precise_enough_to_correct_it_within_tolerance():
    # Matching heights alone left a cup up to 3.7 degrees off (its handle is small); the
    # execution loop corrects a cup to 0.02 rad only if it sees it well inside that.
    cups = [("cup", (-0.30, -0.20), 200.0), ("cup", (0.20, -0.10), 100.0),
            ("cup", (0.32, 0.20), 30.0), ("cup", (-0.05, 0.18), 287.0)]
    station, specs, rgb, depth, _ = render(cups)
    obs = observe(rgb, depth, station.camera_model(), GeometricSegmenter())
    _check(obs, specs, pos_tol=0.002, yaw_tol_deg=0.5)


def test_ground_truth_backend_localises(frame):
    station, specs, rgb, depth, labels = frame
    obs = observe(rgb, depth, station.camera_model(),
                  GroundTruthSegmenter(station.label_classes()), labels)
    _check(obs, specs, pos_tol=0.002, yaw_tol_deg=1.0)


def test_no_half_pixel_bias():
    """Rendered pixels sample at +0.5 px from Drake's principal point (table.py): without that
    offset every object comes out ~0.9 mm off along both image axes."""
    flat = [(label, (x, y), yaw) for k, (label, x, y, yaw) in enumerate([
        ("book", -0.35, -0.2, 10), ("cell phone", -0.1, -0.2, 35), ("book", 0.15, -0.2, 80),
        ("cell phone", 0.38, -0.18, 120), ("book", -0.35, 0.15, 160), ("cell phone", -0.1, 0.17, 5),
        ("book", 0.15, 0.17, 50), ("cell phone", 0.38, 0.15, 95)])]
    station, specs, rgb, depth, labels = render(flat)
    obs = observe(rgb, depth, station.camera_model(),
                  GroundTruthSegmenter(station.label_classes()), labels)
    offsets = []
    for o in obs.objects:
        truth = min(specs, key=lambda s: math.hypot(s.xy[0] - o.xy[0], s.xy[1] - o.xy[1]))
        offsets.append(np.subtract(o.xy, truth.xy))
    assert len(offsets) == 8
    assert np.abs(np.mean(offsets, axis=0)).max() < 5e-4  # uncorrected: 0.7-1.1 mm


def test_touching_objects_are_split():
    objects = [("remote", (0.0, 0.0), 0.0), ("cell phone", (0.0, 0.0575), 0.0),
               ("knife", (0.0, -0.034), 0.0)]
    station, specs, rgb, depth, _ = render(objects)
    obs = observe(rgb, depth, station.camera_model(), GeometricSegmenter())
    assert sorted(obs.labels()) == ["cell phone", "knife", "remote"]


def test_scissors_against_a_fork_are_two_objects():
    """Scissors lying against a fork (dense table random_both_1): the watershed's outside
    flood took blob pixels between their colour regions, the regions of each object were no
    longer adjacent and the blob was read as a fork and a spoon; every blob pixel now belongs
    to a region, and the best grouping is the scissors and the fork."""
    objects = [("scissors", (-0.3534, 0.0766), 279.606), ("fork", (-0.2951, 0.0513), 288.851)]
    station, specs, rgb, depth, _ = render(objects)
    obs = observe(rgb, depth, station.camera_model(), GeometricSegmenter())
    _check(obs, specs, 0.005, 3.0)


def test_empty_table_gives_empty_observation():
    station, _, rgb, depth, _ = render([])
    obs = observe(rgb, depth, station.camera_model(), GeometricSegmenter())
    assert obs.objects == () and obs.error == ""
    assert obs.table_height == pytest.approx(0.75, abs=1e-3)


def test_no_table_in_view_is_a_clear_error(frame):
    station, _, _, depth, _ = frame
    rng = np.random.default_rng(0)
    clutter = rng.uniform(0.3, 1.7, depth.shape[:2]).astype(np.float32)
    with pytest.raises(PerceptionError, match="no table in view"):
        find_table(clutter, station.camera_model())
    with pytest.raises(PerceptionError, match="depth image is"):
        find_table(clutter[:100], station.camera_model())


def test_handle_detection_on_two_tone_pixels():
    steel = np.tile([200, 200, 205], (300, 1))
    brown = np.tile([77, 41, 20], (200, 1))
    two_tone, labels, handle = detect_handle(np.vstack([steel, brown]), np.array([77, 41, 20]))
    assert two_tone
    assert np.all(labels[300:] == handle) and np.all(labels[:300] != handle)
    one_tone, _, _ = detect_handle(np.tile([240, 20, 20], (400, 1)))
    assert not one_tone


def test_direction_in_image():
    assert direction_in_image(math.radians(80)) == "up"
    assert direction_in_image(math.radians(260)) == "down"


def test_perception_system_captures_on_request(frame):
    from pydrake.common.value import AbstractValue
    from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U
    station, specs, rgb, depth, labels = frame
    system = PerceptionSystem(station.camera_model(), GeometricSegmenter())
    context = system.CreateDefaultContext()
    images = {"color_image": (ImageRgba8U, rgb), "depth_image": (ImageDepth32F, depth),
              "label_image": (ImageLabel16I, labels)}
    for name, (kind, data) in images.items():
        image = kind(data.shape[1], data.shape[0])
        image.mutable_data[:] = data
        system.GetInputPort(name).FixValue(context, AbstractValue.Make(image))
    system.GetInputPort("camera_pose").FixValue(context, AbstractValue.Make(station.X_WC))
    request = system.GetInputPort("capture_request").FixValue(context, [0.0])
    for k in range(system.num_input_ports()):  # the output reads state only: no feedthrough
        assert not system.HasDirectFeedthrough(k, 0)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.05)
    assert system.GetOutputPort("observation").Eval(context).capture_id == 0
    assert simulator.get_num_unrestricted_updates() == 0  # polls with nothing asked: DidNothing
    request.GetMutableData().set_value(np.array([1.0]))  # ask for a capture
    simulator.AdvanceTo(0.1)
    obs = system.GetOutputPort("observation").Eval(context)
    assert obs.capture_id == 1 and len(obs.objects) == len(specs)
    assert simulator.get_num_unrestricted_updates() == 1  # one frame: one update
    simulator.AdvanceTo(0.2)  # the counter did not rise: the latched observation stays
    assert simulator.get_num_unrestricted_updates() == 1
    assert system.GetOutputPort("observation").Eval(context) is obs or \
        system.GetOutputPort("observation").Eval(context).capture_id == 1


def test_bench_perception_small(tmp_path):
    import json
    import subprocess
    import sys
    path = tmp_path / "p.json"
    result = subprocess.run([sys.executable, "-m", "rearrange_drake", "bench", "perception",
                             "--tables", "2", "--json", str(path)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    res = json.loads(path.read_text())
    for key in ("precision", "recall", "class_accuracy", "centroid_error_mm_median",
                "yaw_error_deg_p95", "direction_accuracy", "ms_per_frame_median"):
        assert key in res["metrics"] and key in res["targets"]
    assert res["metrics"]["recall"] > 0.5


@pytest.mark.slow
def test_shipped_descriptors_match_a_fresh_render():
    from rearrange_drake.perception.descriptors import load_descriptors
    from rearrange_drake.rendering import render_descriptors
    shipped, fresh = load_descriptors(), render_descriptors()
    assert set(shipped) == set(fresh) == set(load_catalogue())
    for label, d in fresh.items():
        s = shipped[label]
        assert abs(d.length - s.length) < 1e-3 and abs(d.width - s.width) < 1e-3, label
        assert abs(d.height - s.height) < 1e-3, label
        assert np.abs(d.as_array() - s.as_array()).sum() < 0.05, label


def _noisy_station(specs, preset="kinect", seed=0):
    from rearrange_drake.scenario import CameraNoiseSpec
    return make_station(Scenario(name="noisy", seed=seed, robots=[], objects=specs,
                                 camera=CameraSpec(noise=CameraNoiseSpec(preset=preset))))


def _frames(station, n):
    from rearrange_drake.systems.sensor import FRAME_RATE
    context = station.diagram.CreateDefaultContext()
    port = lambda name: np.array(station.diagram.GetOutputPort(name).Eval(context).data)
    out = []
    for k in range(n):
        context.SetTime(k / FRAME_RATE)
        out.append((port("camera.color_image"), port("camera.depth_image")[..., 0]))
    return out


def test_fusing_frames_lowers_the_noise_and_keeps_depth_edges():
    from rearrange_drake.perception.fusion import FUSED_FRAMES, fuse
    station = _noisy_station([ObjectSpec(label="cup", xy=[0.0, 0.0], yaw_deg=0.0, name="c")])
    frames = _frames(station, FUSED_FRAMES)
    clean = make_station(Scenario(name="clean", robots=[], objects=station.scenario.objects,
                                  camera=CameraSpec().noise_free()))
    truth = np.array(clean.diagram.GetOutputPort("camera.depth_image").Eval(
        clean.diagram.CreateDefaultContext()).data)[..., 0]
    table = np.zeros(truth.shape, bool)
    table[40:120, 40:200] = True  # bare table, far from the cup
    one = frames[0][1][table & (frames[0][1] > 0)] - truth[table & (frames[0][1] > 0)]
    _, fused = fuse(frames)
    many = fused[table] - truth[table]
    assert np.std(many) < 0.6 * np.std(one)  # about 1 / sqrt(5) of a frame's noise
    # Around the cup's rim each pixel keeps a depth the scene has within 2 px (the lateral
    # jitter's reach), not one in between the rim and the table (a flying pixel).
    with np.errstate(invalid="ignore"):  # the floor beyond the table: inf
        rim = np.abs(truth - np.roll(truth, 1, axis=1)) > 0.02
    nearest = np.min([np.abs(fused - np.roll(truth, (dv, du), axis=(0, 1)))
                      for dv in range(-2, 3) for du in range(-2, 3)], axis=0)
    assert np.mean(nearest[rim & np.isfinite(fused)] < 0.004) > 0.95


def test_perception_under_a_kinect_finds_and_localises_every_object():
    """Three of bench perception's tables through the kinect preset, fused as the closed
    loop fuses them: everything found and classified, within 3 mm, each heading within
    3 degrees and their median within 1 (issue 15's p95 and median targets)."""
    from rearrange_drake.bench.perception import random_table
    from rearrange_drake.perception.fusion import FUSED_FRAMES, fuse
    rng = np.random.default_rng(3)
    catalogue = load_catalogue()
    headings = []
    for k in range(3):
        specs = random_table(rng, catalogue, 5)
        station = _noisy_station(specs, seed=k)
        rgb, depth = fuse(_frames(station, FUSED_FRAMES))
        obs = observe(rgb, depth, station.camera_model(), GeometricSegmenter())
        assert sorted(obs.labels()) == sorted(s.label for s in specs), k
        for spec in specs:
            o = min(obs.objects, key=lambda o: math.dist(o.xy, spec.xy))
            cls = catalogue[spec.label]
            assert math.dist(o.xy, spec.xy) < 0.003, (k, spec.label)
            if cls.symmetry != "full":
                error = yaw_error(o.yaw, math.radians(spec.yaw_deg), cls.symmetry_period())
                assert math.degrees(error) < 3.0, (k, spec.label)
                headings.append(math.degrees(error))
    assert np.median(headings) < 1.0


def test_perception_system_fuses_frames_a_frame_period_apart(frame):
    from pydrake.systems.framework import DiagramBuilder
    station = _noisy_station(frame[1])
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    system = builder.AddSystem(PerceptionSystem(station.camera_model(), GeometricSegmenter(),
                                                frames=3, frame_period=0.04))
    for name in ("color_image", "depth_image", "label_image"):
        builder.Connect(station.diagram.GetOutputPort(f"camera.{name}"),
                        system.GetInputPort(name))
    builder.Connect(station.diagram.GetOutputPort("camera.pose"),
                    system.GetInputPort("camera_pose"))
    builder.ExportInput(system.GetInputPort("capture_request"), "request")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("request").FixValue(context, [1.0])
    system_context = system.GetMyContextFromRoot(context)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.075)  # frames at 0 and 0.04: not yet
    assert system.GetOutputPort("observation").Eval(system_context).capture_id == 0
    simulator.AdvanceTo(0.095)  # the third at 0.08
    obs = system.GetOutputPort("observation").Eval(system_context)
    assert obs.capture_id == 1 and obs.time == pytest.approx(0.08)
    assert len(obs.objects) == len(frame[1])
