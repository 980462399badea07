"""Task-parameterised Gaussian mixture models (paper Sect. III-F.2, eqs. 1-9). Pure numpy.

A datum is [t, x_1..x_d]: time first, then space (2-D on the table, 3-D with height). A task
frame {A, b} maps frame coordinates to world ones, x_world = A x_frame + b; A is identity on
time and a proper rotation on space (never the authors' singular "orientation" matrices), and b
is zero on time.

Fitting runs real EM in log space (every M-step writes priors, means and covariances back);
reproduction takes the product of the linearly transformed Gaussians (A Sigma A^T, eq. 4) and
regresses space on time with GMR (eqs. 5-9).
"""

import dataclasses as dc
import math

import numpy as np

LOG_2PI = math.log(2 * math.pi)


class FrameError(ValueError):
    pass


@dc.dataclass(frozen=True)
class TaskFrame:
    A: np.ndarray  # (D, D): identity on time, rotation on space
    b: np.ndarray  # (D,): zero on time

    def __post_init__(self):
        A, b = np.asarray(self.A, float), np.asarray(self.b, float)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or b.shape != (A.shape[0],):
            raise FrameError(f"frame shapes A {A.shape}, b {b.shape} do not match")
        if not np.allclose(A.T @ A, np.eye(len(b)), atol=1e-6) or np.linalg.det(A) < 0:
            raise FrameError("frame A must be a proper rotation (orthonormal, det +1)")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)

    @classmethod
    def planar(cls, origin, angle: float, dim: int = 2) -> "TaskFrame":
        """A frame at `origin` (d values) rotated by `angle` about the vertical; D = 1 + dim."""
        A = np.eye(1 + dim)
        c, s = math.cos(angle), math.sin(angle)
        A[1:3, 1:3] = [[c, -s], [s, c]]
        b = np.zeros(1 + dim)
        b[1:] = np.asarray(origin, float)[:dim]
        return cls(A, b)

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """World data (N, D) -> frame coordinates: A^T (x - b)."""
        return (np.asarray(points, float) - self.b) @ self.A

    def gaussian_to_world(self, mean: np.ndarray, cov: np.ndarray):
        """(A mu + b, A Sigma A^T) for batches of means (..., D) and covariances (..., D, D)."""
        return mean @ self.A.T + self.b, self.A @ cov @ self.A.T


