"""Imagination's work saved (issue 19): each shortcut answers as the full work did."""

import math
from collections import Counter

import numpy as np

from rearrange_drake.geometry import obb_corners, obbs_overlap
from rearrange_drake.imagination.footprints import far_apart, footprint, radius
from rearrange_drake.imagination.imagine import (Judged, ProceduralImaginer, _reading_once,
                                                 _in_preference_order, select)
from rearrange_drake.imagination.layouts import (Slot, _all_fit, _fits, _local_corners,
                                                 _overlapping, _placed_corners, TABLE_REGION)
from rearrange_drake.models import load_catalogue
from rearrange_drake.rendering import LayoutRenderer
from rearrange_drake.scenario import ImaginationSpec
from rearrange_drake.scene import CandidateRecord


def _every_move_counted(judged, doable, fits):
    """select as it was: every move of every candidate tested, in preference order."""
    best, best_score = None, (-1, False)
    for j in _in_preference_order(judged):
        count = sum(bool(doable(*move)) for move in j.moves)
        score = (count, count == len(j.moves) and bool(fits(j.moves)))
        if score[1]:
            return j
        if score > best_score:
            best, best_score = j, score
    return best


def test_selection_tests_only_the_moves_that_decide():
    rng = np.random.default_rng(7)
    saved = 0
    for trial in range(300):
        judged = []
        for k in range(int(rng.integers(1, 7))):
            moves = tuple((str(rng.choice(["fork", "cup"])), (float(k), float(m), 0.0),
                           (float(rng.random()), 0.0, 0.0))
                          for m in range(int(rng.integers(0, 5))))
            record = CandidateRecord(k, str(rng.choice(["exact", "approx"])),
                                     int(rng.integers(1, 3)), (), float(rng.random()),
                                     bool(rng.random() < 0.8))
            judged.append(Judged(None, record, None, [], moves))
        undoable = {m for j in judged for m in j.moves if rng.random() < 0.3}
        unfitting = {j.moves for j in judged if rng.random() < 0.4}
        calls = []

        def doable(label, pick, place):
            calls.append((label, pick, place))
            return (label, pick, place) not in undoable
        fits = lambda moves: moves not in unfitting
        chosen = select(judged, doable, fits)
        ours = len(calls)
        assert chosen is _every_move_counted(judged, doable, fits), trial
        assert ours <= len(calls) - ours  # never more calls than counting every move
        saved += len(calls) - 2 * ours
    assert saved > 0


def test_selection_without_a_winner_counts_the_first_of_the_most_doable():
    def judged(index, moves):
        return Judged(None, CandidateRecord(index, "exact", 0, (), 1.0 - 0.1 * index, True),
                      None, [], tuple(("fork", (index, m, 0.0), (0.1, 0.0, 0.0))
                                      for m in range(moves)))
    calls = []
    doable = lambda label, pick, place: calls.append(pick) or True
    # None fits: the first has all its 3 moves doable; the second, as many moves, cannot do
    # better and is not tested; the third, with 4, is.
    chosen = select([judged(0, 3), judged(1, 3), judged(2, 4)], doable, lambda moves: False)
    assert chosen.record.index == 2
    assert sorted(calls) == sorted([(0, m, 0.0) for m in range(3)] +
                                   [(2, m, 0.0) for m in range(4)])


class _CountingRenderer:
    """A renderer whose pictures depend on the layout alone, counting its renders."""
    renders = 0

    def __init__(self, counts):
        self.counts = counts

    def render(self, slots, depth=True, labels=True):
        _CountingRenderer.renders += 1
        value = sum(int(1000 * (s.xy[0] + 2 * s.xy[1] + 3 * s.yaw)) for s in slots)
        rgb = np.full((4, 6, 3), value % 256, np.uint8)
        return rgb, np.full((4, 6), 0.5 + value, np.float32), None


