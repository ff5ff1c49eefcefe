"""Pinhole camera intrinsics, made once for the simulator, imported bags and every reader.

Pixel centres are at integers, so an ideal camera's principal point is ((W-1)/2, (H-1)/2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from flowahead.errors import InvalidParameterError


@dataclass(frozen=True)
class Intrinsics:
    """Focal lengths and principal point in pixels.

    Examples
    --------
    >>> cam = Intrinsics.from_fov(320, 240, fovy_deg=60.0)
    >>> round(cam.fx, 2), cam.cx, cam.cy
    (207.85, 159.5, 119.5)
    >>> cam.matrix()[2].tolist()
    [0.0, 0.0, 1.0]
    """

    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(
        cls,
        width: int,
        height: int,
        *,
        fovy_deg: float | None = None,
        hfov_deg: float | None = None,
    ) -> Intrinsics:
        """Square pixels, centred principal point, from the vertical or horizontal field of
        view (exactly one of them)."""
        if (fovy_deg is None) == (hfov_deg is None):
            raise TypeError("give exactly one of fovy_deg and hfov_deg")
        if fovy_deg is not None:
            f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
        else:
            f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0)

    @classmethod
    def from_attrs(cls, attrs: Mapping[str, Any]) -> Intrinsics:
        """From a Recording's attributes (fx, fy, cx, cy)."""
        return cls(*(float(attrs[k]) for k in ("fx", "fy", "cx", "cy")))

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def as_attrs(self) -> dict[str, float]:
        """The Recording attributes fx, fy, cx, cy."""
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}


def check_fov(fov_deg: float | None) -> None:
    """Refuse a horizontal field of view (``--fov``) that no pinhole camera has.

    >>> check_fov(60.0)
    >>> check_fov(200.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flowahead.errors.InvalidParameterError: --fov must be ... in (0, 180) deg, got 200.0
    """
    if fov_deg is not None and not (math.isfinite(fov_deg) and 0 < fov_deg < 180):
        raise InvalidParameterError(
            f"--fov must be a horizontal field of view in (0, 180) deg, got {fov_deg}"
        )
