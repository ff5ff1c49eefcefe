"""Looming features against projective geometry, and the looming anticipator on a stream
whose bumps are preceded by an approach to a wall."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.anticipation.looming import (
    LoomingAnticipator,
    LoomingFeatures,
    cell_offsets,
    expansion_rates,
    time_to_contact,
)
from flowahead.evaluation.collision_metrics import choose_threshold, recall_at

GRID, W, H, CX, CY, F, RATE = (4, 5), 320, 240, 159.5, 119.5, 304.6, 15.0


def _plane_flow(depth, speed, pan_px=0.0):
    """Grid flow (frame n-1 to n) of a fronto-parallel plane at ``depth`` m at frame n,
    the camera moving forward ``speed`` m/s, by projecting the plane's points twice."""
    x, y = cell_offsets(GRID, W, H, CX, CY)
    xx, yy = np.meshgrid(x, y)  # pixel offsets at frame n-1
    before = depth + speed / RATE
    X, Y = xx * before / F, yy * before / F  # back-projected plane points
    u = F * X / depth - xx + pan_px
    v = F * Y / depth - yy
    return np.stack([u, v], axis=-1)


@pytest.mark.parametrize(("depth", "speed"), [(0.6, 0.3), (0.3, 0.3), (2.0, 0.2), (1.0, 0.5)])
def test_time_to_contact_of_an_approached_plane(depth, speed):
    x, y = cell_offsets(GRID, W, H, CX, CY)
    du_dx, dv_dy = expansion_rates(_plane_flow(depth, speed, pan_px=3.0), x, y, RATE)
    for tau in (time_to_contact(du_dx), time_to_contact(dv_dy)):
        np.testing.assert_allclose(tau, depth / speed, rtol=0.03)


def test_missing_cells_are_skipped_and_receding_gives_no_contact():
    x, y = cell_offsets(GRID, W, H, CX, CY)
    flow = _plane_flow(1.0, 0.3)
    flow[0, 0] = np.nan
    du_dx, _ = expansion_rates(flow, x, y, RATE)
    np.testing.assert_allclose(time_to_contact(du_dx), 1.0 / 0.3, rtol=0.03)
    receding, _ = expansion_rates(_plane_flow(1.0, -0.3), x, y, RATE)
    assert np.all(time_to_contact(receding, max_s=10.0) == 10.0)


def test_bad_grid_shape_is_one_clear_error():
    x, y = cell_offsets(GRID, W, H, CX, CY)
    with pytest.raises(ValueError, match="shape"):
        expansion_rates(np.zeros((5, 4, 2)), x, y, RATE)


def _approach_stream(rng, episodes):
    """Episodes: turn in place, cruise past far walls, approach a wall until contact.

    Returns flow (N, 4, 5, 2), velocity (N, 2), bump (N,).
    """
    flow, vel, bump = [], [], []
    for _ in range(episodes):
        for _ in range(rng.integers(20, 40)):  # turning: uniform pan, no expansion
            w = rng.choice([-0.8, 0.8])
            flow.append(_plane_flow(3.0, 0.0, pan_px=F * w / RATE) + rng.normal(0, 0.05, (4, 5, 2)))
            vel.append([0.0, w])
            bump.append(False)
        for _ in range(rng.integers(30, 60)):  # cruising, walls 4-6 m away
            flow.append(_plane_flow(rng.uniform(4, 6), 0.3) + rng.normal(0, 0.05, (4, 5, 2)))
            vel.append([0.3, 0.0])
            bump.append(False)
        depth = rng.uniform(1.5, 2.0)
        while depth > 0.15:  # approach at 0.3 m/s: tau falls from ~6 s to 0.5 s
            flow.append(_plane_flow(depth, 0.3) + rng.normal(0, 0.05, (4, 5, 2)))
            vel.append([0.3, 0.0])
            bump.append(False)
            depth -= 0.3 / RATE
        for k in range(6):  # contact with a flickering bumper
            flow.append(np.zeros((4, 5, 2)))
            vel.append([0.0, 0.0])
            bump.append(k % 3 == 0)
    return np.array(flow), np.array(vel), np.array(bump)


def test_signal_rises_at_least_a_second_before_the_bumps():
    rng = np.random.default_rng(0)
    model = LoomingAnticipator.for_recording(GRID, W, H, CX, CY, RATE)
    flow, vel, bump = _approach_stream(rng, 40)
    learn_sig = np.array(
        [model.update_arrays(f, v, bool(b)) for f, v, b in zip(flow, vel, bump, strict=True)]
    )
    assert model.n_bumps_ == 40
    threshold = choose_threshold(learn_sig, bump, RATE)
    model.features.reset()
    flow, vel, bump = _approach_stream(rng, 15)
    sig = np.array([model.signal_arrays(f, v) for f, v in zip(flow, vel, strict=True)])
    assert recall_at(sig >= threshold, bump, RATE, lead_s=1.0) >= 0.8
    # Turning and cruising (no bump within 2 s) stay low; the last second before contact is high
    onsets = np.flatnonzero(bump & ~np.r_[False, bump[:-1]])
    onsets = onsets[np.r_[True, np.diff(onsets) > 15]]
    near = np.zeros(len(sig), dtype=bool)
    far = np.ones(len(sig), dtype=bool)
    for b in onsets:
        near[b - 15 : b] = True
        far[max(0, b - 45) : b + 6] = False
    assert np.median(sig[near]) > 0.5 > np.quantile(sig[far], 0.95)


