"""import_tub and ``flowahead import`` on donkeycar tubs: every stream against the truth written."""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from bag_fixtures import BagBuilder, truth_image

from flowahead.cli import main
from flowahead.errors import TubError
from flowahead.io.actions import ACTION_NAMES
from flowahead.io.recording import Recording
from flowahead.io.tubs import TubImportWarning, import_tub

T0_MS = 1_700_000_000_000  # an epoch-like start in milliseconds, as donkeycar writes
W, H = 160, 120
LINEAR, ANGULAR = 2.0, 1.5  # the scales the main scenario is imported with
PAUSE_MS = 59_000
DELETED = {0, 7, 26, 33}  # single records (a 100 ms step is no pause); 0 shifts the start
# (throttle, angle) at some records: exact discrete actions once scaled, the rest continuous
DISCRETE = {
    2: (0.0, 0.0, "stop"),
    5: (0.15, 0.0, "forward"),
    9: (-0.15, 0.0, "backward"),
    12: (0.0, -0.4, "left"),  # donkeycar's angle is positive to the right
    30: (0.0, 0.4, "right"),
}
# user/mode and pilot values: local_angle takes the pilot's angle, local both
PILOT = {14: ("local_angle", 0.2, 0.9), 15: ("local", -0.3, 0.25)}


def tub_image(k: int) -> np.ndarray:
    """A textured BGR frame, different per record (what cv2.imwrite is given)."""
    rng = np.random.default_rng(k)
    small = rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)


def write_tub(
    folder: Path,
    times_ms: list[int],
    deleted: set[int] = frozenset(),
    *,
    max_len: int = 20,
    extra: dict[int, dict] | None = None,
    image_of=None,
    command_of=None,
) -> Path:
    """A tub in the Tub v2 layout: manifest.json, catalog_<k>.catalog (max_len records each,
    with their .catalog_manifest), images/<index>_cam_image_array_.jpg. ``image_of(k)`` and
    ``command_of(k) -> (throttle, angle)`` replace this file's scenario."""
    inputs = ["cam/image_array", "user/angle", "user/throttle", "user/mode"]
    inputs += ["pilot/angle", "pilot/throttle", "imu/acl_x", "imu/gyr_z"]
    types = ["image_array", "float", "float", "str", "float", "float", "float", "float"]
    (folder / "images").mkdir(parents=True)
    catalogs: list[str] = []
    lines: dict[str, list[str]] = {}
    for k, t in enumerate(times_ms):
        if k % max_len == 0:
            catalogs.append(f"catalog_{len(catalogs)}.catalog")
            lines[catalogs[-1]] = []
        name = f"{k}_cam_image_array_.jpg"
        cv2.imwrite(str(folder / "images" / name), (image_of or tub_image)(k))
        throttle, angle = 0.2 + 0.1 * np.cos(k / 7), 0.5 * np.sin(k / 5)
        if k in DISCRETE:
            throttle, angle, _ = DISCRETE[k]
        if command_of is not None:
            throttle, angle = command_of(k)
        mode, pilot_angle, pilot_throttle = PILOT.get(k, ("user", 0.01 * k, 0.02))
        record = {
            "_index": k,
            "_session_id": "26-12-16_0",
            "_timestamp_ms": t,
            "cam/image_array": name,
            "imu/acl_x": 0.1,
            "imu/gyr_z": -0.2,
            "pilot/angle": pilot_angle,
            "pilot/throttle": pilot_throttle,
            "user/angle": float(angle),
            "user/mode": mode,
            "user/throttle": float(throttle),
            **(extra or {}).get(k, {}),
        }
        lines[catalogs[-1]].append(json.dumps(record, sort_keys=True))
    for name, rows in lines.items():
        (folder / name).write_text("".join(r + "\n" for r in rows))
        manifest = {"path": name.replace(".catalog", ".catalog_manifest"), "start_index": 0}
        manifest["line_lengths"] = [len(r) + 1 for r in rows]
        (folder / manifest["path"]).write_text(json.dumps(manifest) + "\n")
    catalog_meta = {
        "paths": catalogs,
        "current_index": len(times_ms),
        "max_len": max_len,
        "deleted_indexes": sorted(deleted),
    }
    manifest_lines = [inputs, types, {}, {"created_at": 1.0}, catalog_meta]
    (folder / "manifest.json").write_text("".join(json.dumps(x) + "\n" for x in manifest_lines))
    return folder


