"""The imagination module (paper Sect. III-E): prompts -> candidate scenes -> selection ->
inpainting -> goal poses matched to the objects on the table.

Imaginers return `Candidate`s: an RGB image (and, when rendered, its registered depth), plus
the layout it was drawn from when that is known (for measuring goal extraction). Selection reads
every candidate with perception (handed in as `read`: perception.observe.scene_reader), exact
matches first, then approximate ones with the fewest extra objects (bounded by max_extra), and
among the valid ones picks the tidiest in which one arm reaches both where each object stands
and its goal. The procedural imaginer's renderer is handed in too (rendering.LayoutRenderer).
"""

import dataclasses as dc
import math
from collections import Counter

import numpy as np

from rearrange_drake.geometry import yaw_error
from rearrange_drake.imagination.candidate import Candidate
from rearrange_drake.imagination.diffusion import DiffusionImaginer
from rearrange_drake.imagination.effort import repairs, utility
from rearrange_drake.imagination.inpaint import load_backgrounds, remove_objects
from rearrange_drake.imagination.layouts import Slot, dense_layout, propose_layout
from rearrange_drake.imagination.matching import assign
from rearrange_drake.imagination.prompts import load_database, make_prompts
from rearrange_drake.imagination.tidiness import tidiness, tidiness_terms
from rearrange_drake.scene import (CandidateRecord, CameraModel, GoalScene, GoalSlot,
                                   SceneObservation)


