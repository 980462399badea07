"""sensor_noise and systems/sensor.py: the camera model's statistics against its parameters,
seeding, invalid pixels; the station's camera model and the uncertain world."""

import dataclasses as dc
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from rearrange_drake import sensor_noise as sn
from rearrange_drake.models.variation import ObjectVariation, vary_sdf
from rearrange_drake.scenario import ScenarioError, scenario_from_dict
from rearrange_drake.station import make_station
from rearrange_drake.systems.sensor import SensorModel

FX = 579.4  # the shipped camera's focal length (px)


def _plane(z: float, shape=(240, 320)) -> np.ndarray:
    return np.full(shape, z, np.float32)


@pytest.mark.parametrize("preset", ["kinect", "d435"])
def test_axial_noise_grows_as_its_model_says(preset):
    axial_only = dc.replace(sn.PRESETS[preset], inverse_depth_step=0.0, depth_unit=0.0,
                            lateral_sigma_px=0.0, baseline=0.0, dead_pixel_share=0.0)
    for z in (0.7, 1.3):  # two ranges
        measured = float(np.std(sn.noisy_depth(_plane(z), axial_only, FX,
                                               sn.frame_rng(4, 0, sn.DEPTH)) - z))
        model = float(axial_only.axial_sigma_at(z))
        assert measured == pytest.approx(model, rel=0.10), (preset, z)
    # Kinect's 1.9 mm at 1 m (Nguyen et al. 2012), D435's 3.6 mm (Intel's z^2 rule).
    assert sn.KINECT.axial_sigma_at(1.0) == pytest.approx(0.00188, abs=2e-5)
    assert sn.D435.axial_sigma_at(1.0) == pytest.approx(0.0036, abs=1e-4)


def test_whole_depth_noise_is_axial_and_quantisation_together():
    z = 1.0
    noisy = sn.noisy_depth(_plane(z), sn.KINECT, FX, sn.frame_rng(1, 0, sn.DEPTH))
    seen = noisy[noisy > 0]
    step = sn.KINECT.inverse_depth_step * z ** 2
    model = math.sqrt(sn.KINECT.axial_sigma_at(z) ** 2 + step ** 2 / 12
                      + sn.KINECT.depth_unit ** 2 / 12)
    assert float(np.std(seen - z)) == pytest.approx(model, rel=0.10)
    assert abs(float(np.mean(seen)) - z) < 2e-4  # unbiased
    # Reported in the driver's millimetres.
    np.testing.assert_allclose(seen * 1000, np.round(seen * 1000), atol=1e-3)


def test_the_same_seed_and_frame_give_the_same_frame():
    rgb = np.full((60, 80, 4), 128, np.uint8)
    depth = _plane(1.0, (60, 80))
    a = sn.apply_noise(rgb, depth, sn.KINECT, FX, seed=7, frame=3)
    b = sn.apply_noise(rgb, depth, sn.KINECT, FX, seed=7, frame=3)
    c = sn.apply_noise(rgb, depth, sn.KINECT, FX, seed=7, frame=4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[1], c[1]) and not np.array_equal(a[0], c[0])
    none = sn.apply_noise(rgb, depth, sn.PRESETS["none"], FX, seed=7, frame=3)
    assert np.array_equal(none[0], rgb[..., :3]) and np.array_equal(none[1], depth)


def test_invalid_pixels_are_zero_beside_depth_steps_and_at_random():
    depth = _plane(1.0)
    depth[100:140, 100:160] = 0.9  # a box 10 cm tall
    noise = dc.replace(sn.KINECT, lateral_sigma_px=0.0, axial_sigma=0.0, axial_growth=0.0)
    out = sn.noisy_depth(depth, noise, FX, sn.frame_rng(0, 0, sn.DEPTH))
    dead = float(np.mean(out[:90] == 0))  # far from the box: only dead pixels
    assert dead == pytest.approx(noise.dead_pixel_share, abs=0.003)
    # The projector's shadow: beyond the box's +u edge, f b (1/z_top - 1/z_table) px wide.
    width = FX * noise.baseline * (1 / 0.9 - 1 / 1.0)
    rows = out[105:135, 160:175] == 0
    shadow = rows.mean(axis=0)
    assert np.all(shadow[:int(width) - 1] > 0.9)  # the band is invalid ...
    assert np.all(shadow[int(width) + 2:] < 0.1)  # ... and ends where the geometry says
    assert np.mean(out[105:135, 85:100] == 0) < 0.05  # the other side is seen


def test_colour_noise_and_gains_follow_their_model():
    rgb = np.full((200, 200, 4), 128, np.uint8)
    noise = dc.replace(sn.KINECT, blur_sigma_px=0.0)
    out = sn.noisy_color(rgb, noise, np.ones(3), sn.frame_rng(0, 0, sn.COLOR)).astype(float)
    sigma = math.sqrt(noise.shot_noise * 128 + noise.read_noise ** 2)
    assert float(np.std(out)) == pytest.approx(sigma, rel=0.10)
    draws = sn.run_draws(sn.KINECT, 5)
    assert np.all(np.abs(draws.gains - 1) < sn.KINECT.gain_range + 5 * 0.02)
    assert np.array_equal(sn.run_draws(sn.KINECT, 5).gains, draws.gains)  # once per run
    assert not np.any(draws.rotation) and not np.any(draws.translation)  # presets: calibrated


