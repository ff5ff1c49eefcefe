"""Collision metrics on hand-built streams with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.evaluation.collision_metrics import (
    alarm_onsets,
    brier,
    bump_onsets,
    bump_within,
    choose_threshold,
    collision_summary,
    contact_mask,
    false_alarms_per_min,
    lead_times,
    pr_auc,
    recall_at,
)

RATE = 10.0


def _stream(n=600, bumps=((100, 105), (300, 302), (500, 510))):
    bump = np.zeros(n, dtype=bool)
    for a, b in bumps:
        bump[a:b] = True
    return bump


def test_leads_and_recall():
    bump = _stream()
    alarm = np.zeros(bump.size, dtype=bool)
    alarm[85:100] = True  # 1.5 s ahead of the first bump
    alarm[295:300] = True  # 0.5 s ahead of the second
    np.testing.assert_allclose(lead_times(alarm, bump, RATE), [1.5, 0.5, np.nan])
    assert recall_at(alarm, bump, RATE, 1.0) == pytest.approx(1 / 3)
    assert bump_onsets(bump).tolist() == [100, 300, 500]


def test_window_does_not_reach_behind_previous_bump():
    bump = _stream(bumps=((100, 110), (125, 130)))  # 1.5 s apart: two bumps
    alarm = np.zeros(bump.size, dtype=bool)
    alarm[90:99] = True  # before the first bump only
    assert np.isnan(lead_times(alarm, bump, RATE)[1])


def test_flicker_merges_into_one_bump_and_its_contact():
    # presses at 100-104, 107-108 (2 frames released), 112 (3 released): one collision;
    # 200-201 after 87 released frames: a second one; at 10 Hz the gap is 10 frames
    bump = np.zeros(300, dtype=bool)
    for a, b in ((100, 105), (107, 109), (112, 113), (200, 202)):
        bump[a:b] = True
    assert bump_onsets(bump).tolist() == [100, 107, 112, 200]  # every rising edge
    assert bump_onsets(bump, RATE, 1.0).tolist() == [100, 200]
    assert bump_onsets(bump, RATE, 0.3).tolist() == [100, 112, 200]  # 3 released frames
    contact = contact_mask(bump, RATE, 1.0)
    assert np.flatnonzero(contact).tolist() == list(range(100, 113)) + [200, 201]
    alarm = np.zeros(bump.size, dtype=bool)
    alarm[105:107] = True  # between flickers: inside contact, neither true nor false
    alarm[180:190] = True  # 2 s before the second bump
    assert alarm_onsets(alarm, bump, RATE).tolist() == [180]
    np.testing.assert_allclose(lead_times(alarm, bump, RATE), [np.nan, 2.0])
    minutes = (300 - 15) / RATE / 60
    alarm[250:255] = True  # no bump follows: false
    assert false_alarms_per_min(alarm, bump, RATE) == pytest.approx(1 / minutes)
    assert collision_summary(alarm.astype(float), bump, RATE, 0.5)["n_bumps"] == 2


def test_false_alarms_count_unfollowed_onsets_and_rearm():
    bump = _stream()
    alarm = np.zeros(bump.size, dtype=bool)
    alarm[90:100] = True  # true: bump follows
    alarm[150:160] = True  # false
    alarm[200:265] = True  # held 6.5 s with no bump: onsets at 200, 230, 260, all false
    assert alarm_onsets(alarm, bump, RATE).tolist() == [90, 150, 200, 230, 260]
    minutes = np.count_nonzero(~bump) / RATE / 60
    assert false_alarms_per_min(alarm, bump, RATE) == pytest.approx(4 / minutes)


def test_probability_scores():
    bump = _stream()
    label = bump_within(bump, RATE, 2.0)
    assert label[80] and label[99] and not label[79] and not label[120]
    perfect = label.astype(float)
    assert pr_auc(perfect, bump, RATE) == pytest.approx(1.0)
    assert brier(perfect, bump, RATE) == pytest.approx(0.0)
    assert brier(np.full(bump.size, 0.5), bump, RATE) == pytest.approx(0.25)


def test_summary_and_threshold_choice():
    bump = _stream()
    signal = bump_within(bump, RATE, 2.0).astype(float) * 0.9
    thr = choose_threshold(signal, bump, RATE, 1.0)
    out = collision_summary(signal, bump, RATE, thr)
    assert out["n_bumps"] == 3 and out["recall_at_1s"] == 1.0
    assert out["median_lead_s"] == pytest.approx(2.0)
    assert out["false_alarms_per_min"] == 0.0
    with pytest.raises(ValueError, match="differ in length"):
        pr_auc(np.zeros(3), np.zeros(4, dtype=bool), RATE)


def test_a_stream_without_any_bump_has_no_contact_and_unknown_recall():
    """A robot without bumper (issue: `zip() argument 2 is longer than argument 1`)."""
    from flowahead.evaluation.collision_metrics import collision_summary, contact_mask

    bump = np.zeros(300, bool)
    assert not contact_mask(bump, 15.0).any()
    signal = np.linspace(0, 1, 300)
    out = collision_summary(signal, bump, 15.0, threshold=0.5)
    assert out["n_bumps"] == 0 and np.isnan(out["recall_at_1s"]) and np.isnan(out["pr_auc_2s"])
    # every alarm onset is false: one held alarm from frame 150 re-arming every 3 s
    assert out["false_alarms_per_min"] == pytest.approx(4 / (300 / 15 / 60))
