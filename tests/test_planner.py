"""planning.planner: from an observation and a goal to a Plan (order, arms, jaw openings,
what cannot move)."""

import dataclasses as dc
import math

import pytest

from conftest import observed, scene
from rearrange_drake.geometry import obb_corners, obbs_overlap
from rearrange_drake.models import load_catalogue
from rearrange_drake.motion.grasp import RELEASE_MARGIN
from rearrange_drake.motion.jaws import JAW_MARGIN
from rearrange_drake.motion.reach import Reach
from rearrange_drake.planning.planner import (_footprint, gripper_blocked, make_plan, palm_clear,
                                              pick_floor, regrasp_yaw)
from rearrange_drake.scene import GoalScene, GoalSlot


def test_plan_orders_assigns_and_skips_tidy_objects(ur3):
    objects = [observed(0, "fork", (-0.15, -0.15), 0.5), observed(1, "knife", (0.06, -0.12), 2.0),
               observed(2, "spoon", (0.15, -0.25), math.pi / 2)]
    slots = [GoalSlot("fork", (-0.05, -0.18), math.pi / 2), GoalSlot("knife", (0.0, -0.18),
                                                                     math.pi / 2),
             GoalSlot("spoon", (0.15, -0.25), math.pi / 2)]
    obs, goal = scene(objects, slots, [0, 1, 2])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert [m.label for m in plan.moves] == ["fork", "knife"]  # the spoon is already tidy
    assert all(m.arm == "ur3" and not m.buffer for m in plan.moves)
    assert plan.moves[0].place == (-0.05, -0.18, math.pi / 2) and not plan.unmovable


def test_a_symmetric_object_is_turned_no_more_than_its_symmetry_asks(ur3):
    objects = [observed(0, "cell phone", (-0.15, -0.15), 0.2),
               observed(1, "fork", (0.12, -0.12), 0.2)]
    slots = [GoalSlot("cell phone", (-0.1, -0.25), 0.2 + math.pi - 0.3),  # a 180 deg class
             GoalSlot("fork", (0.15, -0.25), 0.2 + math.pi - 0.3)]  # the fork has none
    obs, goal = scene(objects, slots, [0, 1])
    phone, fork = make_plan(obs, goal, Reach([ur3])).moves
    assert phone.place[2] == pytest.approx(0.2 - 0.3)  # the same look, a 0.3 rad turn
    assert fork.place[2] == pytest.approx(0.2 + math.pi - 0.3)


def test_goal_out_of_reach_is_reported_and_the_rest_planned(ur3):
    objects = [observed(0, "fork", (-0.15, -0.15), 0.5), observed(1, "knife", (0.06, -0.12), 2.0)]
    slots = [GoalSlot("fork", (0.45, 0.30), 0.0), GoalSlot("knife", (0.0, -0.18), math.pi / 2)]
    obs, goal = scene(objects, slots, [0, 1])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert [m.label for m in plan.moves] == ["knife"]
    assert plan.unmovable == ((0, "fork", "no arm reaches its goal"),)


def test_swap_in_a_plan_uses_a_buffer(ur3):
    objects = [observed(0, "knife", (-0.08, -0.18), math.pi / 2),
               observed(1, "knife", (0.08, -0.18), math.pi / 2)]
    # Force the swap: knife 0 to knife 1's place and back (an assignment made elsewhere).
    slots = [GoalSlot("knife", (0.08, -0.18), math.pi / 2 + 0.5),
             GoalSlot("knife", (-0.08, -0.18), math.pi / 2 + 0.5)]
    obs, goal = scene(objects, slots, [0, 1])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert [m.buffer for m in plan.moves].count(True) == 1 and len(plan.moves) == 3


def test_invalid_goal_gives_an_empty_plan_with_the_reason():
    obs, _ = scene([observed(0, "fork", (0, 0), 0)], [], [-1])
    goal = GoalScene((), (-1,), 1, "", "", (), -1, 0.0, None, "no imagined scene holds it")
    plan = make_plan(obs, goal, Reach([]))
    assert plan.done and plan.unmovable == ((0, "fork", "no imagined scene holds it"),)


