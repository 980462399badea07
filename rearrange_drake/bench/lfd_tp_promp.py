"""bench lfd-tp-promp: the paper's Table 4 protocol on the shooting and sweeping data, and on a
second data set of another character (lfd/synthetic.py, built by the package's seeded generator).

For each of the 100 splits: learn from the 6 training demonstrations only (the split's
validation demonstration may score capacities, except where it is a copy of the test one),
predict the held-out one from its frames and time stamps, and measure the Euclidean error (mm)
at the start, at the end, averaged over the steps, and averaged along a dynamic-time-warping
alignment (which separates shape from timing). Methods:

- ours: TPGMM on 4 frames (the 2 objects + the 2 object-pair frames) with KL relevance
  selection, its capacity (states, regularisation, relevance threshold) chosen per fit from
  the training demonstrations (lfd/relevance.py, lfd/selection.py)
- tpgmm4: the same TPGMM on the same 4 frames, all demonstrations (no relevance selection)
- tpgmm: classic TPGMM on the 2 object frames, all demonstrations
- promp: a ProMP's mean movement (it has no task parameters)

tpgmm and tpgmm4 choose their states and regularisation the same way, the capacities weighted
phase by phase (lfd/relevance.py's `time_local`), so tpgmm4 is ours without relevance
selection; `--states K` fixes the number of states of all three.
`ours_fixed{K}_...`: ours with K states fixed, for each K of the grid (the other
choices still made from the data): the best of them is what the defaults are held to.
`sweep71` repeats sweeping over the 71 splits whose training set holds no augmented copy of
the test demonstration. The held-out trajectory is only ever used for scoring.

Reference, outside the protocol: how far more demonstrations would take our method. Each
distinct demonstration of a file is predicted (ours, from its own frames) from n others drawn
from all the file's demonstrations (never itself or an augmented copy of it), n = 6, 12, 24
and all of them (`pooled_n{n}_...`, `pooled_all_...`). It uses data the protocol withholds, so
it is printed apart and carries no target.
"""

from pathlib import Path

import numpy as np

from rearrange_drake.bench import (BenchArgumentError, count, positive_int, result, steps,
                                   target)

# Paper Table 4 (mean over splits, mm: start, end, mean), printed beside ours.
PAPER = {
    "promp": {"shoot": (269.8, 175.3, 237.0), "sweep": (638.1, 240.4, 479.9)},
    "tpgmm": {"shoot": (76.3, 55.2, 67.9), "sweep": (107.0, 189.2, 152.6)},
    "kmp": {"shoot": (72.0, 51.7, 65.8), "sweep": (97.6, 180.4, 139.3)},
    "tp_promp": {"shoot": (42.2, 52.9, 57.5), "sweep": (68.9, 110.5, 106.4)},
    "paper_method": {"shoot": (17.5, 15.3, 16.4), "sweep": (14.1, 13.3, 16.3)},
}
TARGETS = {  # issue 5: ours must reach these (mm)
    "ours_shoot_mean_mm": 40, "ours_sweep_mean_mm": 95,
    "ours_shoot_start_mm": 30, "ours_sweep_start_mm": 55,
    "ours_shoot_end_mm": 33, "ours_sweep_end_mm": 95,
    "ours_shoot_dtw_mm": 20, "ours_sweep_dtw_mm": 45,
}
POINTS = ("start", "end", "mean", "dtw")
PAPER_POINTS = ("start", "end", "mean")  # Table 4 has no DTW row
TASKS = ("shoot", "sweep", "synth")  # synth: lfd/synthetic.py's data set
BASELINES = ("tpgmm", "tpgmm4", "promp")
METHODS = ("ours",) + BASELINES
FIXED_STATES_WITHIN = 1.05  # issue 16: the defaults within 5 % of the best fixed state count
POOLED_SIZES = (6, 12, 24)  # training-set sizes of the reference learning curve (and all)


def add_arguments(parser) -> None:
    default = Path(__file__).resolve().parents[3] / "shared" / "data" / "tp_promp"
    parser.add_argument("--data", default=str(default), help="folder with shooting.mat, sweeping.mat")
    parser.add_argument("--splits", type=positive_int, default=100,
                        help="use the first N splits")
    parser.add_argument("--states", type=positive_int, default=None,
                        help="fix the Gaussians per model (default: chosen per fit from the "
                             "training demonstrations)")
    parser.add_argument("--pooled-draws", type=count, default=5,
                        help="random training sets per demonstration and size in the reference "
                             "learning curve (0: only the one with all demonstrations)")


def _config(states: int | None):
    """The package's defaults; --states fixes the state count."""
    from rearrange_drake.lfd.relevance import LfdConfig

    return LfdConfig(n_states=states)


