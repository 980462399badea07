"""Imagination: prompts, layouts, tidiness, selection, inpainting, matching, the LeafSystem."""

import dataclasses as dc
import math
from collections import Counter

import numpy as np
import pytest

from rearrange_drake.imagination.imagine import (Judged, ProceduralImaginer,
                                                 categorize, goal_extraction_errors, imagine_goal,
                                                 select)
from rearrange_drake.imagination.inpaint import load_backgrounds, remove_objects
from rearrange_drake.imagination.layouts import Slot, _corners, propose_layout
from rearrange_drake.imagination.matching import assign
from rearrange_drake.imagination.prompts import (PromptError, load_database, make_prompts,
                                                 negative_prompt)
from rearrange_drake.imagination.tidiness import tidiness
from rearrange_drake.geometry import obbs_overlap
from rearrange_drake.models import load_catalogue
from rearrange_drake.perception.observe import observe, scene_reader
from rearrange_drake.perception.segmenters import GeometricSegmenter
from rearrange_drake import rendering
from rearrange_drake.rendering import LayoutRenderer
from rearrange_drake.scenario import CameraSpec, ImaginationSpec
from rearrange_drake.scene import CandidateRecord


@pytest.mark.parametrize("n,text", [(1, "one fork"), (2, "two forks"), (12, "twelve forks"),
                                    (25, "25 forks")])
def test_prompts_for_counts_of_a_class(n, text):
    prompts = make_prompts(["fork"] * n)
    assert len(prompts) >= 4 and all(text in p.lower() for p in prompts)


def test_prompts_mix_classes_and_irregular_plurals():
    p = make_prompts(["knife", "mouse", "mouse", "scissors", "cell phone", "cell phone"])[0]
    assert "one knife, two mice, one pair of scissors and two cell phones" in p.lower()
    assert "overlap" in negative_prompt()


