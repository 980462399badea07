from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))
SHARED = ROOT.parent / "shared"


@pytest.fixture
def write_scenario(tmp_path):
    """Writes YAML text to a scenario file and returns its path."""
    def write(text: str, name: str = "scenario.yaml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path
    return write


# Arms and observations shared by the planner, motion, execution and system tests.
UR3_ROBOT = dict(kind="ur3", name="ur3", base_xyz=[0.0, -0.42, 0.75], base_yaw_deg=90)
TIAGO_ROBOT = dict(kind="tiago", name="tiago", base_xyz=[0.0, 0.62, 0.0], base_yaw_deg=-90)


def _arm_model(robot: dict):
    from rearrange_drake.motion.arm_model import make_arm_model
    from rearrange_drake.scenario import RobotSpec
    from rearrange_drake.station import base_pose
    return make_arm_model(robot["name"], robot["kind"], base_pose(RobotSpec(**robot)))


@pytest.fixture(scope="session")
def ur3():
    """The UR3's control plant, mounted as in the shipped scenarios."""
    return _arm_model(UR3_ROBOT)


@pytest.fixture(scope="session")
def tiago():
    """TIAGo's arm's control plant, mounted as in the shipped scenarios."""
    return _arm_model(TIAGO_ROBOT)


def observed(k: int, label: str, xy, yaw: float, **fields):
    """An ObjectObservation of a `label` object at (xy, yaw), the rest plausible defaults."""
    import math
    from rearrange_drake.scene import ObjectObservation, OrientedBox
    values = dict(label=label, instance=k, mask=None, obb=OrientedBox((0, 0), (1, 1), 0),
                  grasp_px=(0, 0), direction="up", xy=xy, z=0.76, yaw=yaw, grasp_xy=xy,
                  grasp_yaw=yaw + math.pi / 2, size=(0.19, 0.02), height=0.01,
                  has_handle=False, score=1.0)
    values.update(fields)
    return ObjectObservation(**values)


def scene(objects, slots, assignment, capture_id: int = 1):
    """(SceneObservation, GoalScene) of observed objects and goal slots, matched by
    assignment (per object: a slot index or -1)."""
    from rearrange_drake.models import TABLE_HEIGHT
    from rearrange_drake.scene import GoalScene, SceneObservation
    obs = SceneObservation(tuple(objects), capture_id, 0.0, None, TABLE_HEIGHT)
    goal = GoalScene(slots=tuple(slots), assignment=tuple(assignment), capture_id=capture_id,
                     prompt="", negative_prompt="", candidates=(), chosen=0, tidiness=1.0)
    return obs, goal
