"""A small synthetic robot Recording for examples, tests and a first try of the pipeline.

The robot drives stop / forward / left-turn commands held 3 s each; its grid flow follows
the command ``delay`` frames late (flow[t] spans (t-1, t], so it shows the command of frame
t - 1 - delay): the floor flows down while driving forward, everything flows sideways while
turning. With ``bumps`` it presses its bumper for two frames every 20 s. Nothing here is
simulated; it is made to be fast and to have a known answer.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from flowahead.io.actions import ACTION_COMMANDS, matches_actions
from flowahead.io.recording import RecordingWriter

CAMERA_ATTRS = {"width": 64, "height": 48, "fx": 50.0, "fy": 50.0, "cx": 31.5, "cy": 23.5}
"""The example robot's camera: 64x48 pixels, principal point at the centre."""


def example_recording(
    path: str | os.PathLike[str],
    *,
    n: int = 900,
    rate_hz: float = 15.0,
    delay: int = 6,
    bumps: bool = True,
    command_scale: float = 1.0,
    odometry: bool = True,
    seed: int = 3,
) -> Path:
    """Write the example Recording (64x48 images, a 4x5 flow grid) and return its path.

    >>> import tempfile
    >>> from flowahead.io import Recording
    >>> rec = Recording.load(example_recording(Path(tempfile.mkdtemp()) / "robot.h5", n=300))
    >>> rec.n_frames, rec.grid, int(rec.bump.sum())
    (300, Grid(rows=4, cols=5), 2)

    ``command_scale`` other than 1 makes the commands continuous (teleop at other speeds
    than the five actions'): their ``action`` is then -1. Without ``odometry`` the measured
    velocity is unknown (NaN), as on a robot without wheel encoders.
    """
    rng = np.random.default_rng(seed)
    action = np.repeat(rng.choice([0, 1, 3], n // 45 + 1), 45)[:n].astype(np.int8)
    command = ACTION_COMMANDS[action] * np.float32(command_scale)
    action = np.where(matches_actions(command), action, -1).astype(np.int8)
    lag = delay + 1
    forward = np.concatenate([np.zeros(lag), command[:-lag, 0]])
    turn = np.concatenate([np.zeros(lag), command[:-lag, 1]])
    flow = np.zeros((n, 4, 5, 2), np.float32)
    flow[..., 1] = (forward * 8)[:, None, None] + rng.normal(0, 0.05, (n, 4, 5))
    flow[..., 0] = (turn * 5)[:, None, None] + rng.normal(0, 0.05, (n, 4, 5))
    flow[0] = np.nan
    attrs = {
        "rate_hz": rate_hz,
        **CAMERA_ATTRS,
        "grid": np.array([4, 5]),
        "flow_method": "dis",
    }
    with RecordingWriter(path, attrs, streams=("flow", "image")) as w:
        for i in range(n):
            w.append(
                time=i / rate_hz,
                action=action[i],
                command=command[i],
                velocity=command[i] if odometry else np.full(2, np.nan, np.float32),
                bump=bumps and (i % 300) in (290, 291),
                flow=flow[i],
                image=np.full((48, 64, 3), i % 256, np.uint8),
            )
    return Path(path)
