"""Relevant-demonstration selection by KL divergence (paper Sect. III-F.3, eq. 11, Alg. 2).

1. Fit a TPGMM on every demonstration.
2. For the new task frames, the model's world-frame Gaussians (the trial reproduction M_trial)
   are compared, state by state and frame by frame, with each demonstration's own Gaussians:
   the responsibility-weighted mean and covariance of demonstration m's points for state s.
   Both are expressed in frame j's local coordinates (the trial through the new frames, the
   demonstration through its own), so the cost
       cost_m = sum_s sum_j KL(trial_s^(j) || demo_m,s^(j))   (eq. 11, spatial dimensions)
   is low for a demonstration that moves, relative to its frames, the way the solution for the
   new frames does, and high for one whose situation or motion differs (an outlier).
3. A demonstration whose covariance is not positive definite (Cholesky fails), or that repeats
   another one, is redundant. Costs are min-max normalised; those above the threshold are
   irrelevant and dropped, the largest first, never more than `max_drop_fraction` of them and
   never below `min_keep` demonstrations.
4. Refit on the kept demonstrations and reproduce.
5. With a workspace (a box the path must stay in): if the reproduction leaves it, the kept
   demonstrations whose own transfer to the new frames leaves it are irrelevant too (a task
   constraint the demonstrator never met), never below `min_keep`; refit once more.

What gets pruned are demonstrations (their frame sets), not frames. `generate_path_from`
tries datasets in turn (e.g. the oriented long set, then the short one) until the path fits
the workspace.
"""

import dataclasses as dc
import math

import numpy as np

from rearrange_drake.lfd.tpgmm import TPGMM


@dc.dataclass
class LfdConfig:
    n_states: int = 12
    fit_points: int = 34  # fit on about this many points per demonstration (every k-th point):
    # the learned shape barely changes, EM gets k times faster
    max_iter: int = 15
    tol: float = 1e-4  # EM stops when the mean log-likelihood per point moves less than this
    reg: float = 1e-8
    reg_init: float = 1e-4
    threshold: float = 0.6  # normalised KL above which a demonstration is irrelevant
    max_drop_fraction: float = 0.5
    min_keep: int = 3
    redundancy_tol: float = 1e-6  # demonstrations this close (RMS, in data units) repeat
    workspace: tuple | None = None  # ((lo_1, lo_2, ...), (hi_1, hi_2, ...)) on the spatial dims
    end_tolerance: float | None = None  # with a workspace: a usable path also starts and ends
    # this close to its first and last frame's origin


def kl_gaussian(mean_f, cov_f, mean_g, cov_g):
    """KL(f || g) of Gaussians (eq. 11), batched over leading axes: means (..., d), covariances
    (..., d, d). Raises LinAlgError where a covariance is not positive definite."""
    mean_f, mean_g = np.asarray(mean_f, float), np.asarray(mean_g, float)
    chol_g = np.linalg.cholesky(np.asarray(cov_g, float))
    chol_f = np.linalg.cholesky(np.asarray(cov_f, float))
    d = mean_f.shape[-1]
    inv_g_chol_f = np.linalg.solve(chol_g, chol_f)
    trace = np.sum(inv_g_chol_f ** 2, axis=(-2, -1))
    diff = np.linalg.solve(chol_g, (mean_f - mean_g)[..., None])[..., 0]
    log_det = 2 * (np.log(np.diagonal(chol_g, axis1=-2, axis2=-1)).sum(-1)
                   - np.log(np.diagonal(chol_f, axis1=-2, axis2=-1)).sum(-1))
    return 0.5 * (log_det + trace - d + np.sum(diff * diff, axis=-1))


@dc.dataclass
class Selection:
    kept: list[int]
    irrelevant: list[int]
    redundant: list[int]
    costs: list[float]  # raw KL sums (nan where redundant)
    normalised: list[float]
    outside: list[int] = dc.field(default_factory=list)  # dropped: their transfer leaves the
    # workspace


