"""Collision events for robots without a bumper: an odometry stall, an IMU deceleration
spike, or a file of event times.

The learner only needs to know when the robot hit something. Without a bumper that can be
read off the wheels (commanded forward, yet the measured speed stays near zero: the robot is
pushing against an obstacle), off an accelerometer (driving forward, the robot stops within
a few tens of milliseconds: a deceleration spike no drive does by itself) or from events
logged by hand or by another sensor (a CSV file of times). Each becomes the Recording's
``bump`` stream, with ``bump_source`` naming where it came from; nothing is invented where
the source says nothing. The IMU is not kept in a Recording, so ``imu`` events are found at
import (the bag and tub imports call :func:`imu_bumps`).
"""

from __future__ import annotations

import csv
import math
import os
import warnings
from dataclasses import dataclass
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


IMU_THRESHOLD = -3.0
"""Forward acceleration (m/s^2) above its slow baseline under which driving forward is a
collision: 0.3 g. A robot at the paper's 0.3 m/s that an obstacle stops within 0.1 s
decelerates by 3 m/s^2 on average, and more at the peak (a rigid contact lasts tens of
milliseconds). What a base does by itself stays well inside: velocity smoothers usually
limit it to about 1 m/s^2, and a MEMS accelerometer on a rolling base shakes by some
0.1-0.5 m/s^2 rms (typical figures, not measured here). Braking is no collision at any
deceleration, as only samples commanded forward count."""
IMU_BASELINE_S = 1.0
"""Width of the rolling median removed from the acceleration: long against an impact (under
0.1 s, which the median ignores), short against what it removes (gravity leaking in as the
base tilts, the sensor's bias drifting with temperature)."""
IMU_REFRACTORY_S = 1.0
"""After a collision, no other for this long: an impact rings (rebound, bumper spring,
the driver backing off), and the anticipation counts a bump only after 1 s released."""
IMU_AXES = ("x", "-x", "y", "-y", "z", "-z")
"""Which accelerometer axis points forward (REP 103's base_link: x)."""


@dataclass(frozen=True)
class ImpactRule:
    """How :func:`impact_times` finds collisions in accelerometer readings.

    Parameters
    ----------
    threshold : float
        m/s^2, negative: a collision is the forward acceleration, less its rolling
        median, falling under this (default :data:`IMU_THRESHOLD`).
    axis : str
        The forward axis of the readings: "x" (REP 103), or "-x", "y", "-y", "z", "-z"
        for an IMU mounted otherwise.
    baseline_s, refractory_s : float
        The rolling median's width and the shortest time between two collisions.

    Raises
    ------
    InvalidParameterError
        A threshold that is not negative, an unknown axis, a time that is not positive.

    >>> rule = ImpactRule(threshold=-4.0, axis="-y")
    >>> rule.forward(np.array([[0.0, 2.0, 9.8]])).tolist()
    [-2.0]
    """

    threshold: float = IMU_THRESHOLD
    axis: str = "x"
    baseline_s: float = IMU_BASELINE_S
    refractory_s: float = IMU_REFRACTORY_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold < 0):
            raise InvalidParameterError(
                "--imu-threshold must be a negative acceleration in m/s^2 (a deceleration), "
                f"got {self.threshold:g}"
            )
        if self.axis not in IMU_AXES:
            raise InvalidParameterError(
                f"--imu-axis must be one of {', '.join(IMU_AXES)}, got {self.axis!r}"
            )
        for name, value in (("baseline_s", self.baseline_s), ("refractory_s", self.refractory_s)):
            if not (math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"{name} must be a positive time in s, got {value}")

    def forward(self, accel: np.ndarray) -> np.ndarray:
        """(S,) forward acceleration of (S, 3) readings (x, y, z)."""
        column = np.asarray(accel, dtype=np.float64).reshape(-1, 3)[:, "xyz".index(self.axis[-1])]
        return -column if self.axis.startswith("-") else column


def _baseline(t: np.ndarray, a: np.ndarray, window_s: float) -> np.ndarray:
    """Centred rolling median of ``a`` over about ``window_s`` seconds. It never spans a
    silence longer than half the window (the IMU paused); the samples' mean rate sets the
    width, so bursts of equal receive times do not matter."""
    from scipy.ndimage import median_filter  # scipy.ndimage: imported when an IMU is read

    out = np.empty_like(a)
    bounds = [0, *(np.flatnonzero(np.diff(t) > window_s / 2) + 1).tolist(), t.size]
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        span = t[hi - 1] - t[lo]
        size = int(round(window_s * (hi - lo - 1) / span)) if span > 0 else 0
        out[lo:hi] = median_filter(a[lo:hi], size=size | 1, mode="nearest")
    return out


