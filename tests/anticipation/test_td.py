"""TD(lambda) collision value: converges to the discounted time-to-bump."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.anticipation.td import TDCollisionValue


@pytest.mark.parametrize("lam", [0.0, 0.8])
def test_td_learns_gamma_power_time_to_bump(lam):
    gamma, length = 0.8, 6
    td = TDCollisionValue(gamma=gamma, lam=lam, alpha=0.2, min_gap_frames=0)
    ids = np.arange(length + 1)
    for _ in range(300):
        for i in range(length + 1):
            onehot = np.eye(length + 1)[i]
            td.update_components(onehot, ids, bump=i == length)
    learnt = [td.component_signal(np.eye(length + 1)[i], ids) for i in range(length)]
    truth = [gamma ** (length - 1 - i) for i in range(length)]
    np.testing.assert_allclose(learnt, truth, atol=0.02)


def test_re_presses_of_one_contact_are_no_bumps():
    """Stream: state 0 for 10 ticks, state 1 for 10 ticks, press (2 ticks), state 2 for 3
    released ticks, re-press (2 ticks). With a 5-tick gap only the first press is a bump:
    state 1 learns gamma**(ticks to it), state 2 (backing off) learns 0, pressed ticks
    (state 3) are never learnt from."""
    gamma = 0.9
    td = TDCollisionValue(gamma=gamma, lam=1.0, alpha=0.004, min_gap_frames=5)
    ids = np.arange(4)
    states = [0] * 10 + [1] * 10 + [3] * 2 + [2] * 3 + [3] * 2
    bumps = [False] * 20 + [True] * 2 + [False] * 3 + [True] * 2
    for _ in range(1500):
        for s, b in zip(states, bumps, strict=True):
            td.update_components(np.eye(4)[s], ids, bump=b)
    # TD(1) on aggregated states converges to the visit-weighted mean return (Monte Carlo)
    want1 = np.mean(gamma ** np.arange(10))
    want0 = np.mean(gamma ** np.arange(10, 20))
    got = [td.component_signal(np.eye(4)[i], ids) for i in range(4)]
    np.testing.assert_allclose(got[:3], [want0, want1, 0.0], atol=0.03)
    assert got[3] == 0.0


def test_signal_is_a_prediction_in_unit_interval():
    rng = np.random.default_rng(0)
    td = TDCollisionValue(alpha=1.0)
    ids = np.arange(4)
    out = [
        td.update_components(rng.dirichlet(np.ones(4)), ids, bool(rng.random() < 0.3))
        for _ in range(500)
    ]
    assert 0.0 <= min(out) and max(out) <= 1.0
    assert out[0] == 0.0  # nothing learnt yet


def test_bad_parameters():
    with pytest.raises(ValueError, match="gamma"):
        TDCollisionValue(gamma=1.5)
    with pytest.raises(ValueError, match="alpha"):
        TDCollisionValue(alpha=0.0)
    with pytest.raises(ValueError, match="min_gap_frames"):
        TDCollisionValue(min_gap_frames=-1)
