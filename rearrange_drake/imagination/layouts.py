"""Tidy layout proposals: where each object would sit on a table a person had tidied.

Objects are grouped by category (cutlery, fruit, desk items, ...), each group laid out in a row
or a column with even spacing, elongated objects parallel and pointing the same way, round ones
in line; the whole arrangement keeps a margin to the table edge. Every proposal is a seeded
variation: strategy, group order, orientation, direction, spacing and where it sits.
"""

import dataclasses as dc
import math

import numpy as np

from rearrange_drake.geometry import inside_rectangle, obb_corners, obbs_overlap, rotation_2d
from rearrange_drake.imagination.footprints import far_apart, footprint, radius
from rearrange_drake.models import TABLE_SIZE, load_catalogue

STRATEGIES = ("rows", "columns", "grid", "clusters")
EDGE_MARGIN = 0.05  # m
MAX_PLACEMENT_TRIES = 60  # anchors tried per proposal
ELONGATED = 1.6  # length / width above which an object is laid parallel to its group
# The whole table top (x0, x1, y0, y1): a layout's region unless one is given.
TABLE_REGION = (-TABLE_SIZE[0] / 2, TABLE_SIZE[0] / 2, -TABLE_SIZE[1] / 2, TABLE_SIZE[1] / 2)


@dc.dataclass(frozen=True)
class Slot:
    label: str
    xy: tuple[float, float]
    yaw: float


def _extent(label: str, yaw: float) -> tuple[float, float]:
    length, width = footprint(label)
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return c * length + s * width, s * length + c * width


def _is_elongated(label: str) -> bool:
    length, width = footprint(label)
    return length > ELONGATED * width


def _groups(labels, rng) -> list[list[str]]:
    catalogue = load_catalogue()
    order = list(catalogue)
    by_category: dict[str, list[str]] = {}
    for label in sorted(labels, key=order.index):
        by_category.setdefault(catalogue[label].category, []).append(label)
    groups = list(by_category.values())
    rng.shuffle(groups)
    return groups


def _line(items, along_x: bool, gap: float, heading: float):
    """Objects side by side in a line (centred on 0); returns [(label, offset, yaw)], size."""
    placed, cursor = [], 0.0
    for label in items:
        yaw = heading if _is_elongated(label) else 0.0
        ex, ey = _extent(label, yaw)
        step = ex if along_x else ey
        placed.append([label, cursor + step / 2, yaw, ex, ey])
        cursor += step + gap
    total = cursor - gap
    out = []
    for label, c, yaw, ex, ey in placed:
        offset = (c - total / 2, 0.0) if along_x else (0.0, c - total / 2)
        out.append((label, offset, yaw))
    across = max((p[4] if along_x else p[3]) for p in placed)
    return out, (total, across) if along_x else (across, total)


def propose_layout(labels, rng, accept=None, region=None, anchors=None,
                   group_anchors=None) -> list[Slot] | None:
    """One tidy arrangement of `labels`, or None when none fits (bounded tries): a seeded
    strategy first, then the others.

    accept(slot) -> bool may veto positions (reachability); region is the table area (x0, x1,
    y0, y1) the layout must stay in; anchors are preferred centres (e.g. where the objects are
    now), tried before random ones; group_anchors (label -> xy) are where each class is now,
    tried first for that class's group by the clusters strategy.
    """
    labels = list(labels)
    if not labels:
        return []
    first = int(rng.integers(len(STRATEGIES)))
    for k in range(len(STRATEGIES)):
        slots = _propose(labels, STRATEGIES[(first + k) % len(STRATEGIES)], rng, accept,
                         region, anchors, group_anchors or {})
        if slots is not None:
            return slots
    return None


