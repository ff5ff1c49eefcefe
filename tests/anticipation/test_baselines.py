"""Baselines against closed forms: naive Gaussian, least squares, one-component GMR."""

from __future__ import annotations

import numpy as np
import pytest
from anticipation_data import GRID
from scipy.stats import multivariate_normal

from flowahead.anticipation.baselines import BatchGMMForecaster, NaiveForecaster, RidgeForecaster
from flowahead.anticipation.stream import ModelFileError, StreamForecaster


def test_naive_predicts_no_change_with_second_moment_density(synth):
    fc = NaiveForecaster(4, grid=GRID)
    x, y = fc.pairs(synth.flow, synth.action, synth.velocity, synth.command)
    fc.partial_fit(x[1:1001], y[1:1001])
    np.testing.assert_array_equal(fc.predict(x[1100:1105]).reshape(5, -1), x[1100:1105])
    second = y[1:1001].T @ y[1:1001] / 1000  # raw units, about zero
    want = multivariate_normal(np.zeros(12), second).logpdf(y[1200])
    assert fc.log_likelihood(x[1200], y[1200])[0] == pytest.approx(want, rel=1e-4)


def test_ridge_recovers_a_linear_law():
    rng = np.random.default_rng(0)
    n, grid = 600, (1, 2)
    flow = rng.normal(size=(n, *grid, 2))
    vel = rng.normal(size=(n, 2))
    coef = rng.normal(size=(6, 4))
    fc = RidgeForecaster(1, grid=grid, action_encoding="none", alpha=1e-8, warmup=50)
    x = np.concatenate([flow.reshape(n, -1), vel], axis=1)
    y = x @ coef + 0.5
    fc.partial_fit(x, y)
    np.testing.assert_allclose(fc.predict(x[:10]).reshape(10, -1), x[:10, :4] + y[:10], atol=1e-5)


def test_one_component_batch_gmm_is_gaussian_conditioning():
    rng = np.random.default_rng(1)
    n, grid = 2000, (1, 1)
    joint = rng.multivariate_normal(np.zeros(6), np.cov(rng.normal(size=(6, 30))), size=n)
    x, y = joint[:, :4], joint[:, 4:]
    fc = BatchGMMForecaster(
        1,
        n_components=1,
        grid=grid,
        action_encoding="none",
        covariance="full",
        mode="mean",
        reg_covar=1e-9,
        warmup=n,
    )
    fc.partial_fit(x, y)
    mu, cov = joint.mean(0), np.cov(joint.T, bias=True)
    gain = cov[4:, :4] @ np.linalg.inv(cov[:4, :4])
    want = mu[4:] + (x[:5] - mu[:4]) @ gain.T
    np.testing.assert_allclose(fc.predict(x[:5]).reshape(5, -1) - x[:5, :2], want, atol=1e-6)


@pytest.mark.parametrize("cls", [NaiveForecaster, RidgeForecaster, BatchGMMForecaster])
def test_round_trip(cls, synth, tmp_path):
    fc = cls(4, grid=GRID, **({"n_components": 5} if cls is BatchGMMForecaster else {}))
    x, y = fc.pairs(synth.flow, synth.action, synth.velocity, synth.command)
    fc.partial_fit(x[1:700], y[1:700])
    fc.save(tmp_path / "m.npz")
    again = StreamForecaster.load(tmp_path / "m.npz")
    assert type(again) is cls
    np.testing.assert_allclose(again.predict(x[800:810]), fc.predict(x[800:810]))


def test_load_refuses_other_files(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelFileError, match=r"not a flowahead model \(not an .npz file\)"):
        NaiveForecaster.load(bad)
    np.savez(tmp_path / "good.npz", a=np.zeros(1000))
    torn = tmp_path / "torn.npz"
    torn.write_bytes((tmp_path / "good.npz").read_bytes()[:300])  # a zip cut short
    with pytest.raises(ModelFileError, match="not a flowahead model"):
        NaiveForecaster.load(torn)
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ModelFileError, match="not a flowahead model"):
        NaiveForecaster.load(tmp_path / "other.npz")


def test_predictive_cdf_is_the_gaussian_marginal_cdf_and_covers_90_percent():
    """On a linear law with Gaussian noise the ridge and one-component batch mixture
    predictive CDFs are the closed-form normal CDF of the residual, so their 90% central
    intervals cover about 90% of fresh draws; the naive one is N(0, second moment)."""
    from scipy.stats import norm

    from flowahead.evaluation.prediction_metrics import interval_coverage

    rng = np.random.default_rng(3)
    n, grid = 6000, (1, 1)
    x = rng.normal(size=(n, 4))
    noise = np.array([0.3, 0.8])
    y = x[:, :2] @ np.array([[0.5, -0.2], [0.1, 0.4]]) + rng.normal(size=(n, 2)) * noise
    naive = NaiveForecaster(1, grid=grid, warmup=50).partial_fit(x[:4000, :2], y[:4000])
    second = np.sqrt(np.mean(y[:4000] ** 2, axis=0))
    np.testing.assert_allclose(
        naive.predictive_cdf(x[4000:4010, :2], y[4000:4010]),
        norm.cdf(y[4000:4010] / second),
        rtol=1e-4,
    )
    opts = {"grid": grid, "action_encoding": "none", "warmup": 50}
    ridge = RidgeForecaster(1, alpha=1e-6, **opts).partial_fit(x[:4000], y[:4000])
    batch = BatchGMMForecaster(1, n_components=1, reg_covar=1e-9, **opts)
    batch.partial_fit(x[:4000], y[:4000])
    for fc in (ridge, batch):
        u = fc.predictive_cdf(x[4000:], y[4000:])
        assert u.shape == (2000, 2)
        assert 0.87 < interval_coverage(u) < 0.93
    resid = y[4000:] - (ridge.predict(x[4000:]).reshape(-1, 2) - x[4000:, :2])
    np.testing.assert_allclose(
        ridge.predictive_cdf(x[4000:4005], y[4000:4005]),
        norm.cdf(resid[:5] / resid.std(axis=0)),
        atol=0.02,
    )
