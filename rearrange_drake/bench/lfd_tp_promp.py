"""bench lfd-tp-promp: the paper's Table 4 protocol on the shooting and sweeping data.

For each of the 100 splits: learn from the 6 training demonstrations only, predict the held-out
one from its frames and time stamps, and measure the Euclidean error (mm) at the start, at the
end, averaged over the 23 steps, and averaged along a dynamic-time-warping alignment (which
separates shape from timing). Methods:

- ours: TPGMM on 4 frames (the 2 objects + the 2 object-pair frames) with KL relevance selection
- tpgmm: classic TPGMM on the 2 object frames, all demonstrations
- promp: a ProMP's mean movement (it has no task parameters)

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

# Paper Table 4 (mean over splits, mm), printed beside ours.
PAPER = {
    "promp": {"shoot": (269.8, 175.3, 237.0), "sweep": (638.1, 240.4, 479.9)},
    "tpgmm": {"shoot": (76.3, 55.2, 67.9), "sweep": (107.0, 189.2, 152.6)},
    "paper_method": {"shoot": (17.5, 15.3, 16.4), "sweep": (14.1, 13.3, 16.3)},
}
TARGETS = {  # issue 5: ours must reach these (mm)
    "ours_shoot_mean_mm": 40, "ours_sweep_mean_mm": 95,
    "ours_shoot_start_mm": 30, "ours_sweep_start_mm": 55,
    "ours_shoot_end_mm": 33, "ours_sweep_end_mm": 95,
    "ours_shoot_dtw_mm": 20, "ours_sweep_dtw_mm": 45,
}
POINTS = ("start", "end", "mean", "dtw")
POOLED_SIZES = (6, 12, 24)  # training-set sizes of the reference learning curve (and all)


def add_arguments(parser) -> None:
    default = Path(__file__).resolve().parents[3] / "shared" / "data" / "tp_promp"
    parser.add_argument("--data", default=str(default), help="folder with shooting.mat, sweeping.mat")
    parser.add_argument("--splits", type=positive_int, default=100,
                        help="use the first N splits")
    parser.add_argument("--states", type=positive_int, default=2,
                        help="Gaussians per model (6 demonstrations of 23 points support few)")
    parser.add_argument("--pooled-draws", type=count, default=5,
                        help="random training sets per demonstration and size in the reference "
                             "learning curve (0: only the one with all demonstrations)")


def _config(states: int):
    from rearrange_drake.lfd.relevance import LfdConfig

    return LfdConfig(n_states=states, fit_points=1000, max_iter=100, tol=1e-6)


def _predict(method: str, split4, split2, states: int) -> np.ndarray:
    from rearrange_drake.lfd.promp import ProMP
    from rearrange_drake.lfd.relevance import generate_path

    config = _config(states)
    if method == "ours":
        return generate_path(split4.train, split4.test_frames, split4.test_t, config).path
    if method == "tpgmm":
        return generate_path(split2.train, split2.test_frames, split2.test_t, config,
                             select=False).path
    return ProMP().fit([d.x for d in split4.train]).mean(split4.test_t)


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


def pooled_errors(demos, states: int, draws: int, seed: int = 0) -> dict[str, list[dict]]:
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


def run(args) -> dict:
    from rearrange_drake.lfd.metrics import path_errors
    from rearrange_drake.lfd.tp_promp_data import load_splits

    if args.pooled_draws < 0:
        raise BenchArgumentError(f"--pooled-draws {args.pooled_draws}: must be 0 or more")
    data = Path(args.data)
    cases, errors, pooled = [], {}, {}  # errors[(method, task)] -> list of dicts
    files = (("shoot", "shooting.mat"), ("sweep", "sweeping.mat"))
    for task, file in steps(files, len(files), args, "tasks"):
        four = load_splits(data / file, 4)[:args.splits]
        two = load_splits(data / file, 2)[:args.splits]
        pooled[task] = pooled_errors(distinct_demonstrations(four), args.states,
                                     args.pooled_draws)
        for s4, s2 in zip(four, two):
            for method in ("ours", "tpgmm", "promp"):
                e = path_errors(_predict(method, s4, s2, args.states), s4.truth)
                tasks = [task] + (["sweep71"] if task == "sweep" and not s4.has_copy_of_test
                                  else [])
                for t in tasks:
                    errors.setdefault((method, t), []).append(e)
                cases.append({"task": task, "split": s4.index, "method": method,
                              "copy_of_test_in_training": s4.has_copy_of_test,
                              **{f"{k}_mm": round(v, 3) for k, v in e.items()}})
    metrics = {}
    for (method, task), es in sorted(errors.items()):
        _summarise(es, f"{method}_{task}", metrics)
    metrics["sweep71_splits"] = len(errors.get(("ours", "sweep71"), []))
    targets = {k: target(metrics[k], "<=", v) for k, v in TARGETS.items() if k in metrics}
    for task in ("shoot", "sweep"):  # ours better than both baselines on every figure
        for point in POINTS:
            key = f"ours_{task}_{point}_mm"
            best_baseline = min(metrics[f"{m}_{task}_{point}_mm"] for m in ("tpgmm", "promp"))
            metrics[f"ours_minus_best_baseline_{task}_{point}_mm"] = metrics[key] - best_baseline
            targets[f"ours_minus_best_baseline_{task}_{point}_mm"] = target(
                metrics[key] - best_baseline, "<=", 0.0)
    for task, curve in pooled.items():  # after the protocol's figures: no targets
        for label, es in curve.items():
            _summarise(es, f"pooled_{label}_{task}", metrics)
        metrics[f"pooled_{task}_demonstrations"] = len(curve["all"])
    return result("lfd-tp-promp", metrics, targets, cases)


def report(res: dict) -> str:
    """Start / end / mean (mm) of ours and the baselines beside the paper's Table 4."""
    m = res["metrics"]
    lines = ["method          task   start    end   mean    dtw   | paper start/end/mean"]
    for method in ("ours", "tpgmm", "promp"):
        for task in ("shoot", "sweep", "sweep71"):
            if f"{method}_{task}_mean_mm" not in m:
                continue
            row = "  ".join(f"{m[f'{method}_{task}_{p}_mm']:6.1f}" for p in POINTS)
            paper = PAPER.get(method if method != "ours" else "paper_method", {}).get(task)
            ref = " / ".join(f"{v:.1f}" for v in paper) if paper else ""
            lines.append(f"{method:14s}  {task:6s} {row}   | {ref}")
    lines.append("reference, outside the protocol: ours from n of all the file's other "
                 "demonstrations")
    for task in ("shoot", "sweep"):
        for size in (*POOLED_SIZES, "all"):
            prefix = f"pooled_{pooled_label(size)}_{task}"
            if f"{prefix}_mean_mm" in m:
                row = "  ".join(f"{m[f'{prefix}_{p}_mm']:6.1f}" for p in POINTS)
                lines.append(f"{f'n = {size}':14s}  {task:6s} {row}")
    return "\n".join(lines)