def _propose(labels, strategy, rng, accept, region, anchors, group_anchors) -> list[Slot] | None:
    x0, x1, y0, y1 = region or TABLE_REGION
    if strategy == "clusters":
        return _clusters(labels, rng, accept, (x0, x1, y0, y1), anchors, group_anchors)
    gap = float(rng.uniform(0.02, 0.05))
    group_gap = gap + float(rng.uniform(0.02, 0.05))
    flip = bool(rng.integers(2))
    groups = _groups(labels, rng)
    # rows: each group a row along x, elongated objects upright; columns: each group a column
    # along y, elongated objects lying; grid: one row of all objects, wrapped.
    if strategy == "grid":
        flat = [l for g in groups for l in g]
        per_row = max(1, math.ceil(math.sqrt(len(flat))))
        groups = [flat[i:i + per_row] for i in range(0, len(flat), per_row)]
    along_x = strategy in ("rows", "grid")
    heading = (math.pi / 2 if along_x else 0.0) + (math.pi if flip else 0.0)
    lines = [_line(g, along_x, gap, heading) for g in groups]
    # Stack the lines across.
    sizes = [size[1] if along_x else size[0] for _, size in lines]
    total = sum(sizes) + group_gap * (len(lines) - 1)
    cursor = -total / 2
    relative = []
    for (items, _), size in zip(lines, sizes):
        centre = cursor + size / 2
        for label, (ox, oy), yaw in items:
            relative.append((label, (ox, oy + centre) if along_x else (ox + centre, oy), yaw))
        cursor += size + group_gap
    tries = list(anchors or [])
    local = _local_corners(relative)
    for _ in range(MAX_PLACEMENT_TRIES):
        anchor = tries.pop(0) if tries else rng.uniform([x0, y0], [x1, y1])
        anchor = np.asarray(anchor, float) + rng.normal(0, 0.01, 2)
        slots = [Slot(l, (float(anchor[0] + o[0]), float(anchor[1] + o[1])), float(yaw % (2 * math.pi)))
                 for l, o, yaw in relative]
        corners = _placed_corners(local, slots)
        if _all_fit(corners, (x0, x1, y0, y1)) and \
                (accept is None or all(accept(s) for s in slots)) and \
                not _overlapping(slots, corners=list(corners)):
            return slots
    return None


def _clusters(labels, rng, accept, region, anchors, group_anchors) -> list[Slot] | None:
    """Each category its own neat line, placed on its own where it fits (for tables whose
    reachable area is split between arms)."""
    x0, x1, y0, y1 = region
    gap = float(rng.uniform(0.02, 0.04))
    flip = bool(rng.integers(2))
    placed: list[Slot] = []
    placed_corners: list[np.ndarray] = []
    for group in _groups(labels, rng):
        along_x = bool(rng.integers(2))
        heading = (math.pi / 2 if along_x else 0.0) + (math.pi if flip else 0.0)
        items, _ = _line(group, along_x, gap, heading)
        here = [group_anchors[label] for label in group if label in group_anchors]
        tries = ([tuple(np.mean(here, axis=0))] if here else []) + list(anchors or [])
        local = _local_corners(items)
        for _ in range(MAX_PLACEMENT_TRIES):
            anchor = np.asarray(tries.pop(0) if tries else rng.uniform([x0, y0], [x1, y1]), float)
            slots = [Slot(l, (float(anchor[0] + o[0]), float(anchor[1] + o[1])),
                          float(yaw % (2 * math.pi))) for l, o, yaw in items]
            corners = _placed_corners(local, slots)
            if _all_fit(corners, region) and \
                    (accept is None or all(accept(s) for s in slots)) and \
                    not _overlapping(placed + slots, 0.02, placed_corners + list(corners)):
                placed += slots
                placed_corners += list(corners)
                break
        else:
            return None
    return placed


def _corners(slot: Slot) -> np.ndarray:
    return obb_corners(slot.xy, footprint(slot.label), slot.yaw)


def _fits(slot: Slot, region) -> bool:
    x0, x1, y0, y1 = region
    corners = _corners(slot)
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    return (inside_rectangle(corners, half, EDGE_MARGIN) and corners[:, 0].min() >= x0
            and corners[:, 0].max() <= x1 and corners[:, 1].min() >= y0
            and corners[:, 1].max() <= y1)


def _overlapping(slots, gap: float = 0.005, corners=None) -> bool:
    """Whether two of the slots come closer than gap (corners: theirs, when known); the
    exact test only for pairs not far_apart."""
    corners = corners if corners is not None else [_corners(s) for s in slots]
    radii = [radius(s.label) for s in slots]
    return any(obbs_overlap(corners[i], corners[j], gap) for i in range(len(slots))
               for j in range(i)
               if not far_apart(slots[i].xy, radii[i], slots[j].xy, radii[j], gap))


# A proposal tries up to MAX_PLACEMENT_TRIES anchors for the same relative layout: its
# footprints are turned once, and each try only shifts them, all slots' table tests at once.
# The corners are obb_corners' to the bit: it too adds the centre to the turned corners
# (test_imagination_work: test_proposals_test_footprints_as_slots_do).

def _local_corners(relative) -> np.ndarray:
    """(n, 4, 2): each (label, offset, yaw)'s footprint corners turned to the yaw its slot
    gets, about the slot's centre."""
    out = []
    for label, _, yaw in relative:
        length, width = footprint(label)
        hx, hy = length / 2, width / 2
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        out.append(local @ rotation_2d(float(yaw % (2 * math.pi))).T)
    return np.array(out).reshape(-1, 4, 2)


