"""Least effort (issue 17): what reaching a layout costs the robot, and layouts that leave a
table as it was found but for the few objects out of its pattern, as a person tidies.

A goal's utility is its tidiness less EFFORT_WEIGHT times its effort per object: an object
moved counts 1, plus its carry over CARRY_SCALE and its turn over TURN_SCALE (turns modulo
the class's symmetry). An already tidy table's own layout (effort 0) then beats an imagined
one no tidier, and a tidy table with one fork astray is best served by moving that fork:
`repairs` proposes the table as found, then the object whose re-slotting into its
neighbours' pattern raises tidiness most (its pattern terms counted twice), repeatedly
(test_effort).
"""

import math

import numpy as np

from rearrange_drake.geometry import obb_corners, obbs_overlap, yaw_error
from rearrange_drake.imagination.footprints import far_apart, footprint, radius
from rearrange_drake.imagination.layouts import TABLE_REGION, Slot, _fits
from rearrange_drake.imagination.tidiness import tidiness, tidiness_terms
from rearrange_drake.models import load_catalogue
from rearrange_drake.scene import Tolerance

# Tidiness a full relayout's effort (about 1.5 an object) must buy: some 0.1. So a table as
# tidy as the imagined scenes stays, and a messy one (tidiness ~0.6 against ~0.95) is tidied.
EFFORT_WEIGHT = 0.07
CARRY_SCALE = 0.3  # m: a carry this long counts as much again as picking the object up
TURN_SCALE = math.pi  # rad: a half turn counts as much again as picking it up
# A repair re-slots at most this share of the table's objects (at least one, at most
# MAX_REPAIRED): a table with more out of place is no pattern to keep, but a relayout's work.
MAX_REPAIRED_SHARE = 0.25
MAX_REPAIRED = 3
REPAIR_SHORTLIST = 3  # objects tried a step: those whose removal raises tidiness most
MIN_GAIN = 0.005  # tidiness a re-slotting must add to count
REPAIR_GAP = 0.01  # m: a re-slotted footprint keeps this far from the others
BESIDE_GAPS = (0.02, 0.035, 0.05)  # m: gaps to a neighbour tried (layouts' spacing range)


def effort(moves, tol: Tolerance = Tolerance()) -> float:
    """moves: (label, (x, y, yaw) now, (x, y, yaw) at the goal) per object; the objects
    beyond `tol` of their goal each count 1 + carry / CARRY_SCALE + turn / TURN_SCALE."""
    catalogue = load_catalogue()
    total = 0.0
    for label, now, goal in moves:
        carry = math.hypot(goal[0] - now[0], goal[1] - now[1])
        turn = yaw_error(now[2], goal[2], catalogue[label].symmetry_period())
        if carry > tol.position or turn > tol.yaw:
            total += 1.0 + carry / CARRY_SCALE + turn / TURN_SCALE
    return total


def utility(tidiness_value: float, moves, n_objects: int) -> float:
    """Tidiness less EFFORT_WEIGHT times the effort of `moves` per object on the table."""
    return tidiness_value - EFFORT_WEIGHT * effort(moves) / max(n_objects, 1)


def repairs(items, accept=None, max_repaired: int | None = None) -> list[tuple[list, tuple]]:
    """Layouts that keep the table as found (items: (label, (x, y), yaw) per object) but for
    up to max_repaired objects (default: MAX_REPAIRED_SHARE of them, at least one, at most
    MAX_REPAIRED), each re-slotted greedily where the others' pattern says it belongs:
    [(layout items, indices moved)], the table as found first.

    accept(index, (x, y)) -> bool may veto a spot for object `index` (reach). Bounded:
    max_repaired steps, each trying REPAIR_SHORTLIST objects at O(objects) spots."""
    layout = [(label, tuple(map(float, xy)), float(yaw)) for label, xy, yaw in items]
    out = [(list(layout), ())]
    moved: tuple = ()
    current = _repair_score(layout) if layout else 3.0
    if max_repaired is None:
        max_repaired = min(MAX_REPAIRED, max(1, int(MAX_REPAIRED_SHARE * len(layout))))
    for _ in range(max_repaired if len(layout) > 1 else 0):
        best = None
        corners = [_corners(item) for item in layout]  # the others' footprints, once a step
        for i in _shortlist(layout, moved):
            for spot in _spots(layout, i):
                if not _clear(corners, i, spot, layout) or (accept is not None and
                                                            not accept(i, spot[1])):
                    continue
                trial = layout[:i] + [spot] + layout[i + 1:]
                score = _repair_score(trial)
                if best is None or score > best[0]:
                    best = (score, i, trial)
        if best is None or best[0] < current + MIN_GAIN:
            break
        current, i, layout = best
        moved = tuple(sorted(set(moved) | {i}))
        out.append((list(layout), moved))
    return out


