"""Credit-assignment collision anticipation, checked against a batch recomputation."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.anticipation.collision import CollisionAnticipator, alarms


def _reference_signals(p, ids, bump, window, decay, min_act, gap):
    """Batch recomputation: at tick t, values from the bumps learnt up to t - 1."""
    n, k = p.shape
    pressed = np.flatnonzero(bump)
    onsets = [b for i, b in enumerate(pressed) if i == 0 or b - pressed[i - 1] - 1 >= max(gap, 1)]
    act = np.where(p >= min_act, p, 0.0)
    act = act / act.sum(axis=1, keepdims=True)
    level = np.zeros(n)  # credit of each released tick from the bump that follows it
    for b in onsets:
        earlier = pressed[pressed < b]
        first = max(b - window, earlier[-1] + 1 if earlier.size else 0)
        level[first:b] = decay ** (b - 1 - np.arange(first, b))
    out = np.zeros(n)
    for t in range(n):
        released = ~bump[:t]
        learnt = np.array([any(s < b < t for b in onsets) for s in range(t)], dtype=bool)
        freq = act[:t][released].sum(axis=0)
        cred = (act[:t] * (level[:t] * learnt)[:, None])[released].sum(axis=0)
        value = np.divide(cred, freq, out=np.zeros(k), where=freq > 0)
        out[t] = act[t] @ value
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_signal_matches_batch_credit_assignment(seed):
    rng = np.random.default_rng(seed)
    n, k = 150, 6
    logits = rng.normal(size=(n, k)) * 3
    p = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    ids = np.arange(100, 100 + k)
    bump = rng.random(n) < 0.08
    bump[60:64] = True  # a held press
    ca = CollisionAnticipator(window_frames=7, decay=0.8, min_activation=0.05, min_gap_frames=4)
    got = np.array([ca.update_components(p[t], ids, bool(bump[t])) for t in range(n)])
    want = _reference_signals(p, ids, bump, 7, 0.8, 0.05, 4)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.all((got >= 0) & (got <= 1))


def _precursor_stream(n_bumps=20, lead=20, seed=0):
    """Component 2 is active from ``lead`` ticks before each bump; component 0 otherwise,
    component 1 while pressed; the bumper flickers while backing off."""
    rng = np.random.default_rng(seed)
    states, bump = [], []
    for _ in range(n_bumps):
        free = int(rng.integers(60, 120))
        states += [0] * free + [2] * lead
        bump += [False] * (free + lead)
        for press in (6, 2, 3):  # contact: presses 3 and 4 ticks apart
            states += [1] * press + [1] * 3
            bump += [True] * press + [False] * 3
    return np.eye(3)[states], np.array(bump)


def test_precursor_component_raises_the_signal_a_second_ahead():
    rate = 15.0
    p, bump = _precursor_stream(lead=20)
    ca = CollisionAnticipator(window_frames=30, decay=0.5 ** (1 / rate))
    sig = ca.run(list(p), [np.array([10, 11, 12])] * len(p), bump)
    assert ca.n_bumps_ == 20  # re-presses of one contact are no new bumps
    # the precursor's value is its mean credit, decay**k for k = 0..19; the window's last
    # 10 ticks credit component 0; component 1 (pressed, backing off) earns nothing
    want = np.mean(ca.decay ** np.arange(20))
    want0 = 20 * np.sum(ca.decay ** np.arange(20, 30)) / np.sum(p[~bump, 0])
    np.testing.assert_allclose(ca.values(np.array([12, 10, 11])), [want, want0, 0.0], atol=1e-12)
    thr = 0.5 * want
    onsets = np.flatnonzero(bump & ~np.r_[False, bump[:-1]])[3::3][5:]  # late bumps
    for b in onsets:
        assert np.all(sig[b - 20 : b] >= thr)  # 20 ticks = 1.33 s ahead at 15 Hz
        assert np.all(sig[b : b + 21] < thr)  # and low while pressed and backing off


def test_new_and_reordered_components_are_tracked_by_id():
    ca = CollisionAnticipator(window_frames=2, decay=1.0)
    ca.update_components(np.array([1.0]), np.array([5]), bump=False)
    ca.update_components(np.array([1.0]), np.array([5]), bump=True)  # id 5 fully credited
    # a new component appears first in the list; id 5 keeps its value
    assert ca.update_components(
        np.array([0.0, 1.0]), np.array([9, 5]), bump=False
    ) == pytest.approx(1.0)
    np.testing.assert_allclose(ca.values(np.array([5, 9, 77])), [1 / 2, 0.0, 0.0])


def test_alarms_and_validation():
    np.testing.assert_array_equal(alarms(np.array([0.1, 0.5, 0.9]), 0.5), [False, True, True])
    with pytest.raises(ValueError, match="decay"):
        CollisionAnticipator(decay=0.0)
    with pytest.raises(ValueError, match="min_gap_frames"):
        CollisionAnticipator(min_gap_frames=-1)
    with pytest.raises(ValueError, match="differ in length"):
        CollisionAnticipator().update_components(np.ones(2), np.arange(3), bump=False)


def test_time_scales_given_in_seconds():
    from flowahead.anticipation.td import TDCollisionValue

    for rate in (10.0, 15.0, 30.0):
        credit = CollisionAnticipator.for_rate(rate, window_s=2.0, half_life_s=1.0, min_gap_s=1.0)
        assert credit.window_frames == round(2 * rate)
        assert credit.min_gap_frames == round(rate)
        assert credit.decay**rate == pytest.approx(0.5)  # halves once a second
        td = TDCollisionValue.for_rate(rate, horizon_s=2.0)
        assert 1.0 / (1.0 - td.gamma) == pytest.approx(2 * rate)
