"""Metrics of flow prediction: end-point and angular errors, reduction and likelihood ratio.

Flow arrays are (..., 2) in pixels per frame; cells where either the prediction or the
truth is not finite are left out of every mean (and counted by ``n_valid``). The errors
are those of :mod:`flowahead.vision.metrics` with ``unknown_above=None``: a prediction has
no unknown marker, so every finite value counts.
"""

from __future__ import annotations

import numpy as np

from flowahead.errors import DataError
from flowahead.vision import metrics as flow_metrics


def n_valid(pred: np.ndarray, true: np.ndarray) -> int:
    """Number of cells where both flows are finite."""
    return flow_metrics.n_known(pred, true, unknown_above=None)


def aepe(pred: np.ndarray, true: np.ndarray) -> float:
    """Average end-point error: mean over cells of ||pred - true||_2 (NaN if no valid cell)."""
    return flow_metrics.aepe(pred, true, unknown_above=None)


def aae(pred: np.ndarray, true: np.ndarray) -> float:
    """Average angular error in degrees between (u, v, 1) vectors (Barron et al. 1994)."""
    return flow_metrics.aae(pred, true, unknown_above=None)


def relative_reduction(aepe_model: float, aepe_naive: float) -> float:
    """1 - AEPE / AEPE_naive: the share of the naive predictor's error the model removes."""
    if not np.isfinite(aepe_naive) or aepe_naive <= 0:
        return float("nan")
    return float(1.0 - aepe_model / aepe_naive)


def _paired_differences(loglik_model: np.ndarray, loglik_naive: np.ndarray) -> np.ndarray:
    """log p_model - log p_naive on the frames where both are finite."""
    a = np.asarray(loglik_model, dtype=np.float64)
    b = np.asarray(loglik_naive, dtype=np.float64)
    if a.shape != b.shape:
        raise DataError(f"log-likelihood arrays differ in shape: {a.shape} vs {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    return a[ok] - b[ok]


def log_likelihood_ratio(loglik_model: np.ndarray, loglik_naive: np.ndarray) -> float:
    """Mean over frames of log p_model(y) - log p_naive(y), in nats per frame.

    Frames where either log-likelihood is not finite are left out.
    """
    diff = _paired_differences(loglik_model, loglik_naive)
    return float(np.mean(diff)) if diff.size else float("nan")


def median_log_likelihood_ratio(loglik_model: np.ndarray, loglik_naive: np.ndarray) -> float:
    """Median over frames of log p_model(y) - log p_naive(y): the typical frame, which the
    mean can hide when a few frames are missed by an overconfident density."""
    diff = _paired_differences(loglik_model, loglik_naive)
    return float(np.median(diff)) if diff.size else float("nan")


def interval_coverage(cdf: np.ndarray, level: float = 0.9) -> float:
    """Share of observed values inside their central ``level`` predictive interval.

    ``cdf`` holds the predictive CDF at each observed value (the probability integral
    transform, one number per frame and output dimension): a value lies inside the central
    interval when its CDF is within [(1 - level) / 2, (1 + level) / 2]. A calibrated model
    covers ``level``; less means overconfident, more underconfident. NaNs are left out.

    >>> interval_coverage(np.array([0.01, 0.2, 0.5, 0.7, 0.99]))
    0.6
    """
    u = np.asarray(cdf, dtype=np.float64).ravel()
    u = u[np.isfinite(u)]
    if not u.size:
        return float("nan")
    tail = (1.0 - level) / 2.0
    return float(np.mean((u >= tail) & (u <= 1.0 - tail)))
