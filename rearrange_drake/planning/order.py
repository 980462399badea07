"""The order of moves (paper Sect. III-F.1, Fig. 6), made to terminate in every case.

The paper's loop: take the next object of the list, put its oriented box at its goal; if it
meets (crosses or contains, or lies inside) the box of any other object where that object
stands now, send it to the back of the list; else the move is committed. What the paper lacks,
added here:

- every pass that commits nothing is a cycle (two objects swapping places, a ring): it is broken
  by moving one blocked object to a free buffer spot on the table, after which its goal is
  retried; each object is buffered at most once, so the loop ends;
- an object already within tolerance of its goal is not moved;
- an object that can be neither placed nor buffered is reported, with the reason, not retried;
- buffer spots are ones an arm can carry the object to and on to its goal from (carriable), and
  moves wait, where the order allows, while the gripper's way down to an object is not clear
  (grip_clear: a cup put beside a knife still to be picked).
"""

import dataclasses as dc
import math

import numpy as np

from rearrange_drake.geometry import inside_rectangle, obb_corners, obbs_overlap
from rearrange_drake.scene import DEFAULT_TOLERANCE

CLEARANCE = 0.01  # m kept between footprints when checking a placement
BUFFER_GRID = 0.03  # m between candidate buffer spots
BUFFER_CLEARANCE = 0.05  # m a buffer spot keeps from the others, where the table has room: the
# fingers come down beside the object there, and beside its neighbours when they are moved


@dc.dataclass(frozen=True)
class Item:
    name: str
    size: tuple[float, float]  # footprint length, width (m)
    start: tuple[float, float, float]  # x, y, yaw
    goal: tuple[float, float, float]


@dc.dataclass(frozen=True)
class OrderedMove:
    name: str
    frm: tuple[float, float, float]
    to: tuple[float, float, float]
    buffer: bool  # a temporary spot, to break a cycle


@dc.dataclass
class Order:
    moves: list[OrderedMove]
    unmovable: dict[str, str]  # name -> why
    passes: int  # loop iterations used (bounded)


def _corners(size, pose) -> np.ndarray:
    return obb_corners(pose[:2], size, pose[2])


def _at_goal(pose, goal, position_tol: float, yaw_tol: float) -> bool:
    return (math.hypot(pose[0] - goal[0], pose[1] - goal[1]) <= position_tol and
            abs(math.remainder(pose[2] - goal[2], 2 * math.pi)) <= yaw_tol)


def blocked_by(item: Item, pose, where: dict, sizes: dict) -> list[str]:
    """Names of the objects whose current footprint `item` would meet at `pose`."""
    c = _corners(item.size, pose)
    return [n for n, p in where.items()
            if n != item.name and obbs_overlap(c, _corners(sizes[n], p), CLEARANCE)]


def plan_order(items, table_half, position_tol: float = DEFAULT_TOLERANCE.position,
               yaw_tol: float = DEFAULT_TOLERANCE.yaw,
               reachable=lambda xy: True, max_passes: int | None = None,
               carriable=lambda name, frm, to: True,
               grip_clear=lambda name, frm, to, where: True) -> Order:
    """Moves in a collision-free order; see the module docstring. Bounded by max_passes
    (default 4 n + 4 loop iterations: n commits, n buffer moves, n retries and slack).
    reachable(xy): whether a buffer spot is within some arm's reach; carriable(name, frm, to):
    whether an arm can carry the object so (checked for a buffer spot, there and on to the
    goal); grip_clear(name, frm, to, where): whether the gripper comes down on it at both ends
    clear of the others where they stand (where: name -> pose). A move that leaves its own or
    another's way down unclear waits, like a blocked one; when nothing else can go and no
    buffer move breaks a cycle, the first such move goes anyway: a preference, never a reason
    to give up."""
    items = list(items)
    table = _Table(items, table_half, reachable, carriable, grip_clear)
    todo = [i.name for i in items if not _at_goal(i.start, i.goal, position_tol, yaw_tol)]
    unmovable: dict[str, str] = {}
    limit = max_passes if max_passes is not None else 4 * len(items) + 4
    passes = 0
    while todo and passes < limit:
        passes += 1
        if table.commit_pass(todo) or not todo:
            continue
        # A full pass committed nothing: a cycle (objects on each other's goals) is broken by
        # a buffer move, else the first move only the gripper's way down held back goes.
        if table.buffer_one(todo) or table.commit_first_unblocked(todo):
            continue
        unmovable.update(table.blocked_reasons(todo))
        todo = []
    for name in todo:  # the pass limit ran out (should not happen: reported, never a hang)
        unmovable[name] = f"no collision-free order found in {limit} passes"
    return Order(table.moves, unmovable, passes)


