"""Instance segmenters: each turns a frame into (mask, class, score) detections.

- GeometricSegmenter (default): no simulator labels, no weights. Objects are what stands above
  the table plane; instances are connected components; a component that no single class
  explains is split along colour regions, choosing the grouping of regions that the class
  descriptors explain best (a bounded search).
- GroundTruthSegmenter: instances and classes from the renderer's label image (the reference).
"""

import dataclasses as dc
import itertools

import cv2
import numpy as np

from rearrange_drake.perception.descriptors import (Descriptor, classify, colour_histogram,
                                                     load_descriptors, measure)
from rearrange_drake.perception.table import TableView

MIN_AREA_PX = 25  # smaller blobs are noise
ACCEPT_DISTANCE = 2.5  # a blob this close to a class descriptor is one object
MAX_DISTANCE = 12.0  # farther than this from every class: not a catalogue object
MAX_REGIONS = 8  # colour regions considered when splitting one blob
MAX_PARTITIONS = 5000  # groupings tried per blob, at most
OBJECT_PENALTY = 1.0  # added per object, so a split must explain the blob clearly better
HEIGHT_STEP = 0.004  # m between neighbouring pixels: an edge between objects (or parts)
COLOUR_STEP = 18.0  # Lab units between neighbouring pixels: a colour edge


@dc.dataclass
class Detection:
    mask: np.ndarray  # bool (H, W)
    label: str
    score: float
    distance: float


def _describe(mask, view: TableView, rgb) -> Descriptor:
    points, heights, colours = view.pixels(mask, rgb)
    return measure(points[:, :2], heights, colours)


class GeometricSegmenter:
    def __init__(self, descriptors: dict[str, Descriptor] | None = None):
        self.descriptors = descriptors or load_descriptors()

    def segment(self, rgb: np.ndarray, view: TableView) -> list[Detection]:
        fg = view.foreground.astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
        detections = []
        for k in range(1, n):
            if stats[k, cv2.CC_STAT_AREA] < MIN_AREA_PX:
                continue
            blob = labels == k
            label, dist, score = classify(_describe(blob, view, rgb), self.descriptors)
            if dist <= ACCEPT_DISTANCE:
                detections.append(Detection(blob, label, score, dist))
                continue
            parts = self._split(blob, rgb, view)
            if parts is None:
                if dist <= MAX_DISTANCE:
                    detections.append(Detection(blob, label, score, dist))
                continue
            detections.extend(parts)
        return detections

    # ------------------------------------------------------------ splitting touching objects

    def _regions(self, blob, rgb, view) -> list[np.ndarray]:
        """Regions of a blob that no object straddles: the blob is cut along height steps and
        colour steps, the uncut parts seed a watershed on the colour image that hands the cut
        pixels back, and the smallest regions join a neighbour until at most MAX_REGIONS stay.
        """
        x0, y0, w, h = cv2.boundingRect(blob.astype(np.uint8))
        x0, y0 = max(x0 - 1, 0), max(y0 - 1, 0)
        box = (slice(y0, y0 + h + 2), slice(x0, x0 + w + 2))
        crop = blob[box]
        kernel = np.ones((3, 3), np.uint8)
        height = np.where(crop, np.nan_to_num(view.height[box]), 0).astype(np.float32)
        step = cv2.morphologyEx(height, cv2.MORPH_GRADIENT, kernel) > HEIGHT_STEP
        colour = np.ascontiguousarray(rgb[box]).astype(np.uint8)
        lab = cv2.cvtColor(colour, cv2.COLOR_RGB2LAB).astype(np.float32)
        contrast = np.max([cv2.morphologyEx(lab[..., c], cv2.MORPH_GRADIENT, kernel)
                           for c in range(3)], axis=0) > COLOUR_STEP
        interior = (crop & ~step & ~contrast & ~_concave_cuts(crop)).astype(np.uint8)
        n, seeds, stats, _ = cv2.connectedComponentsWithStats(interior, connectivity=4)
        keep = [j for j in range(1, n) if stats[j, cv2.CC_STAT_AREA] >= MIN_AREA_PX]
        if len(keep) < 2:
            return []
        keep = sorted(keep, key=lambda j: -stats[j, cv2.CC_STAT_AREA])[:MAX_REGIONS]
        markers = np.zeros(crop.shape, np.int32)
        markers[~crop] = 1  # outside the blob
        for k, j in enumerate(keep):
            markers[seeds == j] = k + 2
        flooded = cv2.watershed(cv2.cvtColor(colour, cv2.COLOR_RGB2BGR), markers)
        # Blob pixels left to no seed (watershed ridges, -1, and those the outside's flood took
        # across a weak edge) go to a seed next to them, grown a pixel at a time: lost to all,
        # they cut touching regions apart and the regions of two objects lying against each
        # other (scissors against a fork) are never grouped (test_perception:
        # test_scissors_against_a_fork_are_two_objects).
        lost = crop & (flooded < 2)
        for _ in range(max(crop.shape)):  # bounded: each pass reaches a pixel further
            if not lost.any():
                break
            grown = cv2.dilate(np.where(flooded > 1, flooded, 0).astype(np.float32), kernel)
            take = lost & (grown > 1)
            if not take.any():
                break
            flooded[take] = grown[take].astype(np.int32)
            lost &= ~take
        full = []
        for k in range(len(keep)):
            region = (flooded == k + 2) & crop
            if region.any():
                m = np.zeros(blob.shape, bool)
                m[box] = region
                full.append(m)
        return full

    def _split(self, blob, rgb, view) -> list[Detection] | None:
        regions = self._regions(blob, rgb, view)
        if len(regions) < 2:
            return None
        kernel = np.ones((3, 3), np.uint8)
        grown = [cv2.dilate(r.astype(np.uint8), kernel) > 0 for r in regions]
        adjacent = {(i, j) for i, j in itertools.combinations(range(len(regions)), 2)
                    if np.any(grown[i] & regions[j])}
        stats = [_RegionStats.of(r, view, rgb) for r in regions]
        cache: dict[frozenset, tuple] = {}

        def group_cost(group: frozenset):
            if group not in cache:
                label, dist, score = classify(_RegionStats.merge([stats[i] for i in group]),
                                              self.descriptors)
                cache[group] = (dist, label, score)
            return cache[group]

        best = None
        for n, partition in enumerate(_connected_partitions(len(regions), adjacent)):
            if n >= MAX_PARTITIONS:
                break
            cost = sum(group_cost(g)[0] + OBJECT_PENALTY for g in partition)
            if best is None or cost < best[0]:
                best = (cost, partition)
        if best is None or len(best[1]) < 2:
            return None
        out = []
        for group in best[1]:
            mask = np.logical_or.reduce([regions[i] for i in group])
            label, dist, score = classify(_describe(mask, view, rgb), self.descriptors)
            if dist <= MAX_DISTANCE:
                out.append(Detection(mask, label, score, dist))
        return out


