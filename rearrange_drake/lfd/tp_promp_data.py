"""Reader for the TP-ProMP shooting/sweeping data (paper Table 4), used by benchmarks only.

The files are not redistributed with the package: pass their folder (shared/data/tp_promp).
Each split gives 6 training demonstrations, a validation one and a held-out one. Only the
held-out demonstration's frames and time stamps are exposed for prediction
(`Split.test_frames`, `Split.test_t`); its trajectory is kept apart in `Split.truth` for
scoring, and never reaches a model. The validation demonstration (`Split.validation`) may
serve model selection, except where it is an augmented copy of the held-out one
(`Split.validation_is_test_copy`, 8 sweeping splits): there it is None.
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
    validation: Demonstration | None = None  # None where it is a copy of the test one
    validation_is_test_copy: bool = False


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


def pair_frame(origin, towards) -> np.ndarray:
    """The data's object-pair frame (world <- frame, 4x4): at `origin`, its x axis towards the
    other object, y = unit(e_x cross x), z = x cross y (it reproduces every split's
    `HTs_test_tp_pmp` from its `HTs_test_tp_gmm`: test_pair_frames_rebuild_the_files)."""
    x = np.asarray(towards, float) - np.asarray(origin, float)
    x /= np.linalg.norm(x)
    y = np.cross([1.0, 0.0, 0.0], x)
    y /= np.linalg.norm(y)
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = np.column_stack([x, y, np.cross(x, y)]), origin
    return H


def four_frames(objects: np.ndarray) -> np.ndarray:
    """The 2 object frames (2, 4, 4) and the 2 pair frames built from their origins."""
    a, b = objects[0][:3, 3], objects[1][:3, 3]
    return np.stack([objects[0], objects[1], pair_frame(a, b), pair_frame(b, a)])


def load_splits(path, n_frames: int = 4) -> list[Split]:
    """Splits of shooting.mat or sweeping.mat. n_frames: 2 (objects) or 4 (+ pair frames)."""
    import scipy.io

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file (pass --data shared/data/tp_promp)")
    data = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)["Data"]
    return splits_from_records(np.atleast_1d(data), n_frames)


def splits_from_records(records, n_frames: int = 4) -> list[Split]:
    """Splits from records holding the files' fields (a .mat struct, or
    `lfd.synthetic.records()`)."""
    splits = []
    for k, s in enumerate(records):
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
        val_copy = base_id(s.validation_ID) == base_id(s.test_ID)
        validation = None
        if not val_copy:  # a copy of the test demonstration would show a selection the answer
            hts_val = four_frames(np.asarray(s.HTs_validation, float))
            validation = Demonstration(t.copy(), np.asarray(s.validation_traj_global, float),
                                       [frame_from_homogeneous(hts_val[j])
                                        for j in range(n_frames)], str(s.validation_ID).strip())
        splits.append(Split(k, train, test_frames, t, np.asarray(s.test_traj_global, float),
                            copy, validation, val_copy))
    return splits
