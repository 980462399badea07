"""Candidate: one imagined scene, as an imaginer returns it."""

import dataclasses as dc

import numpy as np

from rearrange_drake.imagination.layouts import Slot


@dc.dataclass
class Candidate:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray | None  # (H, W) m, registered; None for generated images
    prompt: str
    intended: list[Slot] | None = None  # the layout it was drawn from, when known
