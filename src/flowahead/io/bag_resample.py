"""Putting asynchronous bag streams onto the camera's clock (times in integer nanoseconds)."""

from __future__ import annotations

import numpy as np

from flowahead.errors import BagError


def median_rate(image_ns: np.ndarray) -> float:
    """Median image rate in Hz (robust to dropped frames).

    Raises
    ------
    BagError
        Fewer than two images.
    """
    if image_ns.size < 2:
        raise BagError(f"bag has {image_ns.size} image(s); at least 2 are needed for a frame rate")
    return float(1e9 / np.median(np.diff(image_ns)))


def frame_clock(
    image_ns: np.ndarray, rate_hz: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Frame times and, per frame, the index of the image it shows.

    Without ``rate_hz`` every image is a frame. With it, frames are the ticks
    ``t0 + k / rate_hz`` up to the last image, each showing the latest image at or before
    it (zero-order hold), so images may repeat or be skipped.

    Raises
    ------
    BagError
        Image times that are not strictly increasing.
    """
    image_ns = np.asarray(image_ns, dtype=np.int64)
    if image_ns.size == 0:
        raise BagError("bag has no image messages")
    steps = np.diff(image_ns)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise BagError(
            f"images {k} and {k + 1} have the same or decreasing time stamps "
            f"({image_ns[k]} ns, {image_ns[k + 1]} ns); the bags overlap or repeat"
        )
    if rate_hz is None:
        return image_ns, np.arange(image_ns.size)
    span = int(image_ns[-1] - image_ns[0])
    count = int(np.floor(span * rate_hz / 1e9 + 1e-9)) + 1
    ticks = image_ns[0] + np.round(np.arange(count) * (1e9 / rate_hz)).astype(np.int64)
    return ticks, np.searchsorted(image_ns, ticks, side="right") - 1


GAP_FACTOR = 2.5
"""A step between images longer than this many median periods is a pause."""


def find_gaps(image_ns: np.ndarray, max_gap_s: float | None = None) -> np.ndarray:
    """Indices of the images that follow a pause: a step longer than ``max_gap_s``, or by
    default than :data:`GAP_FACTOR` median steps (a dropped frame or two is no pause).

    >>> find_gaps(np.array([0, 1, 2, 3, 9, 10, 11]) * 10**8).tolist()
    [4]
    """
    steps = np.diff(np.asarray(image_ns, dtype=np.int64))
    if steps.size == 0:
        return np.zeros(0, dtype=np.int64)
    if max_gap_s is not None and not (np.isfinite(max_gap_s) and max_gap_s > 0):
        raise BagError(f"--max-gap must be a positive number of seconds, got {max_gap_s}")
    limit = max_gap_s * 1e9 if max_gap_s is not None else GAP_FACTOR * float(np.median(steps))
    return np.flatnonzero(steps > limit) + 1


def segmented_clock(
    image_ns: np.ndarray, rate_hz: float | None = None, max_gap_s: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`frame_clock` within each stretch between pauses: (frame times, image index per
    frame, segment per frame). No frame is made inside a pause, whatever the rate.
    """
    image_ns = np.asarray(image_ns, dtype=np.int64)
    frame_clock(image_ns)  # checks the times
    bounds = [0, *find_gaps(image_ns, max_gap_s).tolist(), image_ns.size]
    ticks, source, segment = [], [], []
    for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        t, src = frame_clock(image_ns[lo:hi], rate_hz)
        ticks.append(t)
        source.append(src + lo)
        segment.append(np.full(t.size, k, dtype=np.int32))
    return np.concatenate(ticks), np.concatenate(source), np.concatenate(segment)


def hold(
    event_ns: np.ndarray,
    values: np.ndarray,
    frame_ns: np.ndarray,
    *,
    before: np.ndarray | float,
    timeout_ns: int | None = None,
    stale: np.ndarray | float | None = None,
) -> np.ndarray:
    """Zero-order hold: the latest value at or before each frame time.

    Parameters
    ----------
    event_ns : (E,) int array
        Message times, non-decreasing.
    values : (E, ...) array
        Value carried by each message.
    frame_ns : (N,) int array
        Frame times.
    before : scalar or array
        Value for frames before the first message.
    timeout_ns : int, optional
        A value older than this is replaced by ``stale`` (a command that stopped coming).
    stale : scalar or array, optional
        Replacement for values older than ``timeout_ns``.
    """
    values = np.asarray(values)
    event_ns = np.asarray(event_ns, dtype=np.int64)
    idx = np.searchsorted(event_ns, frame_ns, side="right") - 1
    out = np.empty((frame_ns.size, *values.shape[1:]), dtype=values.dtype)
    known = idx >= 0
    out[known] = values[idx[known]]
    out[~known] = before
    if timeout_ns is not None and event_ns.size:
        age = frame_ns - event_ns[np.maximum(idx, 0)]
        out[known & (age > timeout_ns)] = stale
    return out


def latch_bumps(event_ns: np.ndarray, pressed: np.ndarray, frame_ns: np.ndarray) -> np.ndarray:
    """Bump per frame: whether a bumper was pressed at any moment in (t[n-1], t[n]].

    Frame 0 takes the state at its own time. The hold alone would lose a press released
    between two frames; a collision the robot felt must reach the learner.
    """
    pressed = np.asarray(pressed, dtype=bool)
    event_ns = np.asarray(event_ns, dtype=np.int64)
    state = hold(event_ns, pressed, frame_ns, before=False)
    bump = state.copy()
    bump[1:] |= state[:-1]  # still pressed just after the previous frame
    first_after = np.searchsorted(frame_ns, event_ns[pressed], side="left")
    bump[first_after[(first_after > 0) & (first_after < frame_ns.size)]] = True
    return bump
