"""Collision events without a bumper: odometry stalls and files of event times."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.errors import DataError, InvalidParameterError
from flowahead.evaluation.example_data import example_recording
from flowahead.io import Recording
from flowahead.io.bump_sources import apply_bump_source, file_bumps, stall_bumps


def _stream(stall_frames: range, n: int = 60, rate: float = 15.0):
    t = np.arange(n) / rate
    cmd = np.tile([0.3, 0.0], (n, 1))
    vel = cmd.copy()
    vel[list(stall_frames), 0] = 0.01  # pushing against a wall
    return t, cmd, vel


def test_a_stall_of_0_3_s_is_a_bump_and_a_shorter_one_is_not():
    t, cmd, vel = _stream(range(10, 20))  # 10 frames = 0.67 s at 15 Hz
    bump = stall_bumps(t, cmd, vel)
    # pressed from the frame 0.3 s (4.5 frames -> the 5th after the start) into the stall
    assert np.flatnonzero(bump).tolist() == list(range(15, 20))
    t, cmd, vel = _stream(range(10, 14))  # 0.2 s: a hesitation, no collision
    assert not stall_bumps(t, cmd, vel).any()
    standing = np.zeros_like(cmd)  # commanded to stand still: not a stall
    assert not stall_bumps(t, standing, np.zeros_like(cmd)).any()


def test_a_stall_does_not_span_a_pause():
    t, cmd, vel = _stream(range(10, 20))
    seg = (np.arange(60) >= 14).astype(np.int32)  # a pause before frame 14
    # the 0.33 s after the pause count anew: only frame 19 is 0.3 s into a stall
    assert np.flatnonzero(stall_bumps(t, cmd, vel, seg)).tolist() == [19]


def test_event_file_presses_the_first_frame_at_or_after_each_event(tmp_path):
    t = np.arange(30) / 10.0
    f = tmp_path / "events.csv"
    f.write_text("time_s,what\n0.45,wall\n2.0,chair\n")
    assert np.flatnonzero(file_bumps(t, f)).tolist() == [5, 20]
    f.write_text("0.5\nsoon\n")
    with pytest.raises(DataError, match="line 2: 'soon'"):
        file_bumps(t, f)
    f.write_text("9.0\n")
    with pytest.raises(DataError, match="outside the recording"):
        file_bumps(t, f)


def test_apply_rewrites_the_recording_and_names_the_source(tmp_path):
    path = example_recording(tmp_path / "r.h5", n=120, bumps=False)
    events = tmp_path / "e.csv"
    events.write_text("1.0\n5.0\n")
    assert apply_bump_source(path, str(events)) == "file"
    rec = Recording.load(path)
    assert rec.attrs["bump_source"] == "file" and np.flatnonzero(rec.bump).tolist() == [15, 75]
    assert rec.has("image")  # the frames were kept
    with pytest.raises(InvalidParameterError, match="--bump-from"):
        apply_bump_source(path, "imu")
    nodom = example_recording(tmp_path / "n.h5", n=60, odometry=False)
    with pytest.raises(DataError, match="no odometry"):
        apply_bump_source(nodom, "stall")
