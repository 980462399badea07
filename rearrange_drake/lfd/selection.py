"""Model capacity from the demonstrations alone, by grouped leave-one-out cross-validation.

Each candidate capacity (for the TPGMM: number of states, covariance regularisation, relevance
threshold; see relevance.capacity_candidates) is scored by predicting held-out demonstrations
from their own frames and time stamps with a model trained on the others, and measuring the
mean Euclidean error of the predicted path over time (the error the path is judged by).

- Demonstrations that trace the same path in some frame (an augmented copy: the same motion
  with an object moved) are held out together: a copy left in training would reward a model
  that memorises (test_copies_are_held_out_together).
- Validation demonstrations, where given, are predicted from all the training demonstrations
  and count as more held-out cases; one that repeats a training demonstration is ignored.
- At most `max_holdouts` groups are held out, spread evenly over them, so the cost stays
  bounded when there are many demonstrations.
- Weights: w_c proportional to exp(-(score_c - best) / se), se the standard error of the best
  candidate's held-out errors. Candidates the held-out data cannot tell from the best share
  the path; those clearly worse get next to nothing (a hard arg-min over 6 noisy held-out
  errors picks worse capacities than any fixed one: test_weights_follow_the_held_out_error).
"""

import math

import numpy as np

SAME_PATH_TOL = 1e-6  # relative RMS (of the data's spread) under which two paths are the same


def mean_error(path: np.ndarray, truth: np.ndarray) -> float:
    return float(np.mean(np.linalg.norm(np.asarray(path) - np.asarray(truth), axis=1)))


def _locals(demo) -> np.ndarray:
    """The demonstration's data in each of its frames: (P, T, D)."""
    data = demo.data
    return np.stack([f.to_local(data) for f in demo.frames])


def same_path(a, b, tol: float = SAME_PATH_TOL) -> bool:
    """Whether two demonstrations trace the same path (same samples) in some common frame."""
    return same_path_groups([a, b], tol)[1] == 0


def same_path_groups(demos, tol: float = SAME_PATH_TOL) -> list[int]:
    """A group label per demonstration (the index of the group's first member): those that
    trace the same path in some frame share one."""
    labels = list(range(len(demos)))
    by_shape = {}
    for i, d in enumerate(demos):
        by_shape.setdefault((d.x.shape, len(d.frames)), []).append(i)
    for members in by_shape.values():
        if len(members) < 2:
            continue
        local = np.stack([_locals(demos[i]) for i in members])  # (G, P, T, D)
        scale = np.ptp(np.stack([demos[i].x for i in members]), axis=1).max(axis=1)  # (G,)
        # RMS difference of every pair in every frame; same path: below tol in some frame.
        rms = np.sqrt(np.mean((local[:, None] - local[None]) ** 2, axis=(3, 4))).min(axis=2)
        same = rms < tol * np.maximum(scale, 1e-12)[:, None]
        for a in range(len(members)):
            for b in range(a):
                if labels[members[b]] == members[b] and same[a, b]:
                    labels[members[a]] = members[b]
                    break
    return labels


def holdout_cases(demos, validation=(), max_holdouts: int = 6) -> list[tuple[list, object]]:
    """(training demonstrations, held-out demonstration) pairs: one group of same-path
    demonstrations held out at a time (each member predicted from the other groups), at most
    max_holdouts groups spread evenly; then each validation demonstration against all the
    training demonstrations."""
    labels = same_path_groups(demos)
    groups = sorted(set(labels))
    if len(groups) > max_holdouts:
        groups = [groups[int(i)] for i in np.linspace(0, len(groups) - 1, max_holdouts).round()]
    cases = []
    if len(set(labels)) > 1:  # one group alone leaves nothing to train on
        for g in groups:
            train = [d for d, lab in zip(demos, labels) if lab != g]
            cases += [(train, d) for d, lab in zip(demos, labels) if lab == g]
    for v in validation:
        if not any(same_path(v, d) for d in demos):
            cases.append((list(demos), v))
    return cases


def capacity_weights(errors: np.ndarray) -> np.ndarray:
    """Weights (C,) from held-out errors (C, H): exp(-(mean_c - best) / se_best); a
    candidate whose errors are inf (ruled out) gets 0."""
    errors = np.asarray(errors, float)
    scores = errors.mean(axis=1)
    best = int(np.argmin(scores))
    finite = np.isfinite(scores)
    if errors.shape[1] > 1:
        se = errors[best].std(ddof=1) / math.sqrt(errors.shape[1])
    else:
        se = 0.0
    se = max(se, 1e-9 * max(abs(scores[best]), 1e-12))
    weights = np.where(finite, np.exp(-(np.where(finite, scores, 0) - scores[best]) / se), 0.0)
    return weights / weights.sum()


def heaviest(weights: np.ndarray, max_members: int) -> list[tuple[int, float]]:
    """(index, weight) of the heaviest candidates, at most max_members, those under a
    thousandth of the heaviest left out, weights renormalised."""
    order = np.argsort(-np.asarray(weights), kind="stable")[:max_members]
    kept = [int(k) for k in order if weights[k] >= 1e-3 * weights[order[0]]]
    total = float(sum(weights[k] for k in kept))
    return [(k, float(weights[k]) / total) for k in kept]


def clearly_better(errors: np.ndarray, base: np.ndarray, sigmas: float = 1.0) -> bool:
    """Whether held-out errors beat the base ones (same cases) by more than `sigmas`
    standard errors of their paired differences."""
    d = np.asarray(errors, float) - np.asarray(base, float)
    if len(d) < 2:
        return False
    return bool(d.mean() < -sigmas * d.std(ddof=1) / math.sqrt(len(d)))
