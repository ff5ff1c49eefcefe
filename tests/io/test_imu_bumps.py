"""Collisions from an IMU (``--bump-from imu``): bags and tubs against the impacts injected."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from bag_fixtures import FORMATS, BagBuilder, truth_image
from test_tub_import import write_tub

from flowahead.cli import main
from flowahead.errors import BagError, InvalidParameterError
from flowahead.io.bag_topics import select_topics
from flowahead.io.bags import import_bags
from flowahead.io.bump_sources import ImpactRule, events_on_frames, impact_times
from flowahead.io.recording import Recording
from flowahead.io.tubs import import_tub

S = 10**9
PULSE_S = 0.06  # a rigid contact: the speed is lost within tens of milliseconds


def forward_accel(t, impacts, brakes=(), seed=0):
    """m/s^2 along x: gravity leaking in through an IMU pitched 15 degrees nose-down (-2.5,
    so the raw readings cross -3 m/s^2 all the time), a bias, floor vibration and the
    base's own gentle speed changes, plus half-sine impacts (-9 m/s^2 peak, then a rebound)
    starting at ``impacts`` and 0.2 s of hard braking (-5 m/s^2) at ``brakes``."""
    rng = np.random.default_rng(seed)
    a = 9.81 * np.sin(np.radians(-15.0)) - 0.15 + 0.3 * rng.standard_normal(t.size)
    a += 0.4 * np.sin(2 * np.pi * t / 7.0)
    for t0 in impacts:
        pulse = (t >= t0) & (t < t0 + PULSE_S)
        a[pulse] -= 9.0 * np.sin(np.pi * (t[pulse] - t0) / PULSE_S)
        a[(t >= t0 + PULSE_S) & (t < t0 + 2 * PULSE_S)] += 2.0
    for t0 in brakes:
        a[(t >= t0) & (t < t0 + 0.2)] -= 5.0
    return a


def readings(a):
    """(S, 3) accelerometer readings with gravity on z and vibration on y."""
    z = np.full(a.size, 9.81 * np.cos(np.radians(15.0)))
    return np.stack([a, 0.1 * np.cos(np.arange(a.size)), z], axis=1)


def test_impacts_are_found_at_contact_once_each_and_braking_is_not_one():
    t = np.arange(2000) / 100.0  # 20 s at 100 Hz
    hits, double, brake = [2.53, 7.41, 12.0], [15.2, 15.6], 10.0
    a = forward_accel(t, hits + double, [brake])
    driving = ~((t >= brake - 0.05) & (t < brake + 0.5))  # commanded stop while braking
    found = impact_times(t, a, driving)
    # one event per impact (the double hit 0.4 s apart is one), within 30 ms of contact
    expected = np.array(hits + double[:1])
    assert found.shape == expected.shape
    assert np.all((found >= expected) & (found - expected < 0.03))
    assert impact_times(t, a).size == found.size + 1  # ungated, the braking counts too
    # a threshold beyond the impacts' peak finds nothing
    assert impact_times(t, a, driving, rule=ImpactRule(threshold=-12.0)).size == 0


def test_events_in_a_pause_or_outside_the_frames_are_left_out():
    frames = np.array([1.0, 1.1, 1.2, 9.0, 9.1])
    seg = np.array([0, 0, 0, 1, 1])
    bump, left = events_on_frames(np.array([0.5, 1.05, 1.2, 4.0, 9.0, 9.5]), frames, seg)
    assert np.flatnonzero(bump).tolist() == [1, 2, 3]
    assert left.tolist() == [0.5, 4.0, 9.5]


def test_impact_rule_checks_its_values():
    with pytest.raises(InvalidParameterError, match="--imu-threshold must be a negative"):
        ImpactRule(threshold=3.0)
    with pytest.raises(InvalidParameterError, match="--imu-axis must be one of"):
        ImpactRule(axis="forward")
    assert ImpactRule(axis="-x").forward(np.array([[2.0, 0.0, 9.8]])).tolist() == [-2.0]


# --------------------------------------------------------------------------- bags
IMAGE_S = np.concatenate([np.arange(81) * 0.1, 14.0 + np.arange(61) * 0.1])  # a 6 s pause
HITS, IN_PAUSE, DOUBLE, BRAKE = [2.53, 5.07, 15.34], 11.0, [18.81, 19.11], 6.5


def write_imu_bag(tmp_path, fmt="mcap", imu_topic="/imu/data"):
    """10 Hz images with a pause from 8 to 14 s, the IMU at 100 Hz throughout, commanded
    forward at 0.3 m/s but for a stop at BRAKE."""
    b = BagBuilder(fmt)
    for k, t in enumerate(IMAGE_S):
        b.image("/camera/image_raw", round(t * S), truth_image(seed=k % 3))
    b.twist("/cmd_vel", 0, 0.3, 0.0)
    b.twist("/cmd_vel", round((BRAKE - 0.05) * S), 0.0, 0.0)
    b.twist("/cmd_vel", round((BRAKE + 0.5) * S), 0.3, 0.0)
    t = np.arange(2001) / 100.0
    accel = readings(forward_accel(t, [*HITS, IN_PAUSE, *DOUBLE], [BRAKE]))
    for tj, aj in zip(t, accel, strict=True):
        b.imu(imu_topic, round(tj * S) + 3_000_000, tuple(aj))
    return b.write(tmp_path / f"imu_{fmt}")


def truth_frames(times, frame_s):
    """Frame index of the first frame at or after each injected contact time."""
    return sorted(int(np.searchsorted(frame_s, t)) for t in times)


@pytest.mark.parametrize("fmt", FORMATS)
def test_bag_imu_collisions_press_the_frames_after_each_impact(tmp_path, fmt):
    bag = write_imu_bag(tmp_path, fmt)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = import_bags([bag], tmp_path / "r.h5", imu=ImpactRule())
    rec = Recording.load(out)
    assert rec.n_frames == IMAGE_S.size and rec.segment_starts.tolist() == [81]
    # the double hit is one collision; the braking, commanded to stop, is none
    expected = truth_frames([*HITS, DOUBLE[0]], IMAGE_S)
    assert np.flatnonzero(rec.bump).tolist() == expected
    assert rec.attrs["bump_source"] == "imu" and rec.attrs["imu_topic"] == "/imu/data"
    assert rec.attrs["imu_threshold"] == -3.0 and "bump" not in rec.attrs["missing_streams"]
    messages = [str(w.message) for w in caught]
    # the impact in the pause is not moved onto a frame, and the import says so
    assert any("1 IMU collision(s) left out" in m and "at 11.0" in m for m in messages)


def test_cli_imu_bag_reports_the_source_and_refuses_a_bag_without_imu(tmp_path, capsys):
    bag = write_imu_bag(tmp_path, "ros1", imu_topic="/mobile_base/sensors/imu_data")
    out = tmp_path / "r.h5"
    code = main(["import", str(bag), "-o", str(out), "--bump-from", "imu"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "4 bump frames (imu)" in captured.out
    assert "imu /mobile_base/sensors/imu_data" in captured.out
    assert "warning: 1 IMU collision(s) left out" in captured.err

    b = BagBuilder("mcap")
    for k in range(4):
        b.image("/camera/image_raw", k * S // 10, truth_image(seed=k))
    b.twist("/cmd_vel", 0, 0.3, 0.0)
    plain = b.write(tmp_path / "plain")
    out2 = tmp_path / "r2.h5"
    assert main(["import", str(plain), "-o", str(out2), "--bump-from", "imu"]) == 2
    err = capsys.readouterr().err
    assert "error: --bump-from imu: bag has no IMU topic (sensor_msgs/Imu)" in err
    assert "Traceback" not in err and not out2.exists()
    # a --bump-from refused after the bag was read (it is checked on the imported frames):
    # one error line, the earlier file at --out as it was, nothing beside it
    before = out.read_bytes()
    assert main(["import", str(bag), "-o", str(out), "--bump-from", "stal"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [
        "error: --bump-from must be bumper, stall, imu or a CSV file of event times, got 'stal'"
    ]
    assert out.read_bytes() == before and not list(tmp_path.glob(".*tmp*"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--imu-threshold", "-3"], "--imu-threshold applies with --bump-from imu"),
        (["--bump-from", "imu", "--imu-threshold", "3"], "--imu-threshold must be a negative"),
        (["--bump-from", "imu", "--imu-axis", "up"], "--imu-axis must be one of"),
        (["--imu-topic", "/imu/data"], "--imu-topic applies with --bump-from imu"),
        (["--bump-from", "imu", "--bump-topic", "/b"], "--bump-topic reads a bumper"),
    ],
)
def test_cli_imu_options_are_checked(tmp_path, capsys, args, message):
    b = BagBuilder("mcap")
    for k in range(3):
        b.image("/camera/image_raw", k * S // 10, truth_image(seed=k))
    bag = b.write(tmp_path / "small")
    assert main(["import", str(bag), "-o", str(tmp_path / "r.h5"), "--no-cmd", *args]) == 2
    assert f"error: {message}" in capsys.readouterr().err


def test_the_imu_topic_is_the_only_one_or_the_one_named_imu():
    base = {"/cam/image": "sensor_msgs/msg/Image", "/cmd_vel": "geometry_msgs/msg/Twist"}
    imu = "sensor_msgs/msg/Imu"
    pick = {**base, "/imu/data": imu, "/camera/accel/sample": imu}
    assert select_topics(pick, imu=True).imu == "/imu/data"
    assert select_topics(pick, imu=True, imu_topic="/camera/accel/sample").imu == (
        "/camera/accel/sample"
    )
    assert select_topics(pick).imu is None  # read only for --bump-from imu
    with pytest.raises(BagError, match="several IMU topics .*choose one with --imu-topic"):
        select_topics({**base, "/imu_a": imu, "/imu_b": imu}, imu=True)


# --------------------------------------------------------------------------- tubs
T0_MS = 1_700_000_000_000
TUB_HITS, TUB_BRAKE = [45, 130, 260, 351], 300  # record indexes
TUB_TIMES = [T0_MS + 50 * k + (30_000 if k >= 200 else 0) for k in range(400)]  # 30 s pause


def small_frame(k):
    rng = np.random.default_rng(k % 5)
    return rng.integers(0, 256, size=(24, 32, 3), dtype=np.uint8)


def write_imu_tub(folder, imu=True):
    """400 records at 20 Hz with a 30 s pause after record 199: donkeycar's IMU fields hold
    the forward acceleration, impacts at TUB_HITS and braking (throttle 0) at TUB_BRAKE."""
    t = (np.array(TUB_TIMES) - T0_MS) / 1000.0
    # each impact's contact began 20 ms before its record: the record sees its peak
    a = forward_accel(t, [t[k] - 0.02 for k in TUB_HITS], [t[TUB_BRAKE] - 0.01], seed=4)
    accel = readings(a)
    fields = {
        k: {
            "imu/acl_x": float(accel[k, 0]) if imu else None,
            "imu/acl_y": float(accel[k, 1]),
            "imu/acl_z": float(accel[k, 2]),
        }
        for k in range(len(TUB_TIMES))
    }
    braking = range(TUB_BRAKE - 2, TUB_BRAKE + 6)
    return write_tub(
        folder,
        TUB_TIMES,
        extra=fields,
        image_of=small_frame,
        command_of=lambda k: (0.0 if k in braking else 0.4, 0.05),
    )


def test_tub_imu_fields_give_the_collisions(tmp_path):
    tub = write_imu_tub(tmp_path / "tub")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = import_tub(tub, tmp_path / "r.h5", imu=ImpactRule())
    rec = Recording.load(out)
    assert rec.n_frames == 400 and rec.segment_starts.tolist() == [200]
    assert np.flatnonzero(rec.bump).tolist() == TUB_HITS  # one frame per record
    assert rec.attrs["bump_source"] == "imu" and rec.attrs["missing_streams"] == ["velocity"]
    # without --bump-from imu the same tub has no collisions
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = Recording.load(import_tub(tub, tmp_path / "p.h5"))
    assert not plain.bump.any() and plain.attrs["bump_source"] == "none"


def test_cli_tub_without_imu_is_one_error_line(tmp_path, capsys):
    tub = write_imu_tub(tmp_path / "tub", imu=False)
    out = tmp_path / "r.h5"
    assert main(["import", str(tub), "-o", str(out), "--bump-from", "imu"]) == 2
    err = capsys.readouterr().err
    assert "error: --bump-from imu: no record of" in err and "'imu/acl_x'" in err
    assert "Traceback" not in err and not out.exists()
    assert main(["import", str(tub), "-o", str(out), "--imu-topic", "/imu"]) == 2
    assert "error: --imu-topic applies to bags, not to a tub" in capsys.readouterr().err
