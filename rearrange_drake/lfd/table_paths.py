"""The LfD path of one move on the table: from the package's oriented datasets (paper Alg. 2),
between an object's pick and place grasp points."""

import functools
import math

import numpy as np

from rearrange_drake.lfd.datasets import choose_dataset, shipped_dataset
from rearrange_drake.lfd.relevance import LfdConfig, generate_path_from, ranking
from rearrange_drake.lfd.tpgmm import TaskFrame
from rearrange_drake.models import TABLE_SIZE

MIN_LFD_DISTANCE = 0.03  # m: shorter moves go straight
PATH_POINTS = 25  # LfD path samples kept for the schedule
PATH_EDGE_MARGIN = 0.02  # m: a carried path stays this far inside the table's edge
PATH_END_TOLERANCE = 0.02  # m: a usable path ends this close to the pick and the place
_HALF_TABLE = np.array(TABLE_SIZE) / 2 - PATH_EDGE_MARGIN
PATH_CONFIG = LfdConfig(workspace=(-_HALF_TABLE, _HALF_TABLE), end_tolerance=PATH_END_TOLERANCE)


def lfd_path(start_xy, goal_xy, n: int = PATH_POINTS) -> np.ndarray:
    """A human-like path in the table plane from the package's oriented datasets (Alg. 2):
    the dataset for the move's direction and length, the other length if that path would leave
    the table; its ends then pinned exactly to start and goal."""
    start_xy, goal_xy = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    d = float(np.linalg.norm(goal_xy - start_xy))
    if d < MIN_LFD_DISTANCE:
        return np.linspace(start_xy, goal_xy, n)
    heading = math.atan2(*(goal_xy - start_xy)[::-1])
    name = choose_dataset(start_xy, goal_xy)
    direction, length = name.rsplit("_", 1)
    other = f"{direction}_{'long' if length == 'short' else 'short'}"
    frames = [TaskFrame.planar(start_xy, heading), TaskFrame.planar(goal_xy, heading)]
    names = (name, other)
    datasets = [list(shipped_dataset(n)) for n in names]
    path = generate_path_from(datasets, frames, PATH_CONFIG,
                              ranked_of=lambda k: dataset_ranking(names[k]))[0].path
    s = np.linspace(0.0, 1.0, len(path))[:, None]
    path = path + (1 - s) * (start_xy - path[0]) + s * (goal_xy - path[-1])
    keep = np.linspace(0, len(path) - 1, n).round().astype(int)
    return path[keep]


@functools.cache
def dataset_ranking(name: str) -> tuple:
    """The capacities (and their weight curves) a shipped dataset's paths mix under
    PATH_CONFIG (lfd.relevance.ranking), chosen once per process: the cross-validation
    depends on the demonstrations alone, not on the move, and is most of a path's cost
    (test_tpgmm: test_table_paths_choose_each_datasets_capacities_once). Keyed by the name
    alone: PATH_CONFIG and the shipped datasets are not to be changed in a running process,
    and the configs it hands out are shared (its curves read-only)."""
    members, curves = ranking(list(shipped_dataset(name)), PATH_CONFIG)
    curves.flags.writeable = False  # shared by every path of the process
    return tuple(members), curves
