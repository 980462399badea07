"""A second data set in the Table 4 split format, of another character, from a seeded generator.

Table 4's data (shared/data/tp_promp) are 23-point motions between two objects whose frames are
translation-only, best fitted by 2 Gaussians. This one is a 3-D "circle, carry and insert" task
of 120 points between two objects whose frames are rotated (a yaw anywhere in [0, 2 pi), a tilt
up to 0.25 rad), with a loop that needs more states:

- it circles object A on a loop drawn in A's own frame and closes above A;
- it comes down onto object B along B's -x axis with a small sideways wiggle, in B's frame;
- between them (42-58 % of the phase) it blends from one to the other.

Each demonstration draws its own shape sizes (10 % spread), timing (a monotone phase warp) and
a smooth hand drift of a few mm. Units: mm. The pair frames (as in the Table 4 files) are built
from the object origins.
`DEMONSTRATIONS` distinct demonstrations; `SPLITS` splits, each 6 training demonstrations, one
validation and one test demonstration, all different (no augmented copies).

`records()` gives the splits as records with the fields of shared/data/tp_promp's files (those
`tp_promp_data.splits_from_records` reads, and the validation fields); `write_mat(path)` writes
them in that file format (`python -m rearrange_drake.lfd.synthetic OUT.mat`), which
`tp_promp_data.load_splits` reads back to the same splits.
"""

import argparse
import math
import types

import numpy as np

from rearrange_drake.lfd.tp_promp_data import pair_frame

SEED = 20250116
DEMONSTRATIONS = 16
POINTS = 120
SPLITS = 100
TRAIN = 6
OBJECTS = ("cup", "tray")


def rotation(yaw: float, tilt: float, tilt_axis: float) -> np.ndarray:
    """A yaw about z after a tilt of `tilt` rad about a horizontal axis at angle `tilt_axis`."""
    axis = np.array([math.cos(tilt_axis), math.sin(tilt_axis), 0.0])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    tilt_rot = np.eye(3) + math.sin(tilt) * k + (1 - math.cos(tilt)) * k @ k
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ tilt_rot


def homogeneous(rot: np.ndarray, origin) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = rot, origin
    return H


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3 - 2 * s)


def demonstration(rng, n: int = POINTS):
    """One demonstration: its world path (n, 3) and its 4 frames (4, 4, 4): A, B, A->B, B->A."""
    rot_a = rotation(rng.uniform(0, 2 * math.pi), rng.uniform(-0.25, 0.25),
                     rng.uniform(0, 2 * math.pi))
    rot_b = rotation(rng.uniform(0, 2 * math.pi), rng.uniform(-0.25, 0.25),
                     rng.uniform(0, 2 * math.pi))
    o_a = rng.uniform([-300, -300, 0], [300, 300, 100])
    heading, distance = rng.uniform(0, 2 * math.pi), rng.uniform(300, 500)
    o_b = o_a + [distance * math.cos(heading), distance * math.sin(heading),
                 rng.uniform(-80, 80)]
    frames = np.stack([homogeneous(rot_a, o_a), homogeneous(rot_b, o_b), pair_frame(o_a, o_b),
                       pair_frame(o_b, o_a)])
    # Shape sizes (mm), each with the demonstrator's 10 % spread.
    radius, lift, approach, above, wiggle = (np.array([70.0, 110.0, 160.0, 90.0, 30.0])
                                             * (1 + 0.1 * rng.standard_normal(5)))
    u = np.linspace(0.0, 1.0, n)
    s = u + rng.uniform(-0.15, 0.15) * u * (1 - u)  # a monotone timing warp
    # Round object A and up, in A's frame: a loop that closes above A.
    sa = np.clip(s / 0.45, 0, 1)
    in_a = np.column_stack([radius * np.sin(2 * math.pi * sa),
                            radius * (1 - np.cos(2 * math.pi * sa)) / 2, lift * _smoothstep(sa)])
    # Down onto object B along its -x axis, wiggling sideways, in B's frame.
    sb = np.clip((s - 0.55) / 0.45, 0, 1)
    in_b = np.column_stack([-approach * (1 - sb) ** 2,
                            wiggle * np.sin(2 * math.pi * sb) * (1 - sb), above * (1 - sb)])
    blend = _smoothstep((s - 0.42) / 0.16)[:, None]
    world = (1 - blend) * (in_a @ rot_a.T + o_a) + blend * (in_b @ rot_b.T + o_b)
    # A slow hand drift: three smooth modes, pinned to zero at both ends.
    drift = sum(np.outer(np.sin(math.pi * (k + 1) * u), rng.normal(0, 3.0, 3)) for k in range(3))
    return world + drift, frames


def _local(world: np.ndarray, H: np.ndarray) -> np.ndarray:
    """x_frame = inv(H) x_world, the data's frame convention."""
    return (world - H[:3, 3]) @ H[:3, :3]


def records(seed: int = SEED, n_demos: int = DEMONSTRATIONS, n_splits: int = SPLITS,
            n_points: int = POINTS) -> list:
    """The splits as records with the Table 4 files' fields (see the module docstring)."""
    if n_demos < TRAIN + 2:
        raise ValueError(f"{n_demos} demonstrations: a split needs {TRAIN + 2}")
    rng = np.random.default_rng(seed)
    demos = [demonstration(rng, n_points) for _ in range(n_demos)]
    ids = [f"synth{k:03d}" for k in range(n_demos)]
    t = np.linspace(0.0, 1.0, n_points)
    out = []
    for _ in range(n_splits):
        pick = rng.permutation(n_demos)[:TRAIN + 2]
        train, val, test = pick[:TRAIN], pick[TRAIN], pick[TRAIN + 1]
        tp_pmp = np.stack([np.concatenate([_local(demos[m][0], H) for H in demos[m][1]], axis=1)
                           for m in train])
        tp_gmm = np.stack([np.concatenate([np.column_stack([t, _local(demos[m][0], demos[m][1][j])])
                                           for m in train]) for j in range(2)])
        out.append(types.SimpleNamespace(
            train_ID=np.array([ids[m] for m in train]), test_ID=ids[test],
            validation_ID=ids[val],
            train_trajs_global=np.stack([demos[m][0] for m in train]),
            train_traj_tp_pmp=tp_pmp, train_traj_tp_gmm=tp_gmm,
            train_times_tp_pmp=np.tile(t, (TRAIN, 1)),
            test_traj_global=demos[test][0], test_t=t.copy(),
            HTs_test_tp_gmm=demos[test][1][:2].copy(), HTs_test_tp_pmp=demos[test][1].copy(),
            validation_traj_global=demos[val][0], HTs_validation=demos[val][1][:2].copy(),
            objs=np.array(OBJECTS),
            objs_all=np.array([*OBJECTS, f"{OBJECTS[0]}-{OBJECTS[1]}",
                               f"{OBJECTS[1]}-{OBJECTS[0]}"])))
    return out


def write_mat(path, seed: int = SEED) -> None:
    """The splits as a .mat file in the layout of shared/data/tp_promp's (a struct array Data)."""
    import scipy.io

    fields = list(vars(records(seed)[0]))
    data = np.empty(SPLITS, dtype=[(f, object) for f in fields])
    for k, rec in enumerate(records(seed)):
        for f in fields:
            data[k][f] = getattr(rec, f)
    scipy.io.savemat(str(path), {"Data": data})


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="the .mat file to write")
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args()
    write_mat(args.out, args.seed)
