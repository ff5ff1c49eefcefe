"""Flow error metrics of the Middlebury benchmark (Baker et al., IJCV 2011).

Both metrics ignore pixels (or grid cells) where either field is unknown: NaN or inf,
and by default a magnitude above 1e9 (the ``.flo`` unknown marker; ``unknown_above=None``
counts every finite value, as flow predictions do). The averages are means over the
pixels known in both fields. They work on dense (H, W, 2) fields and on grids
(rows, cols, 2) alike, or on any (..., 2) arrays of equal shape.

>>> flow = np.array([[3.0, 4.0], [0.0, 0.0], [np.nan, 1.0], [1e10, 0.0]])
>>> truth = np.zeros((4, 2))
>>> aepe(flow, truth)  # (5 + 0) / 2: the NaN cell and the 1e10 marker are unknown
2.5
>>> aepe(flow, truth, unknown_above=None)  # (5 + 0 + 1e10) / 3
3333333335.0
"""

from __future__ import annotations

import numpy as np

from flowahead.errors import DataError
from flowahead.vision.flo import UNKNOWN_THRESHOLD


def _known(field: np.ndarray, unknown_above: float | None) -> np.ndarray:
    """Pixels whose two components are finite (and at most ``unknown_above`` in magnitude)."""
    if unknown_above is None:
        return np.isfinite(field).all(-1)
    return (np.abs(field) <= unknown_above).all(-1)  # NaN compares False: unknown too


def _pairs(
    flow: np.ndarray, gt: np.ndarray, unknown_above: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    flow = np.asarray(flow, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if flow.shape != gt.shape or flow.ndim < 1 or flow.shape[-1] != 2:
        raise DataError(
            f"flow and ground truth must have equal shapes (..., 2), got {flow.shape} "
            f"and {gt.shape}"
        )
    known = _known(flow, unknown_above) & _known(gt, unknown_above)
    return flow[known], gt[known], known


def endpoint_errors(
    flow: np.ndarray, gt: np.ndarray, *, unknown_above: float | None = UNKNOWN_THRESHOLD
) -> np.ndarray:
    """Euclidean distance ||flow - gt|| per pixel (NaN where either is unknown)."""
    f, g, known = _pairs(flow, gt, unknown_above)
    out = np.full(known.shape, np.nan)
    out[known] = np.hypot(f[:, 0] - g[:, 0], f[:, 1] - g[:, 1])
    return out


def angular_errors(
    flow: np.ndarray, gt: np.ndarray, *, unknown_above: float | None = UNKNOWN_THRESHOLD
) -> np.ndarray:
    """Barron angle in degrees between (u, v, 1) and (u_gt, v_gt, 1) (NaN where unknown)."""
    f, g, known = _pairs(flow, gt, unknown_above)
    dot = 1.0 + f[:, 0] * g[:, 0] + f[:, 1] * g[:, 1]
    norms = np.sqrt((1.0 + (f**2).sum(1)) * (1.0 + (g**2).sum(1)))
    out = np.full(known.shape, np.nan)
    out[known] = np.degrees(np.arccos(np.clip(dot / norms, -1.0, 1.0)))
    return out


def _mean(values: np.ndarray) -> float:
    valid = values[np.isfinite(values)]
    return float(valid.mean()) if valid.size else float("nan")


def aepe(
    flow: np.ndarray, gt: np.ndarray, *, unknown_above: float | None = UNKNOWN_THRESHOLD
) -> float:
    """Average endpoint error in pixels over pixels known in both fields (NaN if none).

    Parameters
    ----------
    flow, gt : ndarray
        Estimated and true flow, equal shapes (..., 2).
    unknown_above : float or None
        Components above this magnitude mark a pixel unknown (default 1e9, Middlebury's
        ``.flo`` marker); None: only NaN and inf do.
    """
    return _mean(endpoint_errors(flow, gt, unknown_above=unknown_above))


def aae(
    flow: np.ndarray, gt: np.ndarray, *, unknown_above: float | None = UNKNOWN_THRESHOLD
) -> float:
    """Average angular error in degrees (Barron et al. 1994) over pixels known in both.

    ``unknown_above`` as in :func:`aepe`.
    """
    return _mean(angular_errors(flow, gt, unknown_above=unknown_above))


def n_known(
    flow: np.ndarray, gt: np.ndarray, *, unknown_above: float | None = UNKNOWN_THRESHOLD
) -> int:
    """Number of pixels known in both fields (those the averages run over)."""
    return int(_pairs(flow, gt, unknown_above)[2].sum())


def density(flow: np.ndarray, gt: np.ndarray | None = None) -> float:
    """Share of pixels with a known estimate, among those where ``gt`` is known (if given)."""
    flow = np.asarray(flow)
    known = (np.abs(flow) <= UNKNOWN_THRESHOLD).all(-1)
    if gt is not None:
        ref = (np.abs(np.asarray(gt)) <= UNKNOWN_THRESHOLD).all(-1)
        if ref.shape != known.shape:
            raise DataError(f"flow {flow.shape} and ground truth {np.shape(gt)} differ in shape")
        return float(known[ref].mean()) if ref.any() else float("nan")
    return float(known.mean()) if known.size else float("nan")


def flow_errors(flow: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """AEPE, AAE and density in one dict (keys ``aepe``, ``aae``, ``density``)."""
    return {"aepe": aepe(flow, gt), "aae": aae(flow, gt), "density": density(flow, gt)}
