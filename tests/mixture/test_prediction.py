"""Conditioning (GMR) against the `gmr` package and scipy densities for the same parameters."""

from __future__ import annotations

import numpy as np
import pytest
from gmr import GMM
from scipy.stats import multivariate_normal, norm

from flowahead.mixture import IncrementalGMM

IN, OUT = [0, 2, 3], [1, 4]


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(10)
    mix = rng.normal(size=(5, 5))
    Z = np.concatenate([rng.normal(size=(300, 5)) @ mix + shift for shift in (0.0, 6.0, -6.0)])
    rng.shuffle(Z)
    return IncrementalGMM(5, initial_std=2.0).partial_fit(Z)


def _gmr_of(model, rows=None):
    rows = np.arange(model.n_components) if rows is None else rows
    w = model.weights_[rows]
    return GMM(
        rows.size,
        priors=w / w.sum(),
        means=model.means_[rows],
        covariances=model.covariances_[rows],
    )


def _queries(n=40):
    return np.random.default_rng(11).normal(size=(n, len(IN))) * 4


def test_gmr_mean_equals_gmr_package(model):
    assert model.n_components >= 3
    X = _queries()
    expected = _gmr_of(model).predict(np.array(IN), X)
    np.testing.assert_allclose(model.predict(X, IN, OUT), expected, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(model.predict(X[0], IN, OUT), expected[0], rtol=1e-8, atol=1e-9)


def test_predictive_and_log_predictive_equal_gmr_conditional(model):
    X = _queries(10)
    Y = np.random.default_rng(12).normal(size=(10, len(OUT))) * 3
    logs = model.log_predictive(X, Y, IN, OUT)
    for x, y, log_p in zip(X, Y, logs, strict=True):
        cond = _gmr_of(model).condition(np.array(IN), x)
        weights, means, covs = model.predictive(x, IN, OUT)
        np.testing.assert_allclose(weights, cond.priors, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(means, cond.means, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(covs, cond.covariances, rtol=1e-8, atol=1e-10)
        assert log_p == pytest.approx(np.log(cond.to_probability_density(y[None])[0]), rel=1e-8)


def test_student_t_and_widened_densities_equal_scipy_on_the_gmr_conditional(model):
    # Reference: the gmr package's conditional (weights, means, covariances), each
    # component a scipy multivariate t with that covariance times spread**2, i.e. the
    # scale matrix spread**2 C (dof - 2) / dof, and its one-dimensional marginals.
    from scipy.stats import multivariate_t, t

    X = _queries(8)
    Y = np.random.default_rng(13).normal(size=(8, len(OUT))) * 3
    pairs = [(1.0, np.inf), (1.5, np.inf), (0.7, 5.0), (1.2, 3.0)]
    spreads, dofs = (np.array(v) for v in zip(*pairs, strict=True))
    logs = model.log_predictive(X, Y, IN, OUT, spread=spreads, dof=dofs)
    cdfs = model.marginal_cdf(X, Y, IN, OUT, spread=spreads, dof=dofs)
    assert logs.shape == (len(pairs), len(X)) and cdfs.shape == (len(pairs), *Y.shape)
    for i, (s, nu) in enumerate(pairs):
        cdf = model.marginal_cdf(X, Y, IN, OUT, spread=s, dof=nu)
        np.testing.assert_array_equal(cdfs[i], cdf)
        for n, (x, y) in enumerate(zip(X, Y, strict=True)):
            cond = _gmr_of(model).condition(np.array(IN), x)
            cov = cond.covariances * s**2
            if np.isinf(nu):
                dens = [
                    multivariate_normal(m, c).pdf(y) for m, c in zip(cond.means, cov, strict=True)
                ]
                marg = [
                    multivariate_normal(m[d], c[d, d]).cdf(y[d])
                    for m, c in zip(cond.means, cov, strict=True)
                    for d in range(len(OUT))
                ]
            else:
                scale = cov * (nu - 2) / nu
                dens = [
                    multivariate_t(m, c, df=nu).pdf(y)
                    for m, c in zip(cond.means, scale, strict=True)
                ]
                marg = [
                    t(nu, m[d], np.sqrt(c[d, d])).cdf(y[d])
                    for m, c in zip(cond.means, scale, strict=True)
                    for d in range(len(OUT))
                ]
            want = np.log(np.dot(cond.priors, dens))
            assert logs[i, n] == pytest.approx(want, rel=1e-7)
            marg = np.dot(cond.priors, np.reshape(marg, (-1, len(OUT))))
            np.testing.assert_allclose(cdf[n], marg, rtol=1e-7, atol=1e-10)
    # one pair at a time gives the same numbers
    one = model.log_predictive(X, Y, IN, OUT, spread=0.7, dof=5.0)
    np.testing.assert_allclose(one, logs[2], rtol=1e-12)


def test_marginal_cdf_of_a_row_without_density_is_nan_alone_or_batched(model):
    # A query so far out that every component's density underflows has no conditional
    # mixture: its CDF is NaN, whichever rows share its chunk (components that are
    # negligible for every row of a chunk are left out of it), and a normal row beside
    # it keeps its own value (to the 1e-12 posterior share that the filter may drop).
    far = np.full((1, len(IN)), 1e200)
    near = _queries(1)
    y = np.zeros((1, len(OUT)))
    alone = model.marginal_cdf(far, y, IN, OUT)
    batched = model.marginal_cdf(np.vstack([near, far]), np.vstack([y, y]), IN, OUT)
    assert np.isnan(alone).all() and np.isnan(batched[1]).all()
    np.testing.assert_allclose(batched[0], model.marginal_cdf(near, y, IN, OUT)[0], atol=1e-10)
    assert np.isfinite(batched[0]).all()


def test_map_mode_returns_the_most_probable_components_conditional_mean(model):
    X = _queries(20)
    got = model.predict(X, IN, OUT, mode="map")
    w, mu, cov = model.weights_, model.means_, model.covariances_
    for x, y in zip(X, got, strict=True):
        score = [
            np.log(w[j]) + multivariate_normal(mu[j, IN], cov[j][np.ix_(IN, IN)]).logpdf(x)
            for j in range(model.n_components)
        ]
        j = int(np.argmax(score))
        c_oi = cov[j][np.ix_(OUT, IN)]
        expect = mu[j, OUT] + c_oi @ np.linalg.solve(cov[j][np.ix_(IN, IN)], x - mu[j, IN])
        np.testing.assert_allclose(y, expect, rtol=1e-8, atol=1e-9)


def test_mass_threshold_uses_only_the_largest_components(model):
    w = model.weights_
    order = np.argsort(-w)
    keep = np.sort(order[: int(np.searchsorted(np.cumsum(w[order]), 0.6)) + 1])
    assert 0 < keep.size < model.n_components
    X = _queries()
    expected = _gmr_of(model, keep).predict(np.array(IN), X)
    np.testing.assert_allclose(model.predict(X, IN, OUT, mass_threshold=0.6), expected, rtol=1e-8)
    weights, _, _ = model.predictive(X[0], IN, OUT, mass_threshold=0.6)
    assert weights.shape == (keep.size,)
    proba = model.predict_proba(X, IN, mass_threshold=0.6)
    assert np.all(proba[:, np.setdiff1d(np.arange(model.n_components), keep)] == 0)


def test_predict_proba_matches_marginal_responsibilities(model):
    X = _queries(15)
    w, mu, cov = model.weights_, model.means_, model.covariances_
    dens = np.array(
        [
            [
                w[j] * multivariate_normal(mu[j, IN], cov[j][np.ix_(IN, IN)]).pdf(x)
                for j in range(model.n_components)
            ]
            for x in X
        ]
    )
    np.testing.assert_allclose(
        model.predict_proba(X, IN), dens / dens.sum(1, keepdims=True), rtol=1e-7, atol=1e-300
    )
    Z = np.random.default_rng(13).normal(size=(5, 5))
    full = np.array(
        [
            [w[j] * multivariate_normal(mu[j], cov[j]).pdf(z) for j in range(model.n_components)]
            for z in Z
        ]
    )
    np.testing.assert_allclose(
        model.predict_proba(Z), full / full.sum(1, keepdims=True), rtol=1e-7, atol=1e-300
    )


def test_cached_factors_follow_learning_creation_and_pruning():
    """Queries after further learning equal those of a fresh copy with no cache."""
    rng = np.random.default_rng(14)
    model = IncrementalGMM(4, initial_std=1.0, v_min=30, sp_min=2, max_components=6)
    X = rng.normal(size=(8, 2))
    Y = rng.normal(size=(8, 2))
    for step in range(400):
        z = rng.normal(size=4) * 2 if step % 40 else rng.uniform(-30, 30, size=4)
        model.learn_one(z)
        if step % 7 == 0 and model.n_components:
            fresh = IncrementalGMM.from_components(
                model.sp_, model.means_, model.covariances_, initial_std=1.0
            )
            for mode in ("mean", "map"):
                np.testing.assert_allclose(
                    model.predict(X, [0, 1], [2, 3], mode=mode),
                    fresh.predict(X, [0, 1], [2, 3], mode=mode),
                    rtol=1e-8,
                    atol=1e-10,
                )
            np.testing.assert_allclose(
                model.predict_proba(X, [0, 1]), fresh.predict_proba(X, [0, 1]), atol=1e-10
            )
            np.testing.assert_allclose(
                model.log_predictive(X, Y, [0, 1], [2, 3]),
                fresh.log_predictive(X, Y, [0, 1], [2, 3]),
                rtol=1e-8,
            )


def test_cached_factors_follow_a_growing_model():
    """Creations only (appended in place, the cache's buffers growing): every query equals
    that of a fresh copy with no cache."""
    rng = np.random.default_rng(15)
    model = IncrementalGMM(4, initial_std=0.5)
    X = rng.normal(size=(3, 2)) * 5
    for _ in range(150):
        model.learn_one(rng.normal(size=4) * 5)  # far apart: most samples are novel
        fresh = IncrementalGMM.from_components(
            model.sp_, model.means_, model.covariances_, initial_std=0.5
        )
        np.testing.assert_allclose(
            model.predict(X, [0, 1], [2, 3]), fresh.predict(X, [0, 1], [2, 3]), atol=1e-9
        )
    assert model.n_components > 40


def test_block_mode_conditioning_on_the_other_block_returns_output_means():
    rng = np.random.default_rng(15)
    model = IncrementalGMM(4, initial_std=1.0, covariance="block", blocks=2)
    model.partial_fit(rng.normal(size=(200, 4)) * [1, 2, 1, 3])
    x, y = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    h = model.predict_proba(x, [0, 1])
    np.testing.assert_allclose(
        model.predict(x, [0, 1], [2, 3]), h @ model.means_[:, 2:], rtol=1e-9, atol=1e-12
    )
    # the same parameters as a full-covariance model, conditioned the general way
    general = IncrementalGMM.from_components(
        model.sp_, model.means_, model.covariances_, initial_std=1.0
    )
    for mode in ("mean", "map"):
        np.testing.assert_allclose(
            model.predict(x, [0, 1], [2, 3], mode=mode),
            general.predict(x, [0, 1], [2, 3], mode=mode),
            rtol=1e-9,
        )
    np.testing.assert_allclose(
        model.log_predictive(x, y, [0, 1], [2, 3]),
        general.log_predictive(x, y, [0, 1], [2, 3]),
        rtol=1e-9,
    )
    for got, expected in zip(
        model.predictive(x[0], [0, 1], [2, 3]),
        general.predictive(x[0], [0, 1], [2, 3]),
        strict=True,
    ):
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-14)


def test_parameter_uncertainty_is_the_least_squares_prediction_interval():
    # One component holding n points with their sample mean and (ML) covariance is the
    # least-squares regression of y on x: its predictive variance with the regression's
    # uncertainty must be the textbook prediction variance s2 (1 + x0' (X'X)^-1 x0), the
    # design matrix X with a column of ones, computed here from the design matrix.
    rng = np.random.default_rng(3)
    n = 40
    x = rng.normal(size=(n, 2))
    y = x @ [1.5, -0.5] + 0.3 + rng.normal(0, 0.4, n)
    z = np.c_[x, y]
    mean, cov = z.mean(axis=0), np.cov(z.T, bias=True)
    m = IncrementalGMM.from_components([n], [mean], [cov], initial_std=1.0)
    design = np.c_[np.ones(n), x]
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    s2 = np.mean((y - design @ coef) ** 2)  # the ML residual variance: the conditional's
    gram_inv = np.linalg.inv(design.T @ design)
    for x0 in ([0.0, 0.0], [2.0, -1.0], [4.0, 3.0]):
        d0 = np.r_[1.0, x0]
        want = s2 * (1.0 + d0 @ gram_inv @ d0)
        _, mu, plain = m.predictive(np.array(x0), [0, 1], [2])
        _, mu2, var = m.predictive(np.array(x0), [0, 1], [2], parameter_uncertainty=True)
        np.testing.assert_allclose(mu, d0 @ coef, rtol=1e-9)
        np.testing.assert_allclose(mu2, mu)
        np.testing.assert_allclose(plain[0, 0, 0], s2, rtol=1e-9)
        np.testing.assert_allclose(var[0, 0, 0], want, rtol=1e-9)
        # the density and the CDF use the same widened variance
        y0 = float(mu[0, 0]) + 0.7
        ll = m.log_predictive([x0], [[y0]], [0, 1], [2], parameter_uncertainty=True)
        np.testing.assert_allclose(ll, multivariate_normal(mu[0], want).logpdf(y0), rtol=1e-9)
        cdf = m.marginal_cdf([x0], [[y0]], [0, 1], [2], parameter_uncertainty=True)
        np.testing.assert_allclose(cdf, [[norm.cdf(0.7 / np.sqrt(want))]], rtol=1e-9)


def _with_slopes(model, slope, strength, intercept=None):
    """The mixture whose components have the shrunk slopes B_j + s_j (B0 - B_j) built into
    their joint covariances (same input marginals and residual covariances), and with an
    intercept c0 their output means moved to mu^O + s_j (c0 + B0 mu^I - mu^O), for gmr."""
    covs, means = model.covariances_.copy(), model.means_.copy()
    for j, sp in enumerate(model.sp_):
        if intercept is not None:
            s = strength / (sp + strength)
            line = intercept + slope @ means[j, IN]
            means[j, OUT] += s * (line - means[j, OUT])
        c_ii, c_oi = covs[j][np.ix_(IN, IN)], covs[j][np.ix_(OUT, IN)]
        b = np.linalg.solve(c_ii, c_oi.T).T
        resid = covs[j][np.ix_(OUT, OUT)] - b @ c_oi.T
        s = strength / (sp + strength)
        b = b + s * (slope - b)
        covs[j][np.ix_(OUT, IN)] = b @ c_ii
        covs[j][np.ix_(IN, OUT)] = (b @ c_ii).T
        covs[j][np.ix_(OUT, OUT)] = resid + b @ c_ii @ b.T
    w = model.weights_
    return GMM(model.n_components, priors=w / w.sum(), means=means, covariances=covs)


@pytest.mark.parametrize("with_intercept", [False, True])
@pytest.mark.parametrize("strength", [0.0, 40.0, 1e9])
def test_a_slope_prior_equals_gmr_of_the_mixture_with_the_shrunk_slopes(
    model, strength, with_intercept
):
    # Shrinking every component's slope (and with an intercept its level) toward the line
    # c0 + B0 x must be Gaussian mixture regression of the mixture whose joint covariances
    # carry those slopes and whose output means those levels: the same means, component
    # probabilities and conditional covariances, hence densities and CDFs.
    from flowahead.mixture import SlopePrior

    slope = np.random.default_rng(5).normal(size=(len(OUT), len(IN)))
    c0 = np.random.default_rng(7).normal(size=len(OUT)) * 2 if with_intercept else None
    prior = SlopePrior(slope, strength, c0)
    ref = _with_slopes(model, slope, strength, c0)
    X = _queries(12)
    Y = np.random.default_rng(6).normal(size=(12, len(OUT))) * 3
    np.testing.assert_allclose(
        model.predict(X, IN, OUT, slope_prior=prior), ref.predict(np.array(IN), X), rtol=1e-7
    )
    logs = model.log_predictive(X, Y, IN, OUT, slope_prior=prior)
    cdf = model.marginal_cdf(X, Y, IN, OUT, slope_prior=prior)
    maps = model.predict(X, IN, OUT, mode="map", slope_prior=prior)
    for x, y, log_p, u, best in zip(X, Y, logs, cdf, maps, strict=True):
        cond = ref.condition(np.array(IN), x)
        weights, means, covs = model.predictive(x, IN, OUT, slope_prior=prior)
        np.testing.assert_allclose(weights, cond.priors, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(means, cond.means, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(covs, cond.covariances, rtol=1e-7, atol=1e-9)
        assert log_p == pytest.approx(np.log(cond.to_probability_density(y[None])[0]), rel=1e-7)
        sd = np.sqrt(np.diagonal(cond.covariances, axis1=1, axis2=2))
        want = np.einsum("k,kd->d", cond.priors, norm.cdf((y - cond.means) / sd))
        np.testing.assert_allclose(u, want, rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(best, cond.means[np.argmax(cond.priors)], rtol=1e-7)
    if strength == 0.0:
        plain = model.predict(X, IN, OUT)
        np.testing.assert_array_equal(model.predict(X, IN, OUT, slope_prior=prior), plain)


def test_a_slope_prior_of_the_wrong_shape_is_refused(model):
    from flowahead.errors import DataError, InvalidParameterError
    from flowahead.mixture import SlopePrior

    with pytest.raises(DataError, match=r"shape \(outputs, inputs\) = \(2, 3\)"):
        model.predict(_queries(2), IN, OUT, slope_prior=SlopePrior(np.zeros((3, 2)), 1.0))
    with pytest.raises(InvalidParameterError, match="strength"):
        SlopePrior(np.zeros((2, 3)), -1.0)
    with pytest.raises(DataError, match=r"intercept must be finite with shape \(2,\)"):
        SlopePrior(np.zeros((2, 3)), 1.0, np.zeros(3))