def test_an_empty_goal_slot_is_reported_not_done(ur3):
    objects = [observed(0, "fork", (-0.05, -0.18), math.pi / 2)]
    slots = [GoalSlot("fork", (-0.05, -0.18), math.pi / 2), GoalSlot("fork", (0.05, -0.18),
                                                                     math.pi / 2)]
    obs, goal = scene(objects, slots, [0])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert plan.done  # nothing that can be seen needs to move ...
    assert plan.unmovable == ((-1, "fork", "its goal slot is empty and no such object is seen "
                                           "on the table"),)  # ... but one fork is missing


class _TurnLimitedReach:
    """Stands in for Reach: one arm that carries anything turning at most `limit` rad."""

    def __init__(self, limit):
        self.limit = limit

    def carriers(self, label, pick, place):
        return ["arm"] if abs(math.remainder(place[2] - pick[2], 2 * math.pi)) <= self.limit \
            else []


def test_a_turn_too_large_for_one_grasp_is_split_by_turning_in_place_first():
    reach = _TurnLimitedReach(1.6)
    start, goal = (0.0, 0.0, 0.0), (0.2, 0.1, 3.0)
    yaw = regrasp_yaw(reach, "fork", start, goal, [])
    assert yaw is not None
    assert reach.carriers("fork", start, (0, 0, yaw)) and reach.carriers("fork", (0, 0, yaw), goal)
    # A neighbour where the turned fork would sweep: that yaw is not used.
    blocker = _footprint("knife", (0.06 * math.cos(yaw), 0.06 * math.sin(yaw), yaw))
    other = regrasp_yaw(reach, "fork", start, goal, [blocker])
    assert other is None or abs(math.remainder(other - yaw, 2 * math.pi)) > 0.1
    # Nothing helps when even half the turn is too much.
    assert regrasp_yaw(_TurnLimitedReach(0.3), "fork", start, goal, []) is None


def test_a_plan_narrows_the_jaws_beside_what_stands_there_when_the_move_starts(ur3):
    objects = [observed(0, "fork", (0.0, -0.15), 0.0), observed(1, "fork", (0.0, -0.11), 0.0),
               observed(2, "knife", (0.15, -0.25), 0.0)]
    slots = [GoalSlot("fork", (-0.1, -0.2), 0.0), GoalSlot("fork", (0.0, -0.11), 0.0),
             GoalSlot("knife", (0.2, -0.15), 0.0)]
    obs, goal = scene(objects, slots, [0, 1, 2])
    plan = make_plan(obs, goal, Reach([ur3]))
    by_object = {m.object_index: m for m in plan.moves}
    assert by_object[0].opening < 0.02 + JAW_MARGIN  # its twin lies 4 cm beside it
    assert by_object[2].opening == pytest.approx(0.02 + JAW_MARGIN)  # room all round
    # And to let go: the twin stands where fork 0 is put down only if the order says so.
    for move in plan.moves:
        assert move.release is not None and move.release <= 0.02 + RELEASE_MARGIN


def test_a_plan_lets_go_narrower_beside_what_stands_at_the_place(ur3):
    objects = [observed(0, "fork", (-0.15, -0.2), 0.0), observed(1, "knife", (0.0, -0.12), 0.0)]
    slots = [GoalSlot("fork", (0.0, -0.155), 0.0), GoalSlot("knife", (0.0, -0.12), 0.0)]
    obs, goal = scene(objects, slots, [0, 1])
    (move,) = make_plan(obs, goal, Reach([ur3])).moves  # the knife is already tidy
    assert move.label == "fork" and move.release < 0.02 + RELEASE_MARGIN


