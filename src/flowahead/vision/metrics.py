"""Flow error metrics of the Middlebury benchmark (Baker et al., IJCV 2011).

Both metrics ignore pixels (or grid cells) where either field is unknown: NaN, or a
magnitude above 1e9 (the ``.flo`` unknown marker). They work on dense (H, W, 2) fields
and on grids (rows, cols, 2) alike, or on any (..., 2) arrays of equal shape.
"""

from __future__ import annotations

import numpy as np

from flowahead.errors import DataError
from flowahead.vision.flo import UNKNOWN_THRESHOLD


def _pairs(flow: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    flow = np.asarray(flow, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if flow.shape != gt.shape or flow.ndim < 1 or flow.shape[-1] != 2:
        raise DataError(
            f"flow and ground truth must have equal shapes (..., 2), got {flow.shape} "
            f"and {gt.shape}"
        )
    known = (np.abs(flow) <= UNKNOWN_THRESHOLD).all(-1) & (np.abs(gt) <= UNKNOWN_THRESHOLD).all(-1)
    return flow[known], gt[known], known


def endpoint_errors(flow: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean distance ||flow - gt|| per pixel (NaN where either is unknown)."""
    f, g, known = _pairs(flow, gt)
    out = np.full(known.shape, np.nan)
    out[known] = np.hypot(f[:, 0] - g[:, 0], f[:, 1] - g[:, 1])
    return out


def angular_errors(flow: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Barron angle in degrees between (u, v, 1) and (u_gt, v_gt, 1) (NaN where unknown)."""
    f, g, known = _pairs(flow, gt)
    dot = 1.0 + f[:, 0] * g[:, 0] + f[:, 1] * g[:, 1]
    norms = np.sqrt((1.0 + (f**2).sum(1)) * (1.0 + (g**2).sum(1)))
    out = np.full(known.shape, np.nan)
    out[known] = np.degrees(np.arccos(np.clip(dot / norms, -1.0, 1.0)))
    return out


def _mean(values: np.ndarray) -> float:
    valid = values[np.isfinite(values)]
    return float(valid.mean()) if valid.size else float("nan")


def aepe(flow: np.ndarray, gt: np.ndarray) -> float:
    """Average endpoint error in pixels over pixels known in both fields (NaN if none).

    Parameters
    ----------
    flow, gt : ndarray
        Estimated and true flow, equal shapes (..., 2).
    """
    return _mean(endpoint_errors(flow, gt))


def aae(flow: np.ndarray, gt: np.ndarray) -> float:
    """Average angular error in degrees (Barron et al. 1994) over pixels known in both."""
    return _mean(angular_errors(flow, gt))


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
