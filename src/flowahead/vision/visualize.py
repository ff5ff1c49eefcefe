"""Colour images of flow fields for figures and videos."""

from __future__ import annotations

import cv2
import numpy as np

from flowahead.errors import DataError


def flow_to_rgb(flow: np.ndarray, max_magnitude: float | None = None) -> np.ndarray:
    """Colour-code a flow field: hue = direction, saturation = speed, black = unknown.

    Parameters
    ----------
    flow : ndarray
        (H, W, 2) flow in pixels (u right, v down); NaN marks unknown pixels.
    max_magnitude : float, optional
        Speed shown fully saturated (default: the largest known speed), so that several
        fields can share one scale.

    Returns
    -------
    ndarray
        (H, W, 3) uint8 RGB. Rightward flow is red, downward yellow-green, leftward cyan,
        upward violet (OpenCV's HSV hue wheel, image axes).
    """
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise DataError(f"flow_to_rgb: flow must have shape (H, W, 2), got {flow.shape}")
    known = np.isfinite(flow).all(axis=-1)
    u = np.where(known, flow[..., 0], 0.0).astype(np.float32)
    v = np.where(known, flow[..., 1], 0.0).astype(np.float32)
    magnitude, angle = cv2.cartToPolar(u, v, angleInDegrees=True)
    if max_magnitude is None:
        max_magnitude = float(magnitude[known].max()) if known.any() else 1.0
    if not max_magnitude > 0:
        max_magnitude = 1.0
    hsv = np.empty((*flow.shape[:2], 3), dtype=np.uint8)
    hsv[..., 0] = np.round(angle / 2.0).astype(np.uint8) % 180  # OpenCV hue runs 0..179
    hsv[..., 1] = np.clip(255.0 * magnitude / max_magnitude, 0, 255).astype(np.uint8)
    hsv[..., 2] = np.where(known, 255, 0).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