def test_components_carry_a_precursor_that_looming_lacks():
    """Flow is noise; component 5 is active in the 1.5 s before each bump, 9 otherwise."""
    rng = np.random.default_rng(1)
    ids = np.array([5, 9])
    model = LoomingAnticipator.for_recording(GRID, W, H, CX, CY, RATE, use_components=True)
    sig, pre = [], []
    for _ in range(40):
        for k in range(90):
            bump, precursor = k >= 85 and k % 2 == 1, 62 <= k < 85
            p = np.array([1.0, 0.0]) if precursor else np.array([0.0, 1.0])
            flow = rng.normal(0, 0.05, (4, 5, 2))
            sig.append(model.update_arrays(flow, np.zeros(2), bump, p, ids))
            pre.append(precursor)
    sig, pre = np.array(sig[-900:]), np.array(pre[-900:])  # the last ten episodes
    assert np.min(sig[pre]) > 0.5 > np.max(sig[~pre])
    w = model._table.get("weight", ids)
    assert w[0] > 0 > w[1]
    with pytest.raises(ValueError, match="activations"):
        model.update_arrays(flow, np.zeros(2), False)


def test_the_forecast_flow_carries_an_approach_that_the_flow_of_now_lacks():
    """The flow of now is cruising past far walls; the forecast shows the wall closing in
    during the 1.5 s before each bump (as a forecaster that knows the action would)."""
    rng = np.random.default_rng(2)

    def episodes(model, n, learn):
        sig, pre = [], []
        for _ in range(n):
            for k in range(90):
                bump, precursor = k >= 85 and k % 2 == 1, 62 <= k < 85
                now = _plane_flow(5.0, 0.3) + rng.normal(0, 0.05, (4, 5, 2))
                ahead = _plane_flow(0.4 if precursor else 5.0, 0.3)
                extra = {"forecast": ahead + rng.normal(0, 0.05, (4, 5, 2))}
                if not model.features.use_forecast:
                    extra = {}
                velocity = np.array([0.3, 0.0])
                if learn:
                    sig.append(model.update_arrays(now, velocity, bump, **extra))
                else:
                    sig.append(model.signal_arrays(now, velocity, **extra))
                pre.append(precursor)
        return np.array(sig), np.array(pre)

    model = LoomingAnticipator.for_recording(GRID, W, H, CX, CY, RATE, use_forecast=True)
    assert model.features.n_features == LoomingFeatures(GRID, W, H, CX, CY, RATE).n_features + 10
    blind = LoomingAnticipator.for_recording(GRID, W, H, CX, CY, RATE)  # the flow of now only
    for m in (model, blind):
        episodes(m, 40, learn=True)
    sig, pre = episodes(model, 10, learn=False)
    assert np.quantile(sig[pre], 0.1) > 0.5 > np.quantile(sig[~pre], 0.99)
    sig, pre = episodes(blind, 10, learn=False)
    assert np.quantile(sig[pre], 0.9) < 0.5  # nothing in the flow of now tells them apart
    with pytest.raises(ValueError, match="forecast"):
        model.update_arrays(_plane_flow(5.0, 0.3), np.array([0.3, 0.0]), False)


def test_bad_settings_are_rejected():
    feats = LoomingFeatures(GRID, W, H, CX, CY, RATE)
    with pytest.raises(ValueError, match="horizon_frames"):
        LoomingAnticipator(feats, horizon_frames=0)
    with pytest.raises(ValueError, match="rate_hz"):
        LoomingFeatures(GRID, W, H, CX, CY, 0.0)


def test_censored_ticks_are_never_learnt_as_safe():
    """An intervention hides whether the ticks before it led to a bump: censor() drops
    them, so they are not learnt as negatives once the horizon passes (reset() keeps them).
    """
    from flowahead.anticipation.anticipator import StreamSpec

    spec = StreamSpec.of(15.0, (4, 5), 320, 240)
    rng = np.random.default_rng(0)
    flows = rng.normal(0.0, 1.0, (60, 4, 5, 2))
    v = np.array([0.3, 0.0])
    kept, censored = (LoomingAnticipator.for_stream(spec, use_forecast=False) for _ in range(2))
    for a in (kept, censored):
        for f in flows[:10]:  # 10 ticks waiting for their label (horizon 30)
            a.update(f, 1, v, bump=False)
    kept.reset()
    censored.censor()
    for a in (kept, censored):
        for f in flows[10:]:  # the horizon passes without a bump
            a.update(f, 1, v, bump=False)
    # the censored one learnt 10 negatives fewer: its bias fell less
    assert censored.intercept_ > kept.intercept_
