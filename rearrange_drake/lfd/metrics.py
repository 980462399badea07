"""Path errors: at the start, at the end, averaged over time, and after time alignment."""

import numpy as np


def dtw_path(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int]]:
    """Dynamic-time-warping alignment of two paths (T_a, d), (T_b, d): index pairs."""
    n, m = len(a), len(b)
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            acc[i, j] = cost[i - 1, j - 1] + min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
    i, j, pairs = n, m, []
    while i > 0 and j > 0:  # bounded: each step decreases i + j
        pairs.append((i - 1, j - 1))
        step = np.argmin([acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1]])
        if step == 0:
            i, j = i - 1, j - 1
        elif step == 1:
            i -= 1
        else:
            j -= 1
    return pairs[::-1]


def path_errors(predicted: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Euclidean errors: start, end, mean over time, and mean along the DTW alignment."""
    d = np.linalg.norm(predicted - truth, axis=1)
    pairs = dtw_path(predicted, truth)
    aligned = np.mean([np.linalg.norm(predicted[i] - truth[j]) for i, j in pairs])
    return {"start": float(d[0]), "end": float(d[-1]), "mean": float(d.mean()),
            "dtw": float(aligned)}
