"""Dense tables (issue 17): blocks per category within reach, reach-aware matching, and a
reason naming what does not fit."""

import math
from collections import Counter

import numpy as np

from rearrange_drake.geometry import inside_rectangle, obbs_overlap
from rearrange_drake.imagination.imagine import ProceduralImaginer, imagine_goal
from rearrange_drake.imagination.layouts import BLOCK_GAP, EDGE_MARGIN, _corners, dense_layout
from rearrange_drake.imagination.matching import assign
from rearrange_drake.imagination.tidiness import tidiness
from rearrange_drake.models import TABLE_SIZE
from rearrange_drake.perception.observe import observe, scene_reader
from rearrange_drake.perception.segmenters import GeometricSegmenter
from rearrange_drake.rendering import LayoutRenderer
from rearrange_drake.robots import one_arm_reaches
from rearrange_drake.scenario import ImaginationSpec, RobotSpec
from rearrange_drake.imagination.layouts import Slot

# mixed_two_arms: a UR3 at the near edge, a TIAGo at the far one.
ARMS = [RobotSpec(kind="ur3", base_xyz=[0.0, -0.42, 0.75], base_yaw_deg=90.0, name="ur3"),
        RobotSpec(kind="tiago", base_xyz=[0.0, 0.62, 0.0], base_yaw_deg=-90.0, name="tiago")]
REACH = lambda a, b: one_arm_reaches(ARMS, a, b)

FIFTEEN = ["fork", "fork", "fork", "knife", "knife", "spoon", "apple", "orange", "banana",
           "cup", "cup", "book", "cell phone", "remote", "mouse"]


def _origins(labels, rng):
    """Where each object stands: a random table point some arm reaches."""
    out = []
    while len(out) < len(labels):
        xy = tuple(rng.uniform([-0.4, -0.28], [0.4, 0.28]))
        if REACH(xy, xy):
            out.append(xy)
    return out


def test_dense_layout_lays_out_fifteen_objects_tidily_within_reach():
    rng = np.random.default_rng(1)
    origins = _origins(FIFTEEN, rng)
    slots = dense_layout(FIFTEEN, origins, np.random.default_rng(2), reach=REACH)
    assert slots is not None and Counter(s.label for s in slots) == Counter(FIFTEEN)
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    corners = [_corners(s) for s in slots]
    assert all(inside_rectangle(c, half, EDGE_MARGIN - 1e-9) for c in corners)
    assert not any(obbs_overlap(corners[i], corners[j], BLOCK_GAP / 2)
                   for i in range(len(slots)) for j in range(i))
    # Headings square to the table and each class pointing one way: a tidy pattern.
    assert all(abs(math.remainder(s.yaw, math.pi / 2)) < 1e-9 for s in slots)
    assert tidiness([(s.label, s.xy, s.yaw) for s in slots]) > 0.85
    # Matched with reach, every object goes to a slot an arm carries it to.
    match = assign([(l, xy, 0.0) for l, xy in zip(FIFTEEN, origins)],
                   [(s.label, s.xy, s.yaw) for s in slots], REACH)
    assert all(j >= 0 and REACH(origins[i], slots[j].xy) for i, j in enumerate(match))


def test_a_category_before_two_arms_gets_a_block_at_each():
    """Forks before the UR3 (its reach alone) and before the TIAGo (its alone): no one
    block serves both, so the forks split by where they stand."""
    near, far = [(-0.15, -0.2), (0.0, -0.2), (0.15, -0.2)], [(-0.2, 0.1), (0.1, 0.1)]
    assert not any(REACH(a, b) for a in near for b in far)  # no arm reaches both edges
    slots = dense_layout(["fork"] * 5, near + far, np.random.default_rng(0), reach=REACH)
    assert slots is not None and len(slots) == 5
    match = assign([("fork", xy, 0.0) for xy in near + far],
                   [(s.label, s.xy, s.yaw) for s in slots], REACH)
    assert all(REACH(xy, slots[j].xy) for xy, j in zip(near + far, match))


def test_matching_keeps_each_object_within_its_arms_reach():
    """The shortest assignment sends fork a to the slot its arm cannot carry it to; with
    carriable, each fork goes where its arm reaches though the travel is longer."""
    a, b = (-0.01, 0.05), (-0.15, -0.05)
    slots = [("fork", (-0.1, 0.0), 0.0), ("fork", (0.1, 0.0), 0.0)]
    observed = [("fork", a, 0.0), ("fork", b, 0.0)]
    assert assign(observed, slots) == [1, 0]  # travel 0.19 against 0.36
    carriable = lambda pick, place: not (pick == a and place == (0.1, 0.0))
    assert assign(observed, slots, carriable) == [0, 1]
    # Where nothing else is left, an uncarriable pair is still taken (the planner reports it).
    assert assign(observed[:1], slots[1:], carriable) == [0]


def test_no_room_names_the_objects_that_do_not_fit():
    failures = []
    assert dense_layout(["fork", "cup"], [(0.0, 0.0), (0.1, 0.0)], np.random.default_rng(0),
                        reach=lambda a, b: False,
                        failures=failures) is None
    assert failures and failures[0][0] in ("fork", "cup") and failures[0][1] is not None


def test_a_crowded_table_gets_a_dense_goal_when_the_usual_layouts_fail():
    """Fifteen objects the usual strategies cannot all fit within reach: imagination falls
    back to blocks, reads them back from the rendered image, and every reachable object's
    goal lies within reach of it."""
    labels = FIFTEEN
    rng = np.random.default_rng(5)
    origins = _origins(labels, rng)
    slots = [Slot(l, xy, float(rng.uniform(0, 2 * math.pi))) for l, xy in zip(labels, origins)]
    renderer = LayoutRenderer(Counter(labels))
    rgb, depth, _ = renderer.render(_spread(slots))
    obs = observe(rgb, depth, renderer.camera, GeometricSegmenter())
    spec = ImaginationSpec(candidates=4)
    imaginer = ProceduralImaginer(spec, LayoutRenderer)
    goal = imagine_goal(obs, imaginer, scene_reader(GeometricSegmenter()), spec,
                        np.random.default_rng(0), REACH)
    assert goal.valid, goal.reason
    assert len(goal.candidates) == 2 * spec.candidates  # the usual ones, then the blocks
    assert goal.chosen >= spec.candidates and goal.candidates[goal.chosen].reachable
    for o, j in zip(obs.objects, goal.assignment):
        if REACH(o.xy, o.xy):
            assert j >= 0 and REACH(o.xy, goal.slots[j].xy)


def _spread(slots):
    """The slots, each moved off its predecessors until no two footprints overlap (a table
    as random as bench e2e's, never overlapping)."""
    out = []
    for s in slots:
        xy = np.array(s.xy)
        for _ in range(200):
            trial = Slot(s.label, (float(xy[0]), float(xy[1])), s.yaw)
            if not any(obbs_overlap(_corners(trial), _corners(o), 0.01) for o in out) and \
                    inside_rectangle(_corners(trial), (0.47, 0.32)):
                out.append(trial)
                break
            xy = np.random.default_rng(len(out) + _).uniform([-0.4, -0.27], [0.4, 0.27])
    return out
