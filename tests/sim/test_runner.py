"""simulate(): valid, reproducible Recordings, written atomically; maps, video and the verb."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import imageio_ffmpeg
import numpy as np
import pytest

from flowahead.cli import main
from flowahead.errors import RecordingError
from flowahead.io.actions import ACTION_COMMANDS
from flowahead.io.recording import Recording
from flowahead.sim import SimConfig, plot_topdown, simulate, write_video

SMALL = dict(width=64, height=48)
MINUTES = 40 / 15 / 60  # 40 frames


def _datasets(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path) as h5:
        return {k: h5[k][()] for k in h5}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "run.h5"
    return simulate(SimConfig(world_seed=4, **SMALL), MINUTES, out, progress=False)


def test_recording_is_valid_with_truthful_attrs(small_run):
    rec = Recording.load(small_run, images=True, depth=True)
    assert rec.n_frames == 40
    assert rec.image.shape == (40, 48, 64, 3) and rec.depth.shape == (40, 48, 64)
    assert rec.camera_pose.shape == (40, 4, 4)
    np.testing.assert_allclose(rec.time, np.arange(40) / 15.0)
    np.testing.assert_array_equal(rec.command, ACTION_COMMANDS[rec.action])
    a = rec.attrs
    assert a["world_seed"] == 4 and a["actuation_delay_s"] == pytest.approx(0.4)
    assert (a["width"], a["height"], a["rate_hz"]) == (64, 48, 15.0)
    assert a["cx"] == pytest.approx(31.5) and a["cy"] == pytest.approx(23.5)
    assert a["fx"] == pytest.approx(24.0 / np.tan(np.deg2rad(43.0) / 2)) == a["fy"]
    # The first camera pose is the start pose's camera.
    x, y, _ = a["start_pose"]
    assert np.hypot(rec.camera_pose[0, 0, 3] - x, rec.camera_pose[0, 1, 3] - y) < 0.05
    assert np.all(rec.depth > 0) and rec.image.std() > 10


def test_same_seed_same_recording_bit_for_bit(small_run, tmp_path):
    again = simulate(SimConfig(world_seed=4, **SMALL), MINUTES, tmp_path / "b.h5", progress=False)
    a, b = _datasets(small_run), _datasets(again)
    assert a.keys() == b.keys()
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    other = simulate(SimConfig(world_seed=5, **SMALL), MINUTES, tmp_path / "c.h5", progress=False)
    c = _datasets(other)
    assert not np.array_equal(a["image"][0], c["image"][0])
    assert not np.array_equal(a["camera_pose"], c["camera_pose"])


def test_frame_hook_fills_extra_streams_and_attrs(tmp_path):
    seen = []

    def hook(n, obs, info):
        seen.append(n)
        grid = obs["depth"][::16, ::16][:2, :3]  # any per-frame value of the right shape
        return {"flow": np.stack([grid, -grid], -1)}

    out = simulate(
        SimConfig(world_seed=1, **SMALL),
        10 / 15 / 60,
        tmp_path / "f.h5",
        images=False,
        depth=False,
        camera_pose=False,
        extra_streams=("flow",),
        extra_attrs={"grid": (2, 3), "flow_method": "test"},
        frame_hook=hook,
        progress=False,
    )
    rec = Recording.load(out)
    assert seen == list(range(10))
    assert rec.flow.shape == (10, 2, 3, 2) and rec.attrs["flow_method"] == "test"
    assert not rec.has("image") and not rec.has("depth") and rec.camera_pose is None


def test_hook_missing_a_stream_and_interruption_leave_no_file(tmp_path):
    out = tmp_path / "x.h5"
    with pytest.raises(ValueError, match="no value for"):
        simulate(
            SimConfig(**SMALL),
            MINUTES,
            out,
            extra_streams=("flow",),
            extra_attrs={"grid": (1, 1)},
            frame_hook=lambda n, o, i: {},
            progress=False,
        )

    def interrupt(n, obs, info):
        if n == 5:
            raise KeyboardInterrupt
        return {}

    with pytest.raises(KeyboardInterrupt):
        simulate(SimConfig(**SMALL), MINUTES, out, frame_hook=interrupt, progress=False)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="minutes"):
        simulate(SimConfig(**SMALL), -1.0, out)


def test_sigterm_leaves_previous_file_untouched(tmp_path):
    out = tmp_path / "run.h5"
    out.write_bytes(b"previous contents")
    env = {**os.environ, "FLOWAHEAD_NO_PROGRESS": "1", "MUJOCO_GL": "egl"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flowahead",
            "simulate",
            "--minutes",
            "5",
            "--width",
            "32",
            "--height",
            "24",
            "--out",
            str(out),
        ],
        env=env,
        stderr=subprocess.PIPE,
    )
    # Wait until the run is writing its temporary file, then kill it.
    deadline = time.monotonic() + 60
    while not any(p.name.startswith(".run.h5.tmp") for p in tmp_path.iterdir()):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    assert proc.returncode != 0
    assert out.read_bytes() == b"previous contents"
    assert [p.name for p in tmp_path.iterdir()] == ["run.h5"]


def test_topdown_and_video(small_run, tmp_path):
    import imageio.v3 as iio

    png = plot_topdown(small_run, tmp_path / "map.png")
    img = iio.imread(png)
    assert img.ndim == 3 and img.shape[0] > 300
    # Dead reckoning from the encoders when a Recording has no camera poses.
    rec = Recording.load(small_run)
    plot_topdown(rec.with_streams(camera_pose=None), tmp_path / "map2.png")
    mp4 = write_video(small_run, tmp_path / "cam.mp4")
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    assert tuple(meta["size"]) == (64, 48) and meta["fps"] == pytest.approx(15.0)
    assert sum(1 for _ in reader) == 40
    # no frames: refused in one error, the video already there kept
    before = mp4.read_bytes()
    empty = rec.slice(0, 0).with_streams(image=np.zeros((0, 48, 64, 3), np.uint8))
    with pytest.raises(RecordingError, match="no frames"):
        write_video(empty, mp4)
    assert mp4.read_bytes() == before


def test_simulate_verb_writes_recording_and_map(tmp_path, capsys):
    out = tmp_path / "cli.h5"
    code = main(
        [
            "simulate",
            "--minutes",
            "0.02",
            "--world-seed",
            "2",
            "--rate",
            "10",
            "--actuation-delay",
            "0.3",
            "--width",
            "40",
            "--height",
            "30",
            "--no-depth",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    rec = Recording.load(out)
    assert rec.n_frames == 12 and rec.attrs["actuation_delay_s"] == pytest.approx(0.3)
    assert rec.has("image") and not rec.has("depth")
    assert (tmp_path / "cli.topdown.png").exists()
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args,message",
    [
        (["--rate", "0"], "rate_hz"),
        (["--minutes", "-2"], "minutes"),
        (["--actuation-delay", "-1"], "actuation_delay_s"),
        (["--world-seed", "-3"], "world_seed"),
        (["--out", "run.txt"], ".h5"),
    ],
)
def test_simulate_verb_bad_input_is_one_line(tmp_path, capsys, args, message):
    code = main(["simulate", "--out", str(tmp_path / "r.h5"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error:") and message in err[0]
    assert not (tmp_path / "r.h5").exists()


def test_simulate_verb_help():
    assert main(["simulate", "--help"]) == 0


def test_rendering_does_not_change_the_run(small_run):
    """Driving statistics from kinematics-only runs hold for rendered runs too."""
    from flowahead.sim import JoystickDriver, RobotEnv, drive

    rec = Recording.load(small_run)
    cfg = SimConfig(world_seed=4, render=False, **SMALL)
    env = RobotEnv(cfg)
    rows = list(drive(env, JoystickDriver(cfg.resolved_driver_seed, 15.0), 40, seed=4))
    np.testing.assert_array_equal([r[3] for r in rows], rec.action)
    np.testing.assert_array_equal(np.array([r[1]["velocity"] for r in rows]), rec.velocity)
    np.testing.assert_array_equal(np.array([r[1]["camera_pose"] for r in rows]), rec.camera_pose)