def _repair_score(layout) -> float:
    """What a re-slotting step maximises: tidiness, plus the pattern terms once more
    (alignment, orientation), so an object askew is squared before a neighbour is nudged to
    even the spacing (test_effort: test_one_displaced_object_is_the_one_moved)."""
    terms = tidiness_terms(layout)
    return float(np.mean(list(terms.values()))) + terms["alignment"] + terms["orientation"]


def _shortlist(layout, moved) -> list[int]:
    """The objects not yet re-slotted whose removal raises the layout's tidiness most."""
    scores = [(tidiness(layout[:i] + layout[i + 1:]), i) for i in range(len(layout))
              if i not in moved]
    return [i for _, i in sorted(scores, reverse=True)[:REPAIR_SHORTLIST]]


def _spots(layout, i) -> list:
    """Where object i might belong: where it stands, turned; beside each same-category
    neighbour (any neighbour, for the only one of its category) along either of its axes, a usual gap away (BESIDE_GAPS: imagination's
    spacing); one step on from such a neighbour along its line (the step to that
    neighbour's own nearest same-category neighbour), or halfway between the two (a gap it
    left). Yaws: its class's among the others, the neighbour's, or its own squared to the
    table."""
    catalogue = load_catalogue()
    label, xy, yaw = layout[i]
    category = catalogue[label].category
    same_class = [layout[j][2] for j in range(len(layout)) if j != i and layout[j][0] == label]
    squared = round(yaw / (math.pi / 2)) * (math.pi / 2)
    yaws = _distinct(same_class)[:3] + [squared]
    kin = [j for j in range(len(layout)) if j != i and catalogue[layout[j][0]].category ==
           category] or [j for j in range(len(layout)) if j != i]  # alone: beside any
    spots = [(label, xy, y) for y in yaws]
    length, width = footprint(label)
    for j in kin:
        pj, yaw_j = np.array(layout[j][1]), layout[j][2]
        along = _distinct([yaw_j] + yaws)
        j_length, j_width = footprint(layout[j][0])
        axis = np.array([math.cos(yaw_j), math.sin(yaw_j)])
        across = np.array([-axis[1], axis[0]])
        for y in along:
            turned = abs(math.sin(y - yaw_j))  # i's extents measured along j's axes
            mine = (length * (1 - turned) + width * turned, width * (1 - turned) +
                    length * turned)
            for gap in BESIDE_GAPS:
                for sign in (1, -1):
                    for p in (pj + sign * across * ((j_width + mine[1]) / 2 + gap),
                              pj + sign * axis * ((j_length + mine[0]) / 2 + gap)):
                        spots.append((label, (float(p[0]), float(p[1])), y))
        others = [k for k in kin if k != j]
        if not others:
            continue
        k = min(others, key=lambda k: np.linalg.norm(np.array(layout[k][1]) - pj))
        pk = np.array(layout[k][1])
        for p in (pj + (pj - pk), (pj + pk) / 2):
            spots += [(label, (float(p[0]), float(p[1])), y) for y in along]
    return spots


def _distinct(yaws, tolerance: float = 0.01) -> list[float]:
    out: list[float] = []
    for y in yaws:
        if all(abs(math.remainder(y - o, 2 * math.pi)) > tolerance for o in out):
            out.append(y)
    return out


def _corners(item) -> np.ndarray:
    label, xy, yaw = item
    return obb_corners(xy, footprint(label), yaw)


def _clear(corners, i, spot, layout) -> bool:
    """Whether object i at spot fits the table and keeps REPAIR_GAP from the others
    (corners: every object's footprint corners, in layout order); the exact test only for
    the others not far_apart from it."""
    label, xy, yaw = spot
    if not _fits(Slot(label, xy, yaw), TABLE_REGION):
        return False
    mine, mine_radius = _corners(spot), radius(label)
    return not any(obbs_overlap(mine, c, REPAIR_GAP) for j, c in enumerate(corners)
                   if j != i and not far_apart(xy, mine_radius, layout[j][1],
                                               radius(layout[j][0]), REPAIR_GAP))
