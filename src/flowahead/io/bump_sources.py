"""Collision events for robots without a bumper: an odometry stall, or a file of event times.

The learner only needs to know when the robot hit something. Without a bumper that can be
read off the wheels (commanded forward, yet the measured speed stays near zero: the robot is
pushing against an obstacle) or from events logged by hand or by another sensor (a CSV file
of times). Either becomes the Recording's ``bump`` stream, with ``bump_source`` naming where
it came from; nothing is invented where the source says nothing.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from flowahead.errors import DataError, InvalidParameterError, RecordingError

STALL_MIN_S = 0.3
"""A stall lasts at least this long before it counts as a collision."""
STALL_SPEED_SHARE = 0.2
"""Measured forward speed below this share of the commanded one is "not moving"."""
STALL_MIN_COMMAND = 0.05
"""Forward commands below this (m/s) are not driving."""


def stall_bumps(
    time: np.ndarray,
    command: np.ndarray,
    velocity: np.ndarray,
    segment: np.ndarray | None = None,
    *,
    min_s: float = STALL_MIN_S,
) -> np.ndarray:
    """(N,) bump from odometry stalls: commanded forward (over :data:`STALL_MIN_COMMAND`)
    while the measured forward speed stays under :data:`STALL_SPEED_SHARE` of the command,
    pressed from the frame the stall has lasted ``min_s`` until it ends. A stall never
    spans a pause (``segment``).

    >>> t = np.arange(10) * 0.1
    >>> cmd = np.tile([0.3, 0.0], (10, 1))
    >>> vel = np.array([[0.3, 0]] * 4 + [[0.0, 0]] * 5 + [[0.3, 0]])
    >>> stall_bumps(t, cmd, vel).astype(int).tolist()
    [0, 0, 0, 0, 0, 0, 0, 1, 1, 0]
    """
    v_cmd = np.asarray(command, dtype=np.float64)[:, 0]
    v = np.asarray(velocity, dtype=np.float64)[:, 0]
    if not np.isfinite(v).any():
        raise DataError("a stall needs the measured velocity; this recording has no odometry")
    with np.errstate(invalid="ignore"):
        stalled = (v_cmd > STALL_MIN_COMMAND) & (np.abs(v) < STALL_SPEED_SHARE * v_cmd)
    seg = np.zeros(len(v), np.int64) if segment is None else np.asarray(segment)
    t = np.asarray(time, dtype=np.float64)
    bump = np.zeros(len(v), bool)
    since = None
    for n in range(len(v)):
        if n and seg[n] != seg[n - 1]:
            since = None
        if not stalled[n]:
            since = None
            continue
        since = t[n] if since is None else since
        bump[n] = t[n] - since >= min_s - 1e-9
    return bump


def file_bumps(time: np.ndarray, path: str | os.PathLike[str]) -> np.ndarray:
    """(N,) bump from a CSV file of event times, seconds from the recording's first frame
    (one per line; a header line and further columns are allowed): each event presses the
    first frame at or after it.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"bump file not found: {path}")
    events = []
    with open(path, newline="") as fh:
        for k, row in enumerate(csv.reader(fh), start=1):
            if not row or not row[0].strip():
                continue
            try:
                events.append(float(row[0]))
            except ValueError:
                if k == 1:
                    continue  # a header
                raise DataError(f"{path}, line {k}: {row[0]!r} is not a time in seconds") from None
    t = np.asarray(time, dtype=np.float64)
    events_arr = np.asarray(events)
    outside = (events_arr < t[0] - 1e-9) | (events_arr > t[-1] + 1e-9)
    if outside.any():
        raise DataError(
            f"{path}: {int(outside.sum())} event time(s) outside the recording "
            f"({t[0]:.2f} .. {t[-1]:.2f} s), e.g. {events_arr[outside][0]:g} s"
        )
    bump = np.zeros(t.size, bool)
    bump[np.searchsorted(t, events_arr - 1e-9, side="left")] = True
    return bump


def apply_bump_source(recording: str | os.PathLike[str], source: str) -> str:
    """Replace a Recording's ``bump`` by the events of ``source`` ("bumper": keep it,
    "stall", or a CSV file path), atomically; returns the ``bump_source`` recorded."""
    from flowahead.io.recording import Recording

    if source == "bumper":
        return str(Recording.load(recording).attrs.get("bump_source", "bumper"))
    rec = Recording.load(recording)
    if source == "stall":
        bump, name = stall_bumps(rec.time, rec.command, rec.velocity, rec.segment), "stall"
    elif source.endswith(".csv") or Path(source).is_file():
        bump, name = file_bumps(rec.time, source), "file"
    else:
        raise InvalidParameterError(
            f"--bump-from must be bumper, stall or a CSV file of event times, got {source!r}"
        )
    attrs = {**rec.attrs, "bump_source": name}
    if name == "file":
        attrs["bump_file"] = str(source)
    rec.with_streams(bump=bump, attrs=attrs).save(recording)
    return name
