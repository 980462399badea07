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

from rearrange_drake.perception.descriptors import Descriptor, classify, load_descriptors, measure
from rearrange_drake.perception.table import TableView

MIN_AREA_PX = 25  # smaller blobs are noise
ACCEPT_DISTANCE = 2.5  # a blob this close to a class descriptor is one object
MAX_DISTANCE = 12.0  # farther than this from every class: not a catalogue object
MAX_REGIONS = 8  # colour regions considered when splitting one blob
MAX_PARTITIONS = 5000  # groupings tried per blob, at most
OBJECT_PENALTY = 1.0  # added per object, so a split must explain the blob clearly better
COLOUR_CLUSTERS = 4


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

    def _regions(self, blob, rgb) -> list[np.ndarray]:
        """Connected regions of similar colour inside a blob (small ones join a neighbour)."""
        pixels = cv2.cvtColor(rgb[blob].reshape(-1, 1, 3).astype(np.uint8),
                              cv2.COLOR_RGB2LAB)[:, 0].astype(np.float32)
        k = min(COLOUR_CLUSTERS, len(pixels))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1.0)
        cv2.setRNGSeed(0)
        _, lab, _ = cv2.kmeans(pixels, k, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
        colour = np.full(blob.shape, -1, int)
        colour[blob] = lab.ravel()
        regions = []
        for c in range(k):
            n, comp = cv2.connectedComponents((colour == c).astype(np.uint8), connectivity=8)
            regions += [comp == j for j in range(1, n)]
        regions.sort(key=lambda r: -r.sum())
        big = [r for r in regions if r.sum() >= MIN_AREA_PX]
        for small in (r for r in regions if r.sum() < MIN_AREA_PX):
            if big:  # give it to the region it touches most
                grown = cv2.dilate(small.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
                big[int(np.argmax([np.sum(grown & b) for b in big]))] |= small
        while len(big) > MAX_REGIONS:  # bounded: merge the smallest into its neighbour
            small = big.pop()
            grown = cv2.dilate(small.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            big[int(np.argmax([np.sum(grown & b) for b in big]))] |= small
        return big

    def _split(self, blob, rgb, view) -> list[Detection] | None:
        regions = self._regions(blob, rgb)
        if len(regions) < 2:
            return None
        grown = [cv2.dilate(r.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0 for r in regions]
        adjacent = {(i, j) for i, j in itertools.combinations(range(len(regions)), 2)
                    if np.any(grown[i] & regions[j])}
        cache: dict[frozenset, tuple] = {}

        def group_cost(group: frozenset):
            if group not in cache:
                mask = np.logical_or.reduce([regions[i] for i in group])
                label, dist, score = classify(_describe(mask, view, rgb), self.descriptors)
                cache[group] = (dist, label, score, mask)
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
            dist, label, score, mask = group_cost(group)
            if dist <= MAX_DISTANCE:
                out.append(Detection(mask, label, score, dist))
        return out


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