class _Table:
    """plan_order's working state: where each object stands now, the moves committed so far,
    which objects were buffered already, and the checks plan_order was given."""

    def __init__(self, items, table_half, reachable, carriable, grip_clear):
        self.by_name = {i.name: i for i in items}
        self.sizes = {i.name: i.size for i in items}
        self.where = {i.name: i.start for i in items}
        self.goals = {i.name: i.goal for i in items}
        self.table_half, self.reachable = table_half, reachable
        self.carriable, self.grip_clear = carriable, grip_clear
        self.moves: list[OrderedMove] = []
        self.buffered: set[str] = set()

    def _blocked(self, name: str) -> list[str]:
        return blocked_by(self.by_name[name], self.goals[name], self.where, self.sizes)

    def _commit(self, name: str, to, buffer: bool) -> None:
        self.moves.append(OrderedMove(name, self.where[name], to, buffer))
        self.where[name] = to

    def commit_pass(self, todo: list) -> bool:
        """One pass over todo, the paper's loop: a move whose goal is free, and whose
        gripper's way down (and that of the others still to move, once it stands at its
        goal: a cup put down beside a knife still to be picked) is clear, is committed; the
        others go to the back of the list. Whether any was committed."""
        progress = False
        for name in list(todo):
            goal, where = self.goals[name], self.where
            if (not self._blocked(name)
                    and self.grip_clear(name, where[name], goal, where)
                    and all(self.grip_clear(o, where[o], where[o], {o: where[o], name: goal})
                            for o in todo if o != name)):
                self._commit(name, goal, False)
                todo.remove(name)
                progress = True
            else:
                todo.remove(name)
                todo.append(name)
        return progress

    def buffer_one(self, todo: list) -> bool:
        """Moves one blocked, not yet buffered object that stands on another's goal to a buffer
        spot (find_buffer), if any has one; whether it did. Those the gripper comes down on clear of the others go
        first: the fingers of one whose way down a neighbour blocks land on that neighbour
        and close on nothing, round after round, where buffering the neighbour frees both
        (test_order: test_a_cycle_buffers_the_object_the_gripper_can_come_down_on). Where
        only such a one is left, a neighbour in its way is moved out of it first, if the
        gripper can come down on that one (_clear_way)."""
        blocking = {n: self._blocked(n) for n in todo}
        blockers = {b for names in blocking.values() for b in names}
        free = {n for n in todo if not blocking[n]}
        # Only an object that stands on another's goal: buffering one that blocks nothing
        # frees nothing (test_order: test_only_an_object_on_anothers_goal_is_buffered).
        blocked = [n for n in todo
                   if n not in self.buffered and n not in free and n in blockers]
        where = self.where
        clear = {n: self.grip_clear(n, where[n], where[n], where) for n in blocked}
        blocked.sort(key=lambda n: not clear[n])  # stable
        for name in blocked:
            if not clear[name] and self._clear_way(name, todo, free, own_grip=True,
                                                   to=where[name]):
                return True  # a neighbour in its way moved first; it is buffered later
            spot = find_buffer(self.by_name[name], self.where, self.goals, self.sizes,
                               self.table_half, self.reachable, self.carriable)
            if spot is not None:
                self._commit(name, spot, True)
                self.buffered.add(name)
                return True
        return False

    def commit_first_unblocked(self, todo: list) -> bool:
        """The first object whose goal is free goes now, only the gripper's way down having
        held it back: first a neighbour in that way goes to its own goal if it is free, or
        is moved to a buffer spot by a move of its own where one can be and that clears the
        way (it comes back to its goal later);
        else the move goes as it is (a preference, never a reason to give up). Whether one
        went."""
        free = [n for n in todo if not self._blocked(n)]
        if not free:
            return False
        name = free[0]
        if not self._clear_way(name, todo, set(free)):
            self._commit(name, self.goals[name], False)
            todo.remove(name)
        return True

    def _clear_way(self, name: str, todo: list, free, own_grip: bool = False,
                   to=None) -> bool:
        """Moves one neighbour in the gripper's way to `name` (at its pick, or where it goes:
        `to`, its goal by default) out of it: to its own goal if that is free (in `free`) and
        clears the way, else to a buffer spot that does (it comes back to its goal later;
        each object is buffered once). With own_grip, only a neighbour the gripper itself
        can come down on clear of the others (the cup beside a pair of scissors, not a fork
        lying along a phone that lies along it: test_order:
        test_a_neighbour_in_the_way_of_an_object_to_buffer_moves_first). Whether one moved."""
        at = self.where[name]
        goal = self.goals[name] if to is None else to
        for other in self._in_the_way(name, goal):
            if own_grip and not self.grip_clear(other, self.where[other], self.where[other],
                                                self.where):
                continue
            if other in free and self.grip_clear(name, at, goal,
                                                 {**self.where, other: self.goals[other]}):
                self._commit(other, self.goals[other], False)  # it had to move anyway
                todo.remove(other)
                return True
            if other in self.buffered:
                continue
            spot = find_buffer(self.by_name[other], self.where, self.goals, self.sizes,
                               self.table_half, self.reachable, self.carriable)
            if spot is not None and self.grip_clear(name, at, goal, {**self.where, other: spot}):
                self._commit(other, spot, True)
                self.buffered.add(other)
                if other not in todo:
                    todo.append(other)  # back to where it belongs, later
                return True
        return False

    def _in_the_way(self, name: str, goal) -> list[str]:
        """The objects whose place alone keeps the gripper's way down to `name` unclear, at
        its pick or at `goal` (bounded: one check per object)."""
        at = self.where[name]
        return [o for o, pose in self.where.items() if o != name and
                not self.grip_clear(name, at, goal, {name: at, o: pose})]

    def blocked_reasons(self, todo: list) -> dict[str, str]:
        return {name: "its goal stays blocked by " + ", ".join(self._blocked(name))
                + " and no free buffer spot is within reach" for name in todo}


