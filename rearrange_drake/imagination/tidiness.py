"""How tidy an arrangement looks, in [0, 1]: the mean of six terms, each in [0, 1].

- alignment: headings close to the table's axes (objects with a direction or a long side)
- orientation: objects of one class point the same way
- spacing: gaps to the nearest neighbour are even (1 / (1 + their coefficient of variation))
- grouping: an object's nearest neighbour is of its category
- margins: footprints keep 5 cm from the table edge
- separation: no footprints overlap
"""

import math

import numpy as np

from rearrange_drake.geometry import obb_corners, obbs_overlap, yaw_error
from rearrange_drake.imagination.footprints import footprint
from rearrange_drake.models import TABLE_SIZE, load_catalogue

MARGIN = 0.05
ALIGN_TOLERANCE = math.radians(10)


def tidiness_terms(items) -> dict[str, float]:
    """items: [(label, (x, y), yaw)]."""
    catalogue = load_catalogue()
    items = list(items)
    if len(items) == 0:
        return {k: 1.0 for k in ("alignment", "orientation", "spacing", "grouping", "margins",
                                 "separation")}
    xy = np.array([i[1] for i in items], float)
    footprints = [footprint(i[0]) for i in items]
    corners = [obb_corners(i[1], f, i[2]) for i, f in zip(items, footprints)]

    directed = [i for i in items if catalogue[i[0]].symmetry != "full"]
    alignment = np.mean([1.0 - min(1.0, yaw_error(y, 0.0, math.pi / 2) / (math.pi / 4))
                         for _, _, y in directed]) if directed else 1.0

    by_class: dict[str, list[float]] = {}
    for label, _, yaw in directed:
        by_class.setdefault(label, []).append(yaw)
    agree = []
    for label, yaws in by_class.items():
        period = catalogue[label].symmetry_period()
        for a in yaws:
            agree.append(np.mean([yaw_error(a, b, period) < ALIGN_TOLERANCE for b in yaws]))
    orientation = float(np.mean(agree)) if agree else 1.0

    if len(items) > 1:
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(items)) * 1e9
        nearest = d.argmin(axis=1)
        gaps = d.min(axis=1)
        spacing = 1.0 / (1.0 + float(np.std(gaps) / max(np.mean(gaps), 1e-9)))
        grouping = float(np.mean([catalogue[items[k][0]].category ==
                                  catalogue[items[nearest[k]][0]].category
                                  for k in range(len(items))]))
        # Only footprints whose circumscribed circles meet can overlap: the exact test runs
        # on those pairs alone (same result; tidiness is scored many times a repair).
        radius = np.array([0.5 * math.hypot(*f) for f in footprints])
        near = d <= radius[:, None] + radius[None]
        overlaps = sum(obbs_overlap(corners[i], corners[j]) for i in range(len(items))
                       for j in range(i) if near[i, j])
        separation = 1.0 - min(1.0, overlaps / len(items))
    else:
        spacing = grouping = separation = 1.0
    half = np.array(TABLE_SIZE) / 2
    margins = float(np.mean([np.all(np.abs(c) <= half - MARGIN) for c in corners]))
    return {"alignment": float(alignment), "orientation": orientation, "spacing": spacing,
            "grouping": grouping, "margins": margins, "separation": separation}


def tidiness(items) -> float:
    return float(np.mean(list(tidiness_terms(items).values())))