def gaussian_log_pdf(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """log N(x | mean_k, cov_k) for x (N, D), mean (K, D), cov (K, D, D) -> (N, K)."""
    chol = np.linalg.cholesky(cov)  # raises LinAlgError when a covariance is not PD
    chol_inv = np.linalg.inv(chol)  # (K, D, D), small
    # Mahalanobis terms |L^-1 (x - mu)|^2 = |L^-1 x - L^-1 mu|^2, one matrix product per state.
    k, d = mean.shape
    y = (x @ chol_inv.reshape(k * d, d).T).reshape(-1, k, d)
    y -= np.einsum("kab,kb->ka", chol_inv, mean)[None]
    maha = np.einsum("nka,nka->nk", y, y)
    log_det = 2 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (maha + log_det[None, :] + x.shape[1] * LOG_2PI)


@dc.dataclass
class GaussianMixture:
    priors: np.ndarray  # (K,)
    means: np.ndarray  # (K, D)
    covs: np.ndarray  # (K, D, D)


def gmr(mixture: GaussianMixture, x_in: np.ndarray, in_idx, out_idx):
    """Gaussian mixture regression: E[out | in] and its covariance at each row of x_in.

    Returns (means (N, |out|), covs (N, |out|, |out|)); responsibilities in log space.
    """
    in_idx, out_idx = list(in_idx), list(out_idx)
    x_in = np.asarray(x_in, float).reshape(-1, len(in_idx))
    mu_i = mixture.means[:, in_idx]
    mu_o = mixture.means[:, out_idx]
    s_ii = mixture.covs[:, in_idx][:, :, in_idx]
    s_oi = mixture.covs[:, out_idx][:, :, in_idx]
    s_oo = mixture.covs[:, out_idx][:, :, out_idx]
    log_h = gaussian_log_pdf(x_in, mu_i, s_ii) + np.log(mixture.priors)[None, :]
    h = np.exp(log_h - _logsumexp_rows(log_h))  # (N, K)
    gain = s_oi @ np.linalg.inv(s_ii)  # (K, O, I)
    cond_means = mu_o[None] + np.einsum("koi,nki->nko", gain, x_in[:, None, :] - mu_i[None])
    cond_covs = s_oo - gain @ np.transpose(s_oi, (0, 2, 1))  # (K, O, O)
    mean = np.einsum("nk,nko->no", h, cond_means)
    # Law of total covariance: mixture of the conditionals.
    spread = cond_means - mean[:, None, :]
    cov = (np.einsum("nk,kab->nab", h, cond_covs)
           + np.einsum("nk,nka,nkb->nab", h, spread, spread))
    return mean, cov


def product_of_gaussians(means: np.ndarray, covs: np.ndarray, weights=None):
    """Product of P Gaussians (P, ..., D), (P, ..., D, D) -> normalised mean and covariance.
    weights (P,): each Gaussian's precision is scaled by its weight (a frame's share in the
    product; 1 each is the plain product, 0 leaves a frame out)."""
    precisions = np.linalg.inv(covs)
    if weights is not None:  # (P,) or (P, ...) over the leading axes of means
        w = np.asarray(weights, float)
        precisions = precisions * w.reshape(w.shape + (1,) * (precisions.ndim - w.ndim))
    cov = np.linalg.inv(precisions.sum(axis=0))
    mean = np.einsum("...ab,...b->...a", cov,
                     np.einsum("p...ab,p...b->...a", precisions, means))
    return mean, cov


@dc.dataclass
class FitResult:
    log_likelihood: list[float]  # mean log-likelihood per datum after each EM iteration
    iterations: int
    converged: bool


class TPGMM:
    """A TPGMM with K states over P frames, fitted by EM (paper eqs. 1-3).

    Covariances are regularised by `reg` (absolute, on every dimension) plus `reg_scale` times
    the data's variance in each frame: its mean spatial variance on space, the time variance on
    time (a ridge that scales with the data, so one value suits metres and millimetres alike).
    max_iter=0 leaves the model at its time-binned (or k-means) initialisation.
    """

    def __init__(self, n_states: int = 12, reg: float = 1e-8, reg_init: float = 1e-4,
                 max_iter: int = 100, min_iter: int = 5, tol: float = 1e-5,
                 init: str = "time", reg_scale: float = 0.0, frame_weights=None):
        if init not in ("time", "kmeans"):
            raise ValueError(f"init must be 'time' or 'kmeans', not {init!r}")
        self.n_states, self.reg, self.reg_init = n_states, reg, reg_init
        self.reg_scale = reg_scale
        self.frame_weights = frame_weights  # (P,) precision weights in the product; None: 1
        self.max_iter, self.min_iter, self.tol, self.init = max_iter, min_iter, tol, init
        self.priors = self.means = self.covs = None  # (K,), (P, K, D), (P, K, D, D)
        self._ridge = None  # (P, D, D): the regularisation of the data being fitted

    # ------------------------------------------------------------ fitting

    @staticmethod
    def project(demos) -> np.ndarray:
        """Stacks every demonstration's data in each of its frames: (P, N, D)."""
        n_frames = len(demos[0].frames)
        data = [d.data for d in demos]  # built once per demonstration, not once per frame
        return np.stack([np.concatenate([d.frames[p].to_local(x) for d, x in zip(demos, data)])
                         for p in range(n_frames)])

    def fit(self, demos, start_from: "TPGMM | None" = None) -> FitResult:
        """EM on the demonstrations; start_from: a model of the same shape (e.g. fitted on a
        superset of them) whose parameters start EM instead of the time-bin/k-means ones."""
        if not demos:
            raise ValueError("no demonstrations to fit")
        if len({len(d.frames) for d in demos}) != 1:
            raise ValueError("every demonstration needs the same number of frames")
        return self.fit_data(self.project(demos), start_from)

    def fit_data(self, z: np.ndarray, start_from: "TPGMM | None" = None) -> FitResult:
        n_frames, n, dim = z.shape
        k = min(self.n_states, n)
        self._ridge = ridge(z, self.reg, self.reg_scale)
        if start_from is not None and start_from.means is not None and \
                start_from.means.shape == (n_frames, k, dim):
            self.priors = start_from.priors.copy()
            self.means, self.covs = start_from.means.copy(), start_from.covs.copy()
        else:
            self._initialise(z, k)
        history: list[float] = []
        converged = self.max_iter == 0
        outer = (z[:, :, :, None] * z[:, :, None, :]).reshape(n_frames, n, dim * dim)
        for it in range(self.max_iter):
            log_gamma, ll = self._e_step(z)
            history.append(ll / n)
            self._m_step(z, np.exp(log_gamma), outer)
            if it + 1 >= self.min_iter and len(history) > 1 and \
                    abs(history[-1] - history[-2]) < self.tol:
                converged = True
                break
        # The log-likelihood of the final parameters, so the history ends where the model is.
        history.append(self._e_step(z)[1] / n)
        return FitResult(history, len(history) - 1, converged)

    def _initialise(self, z: np.ndarray, k: int) -> None:
        n_frames, n, dim = z.shape
        self._ridge = ridge(z, self.reg, self.reg_scale)
        if self.init == "time":
            labels = time_bins(z[0, :, 0], k)
        else:
            labels = _kmeans_labels(np.concatenate(list(z), axis=1), k)
            for j in range(k):  # an empty k-means cluster: seed it from a datum
                if not (labels == j).any():
                    labels[j * n // k] = j
        priors, self.means, cov = label_moments(z, labels, k)
        self.covs = cov + self.reg_init * np.eye(dim) + self._ridge[:, None]
        self.priors = np.maximum(priors, 1e-12)
        self.priors /= self.priors.sum()

    def _e_step(self, z: np.ndarray):
        log_p = np.log(self.priors)[None, :] + sum(
            gaussian_log_pdf(z[p], self.means[p], self.covs[p]) for p in range(z.shape[0]))
        norm = _logsumexp_rows(log_p)
        return log_p - norm, float(norm.sum())

    def _m_step(self, z: np.ndarray, gamma: np.ndarray, outer: np.ndarray) -> None:
        """Eqs. 2-3; `outer` holds each datum's x x^T (P, N, D*D), computed once per fit."""
        n_frames, n, dim = z.shape
        weight = gamma.sum(axis=0) + 1e-300  # (K,)
        self.priors = weight / n
        for p in range(n_frames):
            means = gamma.T @ z[p] / weight[:, None]
            # Weighted E[x x^T] - mu mu^T as one matrix product.
            second = (gamma.T @ outer[p]).reshape(-1, dim, dim)
            covs = second / weight[:, None, None] - np.einsum("ka,kb->kab", means, means)
            self.means[p] = means
            self.covs[p] = 0.5 * (covs + np.transpose(covs, (0, 2, 1))) + self._ridge[p]

    def responsibilities(self, demo) -> np.ndarray:
        """gamma (T, K): how much each state explains each point of one demonstration."""
        return np.exp(self._e_step(self.project([demo]))[0])

    def log_likelihood(self, demos) -> float:
        z = self.project(demos)
        return self._e_step(z)[1] / z.shape[1]

    # ------------------------------------------------------------ reproduction

    def mixture_in(self, frames) -> GaussianMixture:
        """The world-frame GMM for new task frames: product over frames (eq. 4)."""
        if self.means is None:
            raise RuntimeError("fit the model first")
        if len(frames) != self.means.shape[0]:
            raise ValueError(f"model has {self.means.shape[0]} frames, got {len(frames)}")
        world = [f.gaussian_to_world(self.means[p], self.covs[p]) for p, f in enumerate(frames)]
        mean, cov = product_of_gaussians(np.stack([w[0] for w in world]),
                                         np.stack([w[1] for w in world]), self.frame_weights)
        return GaussianMixture(self.priors.copy(), mean, cov)

    def reproduce(self, frames, times) -> tuple[np.ndarray, np.ndarray]:
        """Path (T, d) and its covariances (T, d, d) at `times` for new frames (GMR on time)."""
        mixture = self.mixture_in(frames)
        dim = mixture.means.shape[1]
        return gmr(mixture, np.asarray(times, float).reshape(-1, 1), [0], range(1, dim))


def label_moments(z: np.ndarray, labels: np.ndarray, k: int):
    """Shares (K,), means (P, K, D) and unbiased covariances (P, K, D, D; zero for a one-point
    state) of the data z (P, N, D) grouped by labels in [0, k), none of them empty."""
    n_frames, n, dim = z.shape
    # Sums over each state's rows, sorted by state (reduceat: no BLAS call, whose threads cost
    # more than these small sums); every state in [0, k) holds at least one row.
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels, minlength=k).astype(float)
    starts = np.r_[0, np.cumsum(counts)[:-1]].astype(int)
    zs = z[:, order]
    means = np.add.reduceat(zs, starts, axis=1) / counts[None, :, None]  # (P, K, D)
    second = np.add.reduceat(zs[:, :, :, None] * zs[:, :, None, :], starts, axis=1)
    scatter = second - counts[None, :, None, None] * np.einsum("pka,pkb->pkab", means, means)
    cov = np.where(counts[None, :, None, None] > 1,
                   scatter / np.maximum(counts - 1, 1)[None, :, None, None], 0.0)
    return counts / n, means, 0.5 * (cov + np.transpose(cov, (0, 1, 3, 2)))


def binned_paths(z: np.ndarray, frames, times, states, reg: float, reg_init: float,
                 reg_scales, frame_weights=None) -> list[np.ndarray]:
    """For each state count k in `states`, the paths (R, T, d) of the time-binned TPGMMs (no
    EM) on data z (P, N, D), one per reg_scale, reproduced for `frames` at `times`:
    TPGMM(k, reg, reg_init, max_iter=0, reg_scale=r).fit_data(z) then .reproduce(frames,
    times), batched (what cross-validation scores for every capacity;
    test_binned_paths_match_the_model). The time order and the data's second moments are
    shared by every k: time bins are runs of that order."""
    n_frames, n, dim = z.shape
    order = np.argsort(z[0, :, 0], kind="stable")  # as time_bins
    zs = z[:, order]
    outer = zs[:, :, :, None] * zs[:, :, None, :]
    ridges = ridge(z, reg, np.asarray(reg_scales, float))  # (R, P, D, D)
    A = np.stack([f.A for f in frames])
    b = np.stack([f.b for f in frames])
    t = np.asarray(times, float)
    weights = np.ones((1, n_frames)) if frame_weights is None else \
        np.asarray(frame_weights, float).reshape(-1, n_frames)
    out = []
    for k in states:
        k = min(k, n)
        starts = (np.arange(k) * n + k - 1) // k  # rank i is in bin (i k) // n
        counts = np.diff(np.r_[starts, n]).astype(float)
        means = np.add.reduceat(zs, starts, axis=1) / counts[None, :, None]  # (P, K, D)
        scatter = (np.add.reduceat(outer, starts, axis=1)
                   - counts[None, :, None, None] * means[..., :, None] * means[..., None, :])
        cov = np.where(counts[None, :, None, None] > 1,
                       scatter / np.maximum(counts - 1, 1)[None, :, None, None], 0.0)
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2)) + reg_init * np.eye(dim)
        covs = cov[None] + ridges[:, :, None]  # (R, P, K, D, D)
        priors = np.maximum(counts / n, 1e-12)
        priors /= priors.sum()
        world_means = np.einsum("pab,pkb->pka", A, means) + b[:, None, :]
        world_covs = A[None, :, None] @ covs @ np.transpose(A, (0, 2, 1))[None, :, None]
        precisions = np.linalg.inv(world_covs)  # (R, P, K, D, D)
        informed = np.einsum("rpkab,pkb->rpka", precisions, world_means)
        if frame_weights is None:  # the plain product: sums over the frames
            prod_covs = np.linalg.inv(precisions.sum(axis=1))[None]  # (1, R, K, D, D)
            prod_means = np.einsum("wrkab,rkb->wrka", prod_covs, informed.sum(axis=1))
        else:
            prod_covs = np.linalg.inv(np.einsum("wp,rpkab->wrkab", weights, precisions))
            prod_means = np.einsum("wrkab,wrkb->wrka", prod_covs,
                                   np.einsum("wp,rpka->wrka", weights, informed))
        paths = _gmr_on_time(priors, prod_means.reshape(-1, k, dim),
                             prod_covs.reshape(-1, k, dim, dim), t)
        paths = paths.reshape(len(weights), -1, *paths.shape[1:])
        out.append(paths[0] if frame_weights is None else paths)
    return out