@dc.dataclass
class _RegionStats:
    """What a group's descriptor needs, additive over regions: hull points, colour counts."""
    hull: np.ndarray  # (n, 2) metric xy of the region's convex hull
    counts: np.ndarray  # colour histogram counts
    height: float  # 95th percentile height
    pixels: int

    @classmethod
    def of(cls, mask, view: TableView, rgb) -> "_RegionStats":
        points, heights, colours = view.pixels(mask, rgb)
        xy = points[:, :2].astype(np.float32)
        hull = cv2.convexHull(xy).reshape(-1, 2)
        return cls(hull, colour_histogram(colours) * len(colours),
                   float(np.percentile(heights, 95)), len(colours))

    @staticmethod
    def merge(stats) -> Descriptor:
        hull = np.concatenate([s.hull for s in stats]).astype(np.float32)
        (_, _), (a, b), _ = cv2.minAreaRect(hull)
        counts = sum(s.counts for s in stats)
        # The group's height: its tallest region's, unless that region is a sliver.
        height = max(s.height for s in stats if s.pixels >= 0.1 * max(t.pixels for t in stats))
        return Descriptor("", float(max(a, b)), float(min(a, b)), height,
                          (counts / max(counts.sum(), 1.0)).tolist())


DEFECT_DEPTH_PX = 4.0  # a concavity of the outline this deep may be where two objects meet
MAX_DEFECTS = 4  # the deepest ones, whose pairs are cut (at most 6 cuts)


def _concave_cuts(mask: np.ndarray) -> np.ndarray:
    """Lines joining the deepest concavities of a blob's outline: two objects pressed together
    leave a notch on each side of where they meet, with no height or colour step between
    them (two remotes of one colour). The lines only add cuts; the partition search still
    keeps together what one class explains best."""
    cuts = np.zeros(mask.shape, np.uint8)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    if not contours:
        return cuts.astype(bool)
    contour = max(contours, key=len)
    if len(contour) < 8:
        return cuts.astype(bool)
    hull = cv2.convexHull(contour, returnPoints=False)
    try:
        defects = cv2.convexityDefects(contour, hull)
    except cv2.error:  # a self-touching outline
        return cuts.astype(bool)
    if defects is None:
        return cuts.astype(bool)
    deep = sorted((d for d in defects.reshape(-1, 4) if d[3] / 256.0 >= DEFECT_DEPTH_PX),
                  key=lambda d: -d[3])[:MAX_DEFECTS]
    points = [tuple(int(v) for v in contour[d[2], 0]) for d in deep]
    for a, b in itertools.combinations(points, 2):
        cv2.line(cuts, a, b, 1, thickness=1)
    return cuts.astype(bool)


def _connected_partitions(n: int, adjacent: set):
    """Every partition of regions 0..n-1 into groups that are connected in the adjacency."""
    def connected(group) -> bool:
        group = list(group)
        seen, todo = {group[0]}, [group[0]]
        while todo:
            a = todo.pop()
            for b in group:
                if b not in seen and ((a, b) in adjacent or (b, a) in adjacent):
                    seen.add(b)
                    todo.append(b)
        return len(seen) == len(group)

    def rec(items):
        if not items:
            yield []
            return
        first, rest = items[0], items[1:]
        for k in range(len(rest) + 1):
            for others in itertools.combinations(rest, k):
                group = frozenset((first,) + others)
                if not connected(group):
                    continue
                remaining = [r for r in rest if r not in others]
                for tail in rec(remaining):
                    yield [group] + tail

    yield from rec(list(range(n)))


class GroundTruthSegmenter:
    """Masks and classes from the label image; `label_classes` maps render labels to classes."""

    def __init__(self, label_classes: dict[int, str]):
        self.label_classes = dict(label_classes)

    def segment(self, label_image: np.ndarray, view: TableView | None = None) -> list[Detection]:
        if label_image.ndim == 3:
            label_image = label_image[..., 0]
        out = []
        for value, label in sorted(self.label_classes.items()):
            mask = label_image == value
            if view is not None:
                mask &= view.foreground  # the visible part above the table, as perception sees
            if mask.sum() >= MIN_AREA_PX:
                out.append(Detection(mask, label, 1.0, 0.0))
        return out
