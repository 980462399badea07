"""Catalogue footprints as imagination asks for them: the same (length, width) as
ObjectClass.footprint(), worked out once per class. Layout proposals, repairs and tidiness ask
for them tens of thousands of times a table, and each answer walks the class's parts.
"""

import math

from rearrange_drake.models import load_catalogue

# label -> (the catalogue's class object, its footprint): an answer is reused only for the
# very class object it was worked out from, so a catalogue loaded anew is measured anew
# (test_imagination_work: test_footprints_are_the_catalogues).
_FOOTPRINTS: dict = {}


def footprint(label: str) -> tuple[float, float]:
    """The footprint (x, y extent, m) of the catalogue's `label` class."""
    cls = load_catalogue()[label]
    known = _FOOTPRINTS.get(label)
    if known is None or known[0] is not cls:
        known = _FOOTPRINTS[label] = (cls, cls.footprint())
    return known[1]


def radius(label: str) -> float:
    """Half the footprint's diagonal: no corner lies farther from the object's centre."""
    length, width = footprint(label)
    return 0.5 * math.hypot(length, width)


# Rounding in the corners and their projections is some 1e-16 m; this much more than the
# bound below leaves far_apart no case that geometry.obbs_overlap could answer otherwise.
FAR_MARGIN = 1e-9  # m


def far_apart(xy_a, radius_a: float, xy_b, radius_b: float, gap: float) -> bool:
    """Whether two footprints (centres and radii) lie so far apart that
    geometry.obbs_overlap(a, b, gap) is False whatever their yaws, so that it need not run:
    their centres more than sqrt(2) (radius_a + radius_b + gap) apart. One of a's two edge
    normals then takes at least 1/sqrt(2) of the centres' distance, more than both boxes'
    projections on it (each at most its radius) plus the gap, and separates them. Not the
    circles' own bound: obbs_overlap's gap is tested along the edge normals alone, which
    calls boxes closer than the gap across a corner (test_imagination_work:
    test_far_apart_footprints_never_overlap)."""
    dx, dy = xy_b[0] - xy_a[0], xy_b[1] - xy_a[1]
    bound = math.sqrt(2.0) * (radius_a + radius_b + gap) + FAR_MARGIN
    return dx * dx + dy * dy > bound * bound
