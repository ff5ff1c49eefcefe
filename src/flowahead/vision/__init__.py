"""flowahead.vision: from camera frames to the learner's flow grid.

Flow estimators (OpenCV DIS and Farneback, the paper's phase-based method), ground-truth
flow from depth and camera poses, grid sampling, Middlebury metrics and ``.flo`` files.
This package imports nothing else of flowahead but the foundation modules (grid, errors,
files).

Names are imported on first use, so that ``flowahead.vision.metrics`` or ``.flo`` can be
used without loading OpenCV.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

# Public name -> the module that defines it.
_EXPORTS = {
    "DIS_PRESETS": "flowahead.vision.opencv_flow",
    "DISFlow": "flowahead.vision.opencv_flow",
    "FarnebackFlow": "flowahead.vision.opencv_flow",
    "FlowEstimator": "flowahead.vision.estimators",
    "METHODS": "flowahead.vision.estimators",
    "VARIANTS": "flowahead.vision.estimators",
    "make_estimator": "flowahead.vision.estimators",
    "GridFlowExtractor": "flowahead.vision.extraction",
    "PhaseFlow": "flowahead.vision.phase",
    "REDUCERS": "flowahead.vision.grid",
    "sample_grid": "flowahead.vision.grid",
    "aae": "flowahead.vision.metrics",
    "aepe": "flowahead.vision.metrics",
    "angular_errors": "flowahead.vision.metrics",
    "density": "flowahead.vision.metrics",
    "endpoint_errors": "flowahead.vision.metrics",
    "flow_errors": "flowahead.vision.metrics",
    "flow_to_rgb": "flowahead.vision.visualize",
    "ground_truth_flow": "flowahead.vision.ground_truth",
    "read_flo": "flowahead.vision.flo",
    "write_flo": "flowahead.vision.flo",
    "to_gray": "flowahead.vision.frames",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'flowahead.vision' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
