"""ForecastCombination against a brute-force search, and FlowForecaster's combined mean on a
linear law (where ridge regression used to beat the mixture) and a nonlinear one."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.anticipation.baselines import RidgeForecaster
from flowahead.anticipation.forecast_combination import ForecastCombination
from flowahead.anticipation.forecaster import COMBINATION_EVERY, FlowForecaster
from flowahead.anticipation.stream import StreamForecaster
from flowahead.errors import InvalidParameterError


def _brute_force_share(y, a, b, shares, decay=1.0):
    """The share of b with the least (decayed) summed endpoint error, by a plain loop."""
    best, best_err = None, np.inf
    for w in shares:
        total = 0.0
        for t in range(len(y)):
            c = a[t] + w * (b[t] - a[t])
            ends = (y[t] - c).reshape(-1, 2)
            total = decay * total + sum(np.hypot(e[0], e[1]) for e in ends)
        if total < best_err - 1e-12:
            best, best_err = w, total
    return best


@pytest.mark.parametrize("half_life", [1e12, 20.0])
def test_the_share_is_the_brute_force_minimum_of_the_endpoint_error(half_life):
    rng = np.random.default_rng(3)
    n = 120
    y = rng.normal(size=(n, 6))
    # a good early and poor late, b the reverse: the decayed choice leans to b
    scale_a = np.where(np.arange(n) < 60, 0.5, 2.0)[:, None]
    a = y + scale_a * rng.standard_t(3, size=(n, 6))
    b = y + 1.0 * rng.normal(size=(n, 6))
    comb = ForecastCombination(half_life=half_life, min_scored=1, group=2)
    for t in range(n):
        comb.learn_one(y[t], a[t], b[t])
    decay = 2.0 ** (-1.0 / half_life)
    want = _brute_force_share(y, a, b, np.linspace(0, 1, 21), decay)
    assert comb.weight_ == pytest.approx(want)
    assert comb.n_scored_ == n


def test_forgetting_follows_the_better_forecast():
    rng = np.random.default_rng(4)
    comb = ForecastCombination(half_life=50, min_scored=1)
    for t in range(1000):
        y = rng.normal(size=4)
        good, bad = y + 0.1 * rng.normal(size=4), y + 3.0 * rng.normal(size=4)
        comb.learn_one(y, *((good, bad) if t < 500 else (bad, good)))
        if t == 499:
            assert comb.weight_ == 0.0  # a is the good one
    assert comb.weight_ == 1.0


def test_the_share_waits_for_min_scored_and_skips_non_finite_outcomes():
    comb = ForecastCombination(min_scored=3)
    y, a, b = np.zeros(2), np.ones(2), np.zeros(2)  # b is exact
    comb.learn_one(y, a, b)
    comb.learn_one([np.nan, 0.0], a, b)
    comb.learn_one(y, a, b)
    assert comb.n_scored_ == 2 and comb.weight_ == 0.0
    comb.learn_one(y, a, b)
    assert comb.weight_ == 1.0
    np.testing.assert_array_equal(comb.combine(a, b), b)


def test_bad_arguments_are_refused():
    with pytest.raises(InvalidParameterError, match="half_life"):
        ForecastCombination(half_life=0)
    with pytest.raises(InvalidParameterError, match="multiple of 2"):
        ForecastCombination(group=2).learn_one(np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(InvalidParameterError, match="one size"):
        ForecastCombination().learn_one(np.zeros(2), np.zeros(3), np.zeros(2))


def test_due_counts_calls():
    comb = ForecastCombination(every=3)
    assert [comb.due() for _ in range(7)] == [False, False, True, False, False, True, False]


def test_state_round_trip_is_exact():
    rng = np.random.default_rng(5)
    comb = ForecastCombination(half_life=30, min_scored=5, group=2)
    for _ in range(40):
        y = rng.normal(size=4)
        comb.learn_one(y, y + rng.normal(size=4), y + 0.5 * rng.normal(size=4))
    again = ForecastCombination.from_state_arrays(comb.state_arrays())
    assert again.weight_ == comb.weight_ and again.n_scored_ == comb.n_scored_
    np.testing.assert_array_equal(again.state_arrays()["errors"], comb.state_arrays()["errors"])


# ------------------------------------------------------------------- in the forecaster
GRID = (1, 2)  # 4 flow numbers; X = flow + velocity (6), Y = change of flow (4)
SMALL = {"grid": GRID, "action_encoding": "none", "warmup": 100}


def _stream(n, law, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 6))
    return x, law(x) + 0.3 * rng.normal(size=(n, 4))


def _aepe(model, x, y):
    want = x[:, :4] + y  # delta target: the future flow
    err = (model.predict(x).reshape(len(x), -1) - want).reshape(-1, 2)
    return np.linalg.norm(err, axis=1).mean()


def test_on_a_linear_law_the_combined_mean_is_as_good_as_ridge():
    """Many small components on a noisy linear law: each local regression, fitted from its
    own share of the samples, is noisier than one regression over all of them (the cells of
    the unseen-world sweep where ridge beat the mixture far ahead). With the components'
    own regressions (slope_prior 0) the combination takes the linear regression's side and
    matches ridge; with each regression shrunk toward the global one (the default) the
    mixture matches ridge by itself, and the combination has nothing left to add."""
    coef = np.random.default_rng(0).normal(size=(6, 4))
    x, y = _stream(4000, lambda x: x @ coef * 0.5, seed=1)
    xt, yt = _stream(1500, lambda x: x @ coef * 0.5, seed=2)
    own = {"initial_std_scale": 0.3, "slope_prior": 0.0}
    alone = FlowForecaster(1, **SMALL, combine_linear=False, **own)
    combined = FlowForecaster(1, **SMALL, **own)
    shrunk = FlowForecaster(1, **SMALL, initial_std_scale=0.3)
    ridge = RidgeForecaster(1, **SMALL)
    for m in (alone, combined, shrunk, ridge):
        m.partial_fit(x, y)
    assert alone.n_components > 20
    assert combined.combination_.n_scored_ == (len(x) - 1) // COMBINATION_EVERY
    assert combined.combination_.weight_ >= 0.8
    best = _aepe(ridge, xt, yt)
    assert _aepe(combined, xt, yt) <= 1.01 * best < 0.7 * _aepe(alone, xt, yt)
    assert _aepe(shrunk, xt, yt) <= 1.01 * best


def test_on_a_nonlinear_law_the_mixture_keeps_its_say():
    """Y switches sign with the first input: a linear regression cannot follow, the mixture
    can; the share of the linear regression stays small and costs nothing."""
    x, y = _stream(4000, lambda x: np.sign(x[:, :1]) * 2.0 + 0.0 * x[:, :4], seed=3)
    xt, yt = _stream(1500, lambda x: np.sign(x[:, :1]) * 2.0 + 0.0 * x[:, :4], seed=4)
    alone = FlowForecaster(1, **SMALL, combine_linear=False).partial_fit(x, y)
    combined = FlowForecaster(1, **SMALL).partial_fit(x, y)
    assert combined.combination_.weight_ <= 0.3
    assert _aepe(combined, xt, yt) <= 1.01 * _aepe(alone, xt, yt)


def test_without_a_global_component_or_when_off_the_mean_is_the_mixtures():
    x, y = _stream(2500, lambda x: x[:, :4], seed=5)
    for options in ({"global_weight": 0.0}, {"combine_linear": False}):
        fc = FlowForecaster(1, **SMALL, **options).partial_fit(x, y)
        assert fc.combination_ is None
    assert FlowForecaster.paper(1).combine_linear is False


def test_the_combination_is_saved_and_resumes(tmp_path):
    coef = np.random.default_rng(6).normal(size=(6, 4))
    x, y = _stream(3000, lambda x: x @ coef * 0.5, seed=7)
    whole = FlowForecaster(1, **SMALL).partial_fit(x, y)
    first = FlowForecaster(1, **SMALL).partial_fit(x[:1789], y[:1789])  # mid-cadence
    first.save(tmp_path / "m.npz")
    resumed = StreamForecaster.load(tmp_path / "m.npz").partial_fit(x[1789:], y[1789:])
    assert resumed.combination_.weight_ == whole.combination_.weight_ > 0
    np.testing.assert_array_equal(resumed.predict(x[:50]), whole.predict(x[:50]))


def test_a_file_missing_part_of_the_combination_is_refused_naming_the_array(tmp_path):
    from flowahead.anticipation.stream import ModelFileError

    x, y = _stream(2000, lambda x: x[:, :4], seed=8)
    FlowForecaster(1, **SMALL).partial_fit(x, y).save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if k != "model/combination_errors"}
    with open(tmp_path / "m.npz", "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(ModelFileError, match="model/combination_errors"):
        StreamForecaster.load(tmp_path / "m.npz")
