"""What the figures show, chosen from the data (the pipeline calls these; figures.py draws).

These functions pick the conditioning regions of figures 1-2, the excerpt of figure 3 and
the camera frames of figure 7, and reduce the grid flow to the floor's vertical flow. They
take and return plain arrays, so the pipeline never imports the drawing module.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flowahead.io.actions import ACTION_NAMES

FLOOR_ROWS = 2  # bottom grid rows: the floor, whose flow follows the forward speed
CONDITIONAL_HORIZONS = (1, 2, 5, 10, 15)  # horizons (frames) of figure 2


def in_region(flow: np.ndarray, region: Sequence[float]) -> np.ndarray:
    """Boolean mask of flow vectors (..., 2) inside the box (u0, v0, u1, v1)."""
    u0, v0, u1, v1 = region
    u, v = flow[..., 0], flow[..., 1]
    with np.errstate(invalid="ignore"):
        return (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)


def floor_vertical_flow(flow: np.ndarray, floor_rows: int) -> np.ndarray:
    """Mean vertical flow (px/frame) of the bottom ``floor_rows`` grid rows per frame, NaN-aware.

    With a camera tilted down the bottom rows see the floor, whose vertical flow follows the
    forward speed: the clearest one-number view of the effect of an action.
    """
    v = np.asarray(flow, float)[:, -floor_rows:, :, 1].reshape(len(flow), -1)
    ok = np.isfinite(v)
    total = np.where(ok, v, 0.0).sum(axis=1)
    count = ok.sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def choose_regions(
    flow: np.ndarray, action: np.ndarray, delay: int, cells: np.ndarray
) -> list[list[float]]:
    """Conditioning boxes in flow space (figure 1/2), one per motion state.

    A box is centred on the median flow of the pooled cells over frames where the action
    in effect (taken ``delay`` frames earlier) has been held for a second, for stop,
    forward and left turns; its half-width is the larger of 0.3 px and the spread (half
    the inter-quartile range). States with too few frames are left out.
    """
    effective = np.full(len(action), -2)
    effective[delay:] = action[: len(action) - delay] if delay else action
    held = np.zeros(len(action), bool)
    run = 0
    for i in range(1, len(action)):
        run = run + 1 if effective[i] == effective[i - 1] else 0
        held[i] = run >= 15
    regions = []
    for a in (
        ACTION_NAMES.index("stop"),
        ACTION_NAMES.index("forward"),
        ACTION_NAMES.index("left"),
    ):
        pts = flow[(effective == a) & held][:, cells].reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) < 50:
            continue
        centre = np.median(pts, axis=0)
        q1, q3 = np.percentile(pts, [25, 75], axis=0)
        half = np.maximum(0.3, 0.5 * (q3 - q1))
        box = [centre[0] - half[0], centre[1] - half[1], centre[0] + half[0], centre[1] + half[1]]
        if not any(in_region(np.array(centre), r) for r in regions):
            regions.append([float(b) for b in box])
    return regions


def choose_excerpt(
    command_v: np.ndarray, rate_hz: float, seconds: float = 20.0, steps: int = 6
) -> slice:
    """A window for the alignment figure: the first whose forward speed changes about
    ``steps`` times (a few clean steps read better than the busiest stretch)."""
    width = int(seconds * rate_hz)
    changes = np.concatenate([[0], (np.diff(command_v) != 0).astype(int)])
    if len(changes) <= width:
        return slice(0, len(changes))
    counts = np.convolve(changes, np.ones(width, int), mode="valid")
    start = int(np.argmin(np.abs(counts - steps)))
    return slice(start, start + width)


def choose_frames(index: np.ndarray, test: Any, delay: int, k: int = 6) -> list[int]:
    """Up to ``k`` kept frames worth looking at: for each action in effect (forward, left,
    right, backward), the frame of typical (median) flow among those whose grid is fully
    measured (the strongest flow comes from walls inches away), then the kept frames
    closest before bumps."""
    if len(index) == 0:
        return []
    flow = test.flow[index]
    mag = np.linalg.norm(flow, axis=-1).mean(axis=(1, 2))
    complete = np.isfinite(flow).all(axis=(1, 2, 3))
    eff = test.action[np.maximum(index - delay, 0)]
    chosen: list[int] = []
    for a in (1, 3, 4, 2):
        sel = np.flatnonzero((eff == a) & complete)
        if sel.size:
            chosen.append(int(sel[np.argmin(np.abs(mag[sel] - np.median(mag[sel])))]))
    onsets = np.flatnonzero(np.diff(test.bump.astype(int), prepend=0) > 0)
    for b in onsets:
        before = np.flatnonzero((index < b) & (index >= b - 2 * test.rate_hz))
        if before.size:
            chosen.append(int(before[-1]))
    unique = list(dict.fromkeys(chosen))[:k]
    return sorted(unique, key=lambda i: index[i])
