"""Demonstrations, their task frames, and the datasets the planner chooses between.

Units are metres and seconds in the table frame for the package's own data; the paper's mouse
drawings live in [-1, 1]^2 and are read by `load_paper_demos` for benchmarks only.
"""

import dataclasses as dc
import math
from pathlib import Path

import numpy as np

from rearrange_drake.lfd.tpgmm import TaskFrame

DIRECTION_POINTS = 20  # a frame's orientation: the direction of the first/last 20 points


@dc.dataclass
class Demonstration:
    t: np.ndarray  # (T,)
    x: np.ndarray  # (T, d)
    frames: list  # [TaskFrame]: start, goal (and any others), constant over the demonstration
    name: str = ""

    @property
    def data(self) -> np.ndarray:
        return np.column_stack([self.t, self.x])

    @property
    def dim(self) -> int:
        return self.x.shape[1]


def path_direction(points: np.ndarray, at_start: bool, n: int = DIRECTION_POINTS) -> float:
    """Heading (rad) of the first or last n points of a path."""
    seg = points[:n] if at_start else points[-n:]
    d = seg[-1] - seg[0]
    if np.linalg.norm(d) < 1e-12:
        d = points[-1] - points[0]
    return math.atan2(d[1], d[0])


def start_goal_frames(x: np.ndarray, start_angle=None, goal_angle=None) -> list:
    """Start and goal frames of a path: at its ends, rotated along its initial/final heading
    (or the given angles)."""
    dim = x.shape[1]
    a0 = path_direction(x[:, :2], True) if start_angle is None else start_angle
    a1 = path_direction(x[:, :2], False) if goal_angle is None else goal_angle
    return [TaskFrame.planar(x[0], a0, dim), TaskFrame.planar(x[-1], a1, dim)]


def demonstration_from_path(x: np.ndarray, duration: float = None, name: str = "") -> Demonstration:
    x = np.asarray(x, float)
    t = np.linspace(0.0, 1.0 if duration is None else duration, len(x))
    return Demonstration(t, x, start_goal_frames(x), name)


# ---------------------------------------------------------------- datasets

@dc.dataclass
class DatasetKey:
    direction: str  # "left_to_right" | "right_to_left" | "mixed"
    length: str  # "short" | "long"


def movement_direction(start_xy, goal_xy) -> str:
    """Which oriented dataset a move belongs to: by where it starts relative to its goal."""
    return "left_to_right" if goal_xy[0] >= start_xy[0] else "right_to_left"


def load_paper_demos(folder) -> list[Demonstration]:
    """The paper's mouse demonstrations (shared/data/paper_demos/<set>), in their [-1, 1]^2 units.

    Each `sampleN_Data.txt` is 3 x T (time, x, y). The stored A matrices are not rotations; the
    frames are rebuilt as proper rotations from the same first/last-20-point directions.
    """
    folder = Path(folder)
    files = sorted(folder.glob("sample*_Data.txt"), key=lambda p: int(p.stem[6:-5]))
    if not files:
        raise FileNotFoundError(f"{folder}: no sampleN_Data.txt files")
    demos = []
    for path in files:
        raw = np.loadtxt(path, delimiter=",")
        if raw.ndim != 2 or raw.shape[0] != 3:
            raise ValueError(f"{path}: expected 3 rows (t, x, y), got shape {raw.shape}")
        x = raw[1:].T
        demos.append(Demonstration(raw[0] - raw[0, 0], x, start_goal_frames(x), path.stem))
    return demos