def _subsample(demo, fit_points: int):
    stride = max(1, len(demo.t) // max(1, fit_points))
    if stride <= 1:
        return demo
    idx = np.unique(np.r_[np.arange(0, len(demo.t), stride), len(demo.t) - 1])
    return dc.replace(demo, t=demo.t[idx], x=demo.x[idx])


def new_model(config: LfdConfig) -> TPGMM:
    return TPGMM(config.n_states, reg=config.reg, reg_init=config.reg_init,
                 max_iter=config.max_iter, tol=config.tol)


def fit_tpgmm(demos, config: LfdConfig, start_from: TPGMM | None = None) -> TPGMM:
    """start_from: a model fitted on a superset of these demonstrations (a refit after some
    were dropped starts from it: fewer EM iterations to the same kind of optimum)."""
    model = new_model(config)
    if start_from is not None:  # it starts near an optimum: a third of the iterations
        model.max_iter = max(model.min_iter, config.max_iter // WARM_ITERATION_SHARE)
    model.fit([_subsample(d, config.fit_points) for d in demos], start_from)
    return model


WARM_ITERATION_SHARE = 3


def _redundant_indices(demos, tol: float) -> set[int]:
    redundant = set()
    for i, a in enumerate(demos):
        for j in range(i):
            b = demos[j]
            if j in redundant or a.x.shape != b.x.shape:
                continue
            if math.sqrt(np.mean((a.x - b.x) ** 2)) >= tol:
                continue  # the cheap test first: frames are compared only for equal paths
            if all(np.allclose(fa.A, fb.A, atol=tol) and np.allclose(fa.b, fb.b, atol=tol)
                   for fa, fb in zip(a.frames, b.frames)):
                redundant.add(i)
    return redundant


def demo_state_gaussians(model: TPGMM, demo, reg: float, gamma=None):
    """Per state, the responsibility-weighted Gaussian of a demonstration's points in each of
    its frames: means (P, K, D), covariances (P, K, D, D). gamma: its responsibilities (T, K)
    when already known."""
    if gamma is None:
        gamma = model.responsibilities(demo)
    weight = gamma.sum(axis=0) + 1e-12
    means, covs = [], []
    for frame in demo.frames:
        local = frame.to_local(demo.data)
        mean = gamma.T @ local / weight[:, None]
        diff = local[None, :, :] - mean[:, None, :]
        cov = np.einsum("nk,kna,knb->kab", gamma, diff, diff) / weight[:, None, None]
        means.append(mean)
        covs.append(cov + reg * np.eye(local.shape[1]))
    return np.array(means), np.array(covs)


def select_relevant(model: TPGMM, demos, new_frames, config: LfdConfig) -> Selection:
    """Scores every demonstration against the new frames and splits them (steps 2-3)."""
    sp = slice(1, None)  # spatial dimensions; time is shared
    trial = model.mixture_in(new_frames)
    # The trial's Gaussians seen from each new frame: (P, K, d) and (P, K, d, d).
    trial_means = np.stack([f.to_local(trial.means)[:, sp] for f in new_frames])
    trial_covs = np.stack([(f.A.T @ trial.covs @ f.A)[:, sp, sp] for f in new_frames])
    redundant = _redundant_indices(demos, config.redundancy_tol)
    gammas = model.responsibilities_of(demos)
    costs = []
    for m, demo in enumerate(demos):
        if m in redundant:
            costs.append(math.nan)
            continue
        means, covs = demo_state_gaussians(model, demo, config.reg_init, gammas[m])
        try:
            costs.append(float(kl_gaussian(trial_means, trial_covs, means[:, :, sp],
                                           covs[:, :, sp, sp]).sum()))
        except np.linalg.LinAlgError:  # not positive definite: a multicollinear, redundant pair
            redundant.add(m)
            costs.append(math.nan)
    valid = [m for m in range(len(demos)) if m not in redundant]
    values = np.array([costs[m] for m in valid])
    span = values.max() - values.min() if len(values) else 0.0
    normalised = [math.nan] * len(demos)
    for m, v in zip(valid, values):
        normalised[m] = float((v - values.min()) / span) if span > 0 else 0.0
    over = sorted((m for m in valid if normalised[m] > config.threshold),
                  key=lambda m: -normalised[m])
    max_drop = min(int(config.max_drop_fraction * len(valid)),
                   max(0, len(valid) - config.min_keep))
    irrelevant = sorted(over[:max_drop])
    kept = [m for m in valid if m not in irrelevant]
    return Selection(kept, irrelevant, sorted(redundant), [float(c) for c in costs], normalised)


@dc.dataclass
class LfdResult:
    path: np.ndarray  # (T, d)
    covs: np.ndarray  # (T, d, d)
    selection: Selection | None


def generate_path(demos, new_frames, times, config: LfdConfig | None = None,
                  select: bool = True) -> LfdResult:
    """Alg. 2: fit, select relevant demonstrations, refit, reproduce. `select=False` is the
    classic TPGMM (all demonstrations)."""
    config = config or LfdConfig()
    model = fit_tpgmm(demos, config)
    selection = None
    if select:
        # Score on the same thinned points the model was fitted on.
        thinned = [_subsample(d, config.fit_points) for d in demos]
        selection = select_relevant(model, thinned, new_frames, config)
        if len(selection.kept) < len(demos):
            model = fit_tpgmm([demos[m] for m in selection.kept], config, start_from=model)
    path, covs = model.reproduce(new_frames, times)
    if select and config.workspace is not None and not usable(path, new_frames, config):
        kept = selection.kept  # select is set, so there is a selection
        fits = [m for m in kept if inside(transfer(demos[m], new_frames), config.workspace)]
        if config.min_keep <= len(fits) < len(kept):
            refit = fit_tpgmm([demos[m] for m in fits], config, start_from=model)
            path2, covs2 = refit.reproduce(new_frames, times)
            if usable(path2, new_frames, config):
                path, covs = path2, covs2
                selection = dc.replace(selection, kept=fits,
                                       outside=sorted(set(kept) - set(fits)))
    return LfdResult(path, covs, selection)


def usable(path: np.ndarray, new_frames, config: LfdConfig) -> bool:
    """Inside config.workspace and, with config.end_tolerance, ending where the frames are."""
    if config.workspace is not None and not inside(path, config.workspace):
        return False
    if config.end_tolerance is None:
        return True
    ends = [(path[0], new_frames[0]), (path[-1], new_frames[-1])]
    return all(np.linalg.norm(p - f.b[1:]) <= config.end_tolerance for p, f in ends)


def inside(path: np.ndarray, workspace) -> bool:
    """Whether every point of a path (T, d) is finite and inside the workspace box."""
    lo, hi = (np.asarray(v, float) for v in workspace)
    return bool(np.all(np.isfinite(path)) and np.all(path >= lo) and np.all(path <= hi))


def transfer(demo, new_frames) -> np.ndarray:
    """A demonstration carried to new frames: seen from its own first frame at the start and
    its last frame at the end (the two TPGMM frames), blended over time; spatial (T, d)."""
    s = np.linspace(0.0, 1.0, len(demo.t))[:, None]
    first, last = (new.A @ old.to_local(demo.data).T + new.b[:, None]
                   for old, new in ((demo.frames[0], new_frames[0]),
                                    (demo.frames[-1], new_frames[-1])))
    return ((1 - s) * first.T + s * last.T)[:, 1:]


def generate_path_from(datasets, new_frames, config: LfdConfig) -> tuple[LfdResult, int]:
    """generate_path on each dataset in turn until a path is usable (inside the workspace,
    ends at the frames; the first one's path when none is); the result and the index of the
    dataset used. Each dataset is reproduced over its own time span, at its own sample count."""
    first = None
    for k, demos in enumerate(datasets):  # bounded by the datasets
        times = np.linspace(demos[0].t[0], demos[0].t[-1], len(demos[0].t))
        result = generate_path(demos, new_frames, times, config)
        if usable(result.path, new_frames, config):
            return result, k
        first = first or (result, k)
    return first