def test_a_layout_drawn_again_is_the_same_picture():
    imaginer = ProceduralImaginer(ImaginationSpec(candidates=2), _CountingRenderer)
    key = imaginer._renderer_key(Counter(["fork"]))
    layout = [Slot("fork", (0.1, 0.0), 0.0)]
    _CountingRenderer.renders = 0
    first, again = imaginer._picture(key, layout), imaginer._picture(key, list(layout))
    other = imaginer._picture(key, [Slot("fork", (0.1, 0.0), 1.0)])
    assert _CountingRenderer.renders == 2  # the repeated layout not rendered again
    assert all(np.array_equal(a, b) and a is not b for a, b in zip(first, again))
    assert not np.array_equal(first[1], other[1])
    # A new table draws anew.
    imaginer.imagine(["fork"], ["p"], np.random.default_rng(0))
    assert _CountingRenderer.renders > 2
    # Perception reads a frame once: an equal frame gets the first reading.
    reads = []
    read = _reading_once(lambda rgb, depth, camera: reads.append(1) or object())
    camera = object()
    seen = read(*first, camera)
    assert read(*again, camera) is seen and len(reads) == 1
    assert read(*other, camera) is not seen and len(reads) == 2
    assert read(first[0], None, camera) is not seen and len(reads) == 3  # no depth: not equal
    assert read(first[0], None, camera) is not seen and len(reads) == 3


def test_a_render_without_labels_draws_the_same_colour_and_depth():
    slots = [Slot("fork", (-0.1, 0.05), 0.4), Slot("apple", (0.2, -0.1), 0.0)]
    renderer = LayoutRenderer(Counter(s.label for s in slots))
    rgb, depth, labels = renderer.render(slots)
    for flags in ((True, False), (False, False), (True, True)):
        out = LayoutRenderer(Counter(s.label for s in slots)).render(
            slots, depth=flags[0], labels=flags[1])
        assert np.array_equal(out[0], rgb)
        assert (out[1] is None) != flags[0] and (out[2] is None) != flags[1]
        assert out[1] is None or np.array_equal(out[1], depth)
        assert out[2] is None or np.array_equal(out[2], labels)
    assert renderer.render([], depth=False, labels=False)[0].shape == rgb.shape


def test_footprints_are_the_catalogues():
    for label, cls in load_catalogue().items():
        assert footprint(label) == cls.footprint()
        assert radius(label) == 0.5 * math.hypot(*cls.footprint())


def test_far_apart_footprints_never_overlap():
    rng = np.random.default_rng(3)
    labels = list(load_catalogue())
    skipped = 0
    for _ in range(4000):
        a, b = rng.choice(labels, 2)
        xy_a, xy_b = rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)
        yaw_a, yaw_b = rng.uniform(0, 2 * math.pi, 2)
        gap = float(rng.choice([0.0, 0.005, 0.01, 0.02]))
        if far_apart(xy_a, radius(a), xy_b, radius(b), gap):
            skipped += 1
            assert not obbs_overlap(obb_corners(xy_a, footprint(a), yaw_a),
                                    obb_corners(xy_b, footprint(b), yaw_b), gap)
    assert skipped > 1000
    # The circles' own bound is not enough: squares corner to corner, the circles a
    # millimetre more than the gap apart, are within the gap along both edge normals.
    half, gap = 0.02, 0.01
    r = half * math.sqrt(2)
    d = (2 * r + gap + 0.001) / math.sqrt(2)
    square = lambda xy: obb_corners(xy, (2 * half, 2 * half), 0.0)
    assert obbs_overlap(square((0.0, 0.0)), square((d, d)), gap)
    assert not far_apart((0.0, 0.0), r, (d, d), r, gap)


def test_proposals_test_footprints_as_slots_do():
    rng = np.random.default_rng(5)
    labels = list(load_catalogue())
    for _ in range(200):
        relative = [(str(rng.choice(labels)), (float(rng.normal(0, 0.1)), 0.0),
                     float(rng.uniform(-7, 7))) for _ in range(int(rng.integers(1, 6)))]
        anchor = rng.uniform(-0.5, 0.5, 2)
        slots = [Slot(l, (float(anchor[0] + o[0]), float(anchor[1] + o[1])),
                      float(yaw % (2 * math.pi))) for l, o, yaw in relative]
        corners = _placed_corners(_local_corners(relative), slots)
        for s, c in zip(slots, corners):  # to the bit
            assert np.array_equal(c, obb_corners(s.xy, footprint(s.label), s.yaw))
        region = (-0.3, 0.45, -0.3, 0.2)
        assert _all_fit(corners, region) == all(_fits(s, region) for s in slots)
        assert _all_fit(corners, TABLE_REGION) == all(_fits(s, TABLE_REGION) for s in slots)
        every_pair = any(obbs_overlap(obb_corners(a.xy, footprint(a.label), a.yaw),
                                      obb_corners(b.xy, footprint(b.label), b.yaw), 0.005)
                         for k, a in enumerate(slots) for b in slots[:k])
        assert _overlapping(slots, 0.005, list(corners)) == every_pair == _overlapping(slots)
    assert _all_fit(np.zeros((0, 4, 2)), TABLE_REGION)
