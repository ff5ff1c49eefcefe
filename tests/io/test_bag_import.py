"""import_bags on bags of all three formats: every stream against the truth written into them."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from bag_fixtures import FORMATS, BagBuilder, strip_definitions, truth_image

from flowahead.io.actions import ACTION_NAMES
from flowahead.io.bags import BagImportWarning, import_bags
from flowahead.io.recording import Recording

S = 10**9
T0 = 1_700_000_000 * S  # an epoch-like start, so nanosecond arithmetic is exercised
FRAME_S = [0.0, 0.1, 0.2, 0.31, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]  # one late frame
# (time s, v, w): forward, left, a continuous command, backward, one exactly at a frame
# time (0.8 s, it applies to that frame), stop.
COMMANDS = [
    (0.05, 0.3, 0.0),
    (0.32, 0.0, 0.6),
    (0.5, 0.15, 0.2),
    (0.7, -0.3, 0.0),
    (0.8, 0.0, -0.6),
    (0.95, 0.0, 0.0),
]
EXPECTED_ACTIONS = {0.05: 1, 0.32: 3, 0.5: -1, 0.7: 2, 0.8: 4, 0.95: 0}
ODOM = [(0.02 + 0.03 * k, 0.01 * k, -0.02 * k) for k in range(40)]
# kobuki events (time s, bumper, pressed): centre and left overlap and the press lasts
# until both are released; the right bumper's press at 0.745-0.76 falls between frames.
BUMPS = [
    (0.33, 1, True),
    (0.41, 0, True),
    (0.52, 1, False),
    (0.61, 0, False),
    (0.745, 2, True),
    (0.76, 2, False),
]
PRESSED_INTERVALS = [(0.33, 0.61), (0.745, 0.76)]
FX, FY, CX, CY = 30.5, 31.0, 15.2, 11.7
DISTORTION = (0.12, -0.25, 0.001, -0.002, 0.03)


def ns(t: float) -> int:
    return T0 + round(t * S)


def scenario(fmt: str, encoding: str = "rgb8") -> BagBuilder:
    b = BagBuilder(fmt)
    for k, t in enumerate(FRAME_S):
        if encoding == "png":
            b.compressed("/camera/rgb/image_raw/compressed", ns(t), truth_image(seed=k), "png")
        else:
            b.image("/camera/rgb/image_raw", ns(t), truth_image(seed=k), encoding)
    for t, v, w in COMMANDS:
        b.twist("/cmd_vel", ns(t), v, w)
    for t, v, w in ODOM:
        b.odom("/odom", ns(t), v, w)
    for t, bumper, pressed in BUMPS:
        b.kobuki("/mobile_base/events/bumper", ns(t), bumper, pressed)
    b.camera_info("/camera/rgb/camera_info", ns(0.0), 32, 24, FX, FY, CX, CY, DISTORTION)
    b.camera_info("/camera/depth/camera_info", ns(0.0), 32, 24, 1.0, 1.0, 1.0, 1.0)
    return b


def latest(events, t):
    """Reference zero-order hold by linear scan: the last event at or before t, or None."""
    found = None
    for event in events:
        if event[0] <= t + 1e-12:
            found = event
    return found


def assert_same_streams(a, b, names=("time", "action", "command", "velocity", "bump", "image")):
    for name in names:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture(scope="module", params=[("ros1", "rgb8"), ("sqlite3", "bgr8"), ("mcap", "png")])
def imported(request, tmp_path_factory):
    fmt, encoding = request.param
    folder = tmp_path_factory.mktemp(fmt)
    bag = scenario(fmt, encoding).write(folder / "run")
    out = import_bags([bag], folder / "run.h5")
    return Recording.load(out, images=True), bag


def test_time_is_seconds_since_first_frame(imported):
    rec, _ = imported
    np.testing.assert_allclose(rec.time, FRAME_S, atol=1e-9)
    assert rec.attrs["start_time_ns"] == ns(0.0)
    assert rec.rate_hz == pytest.approx(10.0)  # the median, despite the late frame


def test_images_are_the_frames_written(imported):
    rec, _ = imported
    assert rec.image.shape == (len(FRAME_S), 24, 32, 3)
    for k in range(len(FRAME_S)):
        np.testing.assert_array_equal(rec.image[k], truth_image(seed=k))


def test_command_and_action_are_held(imported):
    rec, _ = imported
    for n, t in enumerate(FRAME_S):
        event = latest(COMMANDS, t)
        if event is None:  # before the first command the robot is at rest
            assert rec.action[n] == ACTION_NAMES.index("stop")
            np.testing.assert_array_equal(rec.command[n], [0.0, 0.0])
        else:
            assert rec.action[n] == EXPECTED_ACTIONS[event[0]], t
            np.testing.assert_allclose(rec.command[n], event[1:], atol=1e-7)


def test_velocity_is_odometry_twist_held(imported):
    rec, _ = imported
    for n, t in enumerate(FRAME_S):
        event = latest(ODOM, t)
        if event is None:
            assert np.all(np.isnan(rec.velocity[n]))
        else:
            np.testing.assert_allclose(rec.velocity[n], event[1:], atol=1e-6)


def test_bump_held_until_released_and_short_presses_kept(imported):
    rec, _ = imported
    expected = []
    for n, t in enumerate(FRAME_S):
        # Pressed at some moment of (previous frame, this frame]; frame 0: at its time.
        start = FRAME_S[n - 1] if n else t
        expected.append(any(a <= t and b > start for a, b in PRESSED_INTERVALS))
    np.testing.assert_array_equal(rec.bump, expected)
    assert rec.bump.sum() == 5  # 0.4-0.7 (released at 0.61), 0.8 from the short press


def test_attributes_name_sources_and_intrinsics(imported):
    rec, bag = imported
    a = rec.attrs
    assert (a["width"], a["height"]) == (32, 24)
    assert (a["fx"], a["fy"], a["cx"], a["cy"]) == (FX, FY, CX, CY)
    assert a["intrinsics_source"] == "camera_info /camera/rgb/camera_info"
    assert a["distortion_model"] == "plumb_bob"
    np.testing.assert_array_equal(a["distortion"], DISTORTION)
    assert a["source_bags"] == [str(bag)]
    assert a["command_topic"] == "/cmd_vel"
    assert a["odometry_topic"] == "/odom"
    assert a["bump_topic"] == "/mobile_base/events/bumper"
    assert a["image_topic"].startswith("/camera/rgb/image_raw")
    assert "missing_streams" not in a
    fmt = "ros1" if bag.suffix == ".bag" else "mcap" if any(bag.glob("*.mcap")) else "ros2-sqlite3"
    assert (a["source_format"], a["bump_source"]) == (fmt, "bumper")


def test_rate_resamples_by_zero_order_hold(tmp_path):
    bag = scenario("ros1").write(tmp_path / "run")
    rec = Recording.load(import_bags([bag], tmp_path / "r.h5", rate_hz=4.0), images=True)
    ticks = np.arange(0, 1.1 + 1e-9, 0.25)
    np.testing.assert_allclose(rec.time, ticks, atol=1e-9)
    assert rec.rate_hz == 4.0
    for n, t in enumerate(ticks):
        k = max(i for i, ft in enumerate(FRAME_S) if ft <= t + 1e-12)
        np.testing.assert_array_equal(rec.image[n], truth_image(seed=k))
        assert rec.action[n] == (EXPECTED_ACTIONS[latest(COMMANDS, t)[0]] if t >= 0.05 else 0)


@pytest.mark.parametrize("formats", [("ros1", "ros1"), ("sqlite3", "mcap")])
def test_split_bags_merge_in_time_order(formats, tmp_path):
    whole = scenario(formats[0])
    pieces = []
    for k, fmt in enumerate(formats):
        piece = scenario(fmt)
        piece.items = [i for i in piece.items if (i[2] < ns(0.55)) == (k == 0)]
        pieces.append(piece.write(tmp_path / f"piece_{k}"))
    merged = Recording.load(import_bags(pieces, tmp_path / "m.h5"), images=True)
    single = Recording.load(import_bags([whole.write(tmp_path / "w")], tmp_path / "w.h5"))
    assert_same_streams(merged, single, ("time", "action", "command", "velocity", "bump"))
    assert merged.attrs["source_bags"] == [str(p) for p in pieces]
    for k in range(len(FRAME_S)):
        np.testing.assert_array_equal(merged.image[k], truth_image(seed=k))


def test_cmd_timeout_turns_old_commands_into_stop(tmp_path):
    b = BagBuilder("sqlite3")
    for k in range(11):
        b.image("/image", ns(0.1 * k), truth_image(seed=k))
    b.twist("/cmd", ns(0.05), 0.3, 0.0)
    b.twist("/cmd", ns(0.62), 0.0, 0.6)
    with pytest.warns(BagImportWarning):
        out = import_bags([b.write(tmp_path / "b")], tmp_path / "r.h5", cmd_timeout_s=0.3)
    rec = Recording.load(out)
    # forward 0.05-0.35 (frames 0.1-0.3), stop, left 0.62-0.92 (frames 0.7-0.9), stop.
    np.testing.assert_array_equal(rec.action, [0, 1, 1, 1, 0, 0, 0, 3, 3, 3, 0])
    np.testing.assert_array_equal(rec.command[4], [0.0, 0.0])
    assert rec.attrs["cmd_timeout_s"] == 0.3


def test_twist_stamped_rosaria_bumpers_and_default_intrinsics(tmp_path):
    b = BagBuilder("mcap")
    for k in range(5):
        b.image("/cam/image", ns(0.1 * k), truth_image(seed=k), "mono8")
    b.twist("/cmd_vel_stamped", ns(0.0), 0.0, -0.6, stamped=True)
    b.rosaria("/RosAria/bumper_state", ns(0.0), [False] * 5, [False] * 5)
    b.rosaria("/RosAria/bumper_state", ns(0.15), [False, False, True, False, False], [False] * 5)
    b.rosaria("/RosAria/bumper_state", ns(0.25), [False] * 5, [False, True, False, False, False])
    b.rosaria("/RosAria/bumper_state", ns(0.35), [False] * 5, [False] * 5)
    with pytest.warns(BagImportWarning) as caught:
        rec = Recording.load(import_bags([b.write(tmp_path / "b")], tmp_path / "r.h5"))
    assert any("default 58 deg horizontal" in str(w.message) for w in caught)
    np.testing.assert_array_equal(rec.action, [4] * 5)
    # pressed during [0.15, 0.35): the frames whose interval (t - 0.1, t] meets it
    np.testing.assert_array_equal(rec.bump, [False, False, True, True, True])
    fx = 16.0 / math.tan(math.radians(29.0))  # half width over tan(half FOV)
    assert rec.attrs["fx"] == pytest.approx(fx)
    assert rec.attrs["fy"] == pytest.approx(fx)
    assert (rec.attrs["cx"], rec.attrs["cy"]) == (15.5, 11.5)
    assert "no CameraInfo" in rec.attrs["intrinsics_source"]
    assert "missing_streams" in rec.attrs and rec.attrs["missing_streams"] == ["velocity"]


def test_bool_collision_topic_and_no_cmd(tmp_path):
    b = BagBuilder("ros1")
    for k in range(4):
        b.image("/image", ns(0.1 * k), truth_image(seed=k))
    b.bool("/collision", ns(0.1), True)
    b.bool("/collision", ns(0.2), False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagImportWarning)
        rec = Recording.load(
            import_bags([b.write(tmp_path / "b")], tmp_path / "r.h5", require_cmd=False)
        )
    # pressed during [0.1, 0.2): frame 0.1 and the interval (0.1, 0.2] of frame 0.2
    np.testing.assert_array_equal(rec.bump, [False, True, True, False])
    np.testing.assert_array_equal(rec.action, [-1] * 4)
    assert np.all(np.isnan(rec.command)) and np.all(np.isnan(rec.velocity))
    assert rec.attrs["missing_streams"] == ["command", "velocity"]


def test_camera_info_scaled_to_a_resized_image_stream(tmp_path):
    b = BagBuilder("sqlite3")
    for k in range(3):
        b.image("/camera/image", ns(0.1 * k), truth_image(seed=k))
    b.twist("/cmd_vel", ns(0.0), 0.0, 0.0)
    b.camera_info("/camera/camera_info", ns(0.0), 64, 48, 60.0, 62.0, 31.5, 23.5)
    with pytest.warns(
        BagImportWarning, match=r"no topic for velocity \(stored as NaN\), bump \(stored as False\)"
    ):
        rec = Recording.load(import_bags([b.write(tmp_path / "b")], tmp_path / "r.h5"))
    assert (rec.attrs["fx"], rec.attrs["fy"]) == (30.0, 31.0)
    assert (rec.attrs["cx"], rec.attrs["cy"]) == (15.5, 11.5)  # centre stays the centre
    assert "scaled from 64x48" in rec.attrs["intrinsics_source"]
    assert (rec.attrs["source_format"], rec.attrs["bump_source"]) == ("ros2-sqlite3", "none")


def test_uncalibrated_camera_info_falls_back_to_the_default(tmp_path):
    b = scenario("ros1")
    b.items = [i for i in b.items if i[0] != "/camera/rgb/camera_info"]
    b.camera_info("/camera/rgb/camera_info", ns(0.0), 32, 24, 0.0, 0.0, 0.0, 0.0)
    with pytest.warns(BagImportWarning, match="'/camera/rgb/camera_info' is uncalibrated"):
        rec = Recording.load(import_bags([b.write(tmp_path / "b")], tmp_path / "r.h5"))
    assert rec.attrs["fx"] == pytest.approx(16.0 / math.tan(math.radians(29.0)))


@pytest.mark.parametrize("fmt", FORMATS)
def test_explicit_topics_pick_among_several(fmt, tmp_path):
    b = BagBuilder(fmt)
    for k in range(3):
        b.image("/left/image", ns(0.1 * k), truth_image(seed=k))
        b.image("/right/image", ns(0.1 * k + 0.01), truth_image(seed=10 + k))
    b.twist("/cmd_vel", ns(0.0), 0.3, 0.0)
    b.twist("/nav/cmd_vel", ns(0.0), 0.0, 0.6)
    with pytest.warns(BagImportWarning):
        out = import_bags(
            [b.write(tmp_path / "b")],
            tmp_path / "r.h5",
            image_topic="/right/image",
            cmd_topic="/nav/cmd_vel",
        )
    rec = Recording.load(out, images=True)
    np.testing.assert_array_equal(rec.image[2], truth_image(seed=12))
    np.testing.assert_array_equal(rec.action, [3, 3, 3])


@pytest.mark.parametrize("stripped", [None, {"kobuki_ros_interfaces/msg/BumperEvent"}])
def test_ros2_bag_without_embedded_definitions(stripped, tmp_path):
    bag = scenario("sqlite3").write(tmp_path / "run")
    strip_definitions(bag, stripped)
    rec = Recording.load(import_bags([bag], tmp_path / "r.h5"), images=True)
    reference = Recording.load(
        import_bags([scenario("sqlite3").write(tmp_path / "ref")], tmp_path / "ref.h5"), images=True
    )
    assert_same_streams(rec, reference)
    assert rec.bump.any()


@pytest.mark.parametrize(
    ("fmt", "compression"),
    [("ros1", "bz2"), ("ros1", "lz4"), ("sqlite3", "message"), ("mcap", "file")],
)
def test_compressed_bags_import_like_plain_ones(fmt, compression, tmp_path):
    packed = scenario(fmt).write(tmp_path / "packed", compression=compression)
    plain = scenario(fmt).write(tmp_path / "plain")
    a = Recording.load(import_bags([packed], tmp_path / "a.h5"), images=True)
    b = Recording.load(import_bags([plain], tmp_path / "b.h5"), images=True)
    assert_same_streams(a, b)
    assert a.attrs["source_format"] == b.attrs["source_format"] != "unknown"


def test_rate_above_the_image_rate_repeats_frames_and_warns(tmp_path):
    bag = scenario("mcap").write(tmp_path / "run")
    with pytest.warns(BagImportWarning, match="above the image rate"):
        out = import_bags([bag], tmp_path / "r.h5", rate_hz=20.0)
    rec = Recording.load(out, images=True)
    assert rec.n_frames == 23  # 0 .. 1.1 s every 50 ms
    np.testing.assert_array_equal(rec.image[0], rec.image[1])
    np.testing.assert_array_equal(rec.image[1], truth_image(seed=0))


def test_a_pause_starts_a_segment_and_no_frame_is_made_inside_it(tmp_path, capsys):
    """Teleop with a 5 s pause: at --rate 10 the import makes no frame in the pause (the
    old zero-order hold invented 50 frames of one frozen image there), and the CLI says so."""
    from flowahead.cli import main

    b = BagBuilder("sqlite3")
    times = [0.1 * k for k in range(10)] + [5.9 + 0.1 * k for k in range(10)]
    for k, t in enumerate(times):
        b.image("/image", ns(t), truth_image(seed=k))
    b.twist("/cmd", ns(0.05), 0.3, 0.0)
    bag = b.write(tmp_path / "b")
    rec = Recording.load(import_bags([bag], tmp_path / "r.h5", rate_hz=10.0), images=True)
    assert rec.segment_starts.tolist() == [10] and rec.n_frames == 20
    assert rec.segment_ids.tolist() == [0] * 10 + [1] * 10
    inside = (rec.time > 0.9 + 1e-9) & (rec.time < 5.9 - 1e-9)
    assert not inside.any()  # not one frame inside the pause
    np.testing.assert_array_equal(rec.image[10], truth_image(seed=10))
    # the CLI prints the pauses it found; a --max-gap above the pause keeps one segment
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "c.h5")]) == 0
    out = capsys.readouterr().out
    assert "2 segments; pauses (no frame made in them): 5.0 s at 0.9 s" in out
    one = Recording.load(import_bags([bag], tmp_path / "o.h5", max_gap_s=10.0))
    assert one.segment_starts.size == 0
