"""OpenCV's dense flow estimators behind the project's FlowEstimator interface."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from flowahead.errors import DataError, InvalidParameterError
from flowahead.vision.frames import as_uint8, check_pair

DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


class DISFlow:
    """Dense Inverse Search flow (Kroeger et al., ECCV 2016) through OpenCV.

    Parameters
    ----------
    preset : {"ultrafast", "fast", "medium"}
        OpenCV's parameter preset.
    **options
        DIS parameters in snake case, e.g. ``finest_scale=1``, ``patch_size=8``,
        ``variational_refinement_iterations=5`` (each maps to OpenCV's ``set...``).
    """

    def __init__(self, preset: str = "fast", **options: Any) -> None:
        if preset not in DIS_PRESETS:
            raise InvalidParameterError(
                f"unknown DIS preset {preset!r}; choose one of {', '.join(DIS_PRESETS)}"
            )
        self.preset = preset
        self.name = f"dis-{preset}"
        self._dis = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
        for key, value in options.items():
            setter = getattr(self._dis, f"set{_camel(key)}", None)
            if setter is None:
                raise InvalidParameterError(f"unknown DIS option {key!r}")
            setter(value)

    def __call__(self, prev: np.ndarray, curr: np.ndarray) -> np.ndarray:
        """Flow (H, W, 2) float32 in pixels from ``prev`` to ``curr``."""
        check_pair(prev, curr)
        try:
            return self._dis.calc(as_uint8(prev), as_uint8(curr), None)
        except cv2.error:
            h, w = np.shape(prev)[:2]
            raise DataError(
                f"DIS ({self.preset}) cannot process {w}x{h} frames; frames this small need "
                "another method (farneback or phase)"
            ) from None


class FarnebackFlow:
    """Farneback's polynomial-expansion flow (SCIA 2003) through OpenCV.

    Parameters are those of ``cv2.calcOpticalFlowFarneback``; the defaults (5 levels,
    15 px window) follow OpenCV's samples and suit 320x240 frames.
    """

    name = "farneback"

    def __init__(
        self,
        *,
        pyr_scale: float = 0.5,
        levels: int = 5,
        winsize: int = 15,
        iterations: int = 3,
        poly_n: int = 5,
        poly_sigma: float = 1.1,
        gaussian: bool = False,
    ) -> None:
        if not 0.0 < pyr_scale < 1.0 or levels < 1 or winsize < 3 or iterations < 1:
            raise InvalidParameterError(
                "farneback: need 0 < pyr_scale < 1, levels >= 1, winsize >= 3"
            )
        if poly_n not in (5, 7):
            raise InvalidParameterError(f"farneback: poly_n must be 5 or 7, got {poly_n}")
        self._params = dict(
            pyr_scale=pyr_scale,
            levels=levels,
            winsize=winsize,
            iterations=iterations,
            poly_n=poly_n,
            poly_sigma=poly_sigma,
            flags=cv2.OPTFLOW_FARNEBACK_GAUSSIAN if gaussian else 0,
        )

    def __call__(self, prev: np.ndarray, curr: np.ndarray) -> np.ndarray:
        """Flow (H, W, 2) float32 in pixels from ``prev`` to ``curr``."""
        check_pair(prev, curr)
        return cv2.calcOpticalFlowFarneback(as_uint8(prev), as_uint8(curr), None, **self._params)