def _gmr_on_time(priors, means, covs, t):
    """gmr(GaussianMixture(priors, means[r], covs[r]), t, [0], space)'s means for a batch of
    mixtures (R, K, D), (R, K, D, D) sharing their priors: (R, T, D - 1)."""
    var_t = covs[:, :, 0, 0]  # (R, K)
    diff = t[None, :, None] - means[:, None, :, 0]  # (R, T, K)
    log_h = (np.log(priors)[None, None, :]
             - 0.5 * (diff ** 2 / var_t[:, None, :] + np.log(var_t)[:, None, :] + LOG_2PI))
    log_h -= log_h.max(axis=2, keepdims=True)
    h = np.exp(log_h)
    h /= h.sum(axis=2, keepdims=True)
    gain = covs[:, :, 1:, 0] / var_t[:, :, None]  # (R, K, d)
    cond = means[:, None, :, 1:] + diff[..., None] * gain[:, None]  # (R, T, K, d)
    return np.einsum("rtk,rtkd->rtd", h, cond)


def ridge(z: np.ndarray, reg: float, reg_scale) -> np.ndarray:
    """(P, D, D): reg on every dimension plus reg_scale times frame p's variance (time on
    time, the mean over the spatial dimensions on space); (R, P, D, D) for an array of R
    reg_scales."""
    n_frames, _, dim = z.shape
    scales = np.asarray(reg_scale, float)
    var = z.var(axis=1)  # (P, D)
    per_dim = np.concatenate([var[:, :1], np.repeat(var[:, 1:].mean(axis=1, keepdims=True),
                                                    dim - 1, axis=1)], axis=1)
    diag = reg + scales[..., None, None] * per_dim  # (..., P, D)
    return diag[..., :, None] * np.eye(dim)