class ProceduralImaginer:
    """Tidy layouts (imagination.layouts) rendered with the scene's camera.

    make_renderer(counts: Counter of labels) -> a renderer whose render(slots, depth=True,
    labels=True) gives (rgb, depth, labels) of a layout of at most that many objects of each
    class, None for an image not asked for (rendering.LayoutRenderer with the scene's
    camera)."""

    def __init__(self, spec, make_renderer):
        self.spec = spec
        self._make_renderer = make_renderer
        self._renderers: dict = {}  # a cache: the latest table's renderer
        # The latest table's renders, by (renderer key, layout): a layout drawn again (the
        # empty one of every candidate no layout fits, a dense layout the raster repeats) is
        # the same picture, copied instead of rendered anew (test_imagination_work:
        # test_a_layout_drawn_again_is_the_same_picture).
        self._rendered: dict = {}
        self.last_candidates: list[Candidate] = []  # the latest table's, for reports
        # (label, where it stands) of each object the latest imagine_dense found no room for
        self.last_failures: list = []

    def _renderer(self, counts: Counter):
        return self._renderers[self._renderer_key(counts)]

    def _renderer_key(self, counts: Counter) -> tuple:
        # One spare of every class, for scenes drawn with an extra object.
        key = tuple(sorted((k, v + 1) for k, v in counts.items()))
        if key not in self._renderers:
            self._renderers = {key: self._make_renderer(Counter(dict(key)))}
            self._rendered = {}
        return key

    def _picture(self, key: tuple, layout) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, depth) of a layout by the renderer of `key`, rendered once per table."""
        seen = (key, tuple((s.label, s.xy, s.yaw) for s in layout))
        if seen not in self._rendered:
            self._rendered[seen] = self._renderers[key].render(layout, labels=False)[:2]
        rgb, depth = self._rendered[seen]
        return rgb.copy(), depth.copy()  # each candidate its own, as when rendered

    def imagine(self, labels, prompts, rng, accept=None, anchors=None,
                group_anchors=None) -> list[Candidate]:
        key = self._renderer_key(Counter(labels))
        self._rendered = {}  # a new table
        out = []
        for k in range(self.spec.candidates):
            drawn, _ = self._drawn(labels, [None] * len(labels), rng)
            layout = propose_layout(drawn, rng, accept=accept, anchors=anchors,
                                    group_anchors=group_anchors) or []
            rgb, depth = self._picture(key, layout)
            out.append(Candidate(rgb, depth, prompts[k % len(prompts)], layout))
        self.last_candidates = out
        return out

    def imagine_dense(self, labels, origins, reach, prompts, rng) -> list[Candidate]:
        """Candidates laid out as imagination.layouts.dense_layout does (blocks per category
        within reach of the objects they are for), for tables imagine() found no doable
        layout for; drawn with extra and missing objects at the same rates. origins: where
        each object stands (None: no arm reaches it there); they add to last_candidates."""
        key = self._renderer_key(Counter(labels))
        out, self.last_failures = [], []
        for k in range(self.spec.candidates):
            drawn, where = self._drawn(labels, origins, rng)
            failures: list = []
            layout = dense_layout(drawn, where, rng, reach=reach, failures=failures) or []
            self.last_failures += [f for f in failures if f not in self.last_failures]
            rgb, depth = self._picture(key, layout)
            out.append(Candidate(rgb, depth, prompts[k % len(prompts)], layout))
        self.last_candidates = self.last_candidates + out
        return out

    def render(self, slots) -> np.ndarray:
        """The RGB image of a layout (GoalSlots or Slots) on the table."""
        layout = [Slot(s.label, tuple(s.xy), s.yaw) for s in slots]
        return self._renderer(Counter(s.label for s in layout)).render(layout, depth=False,
                                                                       labels=False)[0]

    def _drawn(self, labels, origins, rng) -> tuple[list, list]:
        """The objects one candidate is drawn with: all of them, or (at the spec's rates)
        one more of a class seen (standing nowhere) or one fewer, as a generative model
        sometimes draws them (paper Table 1's categories)."""
        drawn, where = list(labels), list(origins)
        roll = rng.random()
        if roll < self.spec.extra_object_rate:
            drawn.append(drawn[rng.integers(len(drawn))])
            where.append(None)
        elif roll < self.spec.extra_object_rate + self.spec.missing_object_rate and \
                len(drawn) > 1:
            k = int(rng.integers(len(drawn)))
            drawn.pop(k)
            where.pop(k)
        return drawn, where


def make_imaginer(spec, camera_spec, make_renderer):
    """The imaginer a scenario's `imagination` section asks for; make_renderer: see
    ProceduralImaginer (the diffusion backend draws, and only needs the camera's image size)."""
    if spec.backend == "procedural":
        return ProceduralImaginer(spec, make_renderer)
    if spec.backend == "diffusion":  # it imports torch and diffusers when it is made
        return DiffusionImaginer(spec, camera_spec)
    raise ValueError(f"unknown imagination backend {spec.backend!r}")


def categorize(observed_labels, seen_labels, max_extra: int) -> tuple[str, int]:
    """Paper Table 1's categories: exact (same classes and counts), approx (all of them plus
    1..max_extra extra objects), invalid (anything missing, or too many extras)."""
    need, seen = Counter(observed_labels), Counter(seen_labels)
    if seen == need:
        return "exact", 0
    if all(seen[c] >= n for c, n in need.items()):
        extra = sum(seen.values()) - sum(need.values())
        if 1 <= extra <= max_extra:
            return "approx", extra
    return "invalid", 0


@dc.dataclass
class Judged:
    candidate: Candidate
    record: CandidateRecord
    observation: SceneObservation | None
    keep: list[int]  # indices (in the candidate's observation) of the objects that are goals
    moves: tuple = ()  # (label, (x, y, yaw) now, (x, y, yaw) in the candidate) per object


def judge(index: int, candidate: Candidate, observed, camera: CameraModel, read,
          reach, max_extra: int) -> Judged:
    """read(rgb, depth, camera) -> SceneObservation, or None when it sees no table (a
    generated image has no depth: perception reads it as a flat table)."""
    labels = [o.label for o in observed]
    obs = read(candidate.rgb, candidate.depth, camera)
    if obs is None:
        record = CandidateRecord(index, "invalid", 0, (), 0.0, False)
        return Judged(candidate, record, None, [])
    category, extra = categorize(labels, obs.labels(), max_extra)
    keep, chosen = [], []
    if category != "invalid":
        # Which of the candidate's objects are goals: the assignment that moves the observed
        # objects least; the rest are extras to paint out.
        slots = [(o.label, o.xy, o.yaw) for o in obs.objects]
        chosen = assign([(o.label, o.xy, o.yaw) for o in observed], slots, _carriable(reach))
        keep = sorted(j for j in chosen if j >= 0)
    goal_items = [(obs.objects[j].label, obs.objects[j].xy, obs.objects[j].yaw) for j in keep]
    # Doable: one arm reaches both where each object stands and where it would go (an object
    # no arm reaches where it stands is left out: no goal helps it, the planner reports it).
    reachable = bool(keep) and all(reach(o.xy, obs.objects[j].xy)
                                   for o, j in zip(observed, chosen)
                                   if j >= 0 and reach(o.xy, o.xy))
    record = CandidateRecord(index, category, extra, tuple(obs.labels()),
                             tidiness(goal_items) if goal_items else 0.0, reachable)
    moves = tuple((o.label, (*o.xy, o.yaw), (*obs.objects[j].xy, obs.objects[j].yaw))
                  for o, j in zip(observed, chosen) if j >= 0)
    return Judged(candidate, record, obs, keep, moves)


def select(judged: list[Judged], doable=None, fits=None) -> Judged | None:
    """Exact first, then approx by fewest extras (a bounded loop over 1..max_extra); among a
    tier, reachable candidates before unreachable ones, then the best by utility (tidiness
    less the effort of reaching it, imagination.effort); unreachable ones
    only when no candidate is reachable.

    doable(label, pick, place) -> bool, when given, is the exact (and slower) test that an arm
    can carry the object there; fits(moves) -> bool that the layout leaves the gripper room to
    set each object down (moves: (label, pick, place) per object). The candidates are tried
    in the order above and the first whose every move is doable and that fits wins; failing
    that, the first whose every move is doable; if none is, the one with the most doable moves
    (the first of those in the order above)."""
    if doable is None and fits is None:
        return _preferred(judged)
    doable = doable or (lambda label, pick, place: True)
    fits = fits or (lambda moves: True)
    order = _in_preference_order(judged)
    # doable is IK along a whole move (a tenth of a second or more each), fits is geometry:
    # doable runs only where its answer can still change the choice. A candidate that does
    # not fit, or has a move no arm can do, cannot win, so its other moves wait; they are
    # counted only when no candidate wins, and then only for a candidate with more moves
    # than the best count so far (a tie goes to the earlier one). The same candidate as
    # counting every move (test_imagination_work:
    # test_selection_tests_only_the_moves_that_decide).
    tested = [0] * len(order)  # per candidate: its moves tested so far (in order)
    counts = [0] * len(order)  # and how many of those were doable
    for k, j in enumerate(order):  # bounded by the candidates
        if not fits(j.moves):
            continue
        for move in j.moves:
            tested[k] += 1
            if not doable(*move):
                break
            counts[k] += 1
        else:
            return j
    best, best_count = None, -1
    for k, j in enumerate(order):
        if len(j.moves) <= best_count:
            continue  # cannot count more than the best so far
        counts[k] += sum(bool(doable(*move)) for move in j.moves[tested[k]:])
        if counts[k] > best_count:
            best, best_count = j, counts[k]
    return best


def _in_preference_order(judged: list[Judged]) -> list[Judged]:
    out, rest = [], list(judged)
    while rest:  # one candidate out per step
        best = _preferred(rest)
        if best is None:
            break
        out.append(best)
        rest = [j for j in rest if j is not best]
    return out


def _preferred(judged: list[Judged]) -> Judged | None:
    """The tidiest reachable candidate of the first tier that has one; when no candidate is
    reachable (some object's goal lies beyond the arm that reaches the object), the tidiest of
    the first tier: the planner reports what no arm can do and does the rest, where no goal
    at all left the whole table as it was."""
    tiers = [[j for j in judged if j.record.category == "exact"]]
    extras = sorted({j.record.extra for j in judged if j.record.category == "approx"})
    tiers += [[j for j in judged if j.record.category == "approx" and j.record.extra == e]
              for e in extras]
    for tier in tiers:
        reachable = [j for j in tier if j.record.reachable]
        if reachable:
            return max(reachable, key=_utility)
    for tier in tiers:
        if tier:
            return max(tier, key=_utility)
    return None


def _utility(j: Judged) -> float:
    """A candidate's tidiness less the effort of reaching it (imagination.effort)."""
    return utility(j.record.tidiness, j.moves, len(j.moves))


def _reading_once(read):
    """read, but a candidate whose images equal an earlier candidate's (the empty table of
    every candidate no layout fits) gets that one's observation: perception is a function of
    the frame (test_imagination_work: test_a_layout_drawn_again_is_the_same_picture)."""
    frames: list = []  # (sample of the images, rgb, depth, camera, observation) per frame

    def read_once(rgb, depth, camera):
        # A sparse sample of the pixels tells most frames apart without comparing them whole.
        sample = (rgb.shape, rgb[::16, ::16].tobytes(),
                  None if depth is None else (depth.shape, depth[::16, ::16].tobytes()))
        for seen, seen_rgb, seen_depth, seen_camera, obs in frames:
            if seen == sample and seen_camera is camera and np.array_equal(seen_rgb, rgb) and (
                    depth is None if seen_depth is None else
                    depth is not None and np.array_equal(seen_depth, depth)):
                return obs
        obs = read(rgb, depth, camera)
        frames.append((sample, rgb, depth, camera, obs))
        return obs
    return read_once


def _carriable(reach):
    """assign's carriable: one arm reaches both ends, or none reaches where the object
    stands (no goal helps it, so none is preferred)."""
    return lambda pick, place: not reach(pick, pick) or reach(pick, place)


def imagine_goal(observation: SceneObservation, imaginer, read, spec, rng,
                 reach=lambda pick_xy, place_xy: True, doable=None, fits=None) -> GoalScene:
    """The whole module for one observation: a GoalScene, valid or saying why not.
    read(rgb, depth, camera): perception for the candidates (see judge);
    reach(pick_xy, place_xy): whether one arm reaches both points (a quick band test);
    doable(label, pick, place): whether an arm can carry the object so; fits(moves): whether
    the gripper can set every object down (see select)."""
    db = load_database(spec.prompts or None)
    labels = observation.labels()
    if not labels:
        return GoalScene((), (), observation.capture_id, "", db.negative, (), -1, 0.0, None,
                         "nothing on the table to tidy")
    prompts = make_prompts(labels, db)
    anchors = [tuple(np.mean([o.xy for o in observation.objects], axis=0))]
    # A slot is worth proposing where one arm reaches it and an object of its class (any
    # reachable slot for a class no arm reaches where it stands).
    picks: dict[str, list] = {}
    for o in observation.objects:
        if reach(o.xy, o.xy):
            picks.setdefault(o.label, []).append(o.xy)
    accept = lambda slot: any(reach(xy, slot.xy) for xy in picks.get(slot.label, [slot.xy]))
    group_anchors = {label: tuple(np.mean(xy, axis=0)) for label, xy in picks.items()}
    candidates = imaginer.imagine(labels, prompts, rng, accept=accept, anchors=anchors,
                                  group_anchors=group_anchors)
    read = _reading_once(read)
    judged = [judge(k, c, observation.objects, observation.camera, read, reach,
                    spec.max_extra) for k, c in enumerate(candidates)]
    dense = getattr(imaginer, "imagine_dense", None)
    if dense is not None and not any(j.record.reachable and j.record.category != "invalid"
                                     for j in judged):
        # No doable layout among the usual ones (a crowded table, or one split between
        # arms): blocks per category within reach (test_layouts).
        origins = [o.xy if reach(o.xy, o.xy) else None for o in observation.objects]
        more = dense(labels, origins, reach, prompts, rng)
        candidates = list(candidates) + more
        judged += [judge(len(judged) + k, c, observation.objects, observation.camera, read,
                         reach, spec.max_extra) for k, c in enumerate(more)]
    records = tuple(j.record for j in judged)
    best = select(judged, doable, fits)
    if best is None:
        if all(c.intended == [] for c in candidates):
            reason = "no tidy layout of these objects fits the table within the arms' reach"
            failures = getattr(imaginer, "last_failures", [])
            if failures:
                reason += ": no room for " + ", ".join(
                    f"the {label}" + (f" at ({xy[0]:.2f}, {xy[1]:.2f}) m" if xy is not None
                                      else "") for label, xy in failures)
        else:
            reason = "no imagined scene holds every observed object"
        return GoalScene((), (-1,) * len(labels), observation.capture_id, prompts[0],
                         db.negative, records, -1, 0.0, None, reason)
    least = min(j.record.tidiness for j in judged if j.record.category != "invalid")
    kept = _least_effort(observation, best, least, reach, doable, fits)
    if kept is not None:
        layout, tidy = kept
        record = CandidateRecord(len(records), "as_found", 0, tuple(labels), tidy, True)
        slots = tuple(GoalSlot(label, xy, yaw) for label, xy, yaw in layout)
        render = getattr(imaginer, "render", None)
        return GoalScene(slots, tuple(range(len(slots))), observation.capture_id,
                         prompts[0], db.negative, records + (record,), record.index, tidy,
                         render(slots) if render is not None else None)
    obs = best.observation
    slots = tuple(GoalSlot(obs.objects[j].label, obs.objects[j].xy, obs.objects[j].yaw)
                  for j in best.keep)
    extras = [o.mask for k, o in enumerate(obs.objects) if k not in best.keep and
              o.mask is not None]
    backgrounds = load_backgrounds(spec.backgrounds or None)
    background = backgrounds[int(rng.integers(len(backgrounds)))] if backgrounds else None
    image = remove_objects(best.candidate.rgb, extras, background)
    assignment = tuple(assign([(o.label, o.xy, o.yaw) for o in observation.objects],
                              [(s.label, s.xy, s.yaw) for s in slots], _carriable(reach)))
    return GoalScene(slots, assignment, observation.capture_id, best.candidate.prompt,
                     db.negative, records, best.record.index, best.record.tidiness, image)


# Tidiness a layout kept as found may fall short of the least tidy valid candidate's by and
# still be kept: imagined layouts of the same objects differ by up to a tenth among
# themselves (in spacing and grouping), and a table laid out as imagination lays one out
# scores anywhere in that range (bench imagination's tidy tables).
REPAIR_SLACK = 0.05
# And it must keep the pattern a person sees at once, as every imagined layout does: headings
# square to the table, each class pointing one way (the chosen candidate's terms, less
# PATTERN_SLACK: a degree or so of perception's yaw error). The softer terms (spacing,
# grouping) vary among imagined layouts themselves (test_effort:
# test_a_messy_table_is_imagined_anew_not_repaired).
PATTERN_TERMS = ("alignment", "orientation")
PATTERN_SLACK = 0.03


def _least_effort(observation, best: Judged, reference: float, reach, doable, fits):
    """The table as found when it is about as tidy as the least tidy valid candidate
    (`reference`, less REPAIR_SLACK) and keeps the chosen one's pattern (PATTERN_TERMS):
    nothing to do; else the table with a few objects re-slotted into its
    pattern (imagination.effort.repairs), when that is as tidy and keeps the pattern, it serves at least as well as the chosen candidate by utility, and every
    re-slotted object is doable and set down with room for the gripper:
    (layout items in observation order, tidiness), else None (test_effort)."""
    objects = observation.objects
    n = len(objects)
    target = _utility(best) if best.moves else -math.inf
    if len(best.moves) < sum(reach(o.xy, o.xy) for o in objects):
        target = -math.inf  # the candidate leaves reachable objects out: not comparable
    items = [(o.label, o.xy, o.yaw) for o in objects]
    as_found = tidiness(items)
    imagined = [(best.observation.objects[j].label, best.observation.objects[j].xy,
                 best.observation.objects[j].yaw) for j in best.keep]
    floor = {t: v - PATTERN_SLACK for t, v in tidiness_terms(imagined).items()
             if t in PATTERN_TERMS}
    keeps_pattern = lambda layout: all(tidiness_terms(layout)[t] >= v for t, v in floor.items())
    if as_found >= reference - REPAIR_SLACK and keeps_pattern(items):
        return items, as_found  # as tidy as imagination makes it: left as it is
    accept = lambda i, xy: reach(objects[i].xy, objects[i].xy) and reach(objects[i].xy, xy)
    chosen = None
    for layout, moved in repairs(items, accept)[1:]:
        tidy = tidiness(layout)
        if tidy < reference - REPAIR_SLACK or not keeps_pattern(layout):
            continue  # not as tidy as imagination makes it: a relayout's work
        moves = [(layout[i][0], (*items[i][1], items[i][2]), (*layout[i][1], layout[i][2]))
                 for i in moved]
        value = utility(tidy, moves, n)
        if value < target or (chosen is not None and value <= chosen[0]):
            continue
        # The IK and gripper checks last: the costly ones, on a repair that would be chosen.
        if doable is not None and not all(doable(*m) for m in moves):
            continue
        standing = [(layout[i][0], (*layout[i][1], layout[i][2])) for i in range(n)
                    if i not in moved]
        if fits is not None and moves and not fits(moves, standing):
            continue
        chosen = (value, layout, tidy)
    if chosen is None:
        return None
    return chosen[1], chosen[2]


def rematch(goal: GoalScene, observation: SceneObservation, reach=None) -> GoalScene:
    """The fixed layout, with the newly observed objects assigned to its slots (reach given:
    each within its arm's reach where it can be, as imagine_goal assigns them)."""
    assignment = tuple(assign([(o.label, o.xy, o.yaw) for o in observation.objects],
                              [(s.label, s.xy, s.yaw) for s in goal.slots],
                              _carriable(reach) if reach is not None else None))
    return dc.replace(goal, assignment=assignment, capture_id=observation.capture_id)


def goal_extraction_errors(candidate: Candidate, observation: SceneObservation,
                           symmetry_periods) -> list[tuple[float, float]]:
    """(position m, yaw rad) errors of the goals read back from a rendered candidate against the
    layout it was drawn from; yaw modulo each class's symmetry."""
    if not candidate.intended or observation is None:
        return []
    intended = [(s.label, s.xy, s.yaw) for s in candidate.intended]
    match = assign([(o.label, o.xy, o.yaw) for o in observation.objects], intended)
    out = []
    for o, j in zip(observation.objects, match):
        if j < 0:
            continue
        s = candidate.intended[j]
        out.append((math.hypot(o.xy[0] - s.xy[0], o.xy[1] - s.xy[1]),
                    yaw_error(o.yaw, s.yaw, symmetry_periods[s.label])))
    return out