def test_an_object_no_arm_can_carry_to_its_buffer_stays_and_the_others_keep_off_it(
        ur3, monkeypatch):
    import rearrange_drake.planning.planner as planner
    from rearrange_drake.planning.order import plan_order

    class ForkOnlyToItsGoal(Reach):  # as if a joint limit stopped every other way
        def carriers(self, label, pick, place):
            if label == "fork" and math.dist(place[:2], (0.06, -0.18)) > 1e-6:
                return []
            return super().carriers(label, pick, place)

    # An order that checks buffer spots for reach only (what the planner's own check, which
    # the order now makes too, may still miss): the fork's buffer leg comes to the planner.
    monkeypatch.setattr(planner, "plan_order",
                        lambda *a, carriable=None, **k: plan_order(*a, **k))
    objects = [observed(0, "fork", (-0.06, -0.18), math.pi / 2),
               observed(1, "knife", (0.06, -0.18), math.pi / 2)]
    slots = [GoalSlot("fork", (0.06, -0.18), math.pi / 2),
             GoalSlot("knife", (-0.06, -0.18), math.pi / 2)]
    obs, goal = scene(objects, slots, [0, 1])
    plan = make_plan(obs, goal, ForkOnlyToItsGoal([ur3]))
    assert (0, "fork", "no arm can carry it to its buffer spot") in plan.unmovable
    assert all(m.object_index != 0 for m in plan.moves)
    fork = obb_corners((-0.06, -0.18), load_catalogue()["fork"].footprint(), math.pi / 2)
    for m in plan.moves:  # nothing is put down where the fork still stands
        size = load_catalogue()[m.label].footprint()
        assert not obbs_overlap(obb_corners(m.place[:2], size, m.place[2]), fork, 0.0)


def test_the_palm_coming_down_on_a_knife_must_clear_a_cup_not_a_fork():
    clear = palm_clear({"k": "knife", "c": "cup", "f": "fork"})
    knife = (-0.1, 0.01, 2.706)  # a random table's: the cup stood 8 cm from its grasp point
    cup, fork = (0.001, 0.052, 0.009), (0.001, 0.052, 2.706)
    assert not clear("k", knife, knife, {"k": knife, "c": cup})  # taller than the palm's underside
    assert clear("k", knife, knife, {"k": knife, "f": fork})  # flat: the palm passes over it
    assert clear("k", knife, knife, {"k": knife, "c": (0.15, 0.15, 0.0)})  # farther off



def test_a_grasp_slides_along_a_phone_whose_neighbour_blocks_a_finger(ur3):
    """A fork lying end-on beside a phone, its end where a finger would come down: the phone
    is grasped 1 cm further along, clear of it, and carried there to its goal."""
    phone = observed(0, "cell phone", (0.1, -0.15), 0.0)
    fork = observed(1, "fork", (0.08, -0.015), math.pi / 2)  # its end 5 mm off the phone's side
    others = [("fork", (0.08, -0.015, math.pi / 2))]
    assert gripper_blocked("cell phone", (0.1, -0.15, 0.0), others, pick_floor("cell phone"))
    slots = [GoalSlot("cell phone", (-0.15, -0.2), 0.0),
             GoalSlot("fork", (0.08, -0.015), math.pi / 2)]
    obs, goal = scene([phone, fork], slots, [0, 1])
    (move,) = make_plan(obs, goal, Reach([ur3])).moves
    assert move.label == "cell phone" and move.grasp_slide == pytest.approx(0.01)
    assert not gripper_blocked("cell phone", move.pick, others,
                               pick_floor("cell phone", move.grasp_slide), move.grasp_slide)
    assert move.place == (-0.15, -0.2, 0.0)