def time_bins(t: np.ndarray, k: int) -> np.ndarray:
    """Labels of k states holding equal shares of the data in time order (the 'time' init)."""
    n = len(t)
    labels = np.empty(n, int)
    labels[np.argsort(t, kind="stable")] = np.minimum((np.arange(n) * k) // n, k - 1)
    return labels


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """log(sum(exp(a), axis=1)) as a column, stable (scipy's is several times slower here)."""
    top = a.max(axis=1, keepdims=True)
    return top + np.log(np.exp(a - top).sum(axis=1, keepdims=True))


def _kmeans_labels(x: np.ndarray, k: int, iterations: int = 50) -> np.ndarray:
    """Deterministic k-means (farthest-point seeding), bounded iterations."""
    x = (x - x.mean(axis=0)) / (x.std(axis=0) + 1e-12)
    centres = [x[0]]
    for _ in range(1, k):
        d = np.min(((x[:, None, :] - np.array(centres)[None]) ** 2).sum(-1), axis=1)
        centres.append(x[int(np.argmax(d))])
    centres = np.array(centres)
    labels = np.zeros(len(x), int)
    for _ in range(iterations):
        new = np.argmin(((x[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        if np.array_equal(new, labels) and _ > 0:
            break
        labels = new
        for j in range(k):
            if (labels == j).any():
                centres[j] = x[labels == j].mean(axis=0)
    return labels
