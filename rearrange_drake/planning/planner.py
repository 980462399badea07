"""From an observation and a goal to a Plan: which objects move, in which order, by which arm.

Objects outside tolerance of their goal slot are ordered by planning.order (collision-checked,
buffers for cycles); each move goes to an arm that reaches both its pick and its place grasp
(top-down IK on the arm's control plant, joint limits kept); moves no arm can do are reported.
"""

import dataclasses as dc
import math
from typing import NamedTuple

import numpy as np

from rearrange_drake.geometry import obb_corners, obbs_overlap, yaw_error
from rearrange_drake.models import TABLE_SIZE, load_catalogue
from rearrange_drake.motion.grasp import (PALM_MARGIN, RELEASE_MARGIN, fingertip_height,
                                          grasp_slides, grip_width, highest_raise)
from rearrange_drake.motion.jaws import (finger_footprints, jaw_opening, palm_footprint,
                                         release_opening)
from rearrange_drake.motion.reach import Reach
from rearrange_drake.motion.push import push_clear, push_distances, pushable_sides, pushed_pose
from rearrange_drake.planning.order import Item, independent_moves, interleave_arms, plan_order
from rearrange_drake.scene import Move, Plan, Tolerance

def within_tolerance(obs_pose, goal_pose, label, tol: Tolerance) -> bool:
    """Whether an object of class `label` at obs_pose (x, y, yaw) counts as at goal_pose."""
    period = load_catalogue()[label].symmetry_period()
    return (math.hypot(obs_pose[0] - goal_pose[0], obs_pose[1] - goal_pose[1]) <= tol.position
            and yaw_error(obs_pose[2], goal_pose[2], period) <= tol.yaw)


def nearest_equivalent_yaw(label: str, yaw: float, near: float) -> float:
    """Of the yaws at which a `label` object looks as it does at `yaw` (its symmetry), the one
    nearest `near`: an apple is not turned at all, a phone at most a quarter turn, so the
    wrist turns no more than the goal asks (test_planner:
    test_a_symmetric_object_is_turned_no_more_than_its_symmetry_asks)."""
    period = load_catalogue()[label].symmetry_period()
    if period <= 0:
        return near
    return near + math.remainder(yaw - near, period) if period < 2 * math.pi else yaw


def make_plan(observation, goal, reach: Reach, tol: Tolerance = Tolerance()) -> Plan:
    """The moves that bring the observed objects to their goal slots (objects within `tol`
    of theirs stay), in a collision-free order, each by an arm `reach` says can carry it
    (turned where it stands first when no arm can in one grasp), the arms interleaved, the
    jaws' opening narrowed beside neighbours; and what cannot be moved, with why."""
    if not goal.valid:
        return Plan((), observation.capture_id,
                    tuple((k, o.label, goal.reason or "no goal") for k, o in
                          enumerate(observation.objects)))
    items, labels, unmovable = _items(observation, goal, tol)
    movable, turned, cannot = _movable(items, labels, reach)
    moves, stuck, order_unmovable = _ordered_moves(items, movable, labels, turned, reach, tol)
    catalogue = load_catalogue()
    # Moves turned where they stand first (two legs) and moves whose gripper cannot come down
    # clear of a neighbour at any grasp slide (a fork lying along a phone: the grasp may fail,
    # and the moves that depend on it with it) go last, where the order allows; found on the
    # order before it is interleaved, an approximation of where the others stand then
    # (test_planner: test_a_move_the_gripper_cannot_come_down_clear_for_is_found).
    risky = {int(name) for name in turned} | _blocked_grips(moves, observation)
    moves = interleave_arms(moves, lambda label: catalogue[label].footprint(),
                            defer=frozenset(risky))
    moves = _with_openings(moves, observation)
    if math.isfinite(observation.table_height):  # grasps and set-downs where the table is
        moves = [dc.replace(m, table_height=float(observation.table_height)) for m in moves]
    moves = _pushed_apart(moves, observation, reach)
    unmovable += cannot + stuck + order_unmovable + _empty_slots(goal)
    return Plan(tuple(moves), observation.capture_id, tuple(sorted(unmovable)))