def test_a_grasp_is_raised_over_a_lower_neighbour_against_it(ur3):
    """A fork lying against a book's long side, its goal where the book stands: at the
    fingertips' own height a finger would come down on the fork at every slide (the grasp
    closed on nothing three rounds running on a dense table), so the book's fingertips rise
    just over the fork (its height plus PALM_MARGIN, leaving MIN_RAISED_PINCH on the book's
    side), the book goes first and the fork follows onto its spot. A remote is too low to
    close on above a fork: its grasp is not raised, its move stays a blocked one."""
    from rearrange_drake.motion.grasp import MIN_RAISED_PINCH, fingertip_height, highest_raise
    from rearrange_drake.planning.planner import PALM_MARGIN, _blocked_grips, grip_choice
    book = observed(0, "book", (0.0, -0.15), 0.0)
    fork = observed(1, "fork", (0.0, -0.15 + 0.0375 + 0.012 + 0.002), 0.0)  # 2 mm off it
    at_fork = [("fork", (fork.xy[0], fork.xy[1], 0.0))]
    assert all(gripper_blocked("book", (0.0, -0.15, s), at_fork, pick_floor("book", s), s)
               for s in (0.0, 0.01, -0.01))
    slots = [GoalSlot("book", (-0.15, -0.27), 0.0), GoalSlot("fork", (0.0, -0.15), 0.0)]
    obs, goal = scene([book, fork], slots, [0, 1])
    moves = make_plan(obs, goal, Reach([ur3])).moves
    assert [m.label for m in moves] == ["book", "fork"]
    cls = load_catalogue()["book"]
    rise = load_catalogue()["fork"].height() + PALM_MARGIN - fingertip_height(cls)
    assert moves[0].grasp_raise == pytest.approx(rise, abs=1e-6)
    assert rise <= highest_raise(cls) + 1e-9  # the fingers still close on its top 5 mm
    assert cls.height() - fingertip_height(cls, moves[0].grasp_raise) >= MIN_RAISED_PINCH - 2e-6
    assert not gripper_blocked("book", moves[0].pick, at_fork, pick_floor("book"), 0.0,
                               moves[0].grasp_raise)
    assert moves[1].grasp_raise == 0.0 and not _blocked_grips(moves, obs)
    remote = (0.0, -0.15, 0.0)
    beside = [("fork", (0.0, -0.15 + 0.0225 + 0.012 + 0.002, 0.0))]
    assert grip_choice("remote", remote, (-0.15, -0.27, 0.0), beside, []) is None


def test_a_move_the_gripper_cannot_come_down_clear_for_is_found(ur3):
    """A phone and a fork lying side by side, touching: whichever goes first, a finger comes
    down on the other at every grasp slide. That move is found (_blocked_grips: make_plan
    defers it) and goes after the others, here a spoon's; there it becomes the push that
    separates the two (test_a_fork_against_a_phones_side_is_pushed_clear_first)."""
    from rearrange_drake.planning.planner import _blocked_grips
    phone = observed(0, "cell phone", (0.05, -0.15), 0.0)
    fork = observed(1, "fork", (0.05, -0.1), 0.0)  # side against side
    spoon = observed(2, "spoon", (-0.2, -0.1), 0.0)
    slots = [GoalSlot("cell phone", (-0.12, -0.25), 0.0), GoalSlot("fork", (0.2, -0.25), 0.0),
             GoalSlot("spoon", (-0.2, -0.18), 0.0)]
    obs, goal = scene([phone, fork, spoon], slots, [0, 1, 2])
    moves = make_plan(obs, goal, Reach([ur3])).moves
    assert [(m.label, m.push) for m in moves] == [("spoon", False), ("cell phone", True)]
    grasps = [dc.replace(m, push=False, place=goal.slots[m.object_index].xy + (0.0,))
              for m in moves]  # as the grasp the push replaced would have been
    assert _blocked_grips(grasps, obs) == {0}