MAX_CARRY_CHECKS = 12  # free buffer spots checked for carrying at most (each costs IK)


def find_buffer(item: Item, where: dict, goals: dict, sizes: dict, table_half,
                reachable, carriable=lambda name, frm, to: True
                ) -> tuple[float, float, float] | None:
    """A free spot for `item`: clear of every object where it stands and of every goal, inside
    the table and reachable, and that an arm can carry it to and on to its goal from; the one
    nearest its current place (a bounded grid search, at most MAX_CARRY_CHECKS free spots
    checked for carrying), with BUFFER_CLEARANCE around it if any spot has, else CLEARANCE."""
    pose = where[item.name]
    hx, hy = table_half
    xs = np.arange(-hx + BUFFER_GRID, hx, BUFFER_GRID)
    ys = np.arange(-hy + BUFFER_GRID, hy, BUFFER_GRID)
    spots = sorted(((float(x), float(y)) for x in xs for y in ys),
                   key=lambda p: math.hypot(p[0] - pose[0], p[1] - pose[1]))
    others = [(_corners(sizes[n], p)) for n, p in where.items() if n != item.name]
    others += [_corners(sizes[n], g) for n, g in goals.items() if n != item.name]
    checks = 0
    for clearance in (BUFFER_CLEARANCE, CLEARANCE):  # roomy if the table allows
        for x, y in spots:
            for yaw in (pose[2], pose[2] + math.pi / 2):
                c = _corners(item.size, (x, y, yaw))
                # IK last: on a crowded table most spots near the object are taken, and an
                # unreachable one costs dozens of IK solves (same spot found either way).
                if not inside_rectangle(c, table_half, 0.03) or \
                        any(obbs_overlap(c, o, clearance) for o in others) or \
                        not reachable((x, y)):
                    continue
                spot = (x, y, yaw % (2 * math.pi))
                if carriable(item.name, pose, spot) and carriable(item.name, spot,
                                                                  goals[item.name]):
                    return spot
                checks += 1
                if checks >= MAX_CARRY_CHECKS:
                    return None
    return None