def _items(observation, goal, tol: Tolerance) -> tuple[list, dict, list]:
    """The order's Items (name: the object's index as a string; an object already within
    tolerance of its slot has its goal where it stands), their labels, and the objects with
    no slot (index, label, why)."""
    catalogue = load_catalogue()
    items, labels, unmovable = [], {}, []
    for k, (obj, slot_index) in enumerate(zip(observation.objects, goal.assignment)):
        if slot_index < 0:
            unmovable.append((k, obj.label, "no goal slot for it in the imagined scene"))
            continue
        slot = goal.slots[slot_index]
        start = (obj.xy[0], obj.xy[1], obj.yaw)
        target = (slot.xy[0], slot.xy[1], nearest_equivalent_yaw(obj.label, slot.yaw, obj.yaw))
        if within_tolerance(start, target, obj.label, tol):
            target = start  # already tidy: stays (plan_order skips it)
        items.append(Item(str(k), catalogue[obj.label].footprint(), start, target))
        labels[str(k)] = obj.label
    return items, labels, unmovable


def _movable(items, labels, reach: Reach) -> tuple[list, dict, list]:
    """Of the items that must move, those an arm reaches at both ends and can carry, in one
    grasp or turned where they stand first; (movable items, name -> the yaw to turn to first,
    the others as (index, label, why))."""
    movable, turned, unmovable = [], {}, []
    for item in items:
        if item.start == item.goal:
            continue
        label = labels[item.name]
        if not reach.arms_for(label, item.start, item.goal):
            where = "its goal" if reach.arms_for(label, item.start) else "where it stands"
            unmovable.append((int(item.name), label, f"no arm reaches {where}"))
            continue
        if not reach.carriers(label, item.start, item.goal):
            others = [_footprint(labels[i.name], i.start) for i in items if i is not item]
            yaw = regrasp_yaw(reach, label, item.start, item.goal, others)
            if yaw is None:
                unmovable.append((int(item.name), label, "no arm can carry it to its goal, in "
                                  "one grasp or turning it where it stands first (a joint "
                                  "would reach its limit on the way)"))
                continue
            turned[item.name] = yaw
        movable.append(item)
    return movable, turned, unmovable


def _ordered_moves(items, movable, labels, turned, reach: Reach, tol: Tolerance):
    """plan_order over the movable items (the others stand where they are), each leg given an
    arm; an object one of whose legs no arm can carry after all stays where it stands, and
    the order is made again around it (bounded: one more object stays per pass). (moves,
    the objects left standing, the order's own unmovable), the last two as (index, label,
    why)."""
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    by_name = {i.name: i for i in items}
    carriable = lambda name, frm, to: bool(reach.carriers(labels[name], frm, to))
    stuck: dict[str, str] = {}  # name -> why
    for _ in range(len(movable) + 1):
        active = [i for i in movable if i.name not in stuck]
        fixed = [dc.replace(i, goal=i.start) for i in items if i not in active]
        order = plan_order(active + fixed, half, tol.position, tol.yaw, reach.point_reachable,
                           carriable=carriable, grip_clear=palm_clear(labels))
        moves, failed = _with_arms(order.moves, labels, by_name, turned, reach)
        if failed is None:
            break
        stuck[failed[0]] = failed[1]  # the others' goals may overlap where it stands
    as_rows = lambda why_by_name: [(int(n), labels[n], why) for n, why in why_by_name.items()]
    return moves, as_rows(stuck), as_rows(order.unmovable)


def _empty_slots(goal) -> list:
    """Slots no observed object fills: something was not seen (occluded, knocked away)."""
    filled = {j for j in goal.assignment if j >= 0}
    return [(-1, slot.label, "its goal slot is empty and no such object is seen on the table")
            for j, slot in enumerate(goal.slots) if j not in filled]




def palm_clear(labels: dict):
    """grip_clear for plan_order: whether the gripper, coming down on an object (item name ->
    label in `labels`) at both ends of its move, keeps off the neighbours where they stand
    (gripper_blocked): its palm off those taller than its underside (a palm on a cup holds
    the fingers above the knife beside it:
    test_planner: test_the_palm_coming_down_on_a_knife_must_clear_a_cup_not_a_fork), its
    fingers off every footprint, open as narrow as they go at the pick, closed on the object
    at the set-down (test_planner: test_fingers_that_would_land_on_a_neighbour_wait_...)."""
    def clear(name, frm, to, where) -> bool:
        others = [(labels[other], at) for other, at in where.items() if other != name]
        return grip_choice(labels[name], frm, to, others, others) is not None
    return clear


