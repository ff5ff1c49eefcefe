"""Pauses: nothing (a flow vector, a learning pair, a horizon, a delay pair) spans two
segments of a Recording."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "anticipation"))
from anticipation_data import GRID, synthetic_recording  # noqa: E402

from flowahead.anticipation import FlowForecaster, estimate_delay  # noqa: E402
from flowahead.evaluation.protocols import (  # noqa: E402
    held_out_scores,
    learn_recordings,
    learnt_naive,
    run_stream,
    stream_pairs,
    within_segments,
)
from flowahead.io import Recording  # noqa: E402

T = 4


def _paused(rec: Recording, at: int) -> Recording:
    """The same frames, with a pause before frame ``at`` (a second segment)."""
    seg = (np.arange(rec.n_frames) >= at).astype(np.int32)
    return rec.with_streams(segment=seg)


@pytest.fixture(scope="module")
def rec():
    return synthetic_recording(n=900, delay=3)


def test_recording_segments_round_trip_and_are_checked(tmp_path, rec):
    from flowahead.errors import RecordingError

    paused = _paused(rec, 500)
    back = Recording.load(paused.save(tmp_path / "p.h5"))
    np.testing.assert_array_equal(back.segment_ids, paused.segment)
    assert back.segment_starts.tolist() == [500]
    assert Recording.load(rec.save(tmp_path / "r.h5")).segment_starts.size == 0
    with pytest.raises(RecordingError, match="'segment' is not non-decreasing"):
        rec.with_streams(segment=np.arange(900)[::-1].astype(np.int32)).save(tmp_path / "b.h5")


def test_no_pair_spans_a_pause(rec):
    paused = _paused(rec, 500)
    fc = FlowForecaster(T, grid=GRID)
    _, _, ticks = stream_pairs(fc, paused)
    assert ticks.size == 900 - T - T  # the T pairs (t, t + T) around frame 500 are left out
    assert not np.any((ticks < 500) & (ticks + T >= 500))
    assert within_segments(paused, T).sum() == ticks.size


def test_learning_a_paused_recording_is_learning_its_segments_in_turn(rec):
    """Independent truth: the two halves learnt one after the other, as two recordings."""
    paused = _paused(rec, 500)
    whole = learn_recordings(FlowForecaster(T, grid=GRID), [paused])
    parts = learn_recordings(FlowForecaster(T, grid=GRID), [rec.slice(0, 500), rec.slice(500, 900)])
    assert whole.n_learnt_ == parts.n_learnt_
    np.testing.assert_allclose(whole.model_.means_, parts.model_.means_)
    # tick by tick (live use) learns the same pairs: the stream breaks at the pause
    live = FlowForecaster(T, grid=GRID)
    run_stream(live, paused, score=False, progress=False)
    assert live.n_learnt_ + live.n_skipped_ == whole.n_learnt_ + whole.n_skipped_
    np.testing.assert_allclose(live.model_.means_, whole.model_.means_)


def test_scores_leave_out_horizons_across_a_pause(rec):
    train, test = rec.slice(0, 600), _paused(rec.slice(600, 900), 150)
    fc = learn_recordings(FlowForecaster(T, grid=GRID), [train])
    naive = learnt_naive(T, GRID, train)
    scores = held_out_scores(fc, test, naive)
    assert scores.n_frames == 300 - T - T
    trace = run_stream(fc, test, learn=False, naive=naive, progress=False)
    t = np.arange(300 - T)
    across = (t < 150) & (t + T >= 150)
    assert np.isnan(trace.prediction[t[across]]).all() and np.isnan(trace.loglik[t[across]]).all()
    assert np.isfinite(trace.loglik[t[~across]]).all()


def test_alignment_pairs_stay_in_one_segment(rec):
    whole = estimate_delay(rec, candidates=range(6), progress=False)
    paused = estimate_delay(_paused(rec, 450), candidates=range(6), progress=False)
    assert paused.n_pairs == whole.n_pairs - 6  # t = 450..455 reach back (t - 1 - 5) over it
    assert paused.best_frames == whole.best_frames == 3


def test_flow_is_not_measured_across_a_pause(tmp_path):
    from flowahead.evaluation.example_data import example_recording
    from flowahead.evaluation.flow_extraction import extract_flow

    src = Recording.load(example_recording(tmp_path / "r.h5", n=60))
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (48, 200, 3), dtype=np.uint8)
    images = np.stack([texture[:, i : i + 64] for i in range(60)])  # slides 1 px per frame
    src = src.with_streams(image=images, flow=None, segment=(np.arange(60) >= 30).astype(np.int32))
    out = Recording.load(extract_flow(src.save(tmp_path / "p.h5"), "dis", progress=False))
    assert np.isnan(out.flow[[0, 30]]).all()
    assert np.isfinite(out.flow[[1, 29, 31, 59]]).any(axis=(1, 2, 3)).all()
