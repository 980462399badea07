"""Every shipped model parses and finalizes; kinematics match shared/facts/robots.md."""

import subprocess
import sys

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from rearrange_drake.models import load_catalogue
from rearrange_drake.models import TABLE_URL
from rearrange_drake.models.parsing import new_parser
from rearrange_drake.robots import GRIPPER, TIAGO, UR3

from conftest import ROOT

ALL_URLS = [UR3.url, TIAGO.url, GRIPPER.url, TABLE_URL] + [c.url for c in load_catalogue().values()]


@pytest.mark.parametrize("url", ALL_URLS)
def test_model_parses_and_finalizes(url):
    plant = MultibodyPlant(1e-3)
    models = new_parser(plant).AddModels(url=url)
    assert len(models) == 1
    plant.Finalize()
    assert plant.num_bodies() > 1


def test_generated_models_match_their_sources():
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "generate_models.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def _arm_plant(kind):
    plant = MultibodyPlant(0.0)
    model = new_parser(plant).AddModels(url=kind.url)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(kind.base_frame, model))
    plant.Finalize()
    return plant, model, plant.CreateDefaultContext()


def test_ur3_tool0_at_zero_matches_dh():
    plant, model, context = _arm_plant(UR3)
    assert plant.num_positions() == 6 and plant.num_actuators() == 6
    X = plant.CalcRelativeTransform(context, plant.GetFrameByName("base_link", model),
                                    plant.GetFrameByName("tool0", model))
    np.testing.assert_allclose(X.translation(), [0.4569, 0.19425, 0.06655], atol=1e-4)


def test_ur3_limits_and_masses():
    plant, model, _ = _arm_plant(UR3)
    np.testing.assert_allclose(plant.GetPositionUpperLimits(),
                               [2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
    np.testing.assert_allclose(plant.GetEffortUpperLimits(), [56, 56, 28, 12, 12, 12])
    assert plant.GetBodyByName("upper_arm_link", model).default_mass() == pytest.approx(3.42)


def test_tiago_arm_1_height_at_home_lift():
    plant, model, context = _arm_plant(TIAGO)
    assert plant.num_positions() == 8  # torso lift + 7 arm joints
    plant.GetJointByName("torso_lift_joint", model).set_translation(context, 0.15)
    X = plant.CalcRelativeTransform(context, plant.GetFrameByName("base_footprint", model),
                                    plant.GetFrameByName("arm_1_link", model))
    np.testing.assert_allclose(X.translation(), [0.093, 0.014, 0.8875], atol=1e-3)
    lift = plant.GetJointByName("torso_lift_joint", model)
    assert (lift.position_lower_limits()[0], lift.position_upper_limits()[0]) == (0.0, 0.35)
    np.testing.assert_allclose(plant.GetJointByName("arm_1_joint", model).position_upper_limits(),
                               [np.radians(157.5)])


def test_gripper_stroke_and_actuators():
    plant = MultibodyPlant(1e-3)
    model = new_parser(plant).AddModels(url=GRIPPER.url)[0]
    plant.Finalize()
    left = plant.GetJointByName("left_finger_sliding_joint", model)
    right = plant.GetJointByName("right_finger_sliding_joint", model)
    stroke = right.position_upper_limits()[0] - left.position_lower_limits()[0]
    assert stroke == pytest.approx(0.085)
    assert plant.num_actuators(model) == 2


def test_catalogue_classes():
    catalogue = load_catalogue()
    assert len(catalogue) >= 12
    for name in ("fork", "knife", "spoon", "apple", "orange", "banana", "cup", "mouse",
                 "remote", "scissors", "cell phone", "book"):
        assert name in catalogue
    for cls in catalogue.values():
        assert cls.symmetry in ("none", "180", "full")
        assert 0.02 <= cls.mass <= 0.5, cls.name
        assert cls.grasp.width <= 0.085 - 0.005, f"{cls.name} wider than the gripper opens"
        length, width = cls.footprint()
        assert 0.05 <= length <= 0.25 and width <= length + 1e-9, cls.name
        handles = [p for p in cls.parts if p.role == "handle"]
        assert bool(handles) == cls.has_handle, cls.name
        if handles:  # a handle is told apart by colour
            body = [p for p in cls.parts if p.role == "body"]
            assert all(np.linalg.norm(np.subtract(h.rgba, b.rgba)) > 0.3
                       for h in handles for b in body), cls.name
    assert catalogue["apple"].symmetry == "full" and catalogue["fork"].symmetry == "none"


def test_object_footprints_are_centred_on_their_frame():
    for cls in load_catalogue().values():
        from rearrange_drake.models import _part_corners_xy
        xs = [x for p in cls.parts for x, _ in _part_corners_xy(p)]
        assert abs(max(xs) + min(xs)) < 2e-3, cls.name


def test_grasp_points_lie_on_the_handle_near_the_centre_of_mass():
    """Thin objects are held by a few newtons: grasped 3.7 cm from its centre of mass a spoon
    turned 0.6 rad in the jaws when lifted, swung into an orange and landed upside down."""
    for cls in load_catalogue().values():
        plant = MultibodyPlant(1e-3)
        model = new_parser(plant).AddModels(url=cls.url)[0]
        plant.Finalize()
        com = plant.GetBodyByName("body", model).default_com()
        assert np.hypot(*(com[:2] - np.asarray(cls.grasp.xy))) <= 0.012, cls.name
        handles = [p for p in cls.parts if p.role == "handle"]
        if handles:
            lo = min(p.xyz[0] - p.size[0] / 2 for p in handles)
            hi = max(p.xyz[0] + p.size[0] / 2 for p in handles)
            assert lo <= cls.grasp.xy[0] <= hi, f"{cls.name}: grasp point off its handle"
