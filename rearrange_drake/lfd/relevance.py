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

Capacity. The number of states, the covariance regularisation (`reg_scale`, relative to the
data's variance), the relevance threshold and, given `frame_sets`, the frames are not
constants: unless fixed in LfdConfig, `generate_path` chooses them per call from the
demonstrations alone by grouped leave-one-out cross-validation (lfd/selection.py,
`capacities`), and returns the weighted mean path of the best-scored capacities. Scoring fits
time-binned TPGMMs (EM's starting point, no EM: a fraction of the cost); the members of the
final path run EM. `--states K` style use: a value set in LfdConfig is not searched.

Phase by phase (`time_local`, the default). The held-out errors are also kept near each of
`local_points` phases of the path (a Gaussian kernel over the normalised time), and the
capacities are weighted at each phase by the errors there: one capacity may follow a loop
best while another puts the start or the end where the frames say. The path at time t is the
members' mix at t's phase (where none of the fitted members won a phase, their global
shares); the members are the heaviest by their mean weight over the phases, except where one
path alone is fitted (member_count 1: many demonstrations), which is the capacity best over
the whole path (a single capacity best at some phases is worse there: sweeping from all 33
other demonstrations, mean 117.8 mm against 104.3). On the synthetic data it halves the
start and end errors of the whole-path weights (ours 5.5 / 1.7 mm -> 3.6 / 0.7, mean 40.0 ->
39.3; test_capacities_are_weighted_phase_by_phase).
Every TPGMM here (ours, and the baselines with select=False) weighs its capacities this way.

Soft frame relevance (`frame_weights`, `frame_weight_grid`). A frame's precision in the
Gaussian product can be scaled by a weight (0 leaves it out), the candidate weight vectors
chosen like the rest; another vector than the first must beat it clearly on the held-out
cases (`weights_must_earn`). Off by default: on the synthetic data, weighting the two pair
frames at 0.1 (grid (1,1,1,1), (1,1,.1,.1), no earning) brings ours' mean to 33.8 mm (2-frame
TPGMM 34.3), but on Table 4's sweeping the same choice costs 62.0 / 107.6 / 107.9 mm against
59.2 / 105.1 / 106.1 without it: six demonstrations do not tell the frames apart reliably
(with earning, the gain on the synthetic data is gone: 38.0).
"""

import dataclasses as dc
import math

import numpy as np

from rearrange_drake.lfd import selection as cv
from rearrange_drake.lfd.tpgmm import TPGMM, binned_paths

PAPER_THRESHOLD = 0.6  # the paper's normalised-KL threshold (its code used 0.8)


@dc.dataclass
class LfdConfig:
    n_states: int | None = None  # None: chosen per fit from state_grid (module docstring)
    state_grid: tuple = (1, 2, 3, 4, 6, 8, 12)  # at most half a fitted demonstration's points
    reg_scale: float | None = None  # covariance ridge relative to the data's variance
    # (TPGMM); None: chosen from reg_grid
    reg_grid: tuple = (0.0, 1e-3, 1e-2)
    fit_points: int = 34  # fit on about this many points per demonstration (every k-th point):
    # the learned shape barely changes, EM gets k times faster
    max_iter: int = 15
    tol: float = 1e-4  # EM stops when the mean log-likelihood per point moves less than this
    reg: float = 1e-8
    reg_init: float = 1e-4
    threshold: float | None = None  # normalised KL above which a demonstration is irrelevant;
    # None: chosen from threshold_grid (select_relevant alone reads None as PAPER_THRESHOLD)
    threshold_grid: tuple = (PAPER_THRESHOLD, math.inf)  # inf: none irrelevant by KL
    frames: tuple | None = None  # indices of the frames the model uses; None: all of them
    frame_sets: tuple | None = None  # candidate `frames`, chosen like the rest (None: frames)
    frame_weights: tuple | None = None  # precision weight of each (used) frame in the
    # Gaussian product (soft frame relevance); None: 1 each, the plain product
    frame_weight_grid: tuple | None = None  # candidate frame_weights, the first the default
    # (None: frame_weights only). Off by default: see the module docstring
    weights_must_earn: bool = True  # another weight vector replaces the first only where
    # clearly better on the held-out cases (test_frame_weights_must_earn_their_place)
    earn_sigmas: float = 1.0  # "clearly": by this many standard errors of the differences
    time_local: bool = True  # capacities weighted phase by phase (module docstring)
    local_points: int = 21  # phases at which the held-out errors weigh the capacities
    local_width: float = 0.08  # kernel width (in phase) of those local errors
    cv_holdouts: int = 6  # at most this many held-out groups score the capacities
    cv_points: int = 12  # capacities are scored on about this many points per demonstration
    max_members: int = 8  # at most this many capacities share the path (each an EM fit) ...
    member_points: int = 1200  # ... and no more than fit this many (thinned) points in all:
    # with many demonstrations one path (test_members_fit_a_point_budget)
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
    idx = np.arange(0, len(demo.t), stride)
    if idx[-1] != len(demo.t) - 1:  # the last point always stays
        idx = np.r_[idx, len(demo.t) - 1]
    return dc.replace(demo, t=demo.t[idx], x=demo.x[idx])


def new_model(config: LfdConfig, em: bool = True) -> TPGMM:
    """The TPGMM of a config whose capacity is fixed (see resolve); em=False: no EM, the
    time-binned initialisation (what cross-validation scores)."""
    if config.n_states is None:
        raise ValueError("n_states is not chosen yet: resolve the config first")
    return TPGMM(config.n_states, reg=config.reg, reg_init=config.reg_init,
                 max_iter=config.max_iter if em else 0, tol=config.tol,
                 reg_scale=config.reg_scale or 0.0, frame_weights=config.frame_weights)


def fit_tpgmm(demos, config: LfdConfig, start_from: TPGMM | None = None,
              em: bool = True, cache: dict | None = None) -> TPGMM:
    """start_from: a model fitted on a superset of these demonstrations (a refit after some
    were dropped starts from it: fewer EM iterations to the same kind of optimum). A config
    whose capacity is open is resolved on these demonstrations first. cache: see _project."""
    if not demos:
        raise ValueError("no demonstrations to fit")
    config = resolve(config, demos, select=False)  # a fit needs no threshold
    if config.frames is not None:
        demos = [restrict(d, config.frames) for d in demos]
    model = new_model(config, em)
    em = em and model.max_iter > 0
    if start_from is not None and em:  # it starts near an optimum: a third of the iterations
        model.max_iter = max(model.min_iter, config.max_iter // WARM_ITERATION_SHARE)
    model.fit_data(_project([_subsample(d, config.fit_points) for d in demos], cache),
                   start_from if em else None)
    return model


def _project(demos, cache: dict | None = None) -> np.ndarray:
    """TPGMM.project(demos), each demonstration's part kept in cache (id -> (demo, data)) when
    given: cross-validation fits the same demonstrations over and over."""
    if len({len(d.frames) for d in demos}) != 1:
        raise ValueError("every demonstration needs the same number of frames")
    if cache is None:
        return TPGMM.project(demos)
    parts = []
    for d in demos:
        entry = cache.get(id(d))
        if entry is None or entry[0] is not d:  # the entry holds d: its id stays d's
            entry = cache[id(d)] = (d, TPGMM.project([d]))
        parts.append(entry[1])
    return np.concatenate(parts, axis=1)


WARM_ITERATION_SHARE = 3


def _redundant_indices(demos, tol: float) -> set[int]:
    """Demonstrations that repeat an earlier one (same path and frames, within tol)."""
    redundant = set()
    by_shape = {}
    for i, d in enumerate(demos):
        by_shape.setdefault(d.x.shape, []).append(i)
    for members in by_shape.values():
        if len(members) < 2:
            continue
        x = np.stack([demos[i].x for i in members])
        # The cheap test first, all pairs at once: frames are compared only for equal paths.
        rms = np.sqrt(np.mean((x[:, None] - x[None]) ** 2, axis=(2, 3)))
        for a in range(len(members)):
            for b in np.flatnonzero(rms[a, :a] < tol):
                i, j = members[a], members[b]
                if j in redundant:
                    continue
                if all(np.allclose(fa.A, fb.A, atol=tol) and np.allclose(fa.b, fb.b, atol=tol)
                       for fa, fb in zip(demos[i].frames, demos[j].frames)):
                    redundant.add(i)
                    break
    return redundant


def select_relevant(model: TPGMM, demos, new_frames, config: LfdConfig,
                    cache: dict | None = None) -> Selection:
    """Scores every demonstration against the new frames and splits them (steps 2-3)."""
    sp = slice(1, None)  # spatial dimensions; time is shared
    trial = model.mixture_in(new_frames)
    # The trial's Gaussians seen from each new frame: (P, K, d) and (P, K, d, d).
    trial_means = np.stack([f.to_local(trial.means)[:, sp] for f in new_frames])
    trial_covs = np.stack([(f.A.T @ trial.covs @ f.A)[:, sp, sp] for f in new_frames])
    redundant = _redundant_indices(demos, config.redundancy_tol)
    costs = _kl_costs(model, _project(demos, cache), [len(d.t) for d in demos], trial_means,
                      trial_covs, config.reg_init)
    for m in range(len(demos)):
        if m in redundant or not math.isfinite(costs[m]):
            redundant.add(m)  # not positive definite: a multicollinear, redundant pair
            costs[m] = math.nan
    valid = [m for m in range(len(demos)) if m not in redundant]
    if not valid:  # no demonstration could be scored (singular covariances): keep them all
        redundant, valid = set(), list(range(len(demos)))
        costs = [math.nan] * len(demos)
    values = np.array([costs[m] for m in valid])
    span = values.max() - values.min() if len(values) else 0.0
    normalised = [math.nan] * len(demos)
    for m, v in zip(valid, values):
        normalised[m] = float((v - values.min()) / span) if span > 0 else 0.0
    threshold = PAPER_THRESHOLD if config.threshold is None else config.threshold
    over = sorted((m for m in valid if normalised[m] > threshold),
                  key=lambda m: -normalised[m])
    max_drop = min(int(config.max_drop_fraction * len(valid)),
                   max(0, len(valid) - config.min_keep))
    irrelevant = sorted(over[:max_drop])
    kept = [m for m in valid if m not in irrelevant]
    return Selection(kept, irrelevant, sorted(redundant), [float(c) for c in costs], normalised)


def _kl_costs(model: TPGMM, z: np.ndarray, lengths, trial_means, trial_covs,
              reg: float) -> list[float]:
    """Eq. 11's cost of each demonstration (its data z (P, N, D), stacked, `lengths` points
    each), from one E-step over all of them: the sum over states and frames of
    KL(trial || the demonstration's own state Gaussian), spatial dimensions; nan where a
    covariance is not positive definite."""
    gamma = np.exp(model._e_step(z)[0])  # (N, K)
    n_demos = len(lengths)
    starts = np.r_[0, np.cumsum(lengths)[:-1]]  # the demonstrations lie one after another
    local = z[:, :, 1:]  # (P, N, d)
    n_frames, n, d = local.shape
    # Responsibility-weighted first and second moments per demonstration: sums over each
    # one's rows (reduceat: no BLAS call, whose threads cost more than these small sums).
    weight = np.add.reduceat(gamma, starts, axis=0) + 1e-12  # (M, K)
    first = np.add.reduceat(gamma[None, :, :, None] * local[:, :, None, :], starts, axis=1)
    outer = local[:, :, :, None] * local[:, :, None, :]
    second = np.add.reduceat(gamma[None, :, :, None, None] * outer[:, :, None], starts,
                             axis=1)
    means = np.moveaxis(first, 0, 1) / weight[:, None, :, None]  # (M, P, K, d)
    second = np.moveaxis(second, 0, 1)
    covs = (second / weight[:, None, :, None, None]
            - means[..., :, None] * means[..., None, :])
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2)) + reg * np.eye(d)
    try:
        return [float(c) for c in kl_gaussian(trial_means[None], trial_covs[None], means,
                                               covs).sum(axis=(1, 2))]
    except np.linalg.LinAlgError:  # find which demonstrations fail, one at a time
        out = []
        for m in range(n_demos):
            try:
                out.append(float(kl_gaussian(trial_means, trial_covs, means[m], covs[m]).sum()))
            except np.linalg.LinAlgError:
                out.append(math.nan)
        return out


@dc.dataclass
class LfdResult:
    path: np.ndarray  # (T, d)
    covs: np.ndarray  # (T, d, d)
    selection: Selection | None  # of the heaviest capacity
    capacities: list = dc.field(default_factory=list)  # [(n_states, reg_scale, threshold,
    # weight)] whose paths were averaged, heaviest first
    frames: list = dc.field(default_factory=list)  # the frame indices each of them used
    # (None: all)
    frame_weights: list = dc.field(default_factory=list)  # the frame weights each of them
    # used (None: 1 each)


# ---------------------------------------------------------------- capacity

def _grids(config: LfdConfig, demos, select: bool):
    """The values searched for each capacity choice: the config's own where set, else its
    grid (states: each spans at least two fitted points of every demonstration; the threshold
    only matters with
    selection, and inf, no pruning, comes first: the default a finite one must beat; frames:
    frame_sets, else the config's frames)."""
    points = min(len(_subsample(d, config.fit_points).t) for d in demos)
    states = [config.n_states] if config.n_states is not None else \
        [k for k in config.state_grid if k <= max(1, points // 2)] or [1]
    regs = [config.reg_scale] if config.reg_scale is not None else list(config.reg_grid)
    if config.threshold is not None or not select:
        thresholds = [config.threshold]
    else:
        thresholds = [math.inf] + [th for th in config.threshold_grid if th != math.inf]
    frame_sets = [config.frames] if config.frame_sets is None else \
        [tuple(f) for f in config.frame_sets]
    weights = [config.frame_weights] if config.frame_weight_grid is None else \
        [tuple(w) for w in config.frame_weight_grid]
    return states, regs, thresholds, frame_sets, weights


def restrict(demo, frames):
    """The demonstration with only the frames at these indices (None: all of them)."""
    return demo if frames is None else dc.replace(demo, frames=[demo.frames[i] for i in frames])


def phase_kernel(t, points: int, width: float) -> np.ndarray:
    """(points, T): rows averaging values at times t near each of `points` phases in [0, 1]
    (a Gaussian kernel of `width` in phase)."""
    t = np.asarray(t, float)
    phase = (t - t[0]) / max(t[-1] - t[0], 1e-12)
    g = np.linspace(0.0, 1.0, points)
    k = np.exp(-0.5 * ((g[:, None] - phase[None]) / width) ** 2)
    return k / k.sum(axis=1, keepdims=True)


def capacities(demos, config: LfdConfig, select: bool = True,
               validation=(), with_curves: bool = False, fitted: int | None = None):
    """(config, weight) of the capacities whose paths make the result, chosen from the
    demonstrations (and validation demonstrations) alone, heaviest first.

    1. Every (frames, n_states, reg_scale) is scored on the held-out cases of
       lfd/selection.py (the demonstrations thinned to about cv_points points) by its
       time-binned TPGMM (no relevance step) and weighted by cv.capacity_weights; the
       heaviest max_members are returned (generate_path fits the first member_count).
    2. With selection and an open threshold, each finite threshold of the grid is scored with
       the heaviest capacity's whole pipeline; it replaces inf (no pruning) only where it is
       better on the held-out cases by more than their standard error (pruning throws
       demonstrations away: it must earn that).

    Frame weight vectors (frame_weight_grid) are candidates like the rest; with
    weights_must_earn another than the first stays only where clearly better at the first's
    own capacity weights. With time_local the members are the heaviest by their mean weight
    over the phases, unless `fitted` (how many generate_path fits) is 1; with_curves=True also
    returns each member's weight at each phase (members, local_points), which generate_path
    mixes the paths by.
    """
    states, regs, thresholds, frame_sets, weights = _grids(config, demos, select)
    combos = [(f, w, k, r) for f in frame_sets for w in weights for k in states for r in regs]

    def fixed(f, w, k, r, th):
        return dc.replace(config, frames=f, frame_sets=None, frame_weights=w,
                          frame_weight_grid=None, n_states=k, reg_scale=r, threshold=th)

    single = [(fixed(*combos[0], thresholds[0]), 1.0)]
    if len(combos) == 1 and len(thresholds) == 1:
        return (single, np.ones((1, config.local_points))) if with_curves else single
    thinned = [_subsample(d, config.cv_points) for d in demos]
    # Held-out cases on all the frames (copies are the same path in some frame), then seen
    # through each frame set.
    cases = cv.holdout_cases(thinned, [_subsample(v, config.cv_points) for v in validation],
                             config.cv_holdouts)
    if not cases:
        return (single, np.ones((1, config.local_points))) if with_curves else single
    errors = np.empty((len(frame_sets), len(weights), len(states), len(regs), len(cases)))
    local = np.empty(errors.shape + (config.local_points,))  # errors near each phase
    seen = {}  # frame set -> (cases through it, projection cache)
    for f, frames in enumerate(frame_sets):
        view = {}
        through = [([view.setdefault(id(d), restrict(d, frames)) for d in train],
                    view.setdefault(id(held), restrict(held, frames))) for train, held in cases]
        seen[frames] = (through, {})
        for c, (train, held) in enumerate(through):
            z = _project(train, seen[frames][1])
            grid = None if weights == [None] else \
                np.array([np.ones(len(held.frames)) if w is None else w for w in weights])
            paths = binned_paths(z, held.frames, held.t, states, config.reg, config.reg_init,
                                 regs, grid)
            kernel = phase_kernel(held.t, config.local_points, config.local_width)
            for i, p in enumerate(paths):
                e = np.linalg.norm(p - held.x, axis=-1)
                errors[f, :, i, :, c] = e.mean(axis=-1)
                local[f, :, i, :, c] = e @ kernel.T
    if len(weights) > 1 and config.weights_must_earn:
        # The first weight vector is the default; another replaces it only where it beats
        # it clearly on the held-out cases, at the default's own capacities.
        shape = errors.shape
        flat = errors.reshape(shape[0], shape[1], -1, shape[-1])  # (F, W, S*R, C)
        chosen = np.zeros(shape[0], int)
        for f in range(shape[0]):
            base_w = cv.capacity_weights(flat[f, 0])
            ens = np.einsum("c,wch->wh", base_w, flat[f])
            best = int(np.argmin(ens.mean(axis=1)))
            if best != 0 and cv.clearly_better(ens[best], ens[0], config.earn_sigmas):
                chosen[f] = best
        keep = np.zeros(shape[:2], bool)
        keep[np.arange(shape[0]), chosen] = True
        errors = np.where(keep[:, :, None, None, None], errors, np.inf)
        local = np.where(keep[:, :, None, None, None, None], local, np.inf)
    errors = errors.reshape(len(combos), len(cases))
    local = local.reshape(len(combos), len(cases), -1)
    members = cv.heaviest(cv.capacity_weights(errors), config.max_members)
    if config.time_local and fitted != 1:
        alpha = np.stack([cv.capacity_weights(local[:, :, g]) for g in range(local.shape[2])],
                         axis=1)  # (C, G)
        members = cv.heaviest(alpha.mean(axis=1), config.max_members)
        curves = alpha[[m for m, _ in members]]
    else:
        curves = np.repeat(np.array([[w] for _, w in members]), config.local_points, axis=1)
    threshold = thresholds[0]
    if len(thresholds) > 1:
        frames, w, k, r = combos[members[0][0]]
        base = errors[members[0][0]]
        through, cache = seen[frames]
        for th in thresholds[1:]:
            trial = fixed(None, w, k, r, th)  # on demonstrations already restricted
            pruned = np.array([cv.mean_error(
                _generate(train, held.frames, held.t, trial, True, em=False, cache=cache).path,
                held.x) for train, held in through])
            if cv.clearly_better(pruned, base):
                threshold, base = th, pruned
    out = [(fixed(*combos[m], threshold), w) for m, w in members]
    return (out, curves) if with_curves else out


def ranking(demos, config: LfdConfig, select: bool = True, validation=()) -> tuple:
    """The capacities generate_path mixes for these demonstrations and their weight curves
    (capacities with_curves, as many fitted as member_count): the demonstrations' alone, the
    same for every pair of new frames."""
    return capacities(demos, config, select, validation, with_curves=True,
                      fitted=member_count(demos, config))


def member_count(demos, config: LfdConfig) -> int:
    """How many capacities share a path: at most max_members, and no more than fit
    member_points (thinned) points in all, at least one (EM is most of a path's cost: with
    many demonstrations, one path; test_members_fit_a_point_budget)."""
    fitted = sum(len(_subsample(d, config.fit_points).t) for d in demos)
    return max(1, min(config.max_members, config.member_points // max(1, fitted)))


def resolve(config: LfdConfig, demos, select: bool = True) -> LfdConfig:
    """The config with the heaviest capacity chosen on these demonstrations."""
    if config.n_states is not None and config.reg_scale is not None and \
            (config.threshold is not None or not select) and config.frame_sets is None and \
            config.frame_weight_grid is None:
        return config
    return capacities(demos, config, select)[0][0]


# ---------------------------------------------------------------- paths

def generate_path(demos, new_frames, times, config: LfdConfig | None = None,
                  select: bool = True, validation=(), ranked=None) -> LfdResult:
    """Alg. 2: fit, select relevant demonstrations, refit, reproduce, for each capacity chosen
    from the demonstrations (and `validation` demonstrations, used only to score capacities);
    the result is their weighted mean, phase by phase (time_local). `select=False` is the
    classic TPGMM (all demonstrations). With a workspace, capacities whose path is not usable
    are left out
    while some path is, and when none of the member_count heaviest is usable the next ones
    are tried in turn (test_an_unusable_capacity_gives_way_to_the_next). ranked: what
    `ranking` gives for these demonstrations, config, select and validation, if the caller
    keeps it (it does not depend on the frames: table paths choose once per dataset)."""
    config = config or LfdConfig()
    count = member_count(demos, config)
    ranked, curves = ranked or ranking(demos, config, select, validation)
    members = [(_generate(demos, new_frames, times, c, select), c, w) for c, w in ranked[:count]]
    curve_of = {id(c): curves[i] for i, (c, _) in enumerate(ranked)}
    if config.workspace is not None:
        fine = [m for m in members if usable(m[0].path, new_frames, config)]
        for c, w in ranked[count:]:  # bounded by max_members: the next capacities, one by one
            if fine:
                break
            result = _generate(demos, new_frames, times, c, select)
            fine = [(result, c, w)] if usable(result.path, new_frames, config) else []
        members = fine or members
    weights = np.array([w for _, _, w in members])
    weights /= weights.sum()
    t = np.asarray(times, float)
    phase = (t - t[0]) / max(t[-1] - t[0], 1e-12)
    grid = np.linspace(0.0, 1.0, config.local_points)
    at = np.stack([np.interp(phase, grid, curve_of[id(c)]) for _, c, _ in members])  # (M, T)
    total = at.sum(axis=0, keepdims=True)
    # Where none of the fitted members won the phase, their global shares.
    at = np.where(total > 1e-12, at / np.maximum(total, 1e-300), weights[:, None])
    paths = np.stack([r.path for r, _, _ in members])
    path = np.einsum("mt,mtd->td", at, paths)
    spread = paths - path[None]
    # Law of total covariance over the members.
    covs = (np.einsum("mt,mtab->tab", at, np.stack([r.covs for r, _, _ in members]))
            + np.einsum("mt,mta,mtb->tab", at, spread, spread))
    return LfdResult(path, covs, members[0][0].selection,
                     [(c.n_states, c.reg_scale, c.threshold, float(w))
                      for (_, c, _), w in zip(members, weights)],
                     [c.frames for _, c, _ in members],
                     [c.frame_weights for _, c, _ in members])


def _generate(demos, new_frames, times, config: LfdConfig, select: bool,
              em: bool = True, cache: dict | None = None) -> LfdResult:
    """One capacity's path (config fully fixed). em=False: time-binned fits, no workspace
    step (what cross-validation scores). cache: see _project."""
    if config.frames is not None:  # the capacity's own frames, then no more restricting
        demos = [restrict(d, config.frames) for d in demos]
        new_frames = [new_frames[i] for i in config.frames]
        config = dc.replace(config, frames=None)
    # Fit and score on the same thinned points.
    thinned = [_subsample(d, config.fit_points) for d in demos]
    model = fit_tpgmm(thinned, config, em=em, cache=cache)
    selection = None
    if select and config.threshold != math.inf:  # inf: no relevance step at all
        selection = select_relevant(model, thinned, new_frames, config, cache)
        if len(selection.kept) < len(demos):
            model = fit_tpgmm([thinned[m] for m in selection.kept], config, start_from=model,
                              em=em, cache=cache)
    path, covs = model.reproduce(new_frames, times)
    if not em:
        return LfdResult(path, covs, selection)
    if select and config.workspace is not None and not usable(path, new_frames, config):
        kept = selection.kept if selection else list(range(len(demos)))
        fits = [m for m in kept if inside(transfer(demos[m], new_frames), config.workspace)]
        if config.min_keep <= len(fits) < len(kept):
            refit = fit_tpgmm([demos[m] for m in fits], config, start_from=model)
            path2, covs2 = refit.reproduce(new_frames, times)
            if usable(path2, new_frames, config):
                path, covs = path2, covs2
                selection = dc.replace(selection or Selection(kept, [], [], [], []), kept=fits,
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


def generate_path_from(datasets, new_frames, config: LfdConfig | None = None,
                       ranked_of=None) -> tuple[LfdResult, int]:
    """generate_path on each dataset in turn until a path is usable (inside the workspace,
    ends at the frames; the first one's path when none is); the result and the index of the
    dataset used. Each dataset is reproduced over its own time span, at its own sample count.
    ranked_of(k): dataset k's `ranking` under config, where the caller keeps them."""
    config = config or LfdConfig()
    first = None
    for k, demos in enumerate(datasets):  # bounded by the datasets
        times = np.linspace(demos[0].t[0], demos[0].t[-1], len(demos[0].t))
        result = generate_path(demos, new_frames, times, config,
                               ranked=ranked_of(k) if ranked_of else None)
        if usable(result.path, new_frames, config):
            return result, k
        first = first or (result, k)
    return first