def scenario_times() -> list[int]:
    """20 Hz with a few ms of jitter, a 59 s pause after record 24, then 20 Hz again."""
    rng = np.random.default_rng(3)
    times, t = [], T0_MS
    for k in range(40):
        if k == 25:
            t += PAUSE_MS
        times.append(t)
        t += 50 + int(rng.integers(-3, 4))
    return times


TIMES = scenario_times()
KEPT = [k for k in range(len(TIMES)) if k not in DELETED]


def truth_command(k: int) -> tuple[float, float]:
    """(v, w) the record k commanded, scaled, with REP 103's sign."""
    throttle, angle = 0.2 + 0.1 * np.cos(k / 7), 0.5 * np.sin(k / 5)
    if k in DISCRETE:
        throttle, angle, _ = DISCRETE[k]
    if k in PILOT:
        mode, pilot_angle, pilot_throttle = PILOT[k]
        angle = pilot_angle
        throttle = pilot_throttle if mode == "local" else throttle
    return throttle * LINEAR, -angle * ANGULAR


def decoded(tub: Path, k: int) -> np.ndarray:
    """The record's JPEG as OpenCV decodes it, in RGB (the Recording's order)."""
    bgr = cv2.imread(str(tub / "images" / f"{k}_cam_image_array_.jpg"))
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="module")
def tub(tmp_path_factory) -> Path:
    return write_tub(tmp_path_factory.mktemp("tub") / "tub", TIMES, DELETED)


@pytest.fixture(scope="module")
def imported(tub) -> Recording:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = import_tub(tub, tub.parent / "run.h5", linear_scale=LINEAR, angular_scale=ANGULAR)
    assert [str(w.message).split(":")[0] for w in caught] == [
        "camera intrinsics",
        "tub has no odometry",
    ]
    return Recording.load(out, images=True)


def test_time_is_seconds_since_the_first_kept_record(imported):
    expected = [(TIMES[k] - TIMES[KEPT[0]]) / 1000 for k in KEPT]
    np.testing.assert_allclose(imported.time, expected, atol=1e-9)
    assert imported.attrs["start_time_ns"] == TIMES[KEPT[0]] * 10**6
    assert imported.rate_hz == pytest.approx(20.0, rel=0.07)


def test_images_are_the_decoded_jpegs_and_deleted_records_absent(imported, tub):
    assert imported.image.shape == (len(KEPT), H, W, 3)
    for n, k in enumerate(KEPT):
        np.testing.assert_array_equal(imported.image[n], decoded(tub, k), err_msg=str(k))
    # the JPEG is lossy but close to what was written (RGB, not BGR)
    assert np.abs(imported.image[0].astype(int) - tub_image(KEPT[0])[..., ::-1]).mean() < 8


def test_commands_are_scaled_with_the_rep103_sign_and_actions_found(imported):
    for n, k in enumerate(KEPT):
        np.testing.assert_allclose(imported.command[n], truth_command(k), atol=1e-6, err_msg=k)
        expected = ACTION_NAMES.index(DISCRETE[k][2]) if k in DISCRETE else -1
        assert imported.action[n] == expected, k
    assert imported.action[KEPT.index(12)] == ACTION_NAMES.index("left")  # w = +0.6
    assert np.all(np.isnan(imported.velocity)) and not imported.bump.any()


def test_the_pause_is_a_segment(imported):
    first_after = KEPT.index(25)
    assert imported.segment_starts.tolist() == [first_after]
    assert imported.segment_ids.tolist() == [0] * first_after + [1] * (len(KEPT) - first_after)


def test_attributes(imported, tub):
    a = imported.attrs
    assert a["source_format"] == "tub"
    assert (a["linear_scale"], a["angular_scale"]) == (LINEAR, ANGULAR)
    assert a["bump_source"] == "none"
    assert (a["width"], a["height"]) == (W, H)
    assert (a["cx"], a["cy"]) == ((W - 1) / 2, (H - 1) / 2)
    assert a["source_tub"] == str(tub)
    assert (a["kept_records"], a["deleted_records"]) == (len(KEPT), len(DELETED))
    assert list(a["missing_streams"]) == ["velocity", "bump"]