WORKSPACE_MARGIN = 0.15  # m around where a gripper works: two arms whose regions, so grown, do
# not overlap may move at the same time


def work_region(points, margin: float = WORKSPACE_MARGIN) -> tuple:
    """The axis-aligned box around the table points (x, y) an arm works over, grown by margin."""
    xy = np.asarray([p[:2] for p in points], float).reshape(-1, 2)
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def regions_overlap(a: tuple, b: tuple) -> bool:
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


GRIP_REACH = 0.06  # m beyond an object's footprint the gripper coming down on it reaches (the
# palm, 12.5 cm along the jaws, 5.25 cm past a 2 cm fork; the open fingers less): moves whose
# ends lie closer keep the order's sequence, which waited for one to clear the other's way
# (test_order: test_interleaving_keeps_a_move_after_the_one_that_clears_its_way_down)


def interleave_arms(moves, size_of, defer=frozenset()) -> list:
    """The moves reordered so that consecutive ones belong to different arms working apart
    (they can then run at the same time), and the moves of objects in `defer` (object indices:
    riskier moves, e.g. turned where they stand first) come as late as possible, wherever the
    order allows: a move stays after every earlier move it depends on (the same object, or
    footprints at either end within GRIP_REACH). Greedy and bounded: each step commits one
    move."""
    moves = list(moves)
    ends = [_ends(m, size_of) for m in moves]

    def dependent(i, j) -> bool:
        return _depends(moves[i], ends[i], moves[j], ends[j])

    after = {j: [i for i in range(j) if dependent(i, j)] for j in range(len(moves))}
    regions = [work_region([m.pick, m.place]) for m in moves]
    remaining, out = list(range(len(moves))), []
    while remaining:  # one move committed per step
        ready = [k for k in remaining if not any(i in remaining for i in after[k])]
        ready.sort(key=lambda k: moves[k].object_index in defer)  # stable: order kept
        last = out[-1] if out else None
        apart = [k for k in ready if last is not None and moves[k].arm != moves[last].arm
                 and not regions_overlap(regions[k], regions[last])]
        chosen = apart[0] if apart else ready[0]
        out.append(chosen)
        remaining.remove(chosen)
    return [moves[k] for k in out]


def _ends(move, size_of) -> list:
    """The footprint corners of a move's object at its pick and at its place."""
    return [_corners(size_of(move.label), p) for p in (move.pick, move.place)]


def _depends(a, a_ends, b, b_ends) -> bool:
    """Whether two moves must keep their order: the same object, or footprints at either end
    within GRIP_REACH of each other."""
    return a.object_index == b.object_index or any(
        obbs_overlap(x, y, GRIP_REACH) for x in a_ends for y in b_ends)


def independent_moves(queue, failed, size_of) -> tuple:
    """The moves of `queue` (in order) that depend neither on the move `failed` (a grasp that
    closed on nothing: its object may stand anywhere near its pick) nor on a queued move that
    does, transitively: what may still run this round
    (test_execution: test_a_failed_grasp_drops_the_moves_that_depend_on_it_and_runs_the_rest).
    """
    dropped = [(failed, _ends(failed, size_of))]
    kept = []
    for move in queue:
        ends = _ends(move, size_of)
        if any(_depends(d, d_ends, move, ends) for d, d_ends in dropped):
            dropped.append((move, ends))
        else:
            kept.append(move)
    return tuple(kept)
