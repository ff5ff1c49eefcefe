"""RunningGaussian: one Gaussian over every sample seen, learnt online, and its conditionals.

The mixture forecasters add it to their mixture as a *global component*: a broad Gaussian
(the joint of all the data, i.e. linear-Gaussian regression of the outputs on the inputs)
with a small prior weight, so that an input far from every learnt component, or an output
no component expected, is still explained by something, instead of by a narrow component
many standard deviations away (module docstring of anticipation.forecaster).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flowahead.errors import DataError

_RIDGE = 1e-6  # relative diagonal load of the covariance


class RunningGaussian:
    """Mean and covariance of the samples learnt so far (Welford), and Gaussian conditioning.

    Parameters
    ----------
    dim : int
        Sample dimension.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=5000)
    >>> g = RunningGaussian(2).partial_fit(np.c_[x, 3 * x + rng.normal(0, 0.5, 5000)])
    >>> mean, cov = g.conditional(np.array([[1.0]]), [0], [1])
    >>> round(float(mean[0, 0]), 1), round(float(np.sqrt(cov[0, 0])), 2)
    (3.0, 0.5)
    """

    def __init__(self, dim: int) -> None:
        self.dim = int(dim)
        self.n_samples_seen_ = 0
        self.mean_ = np.zeros(self.dim)
        self._scatter = np.zeros((self.dim, self.dim))

    def learn_one(self, z: Any) -> None:
        """Add one sample (dim,)."""
        z = np.asarray(z, dtype=np.float64)
        self.n_samples_seen_ += 1
        delta = z - self.mean_
        self.mean_ = self.mean_ + delta / self.n_samples_seen_
        self._scatter += np.outer(delta, z - self.mean_)

    def partial_fit(self, Z: Any) -> RunningGaussian:
        """Add the rows of Z (n, dim) in order."""
        for z in np.atleast_2d(np.asarray(Z, dtype=np.float64)):
            self.learn_one(z)
        return self

    @property
    def covariance_(self) -> np.ndarray:
        """Covariance of the samples seen (lightly loaded so it stays positive definite)."""
        if self.n_samples_seen_ < 2:
            raise DataError("RunningGaussian needs at least two samples")
        cov = (self._scatter + self._scatter.T) / (2.0 * self.n_samples_seen_)
        return cov + _RIDGE * max(np.trace(cov) / self.dim, 1e-12) * np.eye(self.dim)

    def slope(self, input_idx: Any, output_idx: Any) -> np.ndarray:
        """The regression slope of the outputs on the inputs, C^OI (C^II)^-1, (dy, dx)."""
        i, o = np.asarray(input_idx), np.asarray(output_idx)
        cov = self.covariance_
        return np.linalg.solve(cov[np.ix_(i, i)], cov[np.ix_(i, o)]).T

    def line(self, input_idx: Any, output_idx: Any) -> tuple[np.ndarray, np.ndarray]:
        """The regression line of the outputs on the inputs, y = c0 + B x: (c0 (dy,), B).

        >>> g = RunningGaussian(2).partial_fit([[0.0, 1.0], [1.0, 3.0], [2.0, 5.0]])
        >>> c0, b = g.line([0], [1])
        >>> round(float(c0[0]), 3), round(float(b[0, 0]), 3)
        (1.0, 2.0)
        """
        i, o = np.asarray(input_idx), np.asarray(output_idx)
        b = self.slope(i, o)
        return self.mean_[o] - b @ self.mean_[i], b

    def conditional(
        self, X: np.ndarray, input_idx: Any, output_idx: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        """For rows X on ``input_idx``: the conditional means (n, dy) and the conditional
        covariance (dy, dy)."""
        i, o = np.asarray(input_idx), np.asarray(output_idx)
        cov, mu = self.covariance_, self.mean_
        err = np.asarray(X, dtype=np.float64) - mu[i]
        gain = self.slope(i, o)  # (dy, dx)
        mean = mu[o] + err @ gain.T
        cond = cov[np.ix_(o, o)] - gain @ cov[np.ix_(i, o)]
        return mean, (cond + cond.T) / 2.0

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The whole state as arrays (from_state_arrays inverts it)."""
        return {
            "n": np.array(self.n_samples_seen_),
            "mean": self.mean_.copy(),
            "scatter": self._scatter.copy(),
        }

    @classmethod
    def from_state_arrays(cls, state: dict[str, np.ndarray]) -> RunningGaussian:
        g = cls(np.asarray(state["mean"]).size)
        g.n_samples_seen_ = int(state["n"])
        g.mean_ = np.asarray(state["mean"], dtype=np.float64).copy()
        g._scatter = np.asarray(state["scatter"], dtype=np.float64).copy()
        return g