def test_rate_makes_no_frame_inside_the_pause(tub, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TubImportWarning)
        out = import_tub(tub, tmp_path / "r.h5", rate_hz=10.0)
    rec = Recording.load(out, images=True)
    kept_ms = np.array([TIMES[k] for k in KEPT])
    start = KEPT.index(25)
    ticks = []
    for lo, hi in ((0, start), (start, len(KEPT))):
        span = kept_ms[hi - 1] - kept_ms[lo]
        ticks += [kept_ms[lo] + 100 * i for i in range(span // 100 + 1)]
    np.testing.assert_allclose(rec.time, (np.array(ticks) - kept_ms[0]) / 1000, atol=1e-9)
    pause = (rec.time > (kept_ms[start - 1] - kept_ms[0]) / 1000 + 1e-9) & (
        rec.time < (kept_ms[start] - kept_ms[0]) / 1000 - 1e-9
    )
    assert not pause.any() and rec.segment_starts.size == 1
    for n, tick in enumerate(ticks):
        k = KEPT[int(np.searchsorted(kept_ms, tick, side="right")) - 1]
        np.testing.assert_array_equal(rec.image[n], decoded(tub, k))
        unscaled = np.array(truth_command(k)) / (LINEAR, ANGULAR)  # default scales 1
        np.testing.assert_allclose(rec.command[n], unscaled, atol=1e-6)
    assert rec.attrs["linear_scale"] == 1.0 and rec.attrs["angular_scale"] == 1.0


def test_cli_detects_the_tub_and_prints_the_summary(tub, tmp_path, capsys):
    out = tmp_path / "c.h5"
    argv = ["import", str(tub), "--out", str(out), "--linear-scale", "2", "--angular-scale", "1.5"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0].startswith(f"wrote {out}: {len(KEPT)} frames 160x120 at ")
    assert "0 bump frames (none), actions continuous 31, " in lines[0]
    assert lines[1] == (
        f"tub: {len(KEPT)} records (4 deleted left out); "
        "v = throttle x 2 m/s, w = -angle x 1.5 rad/s"
    )
    pause, before = (TIMES[25] - TIMES[24]) / 1000, (TIMES[24] - TIMES[KEPT[0]]) / 1000
    assert (
        lines[2] == f"2 segments; pauses (no frame made in them): {pause:.1f} s at {before:.1f} s"
    )
    assert "warning: tub has no odometry: velocity stored as NaN" in captured.err
    print(captured.out)  # the summary, for the record (pytest -s)
    assert Recording.load(out).attrs["source_format"] == "tub"


def test_cli_detects_a_bag_and_import_bag_stays_an_alias(tmp_path, capsys):
    b = BagBuilder("mcap")
    for k in range(4):
        b.image("/image", 10**8 * k, truth_image(seed=k))
    b.twist("/cmd_vel", 0, 0.3, 0.0)
    b.bool("/bumper", 2 * 10**8, True)
    bag = b.write(tmp_path / "bag")
    for verb in ("import", "import-bag"):
        out = tmp_path / f"{verb}.h5"
        assert main([verb, str(bag), "--out", str(out)]) == 0
        rec = Recording.load(out)
        assert rec.attrs["source_format"] == "mcap" and rec.attrs["bump_source"] == "bumper"
        assert "topics: " in (printed := capsys.readouterr().out) and "image /image" in printed


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--image-topic", "/x"], "error: --image-topic applies to bags, not to a tub"),
        (["--linear-scale", "-1"], "error: --linear-scale must be a positive number, got -1.0"),
    ],
)
def test_cli_options_that_do_not_fit_a_tub(tub, tmp_path, capsys, argv, expected):
    assert main(["import", str(tub), "--out", str(tmp_path / "x.h5"), *argv]) == 2
    assert capsys.readouterr().err.strip() == expected
    assert not (tmp_path / "x.h5").exists()


