"""Move ordering (paper Fig. 6 and 7), swaps by buffer moves, termination on every input."""

import math

import numpy as np
import pytest

from rearrange_drake.planning.order import Item, blocked_by, plan_order

HALF = (0.5, 0.35)
BOX = (0.12, 0.05)


def names(order):
    return [m.name for m in order.moves]


def test_paper_figure_6():
    # 1 and 2 move freely, 3's goal lies on 4's start, 4 moves freely: order 1, 2, 4, 3.
    items = [Item("1", BOX, (-0.35, 0.2, 0), (-0.35, -0.1, 0)),
             Item("2", BOX, (-0.15, 0.2, 0), (-0.15, -0.1, 0)),
             Item("3", BOX, (0.05, 0.2, 0), (0.25, 0.2, 0)),
             Item("4", BOX, (0.25, 0.2, 0), (0.25, -0.1, 0))]
    order = plan_order(items, HALF)
    assert names(order) == ["1", "2", "4", "3"] and not order.unmovable
    assert not any(m.buffer for m in order.moves)


def test_paper_figure_7():
    # Detection order: cell phone, scissors, remote; the phone's goal meets the scissors.
    phone = Item("cell phone", (0.15, 0.07), (-0.2, 0.0, 0.3), (0.1, -0.1, math.pi / 2))
    scissors = Item("scissors", (0.17, 0.05), (0.1, -0.1, 0.0), (0.3, 0.15, math.pi / 2))
    remote = Item("remote", (0.17, 0.045), (0.2, 0.2, 1.0), (0.0, 0.15, math.pi / 2))
    order = plan_order([phone, scissors, remote], HALF)
    assert names(order) == ["scissors", "remote", "cell phone"]


