"""Least effort (issue 17): a tidy table is left as it is, a tidy table with one object out of
place gets that object moved, a messy one is imagined anew."""

import math
from collections import Counter

import numpy as np
import pytest

from rearrange_drake.imagination.effort import effort, repairs
from rearrange_drake.imagination.imagine import Judged, ProceduralImaginer, imagine_goal, select
from rearrange_drake.imagination.layouts import Slot
from rearrange_drake.perception.observe import observe, scene_reader
from rearrange_drake.perception.segmenters import GeometricSegmenter
from rearrange_drake.rendering import LayoutRenderer
from rearrange_drake.scenario import ImaginationSpec
from rearrange_drake.scene import CandidateRecord, Tolerance

# A tidy table: cutlery in a row, parallel and pointing one way, fruit in a row beside it.
UP = math.pi / 2
TIDY = [("fork", (-0.15, -0.12), UP), ("fork", (-0.10, -0.12), UP), ("fork", (-0.05, -0.12), UP),
        ("knife", (0.0, -0.12), UP), ("spoon", (0.05, -0.12), UP),
        ("apple", (-0.12, 0.12), 0.0), ("orange", (-0.02, 0.12), 0.0)]


def _goal(layout, seed=0):
    slots = [Slot(l, xy, yaw) for l, xy, yaw in layout]
    renderer = LayoutRenderer(Counter(s.label for s in slots))
    rgb, depth, _ = renderer.render(slots)
    obs = observe(rgb, depth, renderer.camera, GeometricSegmenter())
    spec = ImaginationSpec(candidates=6)
    goal = imagine_goal(obs, ProceduralImaginer(spec, LayoutRenderer),
                        scene_reader(GeometricSegmenter()), spec, np.random.default_rng(seed))
    return obs, goal


def _moved(obs, goal):
    from rearrange_drake.bench.imagination import moved_objects
    return {obs.objects[k].label + f"@{obs.objects[k].xy[0]:.2f}" for k in
            moved_objects(obs, goal)}


def test_effort_counts_only_the_objects_beyond_tolerance():
    tol = Tolerance()
    assert effort([("fork", (0, 0, 0), (0.004, 0, 0.01))], tol) == 0.0
    # picked up (1), carried 0.3 m (1 more), turned half a turn (1 more)
    assert effort([("fork", (0, 0, 0), (0.3, 0, math.pi))], tol) == pytest.approx(3.0)
    # an apple is round: no turn counts
    assert effort([("apple", (0, 0, 0), (0.3, 0, math.pi))], tol) == pytest.approx(2.0)


def test_of_two_equally_tidy_goals_the_nearer_is_chosen():
    near = (("fork", (0, 0, 0), (0.05, 0, 0)),)
    far = (("fork", (0, 0, 0), (0.4, 0, 0)),)
    judged = [Judged(None, CandidateRecord(k, "exact", 0, (), 0.9, True), None, [], moves)
              for k, moves in enumerate((far, near))]
    assert select(judged).record.index == 1


def test_repairs_re_slot_the_one_object_out_of_its_row():
    row = [("fork", (x, -0.12), UP) for x in (-0.15, -0.10, -0.05, 0.0, 0.05)]
    astray = row[:2] + [("fork", (0.2, 0.1), 0.7)] + row[3:]
    layout, moved = repairs(astray)[1]
    assert moved == (2,)
    label, xy, yaw = layout[2]
    # Back in line, parallel, on the row's 5 cm pitch (where the gap was, or at an end: the
    # nearest-neighbour spacing tidiness scores cannot tell the two apart).
    assert abs(xy[1] + 0.12) < 0.005 and abs(math.remainder(yaw - UP, math.pi)) < 0.01
    assert abs(math.remainder(xy[0] + 0.15, 0.05)) < 0.005


def test_a_tidy_table_is_left_as_it_is():
    obs, goal = _goal(TIDY)
    assert goal.valid and goal.candidates[goal.chosen].category == "as_found"
    assert _moved(obs, goal) == set()


def test_one_displaced_object_is_the_one_moved():
    displaced = list(TIDY)
    displaced[1] = ("fork", (0.25, 0.1), 2.2)  # the second fork, off to one side, turned
    obs, goal = _goal(displaced)
    assert goal.valid and goal.candidates[goal.chosen].category == "as_found"
    assert _moved(obs, goal) == {"fork@0.25"}


def test_a_messy_table_is_imagined_anew_not_repaired():
    messy = [("fork", (-0.2, -0.1), math.radians(40)), ("fork", (0.1, 0.15), math.radians(200)),
             ("knife", (0.2, -0.15), math.radians(100)), ("apple", (-0.25, 0.15), 0.0)]
    obs, goal = _goal(messy)
    assert goal.valid and goal.candidates[goal.chosen].category in ("exact", "approx")
    assert len(_moved(obs, goal)) >= 3


@pytest.mark.slow
def test_a_run_on_a_tidy_table_ends_with_nothing_to_do(tmp_path):
    """The whole run, through the kinect camera: the first look finds the table as tidy as
    imagination would make it, so no arm moves and the run ends at once."""
    from rearrange_drake.run import run_scenario
    from rearrange_drake.scenario import scenario_from_dict

    raw = {"name": "tidy", "seed": 0, "outputs": {"replay": False},
           "robots": [{"kind": "ur3", "base_xyz": [0.0, -0.42, 0.75], "base_yaw_deg": 90},
                      {"kind": "tiago", "base_xyz": [0.0, 0.62, 0.0], "base_yaw_deg": -90}],
           "objects": [{"label": l, "xy": list(xy), "yaw_deg": math.degrees(yaw)}
                       for l, xy, yaw in TIDY]}
    report = run_scenario(scenario_from_dict(raw, "<tidy>"), tmp_path / "out")
    assert report.ending == "nothing_to_do" and report.exit_status == 0
    assert report.execution["moves"] == []
    assert report.data["goal"]["candidates"][-1]["category"] == "as_found"
