"""Exact optical flow of a static scene from metric depth and two camera poses.

Conventions (shared with the simulator): poses are camera-to-world 4x4 transforms in the
OpenCV camera frame (x right, y down, z forward); depth is the metric z coordinate in the
camera frame; pixel centres sit at integer coordinates.
"""

from __future__ import annotations

import numpy as np

from flowahead.errors import DataError


def _check_pose(name: str, pose: np.ndarray) -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise DataError(f"{name} must be a finite 4x4 camera-to-world matrix, got {pose.shape}")
    return pose


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame 3-D points (H, W, 3) of every pixel of a metric z-depth map."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    z = depth.astype(np.float64)
    return np.stack(((u - cx) / fx * z, (v - cy) / fy * z, z), axis=-1)


def ground_truth_flow(
    depth0: np.ndarray,
    pose0: np.ndarray,
    pose1: np.ndarray,
    K: np.ndarray,
    *,
    depth1: np.ndarray | None = None,
    occlusion_tol: float = 0.05,
) -> np.ndarray:
    """Flow from frame 0 to frame 1 induced by the camera motion over a static scene.

    Each pixel is back-projected with ``depth0``, moved into camera 1 and projected again.

    Parameters
    ----------
    depth0 : ndarray
        (H, W) metric z-depth of frame 0; non-finite or non-positive values are unknown.
    pose0, pose1 : ndarray
        4x4 camera-to-world transforms of frames 0 and 1 (OpenCV camera axes).
    K : ndarray
        3x3 pinhole intrinsics (fx, fy, cx, cy; cx = (W - 1) / 2 for a centred camera).
    depth1 : ndarray, optional
        (H, W) depth of frame 1. When given, a pixel whose reprojected depth differs from
        ``depth1`` at its (nearest) landing pixel by more than ``occlusion_tol`` (relative)
        is occluded and set to NaN.
    occlusion_tol : float
        Relative depth tolerance of the occlusion test.

    Returns
    -------
    ndarray
        (H, W, 2) float32 flow (u right, v down) in pixels; NaN where the point leaves the
        view, falls behind the camera, is occluded or has no depth.
    """
    depth0 = np.asarray(depth0)
    if depth0.ndim != 2:
        raise DataError(f"depth0 must have shape (H, W), got {depth0.shape}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise DataError(f"K must be a 3x3 intrinsics matrix, got {K.shape}")
    pose0, pose1 = _check_pose("pose0", pose0), _check_pose("pose1", pose1)
    h, w = depth0.shape
    points0 = backproject(depth0, K)
    rel = np.linalg.inv(pose1) @ pose0  # camera-0 coordinates -> camera-1 coordinates
    # Row by row rather than a (H*W, 3) @ (3, 3) matmul, whose BLAS threads stall on a
    # busy machine.
    p1 = [sum(rel[i, j] * points0[..., j] for j in range(3)) + rel[i, 3] for i in range(3)]
    z1 = p1[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x1 = K[0, 0] * p1[0] / z1 + K[0, 2]
        y1 = K[1, 1] * p1[1] / z1 + K[1, 2]
    v, u = np.mgrid[0:h, 0:w]
    valid = (
        np.isfinite(depth0)
        & (depth0 > 0)
        & (z1 > 1e-9)
        & (x1 > -0.5)
        & (x1 < w - 0.5)
        & (y1 > -0.5)
        & (y1 < h - 0.5)
    )
    if depth1 is not None:
        depth1 = np.asarray(depth1, dtype=np.float64)
        if depth1.shape != depth0.shape:
            raise DataError(f"depth1 has shape {depth1.shape}, depth0 has {depth0.shape}")
        col = np.clip(np.rint(np.where(valid, x1, 0)), 0, w - 1).astype(int)
        row = np.clip(np.rint(np.where(valid, y1, 0)), 0, h - 1).astype(int)
        seen = depth1[row, col]
        with np.errstate(invalid="ignore"):
            valid &= np.abs(z1 - seen) <= occlusion_tol * seen
    flow = np.stack((x1 - u, y1 - v), axis=-1).astype(np.float32)
    flow[~valid] = np.nan
    return flow