def _placed_corners(local: np.ndarray, slots) -> np.ndarray:
    """(n, 4, 2): the slots' footprint corners, from _local_corners of their layout."""
    return local + np.array([s.xy for s in slots], float).reshape(-1, 1, 2)


def _all_fit(corners: np.ndarray, region) -> bool:
    """Whether every footprint (corners (n, 4, 2)) fits as _fits has one fit."""
    x0, x1, y0, y1 = region
    if not corners.size:
        return True
    xs, ys = corners[..., 0], corners[..., 1]
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    return bool(np.all(np.abs(xs) <= half[0] - EDGE_MARGIN) and
                np.all(np.abs(ys) <= half[1] - EDGE_MARGIN) and xs.min() >= x0 and
                xs.max() <= x1 and ys.min() >= y0 and ys.max() <= y1)


# Dense tables (issue 17): blocks per category, each placed at the nearest raster point where
# it fits, split when it does not (test_layouts).
RASTER_STEP = 0.02  # m between the anchors a block is tried at
MAX_BLOCK_ROWS = 4  # a block is tried as 1..this many rows (or columns) of its objects
BLOCK_GAP = 0.02  # m between blocks, and between the objects of one


def dense_layout(labels, origins, rng, reach=None, region=None,
                 failures: list | None = None) -> list[Slot] | None:
    """A tidy layout for a crowded table: each category a block of rows (or columns) of
    evenly spaced objects, elongated ones parallel and pointing one way, every block at the
    raster point nearest where its objects stand at which it fits the table, keeps clear of
    the blocks placed before it, and (reach given) lies within reach of every object of its
    class that it is for. A block that fits nowhere is split in two by where its objects
    stand (so a category whose objects lie before two arms gets a block at each), down to
    single objects; None when even one object fits nowhere, its label (and where it stands)
    appended to `failures`.

    labels: the objects to lay out; origins: where each stands (xy), None for one that is not
    on the table (an imagined extra); reach(pick_xy, place_xy) -> bool. Bounded: at most
    2 len(labels) blocks, each tried at 2 MAX_BLOCK_ROWS shapes and the raster's points."""
    labels = list(labels)
    if not labels:
        return []
    x0, x1, y0, y1 = region or TABLE_REGION
    catalogue = load_catalogue()
    order = list(catalogue)
    origins = list(origins) if origins is not None else [None] * len(labels)
    tokens = sorted(zip(labels, origins), key=lambda t: order.index(t[0]))
    by_category: dict[str, list] = {}
    for token in tokens:
        by_category.setdefault(catalogue[token[0]].category, []).append(token)
    pending = sorted(by_category.values(), key=len, reverse=True)  # the biggest first
    heading = math.pi / 2 + (math.pi if rng.integers(2) else 0.0)
    xs = np.arange(x0 + RASTER_STEP / 2, x1, RASTER_STEP)
    ys = np.arange(y0 + RASTER_STEP / 2, y1, RASTER_STEP)
    raster = np.array([(x, y) for x in xs for y in ys])
    placed: list[Slot] = []
    for _ in range(2 * len(labels)):  # each pass places a block or splits one
        if not pending:
            return placed
        block = pending.pop(0)
        slots = _place_block(block, placed, raster, heading, rng, reach, (x0, x1, y0, y1))
        if slots is not None:
            placed += slots
        elif len(block) > 1:
            pending[:0] = _split_by_origin(block)
        else:
            label, origin = block[0]
            if failures is not None:
                failures.append((label, origin))
            return None
    return placed if not pending else None