class Grip(NamedTuple):
    """Where the fingers close on an object: the grasp point slid `slide` m along it
    (motion.grasp.grasp_slides), the fingertips `raised` m above their height
    (motion.grasp.highest_raise)."""
    slide: float = 0.0
    raised: float = 0.0


def grip_choice(label: str, pick, place, at_pick, at_place) -> Grip | None:
    """The grip at which the gripper comes down on a `label` object at pick clear of at_pick
    ((label, pose) pairs), its jaws as narrow as they open there, and sets it down at place
    clear of at_place, closed on it; None if at none. Slides are tried in turn (0 first), each
    at the fingertips' own height first, then raised just over the neighbours in the fingers'
    way where the object is tall enough (a book's fingers over a fork lying against it:
    test_planner: test_a_grasp_is_raised_over_a_lower_neighbour_against_it)."""
    cls = load_catalogue()[label]
    for slide in grasp_slides(cls):
        ends = ((pick, at_pick, pick_floor(label, slide)),
                (place, at_place, grip_width(cls, slide)))
        raises = [0.0]
        over = max(_raise_over(label, pose, others, opening, slide)
                   for pose, others, opening in ends)
        if 0.0 < over <= highest_raise(cls, slide) + 1e-9:
            raises.append(over + 1e-6)  # a micrometre over: clear of gripper_blocked's bound
        for raised in raises:
            if not any(gripper_blocked(label, pose, others, opening, slide, raised)
                       for pose, others, opening in ends):
                return Grip(slide, raised)
    return None


def _raise_over(label: str, pose, others, opening: float, slide: float) -> float:
    """How far the fingertips must rise for the fingers, coming down on a `label` object at
    pose, to pass over every neighbour (others: (label, pose) pairs) whose footprint they
    overlap (gripper_blocked's margin); 0 where none is in their way."""
    catalogue = load_catalogue()
    fingers = finger_footprints(label, pose, opening, slide)
    heights = [catalogue[other].height() for other, at in others
               if any(obbs_overlap(f, _footprint(other, at), 0.0) for f in fingers)]
    if not heights:
        return 0.0
    return max(0.0, max(heights) + PALM_MARGIN - fingertip_height(catalogue[label]))


def palm_fits(moves, standing=()) -> bool:
    """Whether a goal layout leaves the gripper room at every place: moves (label, pick,
    place), each place clear, as palm_clear sees it at the class's own grasp point (no
    slide: imagination prefers layouts that need none), of the others' places and of the
    objects `standing` where they are ((label, pose) pairs: those the goal leaves alone). A
    layout that puts a cup beside where a fork is set down would have the palm land on the
    cup, whatever the order (imagination prefers layouts that fit)."""
    places = [(label, place) for label, _, place in moves]
    standing = list(standing)
    return not any(gripper_blocked(label, place, places[:k] + places[k + 1:] + standing,
                                   load_catalogue()[label].grasp.width)
                   for k, (label, place) in enumerate(places))


def pick_floor(label: str, slide: float = 0.0) -> float:
    """The narrowest the jaws open to pick a `label` object, the grasp slid `slide` along it
    (motion.jaws.jaw_opening's)."""
    return grip_width(load_catalogue()[label], slide) + RELEASE_MARGIN


def gripper_blocked(label: str, pose, others, opening: float, slide: float = 0.0,
                    raised: float = 0.0) -> bool:
    """Whether the gripper, coming down on a `label` object at pose (x, y, yaw) with its jaws
    `opening` apart (the grasp slid `slide` along it, the fingertips `raised`), meets one of
    others ((label, pose)
    pairs): the palm's footprint overlaps one taller than its underside (less PALM_MARGIN),
    or a finger's overlaps the footprint of one taller than the fingertips come down to (less
    PALM_MARGIN: the fingers of a grasp on a cup, 4 cm up, pass over a fork beside it;
    test_planner: test_fingers_pass_over_a_neighbour_lower_than_the_fingertips)."""
    catalogue = load_catalogue()
    fingertips = fingertip_height(catalogue[label], raised)
    taller = [(other, at) for other, at in others
              if catalogue[other].height() > fingertips - PALM_MARGIN]
    return palm_blocked(label, pose, others, slide, raised) or any(
        obbs_overlap(finger, _footprint(other, at), 0.0)
        for finger in finger_footprints(label, pose, opening, slide) for other, at in taller)