def test_a_fork_against_a_phones_side_is_pushed_clear_first(ur3):
    """A fork lying against a phone's long side, both to be moved: at every grip a finger
    comes down 2 mm or more onto the other object, so the round's first move of them is a
    push (motion.push): the phone slid along its own length, the shortest distance after
    which one of the two can be grasped clear, the closed fingers keeping off the fork on
    the way. Both objects' moves wait for the next round's capture."""
    from rearrange_drake.motion.push import MAX_PUSH, PUSH_STEP, push_clear
    from rearrange_drake.planning.planner import grip_choice
    phone = observed(0, "cell phone", (0.05, -0.15), 0.0)
    fork = observed(1, "fork", (0.05, -0.15 + 0.035 + 0.013 + 0.001), 0.0)  # 1 mm off it
    slots = [GoalSlot("cell phone", (-0.15, -0.25), 0.0), GoalSlot("fork", (0.2, -0.25), 0.0)]
    obs, goal = scene([phone, fork], slots, [0, 1])
    (push,) = make_plan(obs, goal, Reach([ur3])).moves
    assert push.push and push.buffer and push.arm == "ur3"
    moved = (push.place[0] - push.pick[0], push.place[1] - push.pick[1])
    distance = math.hypot(*moved)
    assert push.place[2] == push.pick[2]  # along its own x axis, not turned
    assert abs(moved[1]) < 1e-9 and PUSH_STEP < distance <= MAX_PUSH + 1e-9
    label, other = push.label, "fork" if push.label == "cell phone" else "cell phone"
    standing = {"cell phone": (0.05, -0.15, 0.0), "fork": (fork.xy[0], fork.xy[1], 0.0)}
    direction = math.copysign(1.0, moved[0])
    assert push_clear(label, push.pick, direction, distance, [(other, standing[other])])
    after = {**standing, label: push.place}
    assert any(grip_choice(k, after[k], after[k], [(j, after[j]) for j in after if j != k], [])
               is not None for k in after)
    # A push one step shorter would free neither.
    shorter = {**standing, label: (push.pick[0] + direction * (distance - PUSH_STEP),
                                   push.pick[1], 0.0)}
    assert all(grip_choice(k, shorter[k], shorter[k],
                           [(j, shorter[j]) for j in shorter if j != k], []) is None
               for k in shorter)


def test_fingers_pass_over_a_neighbour_lower_than_the_fingertips():
    cup = (0.0, -0.2, 0.0)  # grasped 6 cm up: the fingertips come down to 4 cm
    beside = lambda label: [(label, (0.0, -0.2 + 0.035 + 0.012, 0.0))]  # where a finger lands
    assert not gripper_blocked("cup", cup, beside("fork"), pick_floor("cup"))  # 1.2 cm high
    assert gripper_blocked("cup", cup, beside("apple"), pick_floor("cup"))  # 8 cm high
    assert gripper_blocked("knife", (0.0, -0.2, 0.0), [("fork", (0.0, -0.176, 0.0))],
                           pick_floor("knife"))  # flat beside flat: the finger lands on it


def test_fingers_that_would_land_on_a_neighbour_wait_for_it_or_have_it_moved_first(ur3):
    """A fork pressed against a knife along its side: even as narrow as the jaws open, a
    finger would come down on the knife. The knife, to be moved anyway, goes first; a knife
    that is tidy where it lies is moved out of the way by a buffer move of its own and put
    back, never pushed by a finger."""
    fork = observed(0, "fork", (0.0, -0.15), 0.0)
    knife = observed(1, "knife", (0.0, -0.126), 0.0)  # 2.4 cm: side against side
    others = [("knife", (0.0, -0.126, 0.0))]
    assert gripper_blocked("fork", (0.0, -0.15, 0.0), others, pick_floor("fork"))
    slots = [GoalSlot("fork", (-0.15, -0.25), 0.0), GoalSlot("knife", (0.15, -0.25), 0.0)]
    obs, goal = scene([fork, knife], slots, [0, 1])
    plan = make_plan(obs, goal, Reach([ur3]))
    assert [m.label for m in plan.moves] == ["knife", "fork"]
    tidy_knife = [GoalSlot("fork", (-0.15, -0.25), 0.0), GoalSlot("knife", (0.0, -0.126), 0.0)]
    obs, goal = scene([fork, knife], tidy_knife, [0, 1])
    moves = make_plan(obs, goal, Reach([ur3])).moves
    assert [(m.label, m.buffer) for m in moves] == [("knife", True), ("fork", False),
                                                     ("knife", False)]
    assert moves[-1].place == (0.0, -0.126, 0.0)
