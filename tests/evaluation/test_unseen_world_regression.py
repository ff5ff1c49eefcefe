"""Regression: the world and delay on which ridge regression used to beat the mixture.

Issue #12 reported, on world seed 104 with a 0.47 s actuation delay (7.05 frames at
15 Hz) and an 8-minute run, a jagged delay curve whose argmax was 12 frames, and with that
horizon a mixture reduction of 0.434 against ridge's 0.535 and a negative likelihood ratio.
The causes were fixed (the robust delay estimate, the global component); this run holds
them: the delay within a frame, the online mixture at least as good as ridge and the batch
mixture on held-out AEPE, a positive likelihood ratio and a calibrated 90% interval.
CI runs it at 160 x 120 with a 4 + 2 minute run (130 s alone on a 2-core AMD EPYC at
57d2a9f, 110 s in the fresh-clone suite at 25d86f0; the mixture's held-out AEPE was
0.569 px, ridge's 0.698, the batch GMM's 0.916, coverage 0.922); the run
at the simulator's default 320 x 240 and 6 + 2 minutes is marked slow (177 s alone under
pytest at 6029278; AEPE 1.048, ridge 1.231, coverage 0.926 in a run of the same settings).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from flowahead.evaluation.pipeline import run
from flowahead.evaluation.settings import RunSettings


@pytest.mark.parametrize(
    "size, minutes, test_minutes",
    [
        ((160, 120), 4.0, 2.0),
        pytest.param((320, 240), 6.0, 2.0, marks=pytest.mark.slow),
    ],
    ids=["ci", "full"],
)
def test_world_104_at_047_s_the_mixture_is_not_beaten_by_ridge(
    tmp_path, size, minutes, test_minutes
):
    settings = RunSettings.resolve(
        world_seed=104,
        actuation_delay_s=0.47,
        minutes=minutes,
        test_minutes=test_minutes,
        sweep_initial_std=(),
        curve_points=1,
    )
    width, height = size
    settings = replace(settings, source=replace(settings.source, width=width, height=height))
    result = run(settings, tmp_path / "run")
    a = result.alignment
    assert abs(a.best_frames - a.true_frames) <= 1.0 and a.true_frames == pytest.approx(7.05)
    assert a.best_frames < max(a.candidates_frames)  # the argmax is not at the range's edge
    aepe = {b.key: b.scores.aepe for b in result.baselines}
    mixture = result.with_action.aepe
    assert mixture <= aepe["ridge_with_action"]
    assert mixture <= aepe["batch_gmm_with_action"]
    assert result.with_action.relative_reduction > result.without_action.relative_reduction
    assert result.with_action.log_likelihood_ratio > 0
    assert 0.85 <= result.with_action.interval_coverage_90 <= 0.95