def _place_block(block, placed, raster, heading, rng, reach, region) -> list[Slot] | None:
    """The block's objects as rows (or columns) at the raster point nearest their mean
    origin where every slot fits, none overlaps `placed`, and each is reached from every
    origin of its class in the block (a class none of whose objects stands within reach:
    from the slot itself). The table and clearance tests run on every raster point at once
    (corner arrays); the exact overlap and the reach tests only where those pass."""
    known = [o for _, o in block if o is not None]
    centre = np.mean(known, axis=0) if known else np.zeros(2)
    by_distance = raster[np.argsort(np.linalg.norm(raster - centre, axis=1))]
    origins_of: dict[str, list] = {}
    for label, origin in block:
        if origin is not None:
            origins_of.setdefault(label, []).append(origin)
    items = [label for label, _ in block]
    shapes = [(rows, along_x) for rows in range(1, min(MAX_BLOCK_ROWS, len(items)) + 1)
              for along_x in (True, False)]
    first = int(rng.integers(2))  # rows or columns first, seeded
    shapes.sort(key=lambda s: (s[0], s[1] != bool(first)))
    placed_corners = [_corners(s) for s in placed]
    boxes = np.array([(c[:, 0].min(), c[:, 0].max(), c[:, 1].min(), c[:, 1].max())
                      for c in placed_corners]).reshape(-1, 4)
    x0, x1, y0, y1 = region
    half = np.array(TABLE_SIZE) / 2 - EDGE_MARGIN
    lo = np.maximum([x0, y0], -half)
    hi = np.minimum([x1, y1], half)
    for rows, along_x in shapes:
        relative = _rows(items, rows, along_x, heading)
        local = np.array([_corners(Slot(l, o, yaw)) for l, o, yaw in relative])  # (n, 4, 2)
        # Every raster point at once: all corners on the table, inside the region.
        corners = by_distance[:, None, None, :] + local[None]  # (anchors, n, 4, 2)
        inside = np.all((corners >= lo) & (corners <= hi), axis=(1, 2, 3))
        candidates = by_distance[inside]
        if len(candidates) and len(boxes):
            # Axis-aligned boxes of each slot against each placed one (BLOCK_GAP apart): the
            # exact test only where some pair's boxes meet.
            c = corners[inside]
            slot_boxes = np.stack([c[..., 0].min(-1), c[..., 0].max(-1),
                                   c[..., 1].min(-1), c[..., 1].max(-1)], -1)  # (a, n, 4)
            meet = ((slot_boxes[:, :, None, 0] < boxes[None, None, :, 1] + BLOCK_GAP) &
                    (slot_boxes[:, :, None, 1] > boxes[None, None, :, 0] - BLOCK_GAP) &
                    (slot_boxes[:, :, None, 2] < boxes[None, None, :, 3] + BLOCK_GAP) &
                    (slot_boxes[:, :, None, 3] > boxes[None, None, :, 2] - BLOCK_GAP))
        else:
            meet = np.zeros((len(candidates), len(local), 0), bool)
        # Boxes square to the table are their own bounding boxes: meeting ones overlap.
        square = all(_square(yaw) for _, _, yaw in relative) and all(_square(p.yaw)
                                                                    for p in placed)
        meets = meet.any(axis=(1, 2))  # the anchors with a pair to test (argwhere is slow)
        for a, anchor in enumerate(candidates):
            if meets[a] and (square or any(obbs_overlap(local[i] + anchor, placed_corners[j],
                                                        BLOCK_GAP)
                                           for i, j in np.argwhere(meet[a]))):
                continue
            slots = [Slot(l, (float(anchor[0] + o[0]), float(anchor[1] + o[1])),
                          float(yaw % (2 * math.pi))) for l, o, yaw in relative]
            if reach is not None and not all(
                    all(reach(o, s.xy) for o in origins_of[s.label]) if s.label in origins_of
                    else reach(s.xy, s.xy) for s in slots):
                continue
            return slots
    return None


def _square(yaw: float) -> bool:
    return abs(math.remainder(yaw, math.pi / 2)) < 1e-9


def _rows(items, rows: int, along_x: bool, heading: float) -> list:
    """items in `rows` lines (along x, or along y), stacked across BLOCK_GAP apart and
    centred on 0: [(label, (dx, dy), yaw)]."""
    per_row = math.ceil(len(items) / rows)
    lines = [_line(items[k:k + per_row], along_x, BLOCK_GAP, heading if along_x else
                   heading - math.pi / 2) for k in range(0, len(items), per_row)]
    sizes = [size[1] if along_x else size[0] for _, size in lines]
    cursor = -(sum(sizes) + BLOCK_GAP * (len(lines) - 1)) / 2
    out = []
    for (line, _), size in zip(lines, sizes):
        centre = cursor + size / 2
        out += [(label, (ox, oy + centre) if along_x else (ox + centre, oy), yaw)
                for label, (ox, oy), yaw in line]
        cursor += size + BLOCK_GAP
    return out


def _split_by_origin(block) -> list[list]:
    """Two parts of a block, split at the widest gap between its objects' origins along the
    axis they spread most along (objects with no origin to the smaller part), each kept in
    catalogue order."""
    known = [t for t in block if t[1] is not None]
    unknown = [t for t in block if t[1] is None]
    if len(known) >= 2:
        xy = np.array([t[1] for t in known], float)
        axis = int(np.argmax(xy.max(axis=0) - xy.min(axis=0)))
        known.sort(key=lambda t: t[1][axis])
        # At the widest gap between neighbours along it: objects before two arms part there.
        cut = 1 + int(np.argmax(np.diff([t[1][axis] for t in known])))
        a, b = known[:cut], known[cut:]
    else:
        a, b = known, []
    for t in unknown:
        (a if len(a) <= len(b) else b).append(t)
    order = list(load_catalogue())
    return [sorted(h, key=lambda t: order.index(t[0])) for h in (a, b) if h]
