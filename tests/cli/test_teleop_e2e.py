"""End to end on a real robot's shape: a donkeycar tub with continuous teleop, a long pause,
no bumper and no odometry, 160x120 JPEG frames: import, flow, demo --recording."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))
from test_tub_import import write_tub  # noqa: E402

from flowahead.cli import main  # noqa: E402
from flowahead.evaluation.report import check_report  # noqa: E402
from flowahead.io import Recording  # noqa: E402

N, RATE_MS, DELAY = 900, 50, 4  # 20 Hz; the image turns 4 frames after the steering
PAUSE_AT, PAUSE_MS = 450, 59_000


def _steering(k: int) -> float:
    """Held for 1-2 s at a time, continuous values (not one of the five actions)."""
    return float(np.sin(1.7 * (k // 30)) * 0.8)


def _scene():
    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, size=(40, 300, 3), dtype=np.uint8)
    return cv2.resize(small, (3000, 120), interpolation=cv2.INTER_CUBIC)


SCENE = _scene()
PAN = np.concatenate([[0.0], np.cumsum([-4.0 * _steering(max(k - DELAY, 0)) for k in range(N)])])


def _image(k: int) -> np.ndarray:
    x = int(round(1400 + PAN[k]))
    return np.ascontiguousarray(SCENE[:, x : x + 160])


def _imported(tmp_path, capsys) -> Path:
    """The tub written, imported and given flow through the command line."""
    times = [1_700_000_000_000 + RATE_MS * k + (PAUSE_MS if k >= PAUSE_AT else 0) for k in range(N)]
    tub = write_tub(
        tmp_path / "tub", times, image_of=_image, command_of=lambda k: (0.2, _steering(k))
    )
    rec_path = tmp_path / "rc.h5"
    argv = ["import", str(tub), "--out", str(rec_path), "--angular-scale", "0.6"]
    assert main([*argv, "--linear-scale", "1.0"]) == 0
    printed = capsys.readouterr().out
    assert "2 segments; pauses (no frame made in them): 59.0 s" in printed
    assert main(["flow", str(rec_path), "--method", "dis"]) == 0
    rec = Recording.load(rec_path)
    assert rec.segment_starts.tolist() == [PAUSE_AT] and np.isnan(rec.flow[PAUSE_AT]).all()
    return rec_path


def _check(metrics: dict) -> None:
    assert metrics["prediction"]["action_encoding"] == "command"
    assert abs(metrics["alignment"]["estimated_delay_frames"] - (DELAY - 1)) <= 1
    wa = metrics["prediction"]["with_action"]["relative_reduction"]
    assert wa > metrics["prediction"]["without_action"]["relative_reduction"]
    assert metrics["collision"]["n_bumps"] == 0


def test_teleop_tub_import_flow_and_pipeline(tmp_path, capsys):
    """CI's short version: the same data through import, flow and the pipeline (no sweep,
    no offline baselines)."""
    from flowahead.evaluation.pipeline import run
    from flowahead.evaluation.settings import RunSettings

    rec_path = _imported(tmp_path, capsys)
    s = RunSettings.resolve(
        recording=rec_path, quick=True, sweep_initial_std=(), baselines=False, curve_points=2
    )
    _check(run(s, tmp_path / "run").metrics())


@pytest.mark.slow
def test_teleop_tub_import_flow_and_demo(tmp_path, capsys):
    rec_path = _imported(tmp_path, capsys)
    out = tmp_path / "run"
    assert main(["demo", "--recording", str(rec_path), "--quick", "--out", str(out)]) == 0
    _check(json.loads((out / "metrics.json").read_text()))
    page = (out / "report.html").read_text()
    assert check_report(out / "report.html") == []
    assert "no collision events in this recording" in page and "no wheel odometry" in page
