"""The demonstration datasets the package ships, and the human-like generator that made them.

Four oriented datasets (paper Sect. III-F.3), 2-D paths on the table in metres, table frame:

  left_to_right_long, right_to_left_long     200 points, start-goal 0.22-0.60 m
  left_to_right_short, right_to_left_short    50 points, start-goal 0.05-0.24 m

Each demonstration is a CSV file `t,x,y` (seconds, metres) in `lfd/data/<dataset>/`. They were
written by `generate_human_like(seed=...)` below (run `python -m rearrange_drake.lfd.datasets`
to rewrite them): a minimum-jerk speed profile along the start-goal chord, a sideways bow of
random sign and size as a hand makes, a slow drift and a small tremor, all from one seeded
generator. A user adds recorded demonstrations with `rearrange-drake demos add`.
"""

import dataclasses as dc
import functools
import math
from pathlib import Path

import numpy as np

from rearrange_drake.lfd.demos import Demonstration, demonstration_from_path, movement_direction

DATA_DIR = Path(__file__).resolve().parent / "data"
DIRECTIONS = ("left_to_right", "right_to_left")
LENGTHS = {"long": 200, "short": 50}
DISTANCES = {"long": (0.22, 0.60), "short": (0.05, 0.24)}
SHORT_BELOW = 0.20  # m: moves shorter than this use the short datasets
N_PER_DATASET = 25
GENERATOR_SEED = 20240611
WORKSPACE = ((-0.45, 0.45), (-0.30, 0.30))  # the part of the table demonstrations cover (m)


class DatasetError(ValueError):
    pass


def dataset_names() -> list[str]:
    return [f"{d}_{l}" for d in DIRECTIONS for l in LENGTHS]


def choose_dataset(start_xy, goal_xy, short_below: float = SHORT_BELOW) -> str:
    """The oriented dataset for a move: by its direction, then short or long by distance."""
    d = float(np.linalg.norm(np.asarray(goal_xy)[:2] - np.asarray(start_xy)[:2]))
    return f"{movement_direction(start_xy, goal_xy)}_{'short' if d < short_below else 'long'}"


# ---------------------------------------------------------------- CSV files

