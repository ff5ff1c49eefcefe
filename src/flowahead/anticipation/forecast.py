"""What a forecaster returns for one tick: the predicted flow and its predictive mixture."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.special import logsumexp

from flowahead.mixture.numerics import log_student, mahalanobis


@dataclass(frozen=True)
class PredictiveMixture:
    """Mixture over the flattened future flow OF_{t+T} (pixels per frame): Gaussian
    components, or Student t ones with ``dof`` degrees of freedom (and these covariances).

    Attributes
    ----------
    weights : (m,)
    means : (m, 2 * rows * cols)
    covariances : (m, 2 * rows * cols, 2 * rows * cols)
    dof : float
        Degrees of freedom of every component (inf: Gaussian).
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    dof: float = float("inf")

    def log_pdf(self, flow: np.ndarray) -> float:
        """log p(OF_{t+T} = flow) (flow of any shape with 2 * rows * cols numbers)."""
        y = np.asarray(flow, dtype=np.float64).ravel()
        terms = []
        for w, mu, cov in zip(self.weights, self.means, self.covariances, strict=True):
            if w <= 0:
                continue
            d2, logdet = mahalanobis(y - mu, cov)
            terms.append(np.log(w) + log_student(d2, logdet, y.size, self.dof))
        return float(logsumexp(terms)) if terms else float("-inf")


@dataclass
class Forecast:
    """The prediction made at tick t for tick t + T.

    Attributes
    ----------
    mean : (rows, cols, 2)
        Predicted grid flow at t + T (pixels per frame).
    activations : (K,)
        p(j | x_t) of the model's components (empty for models without components).
    component_ids : (K,)
        Stable ids of those components.
    horizon : int
        T in frames.
    predictive : PredictiveMixture
        The full predictive distribution of OF_{t+T}, computed on first access.
    """

    mean: np.ndarray
    activations: np.ndarray
    component_ids: np.ndarray
    horizon: int
    _make_predictive: Callable[[], PredictiveMixture] = field(repr=False, compare=False)
    _predictive: PredictiveMixture | None = field(default=None, repr=False, compare=False)

    @property
    def predictive(self) -> PredictiveMixture:
        """The predictive mixture of OF_{t+T} (cached)."""
        if self._predictive is None:
            self._predictive = self._make_predictive()
        return self._predictive
