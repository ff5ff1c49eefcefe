"""The guard in the simulated robot's loop: it acts on the alarms (before any threshold is
learnt, on ttc's prior time to contact), and it prevents bumps (slow: minutes of
simulation, guarded against unguarded on the same seed)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flowahead.live import Guard, LiveSettings, run_live
from flowahead.live.guard import away_side


def test_without_the_prior_a_guarded_run_drives_as_an_unguarded_one_until_thresholds_exist():
    runs = [
        run_live(
            LiveSettings(
                world_seed=2,
                minutes=0.1,
                width=64,
                height=48,
                realtime=False,
                guard=g,
                prior_time_to_contact_s=None,
            ),
            progress=False,
        )
        for g in (False, True)
    ]
    off, on = runs
    assert on.guard and not off.guard and on.stops == 0
    assert (on.bumps, on.distance_m) == (off.bumps, off.distance_m)


def test_with_the_prior_time_to_contact_the_guard_stops_before_any_bump_is_learnt():
    # Tuning world 8 drives at a wall in its first 5 s; no threshold can be learnt from
    # bumps in 6 s (two are needed), so only ttc's prior can stop the robot there.
    settings = LiveSettings(world_seed=8, minutes=0.1, realtime=False, guard=True)
    on = run_live(settings, progress=False)
    off = run_live(replace(settings, prior_time_to_contact_s=None), progress=False)
    assert on.stops > 0 and off.stops == 0
    assert on.false_stops < on.stops  # it stopped near the wall, not in the open


def test_an_alarm_while_driving_forward_is_a_stop_a_reverse_then_a_turn_away():
    guard = Guard(rate_hz=15.0, stop_s=0.4, back_s=0.2, turn_s=0.6)
    flow = np.zeros((4, 5, 2))
    flow[:, 3:, 0] = 4.0  # the right half streams by: the obstacle is on the right
    drive = [guard.command((0.3, 0.0), alarm=False, flow=flow) for _ in range(10)]
    sent = [guard.command((0.3, 0.0), alarm=(n == 0), flow=flow) for n in range(23)]
    assert drive == [(0.3, 0.0)] * 10
    assert sent[:6] == [(0.0, 0.0)] * 6  # 0.4 s at 15 Hz
    assert sent[6:9] == [(-0.3, 0.0)] * 3  # back along the path just driven, 0.2 s
    assert sent[9:18] == [(0.0, 0.6)] * 9  # turning left, away from it, 0.6 s
    assert sent[18:] == [(0.3, 0.0)] * 5 and guard.interventions == 1
    assert away_side(flow) == 1 and away_side(flow[:, ::-1]) == -1


def test_the_reverse_is_never_longer_than_the_forward_drive_before_it():
    guard = Guard(rate_hz=15.0, stop_s=0.0, back_s=1.0, turn_s=0.0)
    flow = np.zeros((4, 5, 2))
    guard.command((0.0, 0.6), alarm=False, flow=flow)  # turning: nothing driven forward
    guard.command((0.3, 0.0), alarm=False, flow=flow)
    guard.command((0.3, 0.0), alarm=False, flow=flow)  # two frames forward
    sent = [guard.command((0.3, 0.0), alarm=(n == 0), flow=flow) for n in range(4)]
    assert sent == [(-0.3, 0.0), (-0.3, 0.0), (0.3, 0.0), (0.3, 0.0)]


@pytest.mark.slow
def test_a_guarded_run_bumps_less_than_the_same_seed_unguarded():
    # world 7: a tuning seed (0-49), never one of the benchmark's (100+)
    off, on = (
        run_live(LiveSettings(world_seed=7, minutes=6, realtime=False, guard=g), progress=False)
        for g in (False, True)
    )
    assert off.bumps >= 4
    assert on.bumps < off.bumps and on.stops > 0
    assert on.distance_m > 0.5 * off.distance_m
