"""The time-to-contact anticipator: closed-form expansion, a ranking fixed by the physics."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.anticipation.anticipator import StreamSpec
from flowahead.anticipation.ttc import ExpansionFeatures, TimeToContactAnticipator
from flowahead.errors import DataError, InvalidParameterError

SPEC = StreamSpec.of(15.0, (4, 5), 320, 240)
XS, YS = SPEC.grid.cell_centres(320, 240)


def radial(rate_per_s: float, turn_px: float = 0.0) -> np.ndarray:
    """The grid flow of a camera approaching a fronto-parallel wall with tau = 1 / rate,
    plus a uniform horizontal shift (a turn, which the row slope ignores)."""
    per_frame = rate_per_s / SPEC.rate_hz
    flow = np.zeros((4, 5, 2))
    flow[..., 0] = per_frame * (XS - 159.5)[None, :] + turn_px
    flow[..., 1] = per_frame * (YS - 119.5)[:, None]
    return flow


def test_the_feature_is_the_closed_form_expansion_rate_whatever_the_turn():
    feats = ExpansionFeatures((4, 5), 320, 240, 159.5, 119.5, 15.0, smooth_frames=1)
    for rate in (0.0, 0.25, 0.8):
        for turn in (0.0, -6.0):
            assert feats.step(radial(rate, turn), np.zeros(2))[0] == pytest.approx(rate)
    smooth = ExpansionFeatures((4, 5), 320, 240, 159.5, 119.5, 15.0, smooth_frames=3)
    values = [smooth.step(radial(r), np.zeros(2))[0] for r in (0.3, 0.6, 0.9, 0.0)]
    assert values == pytest.approx([0.3, 0.45, 0.6, 0.5])
    ahead = ExpansionFeatures((4, 5), 320, 240, 159.5, 119.5, 15.0, 1, use_forecast=True)
    assert ahead.step(radial(0.2), np.zeros(2), radial(0.7))[0] == pytest.approx(0.7)
    assert ahead.step(radial(0.5), np.zeros(2), radial(0.1))[0] == pytest.approx(0.5)
    with pytest.raises(DataError, match="forecast"):
        ahead.step(radial(0.2), np.zeros(2))


def test_after_learning_the_signal_still_rises_with_the_expansion():
    # Approaches that end in bumps, and fast expansion that never does (a surface passing
    # close by): the calibration learns both, yet the ranking stays that of the physics.
    ttc = TimeToContactAnticipator.for_stream(SPEC, use_forecast=False)
    v = np.array([0.3, 0.0])
    rng = np.random.default_rng(0)
    for _ in range(12):
        for k in range(45):
            ttc.update(radial(0.1 + 0.6 * k / 45) + rng.normal(0, 0.02, (4, 5, 2)), 1, v, False)
        for _ in range(3):
            ttc.update(radial(0.0), 1, v, True)
        for _ in range(30):
            ttc.update(radial(0.9), 1, v, False)
    assert ttc.n_bumps_ == 12 and ttc.coef_[0] >= 0
    probe = []
    for rate in np.linspace(0.0, 1.2, 13):
        ttc.reset()
        probe.append([ttc.signal(radial(rate), 1, v) for _ in range(3)][-1])
    assert np.all(np.diff(probe) > 0)
    assert 0.0 < probe[0] < probe[-1] < 1.0


def test_it_reads_no_components():
    with pytest.raises(InvalidParameterError, match="no mixture components"):
        TimeToContactAnticipator.for_stream(SPEC, use_components=True)