def palm_blocked(label: str, pose, others, slide: float = 0.0, raised: float = 0.0) -> bool:
    """Whether the palm, coming down on a `label` object at pose (x, y, yaw) (the grasp slid
    `slide` along it, the fingertips `raised`), meets one of others ((label, pose) pairs): its
    footprint overlaps one taller than the palm's underside (less PALM_MARGIN)."""
    catalogue = load_catalogue()
    palm, underside = palm_footprint(label, pose, slide, raised)
    return any(catalogue[other].height() > underside - PALM_MARGIN
               and obbs_overlap(palm, _footprint(other, at), 0.0) for other, at in others)


def _with_arms(order_moves, labels, by_name, turned, reach) -> tuple[list, tuple | None]:
    """The ordered moves with the arm to do each (an object in `turned` is first turned where
    it stands, in a leg of its own); or, if no arm can carry one of the legs, (the moves so
    far, (that object's name, why))."""
    moves, pending = [], dict(turned)
    for m in order_moves:
        label = labels[m.name]
        legs = [(tuple(m.frm), tuple(m.to), m.buffer)]
        if m.name in pending and not m.buffer and m.frm == by_name[m.name].start:
            mid = (m.frm[0], m.frm[1], pending.pop(m.name))
            legs = [(tuple(m.frm), mid, True), (mid, tuple(m.to), False)]
        for frm, to, buffer in legs:
            arms = reach.carriers(label, frm, to)
            if not arms:
                return moves, (m.name, "no arm can carry it to its buffer spot" if buffer else
                               "no arm can carry it from its buffer spot to its goal")
            moves.append(Move(int(m.name), label, _nearest(arms, reach, frm), frm, to, buffer))
    return moves, None


def _with_openings(moves, observation) -> list:
    """Each move's grip (grip_choice: the class's own where the fingers' way down is clear or
    no grip clears it) and jaw openings, narrowed beside the objects standing around its pick
    when it starts and around its place when it lets go, and those objects (Move.neighbours:
    the arm keeps its links off them where it can)."""
    out = []
    for move, standing in _replayed(moves, observation):
        others = [_footprint(label, pose) for label, pose in standing]
        slide, raised = grip_choice(move.label, move.pick, move.place, standing,
                                    standing) or Grip()
        out.append(dc.replace(move, grasp_slide=slide, grasp_raise=raised,
                              opening=jaw_opening(move.label, move.pick, others, slide),
                              release=release_opening(move.label, move.place, others, slide),
                              neighbours=tuple(standing)))
    return out


def _blocked_grips(moves, observation) -> set:
    """The objects (indices) one of whose moves finds the gripper's way down blocked at every
    grip (grip_choice None)."""
    return {move.object_index for move, standing in _replayed(moves, observation)
            if grip_choice(move.label, move.pick, move.place, standing, standing) is None}


def _replayed(moves, observation):
    """(move, the others standing as (label, pose) pairs) for each move in turn, where the
    observation and the moves before it, in order, have put them."""
    where = {k: (o.xy[0], o.xy[1], o.yaw) for k, o in enumerate(observation.objects)}
    labels = [o.label for o in observation.objects]
    for move in moves:
        yield move, [(labels[k], tuple(pose)) for k, pose in where.items()
                     if k != move.object_index]
        where[move.object_index] = move.place


def _pushed_apart(moves, observation, reach: Reach) -> list:
    """The moves, the first whose gripper cannot come down clear at any grip (grip_choice
    None where the objects then stand) replaced by a push that frees it (_freeing_push), if
    one does: the object, or the neighbour in its fingers' way, slid along its own length
    with the jaws closed (motion.push). The moves of both objects and those that depend on
    the push go to the next round, planned from where the next capture sees them (test_planner:
    test_a_fork_against_a_phones_side_is_pushed_clear_first). At most one push a round."""
    where = {k: (o.xy[0], o.xy[1], o.yaw) for k, o in enumerate(observation.objects)}
    labels = [o.label for o in observation.objects]
    for k, move in enumerate(moves):
        standing = {j: pose for j, pose in where.items() if j != move.object_index}
        others = [(labels[j], pose) for j, pose in standing.items()]
        if not move.push and grip_choice(move.label, move.pick, move.place, others,
                                         others) is None:
            push = _freeing_push(move, standing, labels, reach)
            if push is not None:
                rest = [m for m in moves[k:]
                        if m.object_index not in (move.object_index, push.object_index)]
                size_of = lambda label: load_catalogue()[label].footprint()
                return [*moves[:k], push, *independent_moves(rest, push, size_of)]
        where[move.object_index] = move.place
    return moves