def test_full_containment_counts_as_collision():
    big = Item("book", (0.2, 0.15), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    small = Item("fork", (0.05, 0.02), (0.3, 0.2, 0.0), (0.0, 0.0, 0.0))  # goal inside the book
    where = {"book": big.start, "fork": small.start}
    assert blocked_by(small, small.goal, where, {"book": big.size, "fork": small.size}) == ["book"]


def test_two_objects_swapping_places_use_a_buffer():
    a = Item("a", BOX, (-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    b = Item("b", BOX, (0.1, 0.0, 0.0), (-0.1, 0.0, 0.0))
    order = plan_order([a, b], HALF)
    assert not order.unmovable
    assert [(m.name, m.buffer) for m in order.moves] == [("a", True), ("b", False), ("a", False)]
    # Replaying the moves never puts two footprints on each other, and ends at the goals.
    where = {"a": a.start, "b": b.start}
    sizes = {"a": BOX, "b": BOX}
    for m in order.moves:
        item = a if m.name == "a" else b
        assert not blocked_by(item, m.to, where, sizes)
        where[m.name] = m.to
    assert where == {"a": a.goal, "b": b.goal}


def test_a_swap_buffers_the_object_an_arm_can_carry_there():
    a = Item("a", BOX, (-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    b = Item("b", BOX, (0.1, 0.0, 0.0), (-0.1, 0.0, 0.0))
    # "a" can only be carried straight to its goal (say a joint limit stops every other turn).
    carriable = lambda name, frm, to: name != "a" or to == a.goal
    order = plan_order([a, b], HALF, carriable=carriable)
    assert not order.unmovable
    assert [(m.name, m.buffer) for m in order.moves] == [("b", True), ("a", False), ("b", False)]
    assert all(carriable(m.name, m.frm, m.to) for m in order.moves)
    # Neither can go anywhere but its goal: reported, not a hang.
    stuck = plan_order([a, b], HALF, carriable=lambda name, frm, to: to in (a.goal, b.goal))
    assert set(stuck.unmovable) == {"a", "b"} and not stuck.moves


def test_a_cycle_buffers_the_object_the_gripper_can_come_down_on():
    a = Item("a", BOX, (-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    b = Item("b", BOX, (0.1, 0.0, 0.0), (-0.1, 0.0, 0.0))
    # A finger coming down on "a" lands on "b" while "b" stands where it is (a fork lying
    # across the jaws' way to a phone): buffering "a" first would fail its grasp.
    def grip_clear(name, frm, to, where):
        return not (name == "a" and frm == a.start and where.get("b") == b.start)
    assert names(plan_order([a, b], HALF))[0] == "a"  # without the check: the list's order
    order = plan_order([a, b], HALF, grip_clear=grip_clear)
    assert [(m.name, m.buffer) for m in order.moves] == [("b", True), ("a", False), ("b", False)]
    assert not order.unmovable


def test_a_neighbour_in_the_way_of_an_object_to_buffer_moves_first():
    a = Item("a", BOX, (-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    b = Item("b", BOX, (0.1, 0.0, 0.0), (-0.1, 0.0, 0.0))
    c = Item("c", BOX, (-0.1, 0.08, 0.0), (-0.1, 0.08, 0.0))  # tidy where it stands
    # A cup (c) stands in the fingers' way down to "a", and "a" in the way down to "b": the
    # swap needs a buffer, and neither can be picked as things stand.
    def grip_clear(name, frm, to, where):
        if name == "a":
            return not (frm == a.start and where.get("c") == c.start)
        if name == "b":
            return not (frm == b.start and where.get("a") == a.start)
        return True
    order = plan_order([a, b, c], HALF, grip_clear=grip_clear)
    moves = [(m.name, m.buffer) for m in order.moves]
    assert moves[:2] == [("c", True), ("a", True)] and not order.unmovable
    where = {i.name: i.start for i in (a, b, c)}
    for m in order.moves:  # every pick with the way down clear
        assert grip_clear(m.name, where[m.name], m.to, where), m
        where[m.name] = m.to
    assert where == {"a": a.goal, "b": b.goal, "c": c.goal}
    # A neighbour the gripper cannot come down on itself (a fork lying against "c") is not
    # moved out of the way first: its grasp would fail as well; "a" goes to its buffer as is.
    def c_blocked_too(name, frm, to, where):
        return grip_clear(name, frm, to, where) and not (name == "c" and frm == c.start)
    order = plan_order([a, b, c], HALF, grip_clear=c_blocked_too)
    assert [(m.name, m.buffer) for m in order.moves][0] == ("a", True)


def test_only_an_object_on_anothers_goal_is_buffered():
    a = Item("a", BOX, (-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    b = Item("b", (0.26, 0.05), (0.12, 0.0, 0.0), (-0.12, 0.0, 0.0))  # a and b swap places
    c = Item("c", BOX, (-0.3, 0.2, 0.0), (0.25, 0.0, 0.0))  # its goal on b's far end
    # "c" waits for "b", but stands on nobody's goal: moving it to a buffer frees nothing.
    order = plan_order([c, a, b], HALF)
    assert [m.name for m in order.moves if m.buffer] in (["a"], ["b"]) and not order.unmovable
    assert [m.name for m in order.moves if m.name == "c"] == ["c"]  # straight to its goal


def test_a_move_waits_rather_than_block_the_way_down_to_an_object_still_to_pick():
    cup = Item("cup", BOX, (0.3, 0.2, 0.0), (0.0, 0.08, 0.0))
    knife = Item("knife", BOX, (0.0, 0.0, 0.0), (-0.3, -0.2, 0.0))
    # The gripper coming down on the knife (at 0, 0) finds the cup in its way within 10 cm.
    def grip_clear(name, frm, to, where):
        return not (name == "knife" and "cup" in where and
                    math.dist(where["cup"][:2], frm[:2]) < 0.1)
    assert names(plan_order([cup, knife], HALF)) == ["cup", "knife"]  # the list's order
    order = plan_order([cup, knife], HALF, grip_clear=grip_clear)
    assert names(order) == ["knife", "cup"] and not order.unmovable
    # A preference, not a reason to give up: with no order that keeps it, one still goes.
    never = plan_order([cup, knife], HALF, grip_clear=lambda *a: False)
    assert sorted(names(never)) == ["cup", "knife"] and not never.unmovable


def test_three_way_ring_terminates_with_one_buffer():
    p = [(-0.2, 0.0, 0.0), (0.0, 0.0, 0.0), (0.2, 0.0, 0.0)]
    items = [Item(str(k), BOX, p[k], p[(k + 1) % 3]) for k in range(3)]
    order = plan_order(items, HALF)
    assert not order.unmovable and sum(m.buffer for m in order.moves) == 1
    assert len(order.moves) == 4


def test_one_object_and_a_chain_terminate():
    one = plan_order([Item("x", BOX, (0.0, 0.0, 0.0), (0.2, 0.1, 0.0))], HALF)
    assert names(one) == ["x"] and one.passes == 1
    # A chain: each goal is the next object's start; the last one is free.
    starts = [(-0.3 + 0.15 * k, 0.0, 0.0) for k in range(5)]
    chain = [Item(str(k), BOX, starts[k], starts[k + 1] if k < 4 else (0.3, 0.2, 0.0))
             for k in range(5)]
    order = plan_order(chain, HALF)
    assert names(order) == ["4", "3", "2", "1", "0"] and not order.unmovable


def test_objects_at_their_goals_stay():
    items = [Item("x", BOX, (0.0, 0.0, 0.0), (0.002, 0.0, 0.01))]
    assert plan_order(items, HALF).moves == []


def test_a_buffer_spot_keeps_room_for_the_fingers_where_the_table_has_it():
    from rearrange_drake.geometry import obb_corners, obbs_overlap
    from rearrange_drake.planning.order import BUFFER_CLEARANCE, CLEARANCE, find_buffer
    a = Item("a", BOX, (-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    others = {"b": (0.1, 0.0, 0.0), "c": (-0.1, 0.1, 0.0)}
    where = {"a": a.start, **others}
    sizes = {"a": BOX, "b": BOX, "c": BOX}
    goals = {"a": a.goal, "b": (-0.1, 0.0, 0.0), "c": (-0.1, 0.1, 0.0)}
    spot = find_buffer(a, where, goals, sizes, HALF, lambda xy: True)
    corners = obb_corners(spot[:2], BOX, spot[2])
    for n, p in [*others.items(), *goals.items()]:
        if n != "a":
            assert not obbs_overlap(corners, obb_corners(p[:2], BOX, p[2]), BUFFER_CLEARANCE - 1e-9)
    # A table with no roomy spot left still gives one at the tight clearance.
    b = (0.1, 0.0, 0.0)
    where, goals, sizes = {"a": a.start, "b": b}, {"a": a.goal, "b": a.start}, {"a": BOX, "b": BOX}
    tight = find_buffer(a, where, goals, sizes, (0.26, 0.1), lambda xy: True)
    assert tight is not None
    corners = obb_corners(tight[:2], BOX, tight[2])
    assert not obbs_overlap(corners, obb_corners(b[:2], BOX, b[2]), CLEARANCE - 1e-9)
    assert obbs_overlap(corners, obb_corners(a.start[:2], BOX, 0.0), BUFFER_CLEARANCE)  # b goal


def test_no_buffer_space_is_reported_not_a_hang():
    a = Item("a", BOX, (-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    b = Item("b", BOX, (0.1, 0.0, 0.0), (-0.1, 0.0, 0.0))
    order = plan_order([a, b], HALF, reachable=lambda xy: False)
    assert set(order.unmovable) == {"a", "b"} and "no free buffer spot" in order.unmovable["a"]


@pytest.mark.parametrize("seed", range(20))
def test_random_tables_always_terminate(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 9))
    items = [Item(str(k), BOX, tuple(rng.uniform([-0.4, -0.3, 0], [0.4, 0.3, 6.28])),
                  tuple(rng.uniform([-0.4, -0.3, 0], [0.4, 0.3, 6.28]))) for k in range(n)]
    order = plan_order(items, HALF)
    assert order.passes <= 4 * n + 4
    assert {m.name for m in order.moves if not m.buffer} | set(order.unmovable) == \
        {i.name for i in items}


def test_interleave_alternates_arms_working_apart_and_keeps_dependencies():
    from rearrange_drake.planning.order import interleave_arms
    from rearrange_drake.scene import Move
    size = lambda label: (0.10, 0.02)
    m = lambda k, arm, pick, place: Move(k, "fork", arm, (*pick, 0.0), (*place, 0.0), False)
    near = [m(0, "ur3", (-0.3, -0.25), (-0.2, -0.25)), m(1, "ur3", (0.3, -0.25), (0.2, -0.25))]
    far = [m(2, "tiago", (-0.3, 0.25), (-0.2, 0.25)), m(3, "tiago", (0.3, 0.25), (0.2, 0.25))]
    order = interleave_arms(near + far, size)
    assert [x.object_index for x in order] == [0, 2, 1, 3]
    # The same object twice (a buffer move, then its goal) never swaps; nor do moves whose
    # footprints meet: the TIAGo move places where the second UR3 move picks up.
    again = m(0, "ur3", (-0.2, -0.25), (-0.1, -0.25))
    blocked = m(4, "tiago", (0.3, 0.05), (0.3, -0.25))
    order = interleave_arms([near[0], again, near[1], blocked], size)
    idx = [(x.object_index, x.pick[:2]) for x in order]
    assert idx.index((0, (-0.3, -0.25))) < idx.index((0, (-0.2, -0.25)))
    assert idx.index((1, (0.3, -0.25))) < idx.index((4, (0.3, 0.05)))
    # One arm: unchanged.
    assert interleave_arms(near, size) == near


def test_deferred_objects_move_last_where_the_order_allows():
    from rearrange_drake.planning.order import interleave_arms
    from rearrange_drake.scene import Move
    size = lambda label: (0.10, 0.02)
    m = lambda k, pick, place: Move(k, "fork", "ur3", (*pick, 0.0), (*place, 0.0), False)
    moves = [m(0, (-0.3, 0.0), (-0.3, 0.2)), m(1, (0.0, 0.0), (0.0, 0.2)),
             m(2, (0.3, 0.0), (0.3, 0.2))]
    assert [x.object_index for x in interleave_arms(moves, size, defer={0})] == [1, 2, 0]
    # Object 1 goes where object 0 stands: 0 must leave first, deferred or not.
    moves[1] = m(1, (0.0, 0.0), (-0.3, 0.0))
    assert [x.object_index for x in interleave_arms(moves, size, defer={0})] == [2, 0, 1]


def test_interleaving_keeps_a_move_after_the_one_that_clears_its_way_down():
    from rearrange_drake.planning.order import CLEARANCE, GRIP_REACH, interleave_arms
    from rearrange_drake.scene import Move
    size = lambda label: (0.10, 0.02)
    m = lambda k, pick, place: Move(k, "fork", "ur3", (*pick, 0.0), (*place, 0.0), False)
    # A knife 4 cm beside a fork (their footprints 2 cm apart) leaves first: the fork's
    # fingers would land on it. Deferring the knife must not put the fork before it.
    knife, fork = m(0, (0.0, 0.04), (-0.3, 0.2)), m(1, (0.0, 0.0), (0.3, 0.2))
    assert CLEARANCE < 0.02 < GRIP_REACH
    assert [x.object_index for x in interleave_arms([knife, fork], size, defer={0})] == [0, 1]
    far = m(1, (0.0, 0.04 - 0.02 - GRIP_REACH - 0.01), (0.3, 0.2))  # beyond the gripper's reach
    assert [x.object_index for x in interleave_arms([knife, far], size, defer={0})] == [1, 0]


def test_work_regions_grow_by_the_margin_and_overlap_only_when_they_meet():
    from rearrange_drake.planning.order import regions_overlap, work_region
    near = work_region([(0.0, -0.2), (0.1, -0.15)], margin=0.05)
    assert near == pytest.approx((-0.05, -0.25, 0.15, -0.1))
    far = work_region([(0.0, 0.2)], margin=0.05)
    assert not regions_overlap(near, far) and not regions_overlap(far, near)
    touching = work_region([(0.0, -0.05)], margin=0.05)
    assert regions_overlap(near, touching) and regions_overlap(touching, near)
