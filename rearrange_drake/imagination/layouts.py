"""Tidy layout proposals: where each object would sit on a table a person had tidied.

Objects are grouped by category (cutlery, fruit, desk items, ...), each group laid out in a row
or a column with even spacing, elongated objects parallel and pointing the same way, round ones
in line; the whole arrangement keeps a margin to the table edge. Every proposal is a seeded
variation: strategy, group order, orientation, direction, spacing and where it sits.
"""

import dataclasses as dc
import math

import numpy as np

from rearrange_drake.geometry import inside_rectangle, obb_corners, obbs_overlap
from rearrange_drake.models import TABLE_SIZE, load_catalogue

STRATEGIES = ("rows", "columns", "grid", "clusters")
EDGE_MARGIN = 0.05  # m
MAX_PLACEMENT_TRIES = 60  # anchors tried per proposal
ELONGATED = 1.6  # length / width above which an object is laid parallel to its group


@dc.dataclass(frozen=True)
class Slot:
    label: str
    xy: tuple[float, float]
    yaw: float


def _extent(label: str, yaw: float) -> tuple[float, float]:
    length, width = load_catalogue()[label].footprint()
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return c * length + s * width, s * length + c * width


def _is_elongated(label: str) -> bool:
    length, width = load_catalogue()[label].footprint()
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
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    x0, x1, y0, y1 = region or (-half[0], half[0], -half[1], half[1])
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
    for _ in range(MAX_PLACEMENT_TRIES):
        anchor = tries.pop(0) if tries else rng.uniform([x0, y0], [x1, y1])
        anchor = np.asarray(anchor, float) + rng.normal(0, 0.01, 2)
        slots = [Slot(l, (float(anchor[0] + o[0]), float(anchor[1] + o[1])), float(yaw % (2 * math.pi)))
                 for l, o, yaw in relative]
        if all(_fits(s, (x0, x1, y0, y1)) for s in slots) and \
                (accept is None or all(accept(s) for s in slots)) and not _overlapping(slots):
            return slots
    return None


def _clusters(labels, rng, accept, region, anchors, group_anchors) -> list[Slot] | None:
    """Each category its own neat line, placed on its own where it fits (for tables whose
    reachable area is split between arms)."""
    x0, x1, y0, y1 = region
    gap = float(rng.uniform(0.02, 0.04))
    flip = bool(rng.integers(2))
    placed: list[Slot] = []
    for group in _groups(labels, rng):
        along_x = bool(rng.integers(2))
        heading = (math.pi / 2 if along_x else 0.0) + (math.pi if flip else 0.0)
        items, _ = _line(group, along_x, gap, heading)
        here = [group_anchors[label] for label in group if label in group_anchors]
        tries = ([tuple(np.mean(here, axis=0))] if here else []) + list(anchors or [])
        for _ in range(MAX_PLACEMENT_TRIES):
            anchor = np.asarray(tries.pop(0) if tries else rng.uniform([x0, y0], [x1, y1]), float)
            slots = [Slot(l, (float(anchor[0] + o[0]), float(anchor[1] + o[1])),
                          float(yaw % (2 * math.pi))) for l, o, yaw in items]
            if all(_fits(s, region) for s in slots) and \
                    (accept is None or all(accept(s) for s in slots)) and \
                    not _overlapping(placed + slots, gap=0.02):
                placed += slots
                break
        else:
            return None
    return placed


def _corners(slot: Slot) -> np.ndarray:
    return obb_corners(slot.xy, load_catalogue()[slot.label].footprint(), slot.yaw)


def _fits(slot: Slot, region) -> bool:
    x0, x1, y0, y1 = region
    corners = _corners(slot)
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    return (inside_rectangle(corners, half, EDGE_MARGIN) and corners[:, 0].min() >= x0
            and corners[:, 0].max() <= x1 and corners[:, 1].min() >= y0
            and corners[:, 1].max() <= y1)


def _overlapping(slots, gap: float = 0.005) -> bool:
    corners = [_corners(s) for s in slots]
    return any(obbs_overlap(corners[i], corners[j], gap)
               for i in range(len(slots)) for j in range(i))