LANDS_ON = 0.002  # m a finger would come down onto a neighbour, at least, for a push to free
# the grasp: a finger just touching a neighbour's edge is tried as it is; one 4 mm onto a
# phone's side (dense table random_tiago_0) closed on a fork's edge and tipped it upside down


def _freeing_push(move, standing: dict, labels: list, reach: Reach) -> Move | None:
    """The shortest push (motion.push: along the object's length, PUSH_STEP to MAX_PUSH) of
    the move's object, or of a neighbour its fingers would come down on, after which the
    gripper comes down clear on one of them at some grip (the next round grasps that one
    first; the other then stands clear), the closed fingers keeping off the others on the
    way (push_clear) and some arm reaching both ends; None if none does, or if no finger
    would come down LANDS_ON onto a neighbour (bounded: the object and its blockers, two
    directions each, MAX_PUSH / PUSH_STEP distances)."""
    catalogue = load_catalogue()
    fingers = finger_footprints(move.label, move.pick, pick_floor(move.label))
    blockers = [j for j, pose in standing.items()
                if any(obbs_overlap(f, _footprint(labels[j], pose), -LANDS_ON) for f in fingers)]
    if not blockers:  # a finger grazing a neighbour's edge: the grasp is tried as it is
        return None
    world = {**standing, move.object_index: tuple(move.pick)}
    pair = [move.object_index, *blockers]

    def grippable(j, where) -> bool:
        others = [(labels[i], p) for i, p in where.items() if i != j]
        return grip_choice(labels[j], where[j], where[j], others, []) is not None

    best = None
    for who in pair:
        label, pose = labels[who], world[who]
        around = [(labels[j], p) for j, p in world.items() if j != who]
        for direction in pushable_sides(catalogue[label]):
            for distance in push_distances():
                if best is not None and distance >= best[0]:
                    break
                if not push_clear(label, pose, direction, distance, around):
                    continue
                pushed = pushed_pose(pose, direction, distance)
                after = {**world, who: pushed}
                if not any(grippable(j, after) for j in pair):
                    continue
                arms = reach.arms_for(label, pose, pushed)
                if arms:
                    best = (distance, who, label, pose, pushed, _nearest(arms, reach, pose),
                            around)
                    break
    if best is None:
        return None
    _, who, label, pose, pushed, arm, around = best
    return Move(who, label, arm, tuple(pose), pushed, True, opening=0.0, release=0.0,
                table_height=move.table_height, neighbours=tuple(around), push=True)


REGRASP_YAWS = 7  # yaws tried for turning an object where it stands before carrying it


def _footprint(label: str, pose) -> np.ndarray:
    return obb_corners(pose[:2], load_catalogue()[label].footprint(), pose[2])


def regrasp_yaw(reach: Reach, label: str, start, goal, others) -> float | None:
    """A yaw to turn the object to where it stands, first, so that one arm can then carry it
    to its goal: both legs doable by the same arm, the turned footprint clear of the others'
    (footprint corners). Tried nearest the goal's yaw first; None if none works (bounded)."""
    yaws = [start[2] + 2 * math.pi * k / (REGRASP_YAWS + 1) for k in range(1, REGRASP_YAWS + 1)]
    yaws.sort(key=lambda y: abs(math.remainder(y - goal[2], 2 * math.pi)))
    for yaw in yaws:
        mid = (start[0], start[1], yaw)
        if any(obbs_overlap(_footprint(label, mid), c, 0.005) for c in others):
            continue
        if set(reach.carriers(label, start, mid)) & set(reach.carriers(label, mid, goal)):
            return yaw % (2 * math.pi)
    return None


def _nearest(arms, reach: Reach, pose) -> str:
    """Of the arms that can, the one whose base is nearest the pick."""
    def distance(name):
        base = reach.arms[name].X_WB.translation()
        return math.hypot(base[0] - pose[0], base[1] - pose[1])
    return min(arms, key=distance)
