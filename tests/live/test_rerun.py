"""A live run streamed to an .rrd headless and read back with Rerun's own reader."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from flowahead.cli import main

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from flowahead.anticipation.anticipator import ANTICIPATOR_NAMES  # noqa: E402
from flowahead.live import LiveSettings, run_live  # noqa: E402
from flowahead.live.viz import RerunLog  # noqa: E402

PER_FRAME = ["camera/image", "camera/flow", "camera/forecast", "model/components", "map/robot"]
NAMES = ANTICIPATOR_NAMES


def read_rrd(path):
    """{entity path: (rows, frame values, time values in s)} of an .rrd's recording."""
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.is_static or "frame" not in chunk.timeline_names:
            out.setdefault(chunk.entity_path.lstrip("/"), [0, [], []])[0] += chunk.num_rows
            continue
        batch = chunk.to_record_batch()
        entry = out.setdefault(chunk.entity_path.lstrip("/"), [0, [], []])
        entry[0] += chunk.num_rows
        entry[1] += batch.column("frame").to_pylist()
        entry[2] += [t.total_seconds() for t in batch.column("time").to_pylist()]
    return out


@pytest.fixture(scope="module")
def live_rrd(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rrd")
    rrd = folder / "live.rrd"
    settings = LiveSettings(minutes=0.1, width=64, height=48, realtime=False)
    log = RerunLog(save=rrd, names=NAMES, width=64, height=48, with_map=True)
    with log:
        summary = run_live(settings, log=log, progress=False)
    return rrd, summary


def test_every_frame_is_in_the_rrd_with_its_timestamps(live_rrd):
    rrd, summary = live_rrd
    n = summary.frames
    data = read_rrd(rrd)
    for path in [*PER_FRAME, *(f"danger/{name}" for name in NAMES)]:
        rows, frames, times = data[path]
        assert rows == n, path
        assert sorted(frames) == list(range(n)), path
        np.testing.assert_allclose(sorted(times), np.arange(n) / 15.0, atol=1e-6)
    assert data["map/room"][0] == 1  # static
    assert 0 < data["map/path"][0] <= n


def test_rrd_is_renamed_into_place_only_when_closed(tmp_path):
    rrd = tmp_path / "x.rrd"
    log = RerunLog(save=rrd, width=64, height=48)
    log.event("guard", "hello")
    assert not rrd.exists()
    log.close()
    assert rrd.exists() and not list(tmp_path.glob(".*tmp*"))


def test_a_run_that_fails_leaves_the_earlier_rrd_as_it_was(tmp_path):
    rrd = tmp_path / "x.rrd"
    with RerunLog(save=rrd, width=64, height=48) as log:
        log.event("guard", "the first run")
    before = rrd.read_bytes()
    with pytest.raises(KeyboardInterrupt), RerunLog(save=rrd, width=64, height=48) as log:
        log.event("guard", "a second run, interrupted")
        raise KeyboardInterrupt
    assert rrd.read_bytes() == before and not list(tmp_path.glob(".*tmp*"))


def test_live_cli_writes_summary_and_rrd(tmp_path, capsys):
    rrd, js = tmp_path / "run.rrd", tmp_path / "summary.json"
    code = main(
        [
            "live",
            "--minutes",
            "0.05",
            "--fast",
            "--viewer",
            "none",
            "--save",
            str(rrd),
            "--summary",
            str(js),
        ]
    )
    assert code == 0
    summary = json.loads(js.read_text())
    for key in ("minutes", "bumps", "bumps_per_min", "distance_m", "false_stops", "guard"):
        assert key in summary
    assert summary["guard"] is False and summary["minutes"] == pytest.approx(0.05)
    assert read_rrd(rrd)["camera/flow"][0] == summary["frames"]


def test_without_rerun_live_runs_headless_and_a_viewer_says_how_to_install(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now fails
    js = tmp_path / "s.json"
    assert (
        main(["live", "--minutes", "0.02", "--fast", "--viewer", "none", "--summary", str(js)]) == 0
    )
    assert json.loads(js.read_text())["frames"] == 18
    capsys.readouterr()
    assert main(["live", "--minutes", "0.02", "--fast", "--viewer", "web"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and "pip install 'flowahead[viz]'" in err[0] and err[0].startswith("error:")
    )


def test_the_flickers_of_one_contact_are_one_bump_event(tmp_path):
    from flowahead.anticipation.forecast import Forecast
    from flowahead.live.session import Tick

    rrd = tmp_path / "bumps.rrd"
    flow = np.zeros((4, 5, 2))
    fc = Forecast(flow, np.zeros(0), np.zeros(0, np.int64), 3, dict)
    pressed = [1, 0, 1, 1, 0, 0, 1] + [0] * 20 + [1]  # one contact, then one 1.4 s later
    with RerunLog(save=rrd, names=["credit"], width=64, height=48) as log:
        for n, b in enumerate(pressed):
            tick = Tick(n, n / 15.0, flow, fc, {"credit": 0.0}, {"credit": np.inf}, "credit", 0)
            log.tick(tick, bump=bool(b))
    rows, frames, _ = read_rrd(rrd)["bumps"]
    assert rows == 2 and frames == [0, 27]