def test_prompt_database_errors(tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("templates: ['no gap here']\nadjectives: []\nstyle: x\nnegative: y\n"
                   "number_words: [zero]\n")
    with pytest.raises(PromptError, match=r"templates\[0\]: needs an \{objects\} gap"):
        load_database(str(bad))
    with pytest.raises(PromptError, match="cannot read"):
        load_database(str(tmp_path / "missing.yaml"))


def test_layouts_are_tidy_seeded_and_fit():
    labels = ["fork", "knife", "spoon", "fork", "apple", "banana", "mouse"]
    a = propose_layout(labels, np.random.default_rng(4))
    b = propose_layout(labels, np.random.default_rng(4))
    assert a == b and Counter(s.label for s in a) == Counter(labels)
    corners = [_corners(s) for s in a]
    assert not any(obbs_overlap(corners[i], corners[j]) for i in range(len(a)) for j in range(i))
    assert np.all(np.abs(np.concatenate(corners)) <= [0.5, 0.35])
    forks = [s.yaw for s in a if s.label == "fork"]
    assert abs(math.remainder(forks[0] - forks[1], 2 * math.pi)) < 1e-9  # parallel, same way


def test_tidy_layout_scores_higher_than_a_scattered_table():
    rng = np.random.default_rng(1)
    labels = ["fork", "knife", "spoon", "apple", "orange", "cell phone"]
    tidy = propose_layout(labels, rng)
    scattered = [Slot("fork", (-0.3, 0.1), 0.7), Slot("knife", (0.2, -0.2), 2.1),
                 Slot("spoon", (0.0, 0.2), 4.0), Slot("apple", (-0.1, -0.25), 0.0),
                 Slot("orange", (0.35, 0.15), 0.0), Slot("cell phone", (0.1, 0.0), 1.0)]
    score = lambda slots: tidiness([(s.label, s.xy, s.yaw) for s in slots])
    assert score(tidy) > score(scattered) + 0.15


def test_categorize():
    assert categorize(["fork", "knife"], ["knife", "fork"], 3) == ("exact", 0)
    assert categorize(["fork", "knife"], ["knife", "fork", "fork"], 3) == ("approx", 1)
    assert categorize(["fork", "knife"], ["knife", "fork", "cup", "cup"], 1) == ("invalid", 0)
    assert categorize(["fork", "knife"], ["knife"], 3) == ("invalid", 0)


def _judged(index, category, extra, tidy, reachable=True):
    return Judged(None, CandidateRecord(index, category, extra, (), tidy, reachable), None, [])


def test_selection_prefers_exact_then_fewest_extras_then_tidiness():
    judged = [_judged(0, "approx", 1, 0.99), _judged(1, "exact", 0, 0.6),
              _judged(2, "exact", 0, 0.8), _judged(3, "invalid", 0, 0.0)]
    assert select(judged).record.index == 2
    judged = [_judged(0, "approx", 2, 0.99), _judged(1, "approx", 1, 0.5),
              _judged(2, "invalid", 0, 0.0)]
    assert select(judged).record.index == 1
    # An exact scene out of reach loses to a reachable approximate one.
    judged = [_judged(0, "exact", 0, 0.9, reachable=False), _judged(1, "approx", 1, 0.5)]
    assert select(judged).record.index == 1
    # None reachable: still a goal (the planner reports what no arm can do, does the rest).
    judged = [_judged(0, "approx", 1, 0.9, reachable=False),
              _judged(1, "exact", 0, 0.5, reachable=False),
              _judged(2, "exact", 0, 0.7, reachable=False)]
    assert select(judged).record.index == 2


def test_selection_prefers_candidates_whose_moves_an_arm_can_do():
    def with_moves(j, labels):
        return dc.replace(j, moves=tuple((label, (0, 0, 0), (0.1, 0, 0)) for label in labels))
    judged = [with_moves(_judged(0, "exact", 0, 0.9), ["cup", "cup", "fork"]),
              with_moves(_judged(1, "exact", 0, 0.8), ["cup", "fork", "fork"]),
              with_moves(_judged(2, "exact", 0, 0.7), ["fork", "fork", "fork"])]
    doable = lambda label, pick, place: label == "fork"
    assert select(judged, doable).record.index == 2  # every move doable, though less tidy
    # None fully doable: the one with the most doable moves, not the tidiest.
    assert select(judged[:2], doable).record.index == 1
    assert select(judged[:2]).record.index == 0  # without the test, the tidiest


def test_selection_prefers_layouts_that_leave_the_gripper_room_to_set_down():
    from rearrange_drake.planning.planner import palm_blocked, palm_fits
    # A random table's goal: the fork set down 9 cm from a cup, across the jaws' closing axis:
    # the palm (12.5 cm along that axis) came down on the cup and dropped the fork 2 cm.
    cup, fork = (0.3009, 0.1763, 0.0125), (0.2114, 0.1241, 4.7096)
    tight = (("cup", cup, cup), ("fork", (-0.27, 0.22, 2.72), fork))
    roomy = (("cup", cup, cup), ("fork", (-0.27, 0.22, 2.72), (0.05, 0.12, 4.7096)))
    assert not palm_fits(tight) and palm_fits(roomy)
    knife = (0.2114, 0.16, 4.7096)
    assert not palm_blocked("fork", fork, [("knife", knife)])  # flat: the palm passes over it
    # ... but lying across the fork's grasp point, the fingers would come down on it.
    assert not palm_fits((("fork", fork, fork), ("knife", fork, knife)))
    judged = [dc.replace(_judged(0, "exact", 0, 0.9), moves=tight),
              dc.replace(_judged(1, "exact", 0, 0.8), moves=roomy)]
    doable = lambda label, pick, place: True
    assert select(judged, doable, palm_fits).record.index == 1  # though less tidy
    assert select(judged[:1], doable, palm_fits).record.index == 0  # none fits: still a goal
    assert select(judged, doable).record.index == 0


def test_selection_with_no_match_ends():
    assert select([_judged(k, "invalid", 0, 0.0) for k in range(1000)]) is None
    assert select([]) is None


def test_matching_duplicates_is_optimal():
    observed = [("fork", (0.0, 0.0), 0.0), ("fork", (0.3, 0.0), 0.0), ("knife", (0.1, 0.1), 0.0)]
    slots = [("knife", (0.1, 0.2), 0.0), ("fork", (0.32, 0.05), 0.0), ("fork", (0.02, 0.05), 0.0)]
    # Greedy by first instance would send fork 0 to slot 1 (0.32 m); optimal is the parallel one.
    assert assign(observed, slots) == [2, 1, 0]
    # A class with no slot stays unassigned.
    assert assign([("cup", (0, 0), 0.0)], slots) == [-1]


def _render(labels_xy_yaw):
    slots = [Slot(l, xy, math.radians(y)) for l, xy, y in labels_xy_yaw]
    renderer = LayoutRenderer(Counter(s.label for s in slots))
    return renderer, slots, renderer.render(slots)


def test_a_kept_renderer_draws_what_a_new_one_draws(monkeypatch):
    """rendering.layout_renderer keeps one renderer a camera, grown to the most of each class
    asked for: the same one while it holds enough, a larger one when it does not, and every
    layout drawn by it to the same pixels as by a renderer built for that layout alone."""
    monkeypatch.setattr(rendering, "_kept_renderers", type(rendering._kept_renderers)())
    small = [Slot("fork", (-0.05, -0.18), 1.5), Slot("cup", (0.2, 0.1), 0.0)]
    large = small + [Slot("fork", (0.1, 0.15), 0.3), Slot("apple", (-0.2, 0.1), 0.0)]
    kept = rendering.layout_renderer(Counter(s.label for s in large))
    assert rendering.layout_renderer(Counter(s.label for s in small)) is kept
    for slots in (small, large):
        alone = LayoutRenderer(Counter(s.label for s in slots)).render(slots, labels=False)
        drawn = kept.render(slots, labels=False)
        assert np.array_equal(alone[0], drawn[0])
        assert np.array_equal(alone[1], drawn[1], equal_nan=True)
    grown = rendering.layout_renderer(Counter({"fork": 3, "book": 1}))
    assert grown is not kept
    assert {label: len(names) for label, names in grown.instances.items()} == {
        "fork": 3, "cup": 1, "apple": 1, "book": 1}
    small_camera = CameraSpec(width=320, height=240)
    other = rendering.layout_renderer(Counter({"fork": 1}), small_camera)
    assert other is not grown and other.camera.width == 320
    assert rendering.layout_renderer(Counter({"fork": 1})) is grown
    monkeypatch.setattr(rendering, "KEPT_RENDERERS", 1)
    rendering.layout_renderer(Counter({"fork": 1}), CameraSpec(width=160, height=120))
    assert rendering.layout_renderer(Counter({"fork": 1})) is not grown  # no longer kept


def test_inpainting_leaves_no_trace_of_a_removed_object():
    renderer, slots, (rgb, depth, labels) = _render([("apple", (0.0, 0.0), 0.0),
                                                     ("book", (0.25, 0.1), 30.0)])
    obs = observe(rgb, depth, renderer.camera, GeometricSegmenter())
    book = next(o for o in obs.objects if o.label == "book")
    background = load_backgrounds()[0]
    cleaned = remove_objects(rgb, [book.mask], background)
    region = book.mask
    diff = np.abs(cleaned[region].astype(int) - background[region].astype(int))
    assert diff.mean() < 3.0  # table colour where the book was
    red = (cleaned[region][:, 0] > 120) & (cleaned[region][:, 1] < 60)
    assert red.mean() < 0.01  # none of the book's red cover left
    apple = next(o for o in obs.objects if o.label == "apple")
    assert np.array_equal(cleaned[apple.mask], rgb[apple.mask])  # the kept object untouched
    plain = remove_objects(rgb, [book.mask])  # cv2.inpaint alone, no background image
    assert np.abs(plain[region].astype(int) - background[region].astype(int)).mean() < 12.0


def _observation(labels_xy_yaw):
    renderer, slots, (rgb, depth, _) = _render(labels_xy_yaw)
    return observe(rgb, depth, renderer.camera, GeometricSegmenter()), renderer


def test_imagine_goal_end_to_end_on_a_rendered_table():
    obs, _ = _observation([("fork", (-0.2, -0.1), 40.0), ("fork", (0.1, 0.15), 200.0),
                           ("knife", (0.2, -0.15), 100.0), ("apple", (-0.25, 0.15), 0.0)])
    assert sorted(obs.labels()) == ["apple", "fork", "fork", "knife"]
    spec = ImaginationSpec(candidates=6, extra_object_rate=0.3)
    imaginer = ProceduralImaginer(spec, LayoutRenderer)
    goal = imagine_goal(obs, imaginer, scene_reader(GeometricSegmenter()), spec,
                        np.random.default_rng(0))
    assert goal.valid and goal.reason == ""
    assert sorted(s.label for s in goal.slots) == sorted(obs.labels())
    assert sorted(goal.assignment) == list(range(4))  # every object has its own slot
    for o, j in zip(obs.objects, goal.assignment):
        assert goal.slots[j].label == o.label
    assert goal.image is not None and goal.image.shape == (480, 640, 3)
    assert "two forks" in goal.prompt.lower()
    assert len(goal.candidates) == 6 and goal.candidates[goal.chosen].category != "invalid"
    # The goals read back from a rendered candidate sit where the layout put them.
    periods = {k: c.symmetry_period() for k, c in load_catalogue().items()}
    exact = ProceduralImaginer(ImaginationSpec(candidates=1), LayoutRenderer)
    cand = exact.imagine(obs.labels(), ["p"], np.random.default_rng(3))[0]
    cand_obs = observe(cand.rgb, cand.depth, obs.camera, GeometricSegmenter())
    errors = goal_extraction_errors(cand, cand_obs, periods)
    assert len(errors) == 4
    assert max(e[0] for e in errors) < 0.003 and max(e[1] for e in errors) < math.radians(2)


def test_no_valid_goal_is_a_clear_result():
    obs, _ = _observation([("fork", (-0.2, -0.1), 40.0), ("apple", (0.2, 0.1), 0.0)])
    spec = ImaginationSpec(candidates=3)
    goal = imagine_goal(obs, ProceduralImaginer(spec, LayoutRenderer),
                        scene_reader(GeometricSegmenter()), spec,
                        np.random.default_rng(0), reach=lambda a, b: False)
    assert not goal.valid and "within the arms' reach" in goal.reason


def test_imagination_system_imagines_once_then_rematches():
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator
    from rearrange_drake.systems.imagination import ImaginationSystem
    obs, _ = _observation([("knife", (-0.2, -0.1), 40.0), ("spoon", (0.15, 0.1), 120.0)])
    spec = ImaginationSpec(candidates=3)
    system = ImaginationSystem(ProceduralImaginer(spec, LayoutRenderer),
                               scene_reader(GeometricSegmenter()), spec, seed=5)
    context = system.CreateDefaultContext()
    port = system.GetInputPort("observation").FixValue(context, AbstractValue.Make(
        dc.replace(obs, capture_id=1)))
    assert not system.HasDirectFeedthrough(0, 0)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.02)
    goal = system.GetOutputPort("goal").Eval(context)
    assert goal.valid and goal.capture_id == 1
    # A later observation with the objects moved: same slots, new assignment.
    moved = dc.replace(obs, capture_id=2, objects=tuple(reversed(obs.objects)))
    port.GetMutableData().set_value(moved)
    simulator.AdvanceTo(0.05)
    again = system.GetOutputPort("goal").Eval(context)
    assert again.slots == goal.slots and again.capture_id == 2
    assert [again.slots[j].label for j in again.assignment] == [o.label for o in moved.objects]


def test_bench_imagination_small(tmp_path):
    import json
    import subprocess
    import sys
    path = tmp_path / "i.json"
    result = subprocess.run([sys.executable, "-m", "rearrange_drake", "bench", "imagination",
                             "--tables", "2", "--candidates", "4", "--dense-tables", "1",
                             "--tidy-tables", "1", "--json", str(path)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    m = json.loads(path.read_text())["metrics"]
    assert m["exact_share"] + m["approx_share"] + m["invalid_share"] == pytest.approx(1.0)
    for key in ("valid_goal_share", "tidiness_initial_mean", "tidiness_chosen_mean",
                "seconds_per_10_candidates_median", "goal_error_mm_median",
                "goal_error_deg_median", "valid_goal_share_dense",
                "moves_per_object_tidy_tables", "extra_moves_one_displaced_mean"):
        assert key in m
    targets = json.loads(path.read_text())["targets"]
    # Issue 17's targets, and the valid_goal_share one a regression once slipped past
    assert targets["valid_goal_share"]["value"] == 0.99
    assert targets["moves_per_object_tidy_tables"]["value"] == 0.05
    assert targets["extra_moves_one_displaced_mean"]["value"] == 0.5