def _predict(method: str, split4, split2, states: int | None) -> np.ndarray:
    from rearrange_drake.lfd.promp import ProMP
    from rearrange_drake.lfd.relevance import generate_path

    if method == "promp":
        return ProMP().fit([d.x for d in split4.train]).mean(split4.test_t)
    split = split2 if method == "tpgmm" else split4
    validation = [split.validation] if split.validation is not None else []
    return generate_path(split.train, split.test_frames, split.test_t, _config(states),
                         select=method == "ours", validation=validation).path


def _load(task: str, data: Path, n_splits: int):
    """The task's splits in 4 and in 2 frames."""
    from rearrange_drake.lfd import synthetic
    from rearrange_drake.lfd.tp_promp_data import load_splits, splits_from_records

    if task == "synth":
        records = synthetic.records()[:n_splits]
        return splits_from_records(records, 4), splits_from_records(records, 2)
    file = data / {"shoot": "shooting.mat", "sweep": "sweeping.mat"}[task]
    return load_splits(file, 4)[:n_splits], load_splits(file, 2)[:n_splits]


def distinct_demonstrations(splits) -> list:
    """Every demonstration that trains some split, once (by id), in id order."""
    by_name = {}
    for split in splits:
        for demo in split.train:
            by_name.setdefault(demo.name, demo)
    return [by_name[name] for name in sorted(by_name)]


def pooled_label(size) -> str:
    """The learning curve's name for a training-set size: "n6", ..., or "all"."""
    return "all" if size == "all" else f"n{size}"


def pooled_training_sets(demos, held, draws: int, rng) -> list[tuple[str, list]]:
    """(size label, training demonstrations) for predicting `held` in the reference: all the
    others, then `draws` random sets of each size in POOLED_SIZES smaller than that. Neither
    `held` nor an augmented copy of it (the same base id) is ever among them."""
    from rearrange_drake.lfd.tp_promp_data import base_id

    others = [d for d in demos if base_id(d.name) != base_id(held.name)]
    sets = [(pooled_label("all"), others)]
    sets += [(pooled_label(n), [others[i] for i in rng.choice(len(others), n, replace=False)])
             for n in POOLED_SIZES if n < len(others) for _ in range(draws)]
    return sets


def pooled_errors(demos, states: int | None, draws: int, seed: int = 0) -> dict[str, list[dict]]:
    """The reference learning curve: size label ("n6", ..., "all") -> the path errors of ours
    predicting each demonstration from n of the others (augmented copies of it excluded)."""
    from rearrange_drake.lfd.metrics import path_errors
    from rearrange_drake.lfd.relevance import generate_path

    rng = np.random.default_rng(seed)
    config = _config(states)
    errors = {}
    for held in demos:
        for label, train in pooled_training_sets(demos, held, draws, rng):
            path = generate_path(train, held.frames, held.t, config).path
            errors.setdefault(label, []).append(path_errors(path, held.x))
    return errors


def _summarise(errors: list[dict], prefix: str, metrics: dict) -> None:
    for point in POINTS:
        values = [e[point] for e in errors]
        metrics[f"{prefix}_{point}_mm"] = float(np.mean(values))
        metrics[f"{prefix}_{point}_sd_mm"] = float(np.std(values))


def _fixed_state_counts(states) -> tuple:
    """The state counts ours is also run with, fixed: the grid the defaults choose from (none
    when --states fixes them anyway)."""
    from rearrange_drake.lfd.relevance import LfdConfig

    return () if states is not None else LfdConfig().state_grid


