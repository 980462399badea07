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
                 reg_scale=config.reg_scale or 0.0)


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
    return states, regs, thresholds, frame_sets


def restrict(demo, frames):
    """The demonstration with only the frames at these indices (None: all of them)."""
    return demo if frames is None else dc.replace(demo, frames=[demo.frames[i] for i in frames])


def capacities(demos, config: LfdConfig, select: bool = True,
               validation=()) -> list[tuple[LfdConfig, float]]:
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
    """
    states, regs, thresholds, frame_sets = _grids(config, demos, select)
    combos = [(f, k, r) for f in frame_sets for k in states for r in regs]

    def fixed(f, k, r, th):
        return dc.replace(config, frames=f, frame_sets=None, n_states=k, reg_scale=r,
                          threshold=th)

    if len(combos) == 1 and len(thresholds) == 1:
        return [(fixed(*combos[0], thresholds[0]), 1.0)]
    thinned = [_subsample(d, config.cv_points) for d in demos]
    # Held-out cases on all the frames (copies are the same path in some frame), then seen
    # through each frame set.
    cases = cv.holdout_cases(thinned, [_subsample(v, config.cv_points) for v in validation],
                             config.cv_holdouts)
    if not cases:
        return [(fixed(*combos[0], thresholds[0]), 1.0)]
    errors = np.empty((len(frame_sets), len(states), len(regs), len(cases)))
    seen = {}  # frame set -> (cases through it, projection cache)
    for f, frames in enumerate(frame_sets):
        view = {}
        through = [([view.setdefault(id(d), restrict(d, frames)) for d in train],
                    view.setdefault(id(held), restrict(held, frames))) for train, held in cases]
        seen[frames] = (through, {})
        for c, (train, held) in enumerate(through):
            z = _project(train, seen[frames][1])
            paths = binned_paths(z, held.frames, held.t, states, config.reg, config.reg_init,
                                 regs)
            for i, p in enumerate(paths):
                errors[f, i, :, c] = np.linalg.norm(p - held.x[None], axis=2).mean(axis=1)
    errors = errors.reshape(len(combos), len(cases))
    members = cv.heaviest(cv.capacity_weights(errors), config.max_members)
    threshold = thresholds[0]
    if len(thresholds) > 1:
        frames, k, r = combos[members[0][0]]
        base = errors[members[0][0]]
        through, cache = seen[frames]
        for th in thresholds[1:]:
            trial = fixed(None, k, r, th)  # on demonstrations already restricted
            pruned = np.array([cv.mean_error(
                _generate(train, held.frames, held.t, trial, True, em=False, cache=cache).path,
                held.x) for train, held in through])
            if cv.clearly_better(pruned, base):
                threshold, base = th, pruned
    return [(fixed(*combos[m], threshold), w) for m, w in members]


def member_count(demos, config: LfdConfig) -> int:
    """How many capacities share a path: at most max_members, and no more than fit
    member_points (thinned) points in all, at least one (EM is most of a path's cost: with
    many demonstrations, one path; test_members_fit_a_point_budget)."""
    fitted = sum(len(_subsample(d, config.fit_points).t) for d in demos)
    return max(1, min(config.max_members, config.member_points // max(1, fitted)))


def resolve(config: LfdConfig, demos, select: bool = True) -> LfdConfig:
    """The config with the heaviest capacity chosen on these demonstrations."""
    if config.n_states is not None and config.reg_scale is not None and \
            (config.threshold is not None or not select) and config.frame_sets is None:
        return config
    return capacities(demos, config, select)[0][0]


# ---------------------------------------------------------------- paths

def generate_path(demos, new_frames, times, config: LfdConfig | None = None,
                  select: bool = True, validation=()) -> LfdResult:
    """Alg. 2: fit, select relevant demonstrations, refit, reproduce, for each capacity chosen
    from the demonstrations (and `validation` demonstrations, used only to score capacities);
    the result is their weighted mean. `select=False` is the classic TPGMM (all
    demonstrations). With a workspace, capacities whose path is not usable are left out
    while some path is, and when none of the member_count heaviest is usable the next ones
    are tried in turn (test_an_unusable_capacity_gives_way_to_the_next)."""
    config = config or LfdConfig()
    ranked = capacities(demos, config, select, validation)
    count = member_count(demos, config)
    members = [(_generate(demos, new_frames, times, c, select), c, w) for c, w in ranked[:count]]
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
    paths = np.stack([r.path for r, _, _ in members])
    path = np.einsum("m,mtd->td", weights, paths)
    spread = paths - path[None]
    # Law of total covariance over the members.
    covs = (np.einsum("m,mtab->tab", weights, np.stack([r.covs for r, _, _ in members]))
            + np.einsum("m,mta,mtb->tab", weights, spread, spread))
    return LfdResult(path, covs, members[0][0].selection,
                     [(c.n_states, c.reg_scale, c.threshold, float(w))
                      for (_, c, _), w in zip(members, weights)],
                     [c.frames for _, c, _ in members])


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


def generate_path_from(datasets, new_frames, config: LfdConfig | None = None
                       ) -> tuple[LfdResult, int]:
    """generate_path on each dataset in turn until a path is usable (inside the workspace,
    ends at the frames; the first one's path when none is); the result and the index of the
    dataset used. Each dataset is reproduced over its own time span, at its own sample count."""
    config = config or LfdConfig()
    first = None
    for k, demos in enumerate(datasets):  # bounded by the datasets
        times = np.linspace(demos[0].t[0], demos[0].t[-1], len(demos[0].t))
        result = generate_path(demos, new_frames, times, config)
        if usable(result.path, new_frames, config):
            return result, k
        first = first or (result, k)
    return first
