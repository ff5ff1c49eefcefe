"""One interface for every dense flow estimator, and the factory that builds them by name."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from flowahead.errors import InvalidParameterError
from flowahead.vision.opencv_flow import DIS_PRESETS, DISFlow, FarnebackFlow
from flowahead.vision.phase import PhaseFlow

METHODS = ("dis", "farneback", "phase")
# Every configuration worth comparing, by estimator name: (method, options).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    **{f"dis-{preset}": ("dis", {"preset": preset}) for preset in DIS_PRESETS},
    "farneback": ("farneback", {}),
    "phase": ("phase", {}),
}


@runtime_checkable
class FlowEstimator(Protocol):
    """Dense flow between two grey frames.

    ``est(prev, curr)`` takes two (H, W) frames, uint8 or float (floats on a 0-1 scale
    when their maximum is at most 1, else 0-255), and returns (H, W, 2) float32 flow in
    pixels from ``prev`` to ``curr`` (u right, v down), NaN where unknown.
    """

    name: str

    def __call__(self, prev: np.ndarray, curr: np.ndarray) -> np.ndarray: ...


def make_estimator(method: str, **options: Any) -> FlowEstimator:
    """Build a flow estimator by name.

    Parameters
    ----------
    method : {"dis", "farneback", "phase"}
        ``"dis"``: OpenCV Dense Inverse Search (``preset`` "ultrafast", "fast" (default)
        or "medium"); ``"farneback"``: OpenCV Farneback; ``"phase"``: the paper's
        phase-based method (:class:`~flowahead.vision.phase.PhaseFlow`). An estimator's
        ``name`` (e.g. ``"dis-medium"``, as stored in a Recording's ``flow_method``) is
        accepted too.
    **options
        Passed to the estimator's constructor.

    Raises
    ------
    InvalidParameterError
        For an unknown method, preset or option, naming it and the choices.
    """
    if method in VARIANTS and method not in METHODS:
        method, preset_options = VARIANTS[method]
        options = {**preset_options, **options}
    if method == "dis":
        preset = options.pop("preset", "fast")
        if preset not in DIS_PRESETS:
            raise InvalidParameterError(
                f"unknown DIS preset {preset!r}; choose one of {', '.join(DIS_PRESETS)}"
            )
        return DISFlow(preset, **options)
    builders = {"farneback": FarnebackFlow, "phase": PhaseFlow}
    if method not in builders:
        raise InvalidParameterError(
            f"unknown flow method {method!r}; choose one of {', '.join(METHODS)}"
        )
    try:
        return builders[method](**options)
    except TypeError as exc:  # an option the constructor does not take
        raise InvalidParameterError(f"{method}: {exc}") from None
