"""Screening skips components only where it provably changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.mixture import IncrementalGMM, SlopePrior, igmm, screening


def _robot_like(n, seed):
    """One-hot actions (8) plus 4 continuous dims whose clusters depend on the action."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(8, 5, 4)) * 3
    action = rng.integers(8, size=n)
    cluster = rng.integers(5, size=n)
    onehot = np.eye(8)[action]
    return np.hstack([onehot, centres[action, cluster] + rng.normal(size=(n, 4)) * 0.7])


@pytest.mark.parametrize("covariance", ["full", "block"])
def test_screened_learning_equals_exhaustive_learning(monkeypatch, covariance):
    Z = _robot_like(3000, seed=60)
    options = {
        "initial_std": [0.3] * 8 + [1.0] * 4,
        "covariance": covariance,
        "blocks": 8 if covariance == "block" else None,
    }
    evaluated = []
    real = igmm.screened_pass

    def recording(store, *args):
        found = real(store, *args)
        evaluated.append((store.k, store.k if found.rows is None else found.rows.size))
        return found

    monkeypatch.setattr(igmm, "screened_pass", recording)
    monkeypatch.setattr(screening, "MIN_WORK", 0)  # screen even this small model
    screened = IncrementalGMM(12, **options)
    exhaustive = IncrementalGMM(12, screen=False, **options)
    for z in Z:
        screened.learn_one(z)
        exhaustive.learn_one(z)
        assert screened.n_components == exhaustive.n_components
        np.testing.assert_allclose(
            screened.last_posterior_, exhaustive.last_posterior_, rtol=0, atol=1e-12
        )
    assert screened.n_components >= 30
    np.testing.assert_allclose(screened.weights_, exhaustive.weights_, rtol=1e-12)
    np.testing.assert_allclose(screened.means_, exhaustive.means_, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(screened.covariances_, exhaustive.covariances_, atol=1e-12)
    late = np.array(evaluated[-500:])
    assert late[:, 1].mean() < 0.3 * late[:, 0].mean()  # most components were skipped


def test_screening_never_hides_a_component_that_explains_the_sample(monkeypatch):
    """A sample far from the probe component but within reach of another is not novel."""
    monkeypatch.setattr(screening, "MIN_WORK", 0)
    rng = np.random.default_rng(61)
    means = rng.normal(size=(40, 3)) * 50
    covs = np.broadcast_to(np.eye(3), (40, 3, 3)).copy()
    covs[7] *= 400.0  # broad: explains far samples, though its mean is not the nearest
    model = IncrementalGMM.from_components(np.full(40, 5.0), means, covs, initial_std=1.0)
    exhaustive = IncrementalGMM.from_components(
        np.full(40, 5.0), means, covs, initial_std=1.0, screen=False
    )
    for z in means[7] + rng.normal(size=(200, 3)) * 25:
        model.learn_one(z)
        exhaustive.learn_one(z)
        assert model.n_components == exhaustive.n_components
    np.testing.assert_allclose(model.covariances_, exhaustive.covariances_, atol=1e-12)


def test_screened_single_row_queries_equal_exhaustive_ones(monkeypatch):
    monkeypatch.setattr(screening, "MIN_WORK", 0)
    Z = _robot_like(3000, seed=62)
    std = [0.3] * 8 + [1.0] * 4
    model = IncrementalGMM(12, initial_std=std).partial_fit(Z)
    exhaustive = IncrementalGMM.from_components(
        model.sp_, model.means_, model.covariances_, initial_std=std, screen=False
    )
    assert model.n_components >= 20
    inputs, outputs = np.arange(10), np.arange(10, 12)
    kept = []
    real = model._conditioners._screen

    def recording(*args):
        chosen = real(*args)
        kept.append(chosen.size)
        return chosen

    monkeypatch.setattr(model._conditioners, "_screen", recording)
    for z in _robot_like(50, seed=63):
        x = z[:10]
        for mode in ("mean", "map"):
            np.testing.assert_allclose(
                model.predict(x, inputs, outputs, mode=mode),
                exhaustive.predict(x, inputs, outputs, mode=mode),
                rtol=1e-12,
                atol=1e-12,
            )
        np.testing.assert_allclose(
            model.predict_proba(x[None], inputs),
            exhaustive.predict_proba(x[None], inputs),
            rtol=0,
            atol=1e-15,
        )
    assert np.mean(kept) < 0.3 * model.n_components


def _joint(rng, k, dx, dy):
    """k random full covariances over dx + dy dimensions (inputs and outputs correlated)."""
    root = rng.normal(size=(k, dx + dy, dx + dy)) * 0.4
    return root @ np.swapaxes(root, 1, 2) + 0.3 * np.eye(dx + dy)


@pytest.mark.parametrize("uncertainty", [False, True])
def test_screened_single_row_densities_equal_exhaustive_ones(monkeypatch, uncertainty):
    """log p(y | x) and the marginal CDFs of one row, screened, equal the exhaustive ones
    at several (spread, dof) pairs, with a slope prior, also for an outcome that only a
    skipped component explains (its h_j(x) is e^-70 of the best, its prediction is y)."""
    monkeypatch.setattr(screening, "MIN_WORK", 0)
    rng = np.random.default_rng(65)
    k, dx, dy = 40, 4, 2
    means = rng.normal(size=(k, dx + dy)) * 40
    covs = _joint(rng, k, dx, dy)
    x = means[0, :dx] + 0.1
    means[1, :dx] = x + [12.0, 0, 0, 0]  # coordinate bound alone: e^-72 of component 0
    covs[1] = np.diag([1.0] * dx + [1e-4] * dy)  # a sharp output where y is
    y = means[0, dx:] + 10.0 * np.sqrt(np.diag(covs[0])[dx:])
    means[1, dx:] = y
    # component 2: its coordinate bound (e^-50) is loose, its exact h (e^-200) is not, and
    # its sharp output sits where the rows near component 0 put y: a suspect that the
    # exact h clears
    means[2, :dx] = x + 10.0
    covs[2] = np.diag([1.0] * dx + [1e-4] * dy)
    means[2, dx:] = means[0, dx:]
    args = (np.full(k, 5.0), means, covs)
    model = IncrementalGMM.from_components(*args, initial_std=1.0)
    exhaustive = IncrementalGMM.from_components(*args, initial_std=1.0, screen=False)
    inputs, outputs = np.arange(dx), np.arange(dx, dx + dy)
    kept, skipped, _ = model._conditioners._screened(
        x[None], inputs, np.arange(k), model._conditioners.marginal(inputs), dy
    )
    assert {1, 2} <= set(skipped) and kept.size < 5  # the premise: 1 and 2 are screened out
    options = {
        "spread": [0.5, 1.0, 2.0],
        "dof": [np.inf, 5.0, 3.0],
        "parameter_uncertainty": uncertainty,
        # no slope on the input where x is far from component 1: its prediction stays y
        "slope_prior": SlopePrior(np.c_[np.zeros(dy), rng.normal(size=(dy, dx - 1))], 10.0),
    }
    near = [(x + rng.normal(size=dx), means[0, dx:] + rng.normal(size=dy)) for _ in range(20)]
    rows = [(x, y), *near]
    for xq, yq in rows:
        for query in ("log_predictive", "marginal_cdf"):
            got = getattr(model, query)(xq[None], yq[None], inputs, outputs, **options)
            want = getattr(exhaustive, query)(xq[None], yq[None], inputs, outputs, **options)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # and under the Gaussian pair component 1 is what explains y: without it the density
    # is far lower (Student t tails of component 0 reach y)
    rest = np.setdiff1d(np.arange(k), [1])
    without = IncrementalGMM.from_components(
        args[0][rest], means[rest], covs[rest], initial_std=1.0, screen=False
    )
    ll = exhaustive.log_predictive(x[None], y[None], inputs, outputs, **options)[:, 0]
    assert ll[0] > without.log_predictive(x[None], y[None], inputs, outputs, **options)[0, 0] + 100


@pytest.mark.parametrize("covariance", ["full", "block"])
def test_screened_rows_get_the_distances_of_the_batched_pass(monkeypatch, covariance):
    """The compiled in-place reads give the evaluated components' batched-pass values,
    also for blocks that are not contiguous."""
    monkeypatch.setattr(screening, "MIN_WORK", 0)
    monkeypatch.setattr(screening, "IN_PLACE_FRACTION", 1.0)  # never fall back to all
    rng = np.random.default_rng(64)
    k, dim = 30, 9
    root = rng.normal(size=(k, dim, dim))
    covs = root @ np.swapaxes(root, 1, 2) + np.eye(dim)
    model = IncrementalGMM.from_components(
        np.full(k, 3.0),
        rng.normal(size=(k, dim)) * 3,
        covs,
        initial_std=1.0,
        covariance=covariance,
        blocks=[[0, 2, 4, 6, 8], [1, 3, 5, 7]] if covariance == "block" else None,
    )
    store = model._store
    log_sp, logdet = np.log(store.sp[:k]), store.total_logdet()
    for z in rng.normal(size=(20, dim)) * 3:
        every = screening.exact_pass(store, z)
        some = screening.screened_pass(store, z, logdet, 1e-4, None, log_sp)
        rows = some.rows
        assert rows is not None and 0 < rows.size
        np.testing.assert_allclose(some.d2[rows], every.d2[rows], rtol=1e-12)
        assert np.all(np.isinf(np.delete(some.d2, rows)))
        np.testing.assert_allclose(some.prec_err, every.prec_err[rows], rtol=1e-11, atol=1e-11)
        np.testing.assert_array_equal(some.err, every.err[rows])
        np.testing.assert_array_equal(every.err, z - store.mean[:k])
        for b, index in enumerate(store.blocks):  # against numpy, block by block
            e_b = every.err[:, index]
            u_b = np.einsum("kij,kj->ki", store.prec[b][:k], e_b)
            np.testing.assert_allclose(every.prec_err[:, index], u_b, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(every.d2_blocks[:, b], np.sum(e_b * u_b, axis=1), rtol=1e-12)
        np.testing.assert_allclose(some.d2_blocks, every.d2_blocks[rows], rtol=1e-12)


@pytest.mark.parametrize("covariance", ["full", "block"])
def test_screened_pass_keeps_every_component_above_the_negligible_bound(monkeypatch, covariance):
    """Against the exhaustive pass: nothing whose posterior exceeds e^-40 / K is skipped."""
    monkeypatch.setattr(screening, "MIN_WORK", 0)
    Z = _robot_like(1500, seed=65)
    options = {
        "initial_std": [0.3] * 8 + [1.0] * 4,
        "covariance": covariance,
        "blocks": 8 if covariance == "block" else None,
    }
    model = IncrementalGMM(12, **options).partial_fit(Z)
    store, k = model._store, model.n_components
    assert k >= 30
    log_sp, logdet = np.log(store.sp[:k]), store.total_logdet()
    skipped = 0
    for z in _robot_like(200, seed=66):
        exact = screening.exact_pass(store, z).d2
        found = screening.screened_pass(store, z, logdet, 0.5, None, log_sp)
        term = log_sp - 0.5 * (logdet + exact)
        share = np.exp(term - term.max())
        share /= share.sum()
        evaluated = np.isfinite(found.d2)
        assert np.all(share[~evaluated] < np.exp(-screening.NEGLIGIBLE_LOG) / k)
        np.testing.assert_allclose(found.d2[evaluated], exact[evaluated], rtol=1e-12)
        skipped += int((~evaluated).sum())
    assert skipped > 0.5 * 200 * k  # and the screen does skip most of them


def test_compiled_and_batched_exhaustive_passes_agree(monkeypatch):
    """Small models take the compiled loop, large ones numpy's batched products."""
    rng = np.random.default_rng(67)
    k, dim = 25, 9
    root = rng.normal(size=(k, dim, dim))
    model = IncrementalGMM.from_components(
        np.full(k, 2.0),
        rng.normal(size=(k, dim)),
        root @ np.swapaxes(root, 1, 2) + np.eye(dim),
        initial_std=1.0,
        covariance="block",
        blocks=[[0, 3, 4, 8], [1, 2, 5, 6, 7]],
    )
    z = rng.normal(size=dim)
    compiled = screening.exact_pass(model._store, z)
    monkeypatch.setattr(screening, "COMPILED_EXHAUSTIVE_MAX", 0)
    batched = screening.exact_pass(model._store, z)
    for field in ("err", "prec_err", "d2_blocks", "d2"):
        np.testing.assert_allclose(
            getattr(compiled, field), getattr(batched, field), rtol=1e-12, atol=1e-12
        )


def test_screening_pauses_while_it_keeps_falling_back_to_the_full_pass(monkeypatch, tmp_path):
    """Samples novel but close: no coordinate bound rules out that a skipped component
    explains them, so screening ends in the full pass; the model then screens only every
    few steps, with the same results."""
    monkeypatch.setattr(screening, "MIN_WORK", 0)
    calls = []
    real = igmm.screened_pass
    monkeypatch.setattr(igmm, "screened_pass", lambda *a: calls.append(1) or real(*a))
    Z = np.random.default_rng(68).normal(size=(400, 12)) * 0.5
    model = IncrementalGMM(12, initial_std=0.3).partial_fit(Z)
    exhaustive = IncrementalGMM(12, initial_std=0.3, screen=False).partial_fit(Z)
    assert model.n_components == exhaustive.n_components > 100
    assert len(calls) < 0.3 * len(Z)
    np.testing.assert_allclose(model.means_, exhaustive.means_, rtol=1e-12, atol=1e-12)
    assert model._screen_waste > 0.5
    model.save(tmp_path / "m.npz")
    assert IncrementalGMM.load(tmp_path / "m.npz")._screen_waste == model._screen_waste