def read_csv(path) -> Demonstration:
    """One demonstration `t,x,y[,z]` with a header row; a clear error names the file."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read: {e.strerror}") from None
    if not lines:
        raise DatasetError(f"{path}: empty file")
    header = [h.strip() for h in lines[0].split(",")]
    if header not in (["t", "x", "y"], ["t", "x", "y", "z"]):
        raise DatasetError(f"{path}: header must be 't,x,y' or 't,x,y,z', got {lines[0]!r}")
    try:
        rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:] if line.strip()])
    except ValueError:
        raise DatasetError(f"{path}: every row must hold {len(header)} numbers") from None
    if rows.ndim != 2 or rows.shape[1] != len(header):
        raise DatasetError(f"{path}: every row must hold {len(header)} numbers")
    if len(rows) < 10:
        raise DatasetError(f"{path}: needs at least 10 points, has {len(rows)}")
    if not np.all(np.isfinite(rows)):
        raise DatasetError(f"{path}: holds NaN or infinite values")
    if np.any(np.diff(rows[:, 0]) <= 0):
        raise DatasetError(f"{path}: time (column t) must increase strictly")
    t = rows[:, 0] - rows[0, 0]
    demo = demonstration_from_path(rows[:, 1:], name=path.stem)
    return dc.replace(demo, t=t)


def write_csv(path, demo: Demonstration) -> None:
    cols = "t,x,y" if demo.dim == 2 else "t,x,y,z"
    body = "\n".join(",".join(f"{v:.6f}" for v in row) for row in demo.data)
    Path(path).write_text(cols + "\n" + body + "\n")


def load_dataset(name: str, root=None) -> list[Demonstration]:
    folder = Path(root or DATA_DIR) / name
    files = sorted(folder.glob("*.csv"))
    if not files:
        raise DatasetError(f"{folder}: no demonstrations (known datasets: "
                           f"{', '.join(dataset_names())})")
    demos = [read_csv(f) for f in files]
    if len({len(d.t) for d in demos}) != 1:
        raise DatasetError(f"{folder}: demonstrations must have the same number of points "
                           f"(TPGMM fits one model over aligned time steps)")
    return demos


@functools.cache
def shipped_dataset(name: str) -> tuple[Demonstration, ...]:
    """load_dataset of the package's own folder, read once per process: execution and the
    planner ask for the same few datasets for every move (reading one costs ~20 ms)."""
    return tuple(load_dataset(name))


def add_demonstrations(csv_files, dataset: str, root=None) -> list[Path]:
    """Validates CSV demonstrations and copies them into a dataset folder; all or nothing."""
    if dataset not in dataset_names():
        raise DatasetError(f"--dataset {dataset!r}: known datasets: {', '.join(dataset_names())}")
    direction, length = dataset.rsplit("_", 1)
    demos = [read_csv(f) for f in csv_files]  # every file is checked before any is written
    for f, demo in zip(csv_files, demos):
        if movement_direction(demo.x[0], demo.x[-1]) != direction:
            raise DatasetError(f"{f}: moves {movement_direction(demo.x[0], demo.x[-1])}, "
                               f"not {direction}")
        if len(demo.t) != LENGTHS[length]:
            raise DatasetError(f"{f}: {dataset} holds {LENGTHS[length]}-point demonstrations, "
                               f"this one has {len(demo.t)} (resample it first)")
    folder = Path(root or DATA_DIR) / dataset
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for f, demo in zip(csv_files, demos):
        target = folder / f"user_{Path(f).stem}.csv"
        k = 1
        while target.exists():  # never overwrite: bounded by the folder's size
            target = folder / f"user_{Path(f).stem}_{k}.csv"
            k += 1
        write_csv(target, demo)
        written.append(target)
    return written


# ---------------------------------------------------------------- the generator

def human_like_path(start, goal, n: int, rng) -> np.ndarray:
    """A reach from start to goal as a hand draws it (see the module docstring)."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    s = np.linspace(0.0, 1.0, n)
    progress = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk
    chord = goal - start
    length = float(np.linalg.norm(chord))
    normal = np.array([-chord[1], chord[0]]) / length
    bow = rng.choice([-1.0, 1.0]) * rng.uniform(0.08, 0.25) * length
    skew = rng.uniform(0.35, 0.65)  # where along the move the bow peaks
    shape = np.sin(np.pi * progress ** (math.log(0.5) / math.log(skew)))
    drift = rng.normal(0, 0.004) * np.sin(2 * np.pi * progress)
    tremor = np.cumsum(rng.normal(0, 0.0004, (n, 2)), axis=0)
    tremor -= np.outer(s, tremor[-1])  # keep the ends where the hand put them
    return (start + np.outer(progress, chord) + np.outer(bow * shape + drift, normal)
            + tremor)


def generate_human_like(seed: int = GENERATOR_SEED, n_per_dataset: int = N_PER_DATASET):
    """{dataset name: [Demonstration]} for every oriented dataset, reproducibly."""
    rng = np.random.default_rng(seed)
    (x0, x1), (y0, y1) = WORKSPACE
    out = {}
    for direction in DIRECTIONS:
        sign = 1.0 if direction == "left_to_right" else -1.0
        for length, n in LENGTHS.items():
            lo, hi = DISTANCES[length]
            demos = []
            for _ in range(100 * n_per_dataset):  # bounded rejection sampling
                if len(demos) == n_per_dataset:
                    break
                d = rng.uniform(lo, hi)
                heading = rng.uniform(-1.0, 1.0)  # rad off the +-x axis: a sideways move
                step = d * np.array([sign * math.cos(heading), math.sin(heading)])
                start = rng.uniform([x0, y0], [x1, y1])
                goal = start + step
                if not (x0 <= goal[0] <= x1 and y0 <= goal[1] <= y1):
                    continue
                path = human_like_path(start, goal, n, rng)
                duration = 1.0 + 2.0 * d  # s: longer moves take longer
                demo = demonstration_from_path(path, duration, name=f"demo_{len(demos):03d}")
                demos.append(demo)
            if len(demos) < n_per_dataset:
                raise RuntimeError(f"could not draw {n_per_dataset} {direction}_{length} moves")
            out[f"{direction}_{length}"] = demos
    return out


def write_shipped_datasets(root=None) -> None:
    root = Path(root or DATA_DIR)
    for name, demos in generate_human_like().items():
        folder = root / name
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("demo_*.csv"):
            old.unlink()
        for demo in demos:
            write_csv(folder / f"{demo.name}.csv", demo)


if __name__ == "__main__":
    write_shipped_datasets()
