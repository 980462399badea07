"""Probabilistic movement primitives (Paraschos et al.), a baseline for the LfD benchmarks.

Each demonstration y(z) over phase z in [0, 1] is fitted by ridge regression on normalised
radial basis functions; the weights' mean and covariance are the model. A ProMP has no task
parameters: without conditioning it predicts the mean movement; `condition` adds via-points.
"""

import numpy as np


class ProMP:
    def __init__(self, n_basis: int = 12, width: float | None = None, ridge: float = 1e-6):
        self.n_basis, self.ridge = n_basis, ridge
        self.width = width if width is not None else 1.0 / (n_basis ** 2)
        self.centres = np.linspace(0, 1, n_basis)
        self.mean_w = self.cov_w = None  # (B*d,), (B*d, B*d)
        self.dim = None

    def basis(self, z) -> np.ndarray:
        z = np.asarray(z, float).reshape(-1, 1)
        phi = np.exp(-0.5 * (z - self.centres[None]) ** 2 / self.width)
        return phi / phi.sum(axis=1, keepdims=True)  # (T, B)

    def _block(self, z) -> np.ndarray:
        """Basis for all d dimensions: (T*d, B*d), rows ordered [t0 dims..., t1 dims...]."""
        return np.kron(self.basis(z), np.eye(self.dim))

    def fit(self, trajectories, phases=None) -> "ProMP":
        self.dim = trajectories[0].shape[1]
        weights = []
        for k, y in enumerate(trajectories):
            z = np.linspace(0, 1, len(y)) if phases is None else phases[k]
            phi = self.basis(z)
            w = np.linalg.solve(phi.T @ phi + self.ridge * np.eye(self.n_basis), phi.T @ y)
            weights.append(w.reshape(-1))  # (B*d,), basis-major like _block
        weights = np.array(weights)
        self.mean_w = weights.mean(axis=0)
        centred = weights - self.mean_w
        self.cov_w = centred.T @ centred / max(1, len(weights) - 1) + \
            self.ridge * np.eye(weights.shape[1])
        return self

    def mean(self, z) -> np.ndarray:
        return (self.basis(z) @ self.mean_w.reshape(self.n_basis, self.dim))

    def condition(self, z_star: float, y_star, noise: float = 1e-6) -> "ProMP":
        """The ProMP conditioned to pass through y_star at phase z_star."""
        h = self._block([z_star])  # (d, B*d)
        s = h @ self.cov_w @ h.T + noise * np.eye(self.dim)
        gain = self.cov_w @ h.T @ np.linalg.inv(s)
        out = ProMP(self.n_basis, self.width, self.ridge)
        out.dim = self.dim
        out.mean_w = self.mean_w + gain @ (np.asarray(y_star, float) - h @ self.mean_w)
        out.cov_w = self.cov_w - gain @ h @ self.cov_w
        return out