def test_sensor_model_reports_frames_by_time_and_the_believed_pose():
    X_WC = RigidTransform([0.0, 0.0, 1.75])
    sensor = SensorModel(sn.KINECT, 3, FX, 64, 48, X_WC)
    context = sensor.CreateDefaultContext()
    color = ImageRgba8U(64, 48)
    color.mutable_data[:] = 120
    depth = ImageDepth32F(64, 48)
    depth.mutable_data[:] = 1.0
    sensor.GetInputPort("color_image").FixValue(context, AbstractValue.Make(color))
    sensor.GetInputPort("depth_image").FixValue(context, AbstractValue.Make(depth))
    first = sensor.GetOutputPort("depth_image").Eval(context).data.copy()
    context.SetTime(0.01)  # the same 30 Hz frame
    assert np.array_equal(sensor.GetOutputPort("depth_image").Eval(context).data, first)
    context.SetTime(0.04)  # the next one
    assert not np.array_equal(sensor.GetOutputPort("depth_image").Eval(context).data, first)
    expected = sn.apply_noise(color.data, depth.data[..., 0], sn.KINECT, FX, 3, 1)[1]
    np.testing.assert_array_equal(sensor.GetOutputPort("depth_image").Eval(context).data[..., 0],
                                  expected)
    assert sensor.GetOutputPort("camera_pose").Eval(context).IsExactlyEqualTo(X_WC)


def _station(**extra):
    raw = {"robots": [], "objects": [{"label": "book", "xy": [0.1, 0.0]},
                                     {"label": "cup", "xy": [-0.2, 0.1]}], "seed": 11}
    raw.update(extra)
    raw.setdefault("robots", [])
    return make_station(scenario_from_dict({**raw, "robots": [{"kind": "ur3", "base_xyz": [
        0.0, -0.42, 0.75], "base_yaw_deg": 90}]}, "<test>"))


def test_a_calibration_error_moves_the_camera_not_what_the_robot_believes():
    station = _station(camera={"noise": {"preset": "kinect", "extrinsic_position_sigma": 0.003,
                                         "extrinsic_angle_sigma": 0.005}})
    context = station.diagram.CreateDefaultContext()
    believed = station.diagram.GetOutputPort("camera.pose").Eval(context)
    assert believed.IsExactlyEqualTo(station.X_WC)
    error = station.X_WC.inverse() @ station.X_WC_true
    assert 0 < np.linalg.norm(error.translation()) < 0.02
    assert 0 < error.rotation().ToAngleAxis().angle() < 0.03


def test_the_uncertain_world_varies_objects_and_table_but_not_the_catalogue():
    world = {"friction": [0.4, 0.6], "mass_scale": 0.2, "com_offset": 0.005,
             "size_scale": 0.03, "table_height": 0.01}
    station = _station(world=world)
    nominal = _station()
    truth = station.truth
    assert 0 < abs(truth.table_height - 0.75) <= 0.01 and nominal.truth.table_height == 0.75
    context = station.plant.CreateDefaultContext()
    for name, variation in truth.variations.items():
        assert 0.8 <= variation.mass_factor <= 1.2 and 0.97 <= variation.size_factor <= 1.03
        assert 0.4 <= variation.friction <= 0.6
        body, plain = station.object_body(name), nominal.object_body(name)
        assert body.default_mass() == pytest.approx(plain.default_mass() * variation.mass_factor)
        com = body.CalcCenterOfMassInBodyFrame(context)
        plain_com = plain.CalcCenterOfMassInBodyFrame(nominal.plant.CreateDefaultContext())
        assert np.linalg.norm(com - plain_com * variation.size_factor) == pytest.approx(
            np.linalg.norm(variation.com_offset), abs=1e-6)
    assert _station(world=world).truth == truth  # seeded


def test_vary_sdf_scales_every_length_and_sets_the_friction():
    text = ('<?xml version="1.0"?><sdf version="1.9" xmlns:drake="http://drake.mit.edu">'
            '<model name="m"><link name="body"><inertial><pose>0 0 0.01 0 0 0</pose>'
            '<mass>0.1</mass><inertia><ixx>1</ixx><ixy>0</ixy><ixz>0</ixz><iyy>2</iyy>'
            '<iyz>0</iyz><izz>3</izz></inertia></inertial><collision name="c"><pose>0 0 0.005 '
            '0 0 0</pose><geometry><box><size>0.1 0.02 0.01</size></box></geometry>'
            '<drake:proximity_properties><drake:mu_dynamic>1.0</drake:mu_dynamic>'
            '</drake:proximity_properties></collision></link></model></sdf>')
    out = vary_sdf(text, ObjectVariation(2.0, (0.001, 0.0, 0.0), 1.1, 0.5))
    assert "<size>0.11 0.022 0.011</size>" in out and "<mass>0.2</mass>" in out
    assert "<ixx>2.42</ixx>" in out and "<pose>0.001 0 0.011 0 0 0</pose>" in out
    assert "<drake:mu_dynamic>0.5</drake:mu_dynamic>" in out
    assert vary_sdf(text, ObjectVariation()) is text


@pytest.mark.parametrize("key,value,message", [
    ("camera.noise", "webcam", "camera.noise.preset: unknown preset 'webcam'"),
    ("camera.noise.axial_sigma", -0.001, "camera.noise.axial_sigma: must be a finite number"),
    ("camera.noise.read_noise", float("inf"), "camera.noise.read_noise: must be a finite"),
    ("world.friction", [0.8, 0.2], "world.friction: expected [lo, hi]"),
    ("world.mass_scale", -0.1, "world.mass_scale: must lie in"),
])
def test_bad_camera_and_world_keys_name_the_key(key, value, message):
    raw = {"robots": [{"kind": "ur3"}]}
    node = raw
    *path, last = key.split(".")
    for part in path:
        node = node.setdefault(part, {})
    node[last] = value
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        scenario_from_dict(raw, "<test>")