def impact_times(
    time_s: np.ndarray,
    forward_accel: np.ndarray,
    driving: np.ndarray | None = None,
    *,
    rule: ImpactRule = ImpactRule(),
) -> np.ndarray:
    """Times (s) of collisions in an accelerometer stream: samples where the forward
    acceleration less its rolling median over ``rule.baseline_s`` (gravity leaking in
    through a tilt, the sensor's bias) falls under ``rule.threshold`` while driving
    forward, at most one per ``rule.refractory_s``. Each is the first sample under the
    threshold, the contact.

    Parameters
    ----------
    time_s : (S,) float array
        Sample times in seconds, non-decreasing.
    forward_accel : (S,) float array
        m/s^2 along the robot's forward axis; NaN samples are left out.
    driving : (S,) bool array, optional
        Whether the robot was commanded forward at each sample: braking or reversing is
        no collision however hard. Default: every sample counts.

    >>> t = np.arange(300) / 100.0  # 3 s at 100 Hz
    >>> a = np.full(300, 0.5)  # gravity leaking in through a 3 degree pitch
    >>> a[150:155] = -8.0  # a 50 ms impact at 1.5 s
    >>> impact_times(t, a).tolist()
    [1.5]
    """
    t = np.asarray(time_s, dtype=np.float64)
    a = np.asarray(forward_accel, dtype=np.float64)
    gate = np.ones(t.shape, bool) if driving is None else np.asarray(driving, dtype=bool)
    if not (t.ndim == 1 and a.shape == t.shape == gate.shape):
        raise DataError(
            f"IMU times {t.shape}, accelerations {a.shape} and driving {gate.shape} differ"
        )
    if np.any(np.diff(t) < 0):
        raise DataError("IMU sample times decrease")
    keep = np.isfinite(a) & np.isfinite(t)
    t, a, gate = t[keep], a[keep], gate[keep]
    events: list[float] = []
    if not t.size:
        return np.zeros(0)
    residual = a - _baseline(t, a, rule.baseline_s)
    for n in np.flatnonzero((residual < rule.threshold) & gate).tolist():
        if not events or t[n] - events[-1] >= rule.refractory_s - 1e-9:
            events.append(float(t[n]))
    return np.asarray(events, dtype=np.float64)


def events_on_frames(
    events_s: np.ndarray, time_s: np.ndarray, segment: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bump and the events left out: each event presses the first frame at or after
    it, unless it lies in a pause (after a segment's last frame, before the next one's
    first) or outside the frames, where no frame is made and none is invented.

    >>> t = np.array([0.0, 0.1, 0.2, 5.0, 5.1])
    >>> seg = np.array([0, 0, 0, 1, 1])
    >>> bump, left_out = events_on_frames(np.array([0.15, 3.0, 5.1]), t, seg)
    >>> bump.astype(int).tolist(), left_out.tolist()
    ([0, 0, 1, 0, 1], [3.0])
    """
    t = np.asarray(time_s, dtype=np.float64)
    e = np.asarray(events_s, dtype=np.float64)
    seg = np.zeros(t.size, np.int64) if segment is None else np.asarray(segment)
    n = np.searchsorted(t, e - 1e-9, side="left")
    inside = n < t.size
    n = np.minimum(n, t.size - 1)
    on_frame = t[n] - e <= 1e-9
    same_segment = (n > 0) & (seg[n] == seg[np.maximum(n - 1, 0)])
    kept = inside & (on_frame | same_segment)
    bump = np.zeros(t.size, bool)
    bump[n[kept]] = True
    return bump, e[~kept]


def imu_bumps(
    imu_s: np.ndarray,
    accel: np.ndarray,
    time_s: np.ndarray,
    segment: np.ndarray | None = None,
    driving: np.ndarray | None = None,
    *,
    rule: ImpactRule = ImpactRule(),
    warning: type[Warning] = UserWarning,
) -> np.ndarray:
    """(N,) bump from (S, 3) accelerometer readings at ``imu_s`` (seconds, on the frames'
    clock ``time_s``): :func:`impact_times` on ``rule``'s forward axis, put on the frames
    by :func:`events_on_frames`. Collisions left out (in a pause, outside the frames) are
    announced by a ``warning``.

    >>> imu_s = np.arange(400) / 100.0
    >>> accel = np.tile([0.2, 0.0, 9.81], (400, 1))
    >>> accel[250:254, 0] = -9.0  # an impact at 2.5 s
    >>> frames = np.arange(40) / 10.0
    >>> np.flatnonzero(imu_bumps(imu_s, accel, frames)).tolist()
    [25]
    """
    events = impact_times(imu_s, rule.forward(accel), driving, rule=rule)
    bump, left_out = events_on_frames(events, time_s, segment)
    if left_out.size:
        warnings.warn(
            f"{left_out.size} IMU collision(s) left out, in a pause or outside the frames "
            "(no frame is made there): at "
            + ", ".join(f"{x:.2f} s" for x in left_out[:5])
            + (", ..." if left_out.size > 5 else ""),
            warning,
            stacklevel=3,
        )
    return bump


def apply_bump_source(recording: str | os.PathLike[str], source: str) -> str:
    """Replace a Recording's ``bump`` by the events of ``source`` ("bumper": keep it,
    "stall", or a CSV file path), atomically; returns the ``bump_source`` recorded.
    "imu" events are found at import (a Recording keeps no IMU): it only checks them."""
    from flowahead.io.recording import Recording

    rec = Recording.load(recording)
    if source == "bumper":
        return str(rec.attrs.get("bump_source", "bumper"))
    if source == "imu":
        if rec.attrs.get("bump_source") != "imu":
            raise InvalidParameterError(
                "--bump-from imu is read at import, from a bag's or tub's IMU; this recording "
                f"holds events from {rec.attrs.get('bump_source', 'bumper')}"
            )
        return "imu"
    if source == "stall":
        bump, name = stall_bumps(rec.time, rec.command, rec.velocity, rec.segment), "stall"
    elif source.endswith(".csv") or Path(source).is_file():
        bump, name = file_bumps(rec.time, source), "file"
    else:
        raise InvalidParameterError(
            f"--bump-from must be bumper, stall, imu or a CSV file of event times, got {source!r}"
        )
    attrs = {**rec.attrs, "bump_source": name}
    if name == "file":
        attrs["bump_file"] = str(source)
    rec.with_streams(bump=bump, attrs=attrs).save(recording)
    return name