def run(args) -> dict:
    from rearrange_drake.lfd.metrics import path_errors

    if args.pooled_draws < 0:
        raise BenchArgumentError(f"--pooled-draws {args.pooled_draws}: must be 0 or more")
    if args.splits < 1:
        raise BenchArgumentError(f"--splits {args.splits}: must be 1 or more")
    if args.states is not None and args.states < 1:
        raise BenchArgumentError(f"--states {args.states}: must be 1 or more")
    data = Path(args.data)
    fixed_counts = _fixed_state_counts(args.states)
    cases, errors, pooled = [], {}, {}  # errors[(method, task)] -> list of dicts
    for task in steps(TASKS, len(TASKS), args, "tasks"):
        four, two = _load(task, data, args.splits)
        if task != "synth":
            pooled[task] = pooled_errors(distinct_demonstrations(four), args.states,
                                         args.pooled_draws)
        for s4, s2 in zip(four, two):
            runs = [(m, args.states) for m in METHODS]
            runs += [(f"ours_fixed{k}", k) for k in fixed_counts]
            for method, states in runs:
                e = path_errors(_predict(method.split("_fixed")[0], s4, s2, states), s4.truth)
                tasks = [task] + (["sweep71"] if task == "sweep" and not s4.has_copy_of_test
                                  else [])
                for t in tasks:
                    errors.setdefault((method, t), []).append(e)
                cases.append({"task": task, "split": s4.index, "method": method,
                              "copy_of_test_in_training": s4.has_copy_of_test,
                              "validation_used": s4.validation is not None and
                              method != "promp",
                              **{f"{k}_mm": round(v, 3) for k, v in e.items()}})
    metrics = {}
    for (method, task), es in sorted(errors.items()):
        _summarise(es, f"{method}_{task}", metrics)
    metrics["sweep71_splits"] = len(errors.get(("ours", "sweep71"), []))
    targets = {k: target(metrics[k], "<=", v) for k, v in TARGETS.items() if k in metrics}
    for task in TASKS:  # ours better than every baseline on every figure (issue 16)
        for point in POINTS:
            key = f"ours_{task}_{point}_mm"
            best_baseline = min(metrics[f"{m}_{task}_{point}_mm"] for m in BASELINES)
            gap = f"ours_minus_best_baseline_{task}_{point}_mm"
            metrics[gap] = metrics[key] - best_baseline
            targets[gap] = target(metrics[gap], "<=", 0.0)
    for task in ("shoot", "sweep"):  # better than the paper's TP-ProMP column (issue 16)
        for point, published in zip(PAPER_POINTS, PAPER["tp_promp"][task]):
            gap = f"ours_minus_tp_promp_{task}_{point}_mm"
            metrics[gap] = metrics[f"ours_{task}_{point}_mm"] - published
            targets[gap] = target(metrics[gap], "<=", 0.0)
    if fixed_counts:  # the defaults against the best fixed state count (issue 16)
        for task in TASKS:
            means = {k: metrics[f"ours_fixed{k}_{task}_mean_mm"] for k in fixed_counts}
            best = min(means, key=means.get)
            metrics[f"best_fixed_states_{task}"] = best
            ratio = f"ours_over_best_fixed_states_{task}_mean"
            metrics[ratio] = metrics[f"ours_{task}_mean_mm"] / means[best]
            targets[ratio] = target(metrics[ratio], "<=", FIXED_STATES_WITHIN)
    for task, curve in pooled.items():  # after the protocol's figures: no targets
        for label, es in curve.items():
            _summarise(es, f"pooled_{label}_{task}", metrics)
        metrics[f"pooled_{task}_demonstrations"] = len(curve["all"])
    return result("lfd-tp-promp", metrics, targets, cases)


def report(res: dict) -> str:
    """Start / end / mean / DTW (mm) of ours and the baselines, the paper's Table 4 beside."""
    m = res["metrics"]
    lines = ["method          task     start    end   mean    dtw"]
    for method in METHODS:
        for task in ("shoot", "sweep", "sweep71", "synth"):
            if f"{method}_{task}_mean_mm" not in m:
                continue
            row = "  ".join(f"{m[f'{method}_{task}_{p}_mm']:6.1f}" for p in POINTS)
            lines.append(f"{method:14s}  {task:7s} {row}")
    states = sorted({int(k[len("ours_fixed"):].split("_")[0]) for k in m
                     if k.startswith("ours_fixed")})
    if states:
        lines.append("ours with the state count fixed, mean (mm): "
                     + "   ".join(f"K={k}" for k in states))
        for task in TASKS:
            lines.append(f"  {task:7s} " + "  ".join(
                f"{m[f'ours_fixed{k}_{task}_mean_mm']:5.1f}" for k in states))
    lines.append("paper Table 4 (mm, start / end / mean), beside ours")
    lines.append("task    " + "  ".join(f"{c:>18s}" for c in (*PAPER, "ours")))
    for task in ("shoot", "sweep"):
        ours = tuple(m[f"ours_{task}_{p}_mm"] for p in PAPER_POINTS)
        cells = [" / ".join(f"{v:.1f}" for v in PAPER[c][task]) for c in PAPER]
        cells.append(" / ".join(f"{v:.1f}" for v in ours))
        lines.append(f"{task:6s}  " + "  ".join(f"{c:>18s}" for c in cells))
    lines.append("reference, outside the protocol: ours from n of all the file's other "
                 "demonstrations")
    for task in ("shoot", "sweep"):
        for size in (*POOLED_SIZES, "all"):
            prefix = f"pooled_{pooled_label(size)}_{task}"
            if f"{prefix}_mean_mm" in m:
                row = "  ".join(f"{m[f'{prefix}_{p}_mm']:6.1f}" for p in POINTS)
                lines.append(f"{f'n = {size}':14s}  {task:7s} {row}")
    return "\n".join(lines)
