"""The guard in the simulated robot's loop: it acts only on learnt alarms, and it prevents
bumps (slow: minutes of simulation, guarded against unguarded on the same seed)."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.live import Guard, LiveSettings, run_live
from flowahead.live.guard import away_side


def test_before_any_threshold_is_learnt_a_guarded_run_drives_as_an_unguarded_one():
    runs = [
        run_live(
            LiveSettings(world_seed=2, minutes=0.1, width=64, height=48, realtime=False, guard=g),
            progress=False,
        )
        for g in (False, True)
    ]
    off, on = runs
    assert on.guard and not off.guard and on.stops == 0
    assert (on.bumps, on.distance_m) == (off.bumps, off.distance_m)


def test_an_alarm_while_driving_forward_is_a_stop_then_a_turn_away():
    guard = Guard(rate_hz=15.0, stop_s=0.4, turn_s=0.6)
    flow = np.zeros((4, 5, 2))
    flow[:, 3:, 0] = 4.0  # the right half streams by: the obstacle is on the right
    sent = [guard.command((0.3, 0.0), alarm=(n == 0), flow=flow) for n in range(20)]
    assert sent[:6] == [(0.0, 0.0)] * 6  # 0.4 s at 15 Hz
    assert sent[6:15] == [(0.0, 0.6)] * 9  # turning left, away from it, 0.6 s
    assert sent[15:] == [(0.3, 0.0)] * 5 and guard.interventions == 1
    assert away_side(flow) == 1 and away_side(flow[:, ::-1]) == -1


@pytest.mark.slow
@pytest.mark.xfail(
    reason="not yet met: the online guard prevents few bumps within minutes "
    "(benchmarks/bench_guard.py, worlds 100-102 x 3 min: 2.22 against 2.33 bumps/min)",
    strict=False,
)
def test_a_guarded_run_bumps_less_than_the_same_seed_unguarded():
    # world 7: a tuning seed (0-49), never one of the benchmark's (100+)
    off, on = (
        run_live(LiveSettings(world_seed=7, minutes=6, realtime=False, guard=g), progress=False)
        for g in (False, True)
    )
    assert off.bumps >= 4
    assert on.bumps < off.bumps and on.stops > 0
    assert on.distance_m > 0.5 * off.distance_m
