"""flowahead: learn online how optical flow will change given the robot's action.

The heavy parts are imported lazily so that ``import flowahead`` stays fast and the
command line starts quickly.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "IncrementalGMM": "flowahead.mixture",
    "Recording": "flowahead.io",
    "RecordingWriter": "flowahead.io",
    "FlowForecaster": "flowahead.anticipation",
    "Grid": "flowahead.grid",
    "RunSettings": "flowahead.evaluation.settings",
    "run": "flowahead.evaluation.pipeline",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'flowahead' has no attribute {name!r}")
