"""Middlebury ``.flo`` files: float32 magic 202021.25, int32 width, int32 height, then
width * height (u, v) float32 pairs in row-major order. Values above 1e9 mean unknown."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from flowahead.errors import DataError, InputNotFoundError
from flowahead.files import atomic_path

FLO_MAGIC = np.float32(202021.25)
UNKNOWN_THRESHOLD = 1e9  # Middlebury: |u| or |v| above this marks unknown flow
_UNKNOWN_VALUE = np.float32(1e10)
_HEADER_BYTES = 12


def read_flo(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a ``.flo`` file.

    Parameters
    ----------
    path : path-like
        The file to read.

    Returns
    -------
    ndarray
        (H, W, 2) float32 flow in pixels; unknown values (above 1e9) become NaN.

    Raises
    ------
    InputNotFoundError
        If the file does not exist (a FileNotFoundError too).
    DataError
        If the magic number is wrong, the size is not positive or the file is truncated.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"flow file not found: {path}")
    raw = path.read_bytes()
    if len(raw) < _HEADER_BYTES:
        raise DataError(f"{path}: not a .flo file (only {len(raw)} bytes)")
    magic = np.frombuffer(raw, "<f4", count=1)[0]
    if magic != FLO_MAGIC:
        raise DataError(f"{path}: not a .flo file (magic {magic!r}, expected 202021.25)")
    width, height = (int(x) for x in np.frombuffer(raw, "<i4", count=2, offset=4))
    if width <= 0 or height <= 0:
        raise DataError(f"{path}: invalid .flo size {width}x{height}")
    expected = _HEADER_BYTES + 8 * width * height
    if len(raw) != expected:
        raise DataError(
            f"{path}: .flo file of {width}x{height} should have {expected} bytes, has {len(raw)}"
        )
    flow = np.frombuffer(raw, "<f4", offset=_HEADER_BYTES).reshape(height, width, 2).copy()
    unknown = ~(np.abs(flow) <= UNKNOWN_THRESHOLD).all(axis=-1)  # also catches NaN
    flow[unknown] = np.nan
    return flow


def write_flo(path: str | os.PathLike[str], flow: np.ndarray) -> Path:
    """Write (H, W, 2) flow as a ``.flo`` file; NaN becomes the unknown marker 1e10.

    The file is written beside the target and renamed, so a failure leaves no partial file.
    """
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[2] != 2 or flow.shape[0] == 0 or flow.shape[1] == 0:
        raise DataError(f"write_flo: flow must have shape (H, W, 2), got {flow.shape}")
    data = flow.astype("<f4", copy=True)
    data[~np.isfinite(data).all(axis=-1)] = _UNKNOWN_VALUE
    height, width = data.shape[:2]
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(np.array([FLO_MAGIC], "<f4").tobytes())
        fh.write(np.array([width, height], "<i4").tobytes())
        fh.write(data.tobytes())
    return path
