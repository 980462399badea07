"""Reader for the TP-ProMP shooting/sweeping data (paper Table 4), used by benchmarks only.

The files are not redistributed with the package: pass their folder (shared/data/tp_promp).
Each split gives 6 training demonstrations and a held-out one. Only the held-out
demonstration's frames and time stamps are exposed for prediction (`TestCase.frames`); its
trajectory is kept apart in `TestCase.truth` for scoring, and never reaches a model.
"""

import dataclasses as dc
import re
from pathlib import Path

import numpy as np

from rearrange_drake.lfd.demos import Demonstration
from rearrange_drake.lfd.tpgmm import TaskFrame


@dc.dataclass
class Split:
    index: int
    train: list[Demonstration]  # 3-D, mm, frames: puck/net (or dust_pan/teabag) + 2 pair frames
    test_frames: list[TaskFrame]
    test_t: np.ndarray
    truth: np.ndarray  # the held-out trajectory (23, 3): for scoring only
    has_copy_of_test: bool  # an augmented copy of the test demonstration is in the training set


def frame_from_homogeneous(H: np.ndarray) -> TaskFrame:
    """World <- frame transform (4x4) as a TaskFrame on [t, x, y, z]."""
    A = np.eye(4)
    A[1:, 1:] = H[:3, :3]
    b = np.zeros(4)
    b[1:] = H[:3, 3]
    return TaskFrame(A, b)


def _fit_frame(local: np.ndarray, world: np.ndarray) -> TaskFrame:
    """The rigid transform mapping a demonstration's frame coordinates onto its world ones
    (Kabsch); the training demonstrations' own transforms are not stored in the files."""
    lc, wc = local - local.mean(0), world - world.mean(0)
    u, _, vt = np.linalg.svd(wc.T @ lc)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ fix @ vt
    H = np.eye(4)
    H[:3, :3] = rot
    H[:3, 3] = world.mean(0) - rot @ local.mean(0)
    return frame_from_homogeneous(H)


def base_id(identifier) -> str:
    """The demonstration an augmented copy (id ending `_0`, `_1`) was made from."""
    return re.sub(r"_\d+$", "", str(identifier).strip())


def load_splits(path, n_frames: int = 4) -> list[Split]:
    """Splits of shooting.mat or sweeping.mat. n_frames: 2 (objects) or 4 (+ pair frames)."""
    import scipy.io

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file (pass --data shared/data/tp_promp)")
    data = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)["Data"]
    splits = []
    for k, s in enumerate(np.atleast_1d(data)):
        t = np.asarray(s.test_t, float)
        train = []
        for m in range(len(s.train_ID)):
            world = np.asarray(s.train_trajs_global[m], float)
            local = np.asarray(s.train_traj_tp_pmp[m], float)
            frames = [_fit_frame(local[:, 3 * j:3 * j + 3], world) for j in range(n_frames)]
            train.append(Demonstration(t.copy(), world, frames, str(s.train_ID[m]).strip()))
        hts = s.HTs_test_tp_pmp
        test_frames = [frame_from_homogeneous(hts[j]) for j in range(n_frames)]
        copy = base_id(s.test_ID) in {base_id(i) for i in s.train_ID}
        splits.append(Split(k, train, test_frames, t, np.asarray(s.test_traj_global, float), copy))
    return splits