def test_cli_refuses_a_folder_that_is_neither_and_scales_on_a_bag(tmp_path, capsys):
    (tmp_path / "plain").mkdir()
    assert main(["import", str(tmp_path / "plain"), "--out", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {tmp_path / 'plain'}: neither a bag nor a tub (expected ")
    assert "manifest.json" in err and "metadata.yaml" in err and "\n" not in err


def _small_tub(folder: Path, **options) -> Path:
    return write_tub(folder, [T0_MS + 50 * k for k in range(4)], **options)


def _tub_error(tub: Path, tmp_path: Path, capsys) -> str:
    """The one error line of ``flowahead import`` (and no output file)."""
    out = tmp_path / "bad.h5"
    with pytest.raises(TubError):
        import_tub(tub, out)
    assert main(["import", str(tub), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and [p.name for p in tmp_path.iterdir()] == ["tub"]  # nothing written
    return err[0]


def test_missing_manifest_names_it(tmp_path, capsys):
    tub = _small_tub(tmp_path / "tub")
    (tub / "manifest.json").unlink()
    err = _tub_error(tub, tmp_path, capsys)
    assert err.startswith(f"error: {tub / 'manifest.json'}: tub manifest not found")


def test_a_catalog_line_that_is_not_json_names_file_and_line(tmp_path, capsys):
    tub = _small_tub(tmp_path / "tub")
    text = (tub / "catalog_0.catalog").read_text().splitlines()
    text[2] = text[2][:-5]
    (tub / "catalog_0.catalog").write_text("\n".join(text) + "\n")
    err = _tub_error(tub, tmp_path, capsys)
    assert err.startswith(f"error: {tub / 'catalog_0.catalog'} line 3: not JSON")


def test_a_missing_image_names_the_file(tmp_path, capsys):
    tub = _small_tub(tmp_path / "tub")
    (tub / "images" / "2_cam_image_array_.jpg").unlink()
    err = _tub_error(tub, tmp_path, capsys)
    expected = f"error: {tub / 'images' / '2_cam_image_array_.jpg'}: image file of "
    assert err.startswith(expected) and "catalog_0.catalog line 3" in err


def test_a_record_without_a_command_names_the_record(tmp_path, capsys):
    tub = _small_tub(tmp_path / "tub", extra={1: {"user/throttle": None}})
    err = _tub_error(tub, tmp_path, capsys)
    assert err == (
        f"error: {tub / 'catalog_0.catalog'} line 2: 'user/throttle' is None, "
        "expected a finite number"
    )


def test_times_that_do_not_increase_name_the_record(tmp_path, capsys):
    tub = write_tub(tmp_path / "tub", [T0_MS, T0_MS + 50, T0_MS + 50, T0_MS + 100])
    err = _tub_error(tub, tmp_path, capsys)
    assert err == (
        f"error: {tub / 'catalog_0.catalog'} line 3: _timestamp_ms {T0_MS + 50} is not after "
        f"{T0_MS + 50} of {tub / 'catalog_0.catalog'} line 2"
    )


def test_the_donkeycar_tub_writer_is_read_alike(tmp_path):
    """A tub written by donkeycar's own Tub (when installed) imports record for record."""
    tub_v2 = pytest.importorskip("donkeycar.parts.tub_v2")
    inputs = ["cam/image_array", "user/angle", "user/throttle", "user/mode"]
    types = ["image_array", "float", "float", "str"]
    writer = tub_v2.Tub(str(tmp_path / "dk"), inputs=inputs, types=types, max_catalog_len=3)
    for k in range(7):
        record = {"cam/image_array": tub_image(k)[..., ::-1], "user/angle": 0.1 * k}
        writer.write_record({**record, "user/throttle": 0.15, "user/mode": "user"})
        time.sleep(0.02)  # donkeycar stamps with the wall clock, in milliseconds
    writer.delete_records({4})
    writer.close()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TubImportWarning)
        rec = Recording.load(import_tub(tmp_path / "dk", tmp_path / "dk.h5"), images=True)
    kept = [0, 1, 2, 3, 5, 6]
    assert rec.n_frames == len(kept)
    np.testing.assert_allclose(rec.command[:, 1], [-0.1 * k for k in kept], atol=1e-6)
    for n, k in enumerate(kept):
        jpeg = tmp_path / "dk" / "images" / f"{k}_cam_image_array_.jpg"
        np.testing.assert_array_equal(
            rec.image[n], cv2.cvtColor(cv2.imread(str(jpeg)), cv2.COLOR_BGR2RGB)
        )


def test_fov_sets_the_intrinsics_of_an_uncalibrated_camera(tub, tmp_path):
    """--fov: a pinhole camera of that horizontal field of view, square pixels, centred."""
    import math

    from flowahead.errors import InvalidParameterError
    from flowahead.io.tubs import import_tub

    rec = Recording.load(import_tub(tub, tmp_path / "f.h5", fov_deg=90.0))
    assert rec.attrs["fx"] == pytest.approx((160 / 2) / math.tan(math.radians(45.0)))
    assert rec.attrs["fy"] == rec.attrs["fx"] and rec.attrs["cx"] == 79.5
    assert rec.attrs["intrinsics_source"] == "--fov 90 deg horizontal"
    with pytest.raises(InvalidParameterError, match="--fov"):
        import_tub(tub, tmp_path / "g.h5", fov_deg=0.0)
