"""Turning camera frames into the grey images the flow estimators read."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from flowahead.errors import DataError, InputNotFoundError


def to_gray(image: np.ndarray) -> np.ndarray:
    """A grey (H, W) version of an RGB, RGBA or grey frame, keeping its dtype family.

    Parameters
    ----------
    image : ndarray
        (H, W), (H, W, 1), (H, W, 3) RGB or (H, W, 4) RGBA; uint8 or float.

    Returns
    -------
    ndarray
        (H, W) uint8 for uint8 input (ITU-R BT.601 luma), else float32 on the input's scale.
    """
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim == 2:
        gray = np.ascontiguousarray(image)  # OpenCV's DIS fails on strided views (a crop)
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        rgb = image[..., :3]
        if rgb.dtype != np.uint8:
            rgb = rgb.astype(np.float32)
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    else:
        raise DataError(f"a frame must be (H, W) grey or (H, W, 3|4) colour, got {image.shape}")
    if gray.shape[0] < 2 or gray.shape[1] < 2:
        raise DataError(f"a frame must be at least 2x2 pixels, got {gray.shape}")
    if gray.dtype == np.uint8:
        return gray
    if gray.dtype.kind not in "fiub":
        raise DataError(f"unsupported frame dtype {gray.dtype}")
    return gray.astype(np.float32)


def _scale_255(gray: np.ndarray) -> float:
    # Float frames count as 0-1 images when nothing exceeds 1, else as 0-255 images.
    finite = gray[np.isfinite(gray)]
    return 255.0 if finite.size and float(finite.max()) <= 1.0 else 1.0


def as_uint8(image: np.ndarray) -> np.ndarray:
    """Grey uint8 frame (float frames on a 0-1 scale are stretched to 0-255)."""
    gray = to_gray(image)
    if gray.dtype == np.uint8:
        return gray
    scaled = np.nan_to_num(gray * _scale_255(gray), nan=0.0)
    return np.clip(np.rint(scaled), 0, 255).astype(np.uint8)


def as_unit_float(image: np.ndarray) -> np.ndarray:
    """Grey float32 frame on a 0-1 scale."""
    gray = to_gray(image)
    if gray.dtype == np.uint8:
        return gray.astype(np.float32) / np.float32(255.0)
    return np.nan_to_num(gray * np.float32(_scale_255(gray) / 255.0), nan=0.0)


def check_pair(prev: np.ndarray, curr: np.ndarray) -> None:
    """Raise DataError unless two frames have the same height and width."""
    if np.shape(prev)[:2] != np.shape(curr)[:2]:
        raise DataError(
            f"frames differ in size: {np.shape(prev)[:2]} and {np.shape(curr)[:2]} (H, W)"
        )


def read_frame(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an image file (PNG, JPEG, ...; grey or colour, 8 or 16 bit) as a grey uint8 frame."""
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"image not found: {path}")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise DataError(f"{path}: not a readable image")
    return image
