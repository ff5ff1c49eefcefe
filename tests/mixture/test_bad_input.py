"""Bad input: one ValueError naming the problem, and the model unchanged (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flowahead.errors import DataError, InvalidParameterError
from flowahead.mixture import IncrementalGMM

DIM = 4


def _trained() -> IncrementalGMM:
    rng = np.random.default_rng(20)
    return IncrementalGMM(DIM, initial_std=1.0).partial_fit(rng.normal(size=(60, DIM)))


def _state(model: IncrementalGMM):
    return (
        model.n_components,
        model.n_samples_seen_,
        model.means_,
        model.covariances_,
        model.precisions_,
        model.sp_,
        model.ages_,
        model.component_ids_,
    )


def _assert_same(before, after):
    assert before[:2] == after[:2]
    for a, b in zip(before[2:], after[2:], strict=True):
        np.testing.assert_array_equal(a, b)


finite = st.floats(-1e6, 1e6, allow_nan=False)
bad_value = st.sampled_from([np.nan, np.inf, -np.inf])


@given(length=st.integers(0, 9).filter(lambda n: n != DIM))
def test_wrong_length_sample_is_refused(length):
    model = _trained()
    before = _state(model)
    with pytest.raises(ValueError, match="length 4"):
        model.learn_one(np.zeros(length))
    _assert_same(before, _state(model))


@given(
    values=st.lists(finite, min_size=DIM, max_size=DIM),
    where=st.integers(0, DIM - 1),
    bad=bad_value,
)
def test_non_finite_sample_is_refused(values, where, bad):
    model = _trained()
    before = _state(model)
    values[where] = bad
    with pytest.raises(ValueError, match="NaN or infinite"):
        model.learn_one(values)
    _assert_same(before, _state(model))


@given(n=st.integers(1, 20), row=st.integers(0, 19), bad=bad_value)
def test_partial_fit_checks_every_row_before_learning(n, row, bad):
    model = _trained()
    before = _state(model)
    Z = np.random.default_rng(n).normal(size=(n, DIM))
    Z[row % n, row % DIM] = bad
    with pytest.raises(ValueError, match="NaN or infinite"):
        model.partial_fit(Z)
    _assert_same(before, _state(model))


@given(
    std=st.one_of(
        st.floats(max_value=0.0),
        bad_value,
        st.lists(st.floats(0.1, 3), min_size=DIM + 1, max_size=DIM + 3),
    )
)
def test_bad_initial_std_is_refused(std):
    with pytest.raises(ValueError, match="initial_std"):
        IncrementalGMM(DIM, initial_std=std)


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"novelty": "distance"}, "novelty"),
        ({"covariance": "diagonal"}, "covariance"),
        ({"novelty_level": 0.0}, "novelty_level"),
        ({"novelty_level": 1.5}, "novelty_level"),
        ({"skip_posterior": -1}, "skip_posterior"),
        ({"v_min": 10}, "v_min and sp_min"),
        ({"max_components": 0}, "max_components"),
        ({"dtype": np.int32}, "dtype"),
        ({"covariance": "block"}, "blocks"),
        ({"covariance": "block", "blocks": 9}, "split point"),
        ({"covariance": "block", "blocks": [[0, 1], [1, 2, 3]]}, "exactly once"),
        ({"blocks": 2}, "blocks"),
    ],
)
def test_bad_options_are_refused_with_their_name(options, named):
    with pytest.raises(ValueError, match=named):
        IncrementalGMM(DIM, initial_std=1.0, **options)


@pytest.mark.parametrize(
    ("call", "named"),
    [
        (lambda m: m.predict(np.zeros(2), [0, 1], [1, 2]), "share"),
        (lambda m: m.predict(np.zeros(2), [0, 7], [2]), "outside"),
        (lambda m: m.predict(np.zeros(3), [0, 1], [2]), "2 values"),
        (lambda m: m.predict(np.zeros(2), [0, 1], [2], mode="median"), "mode"),
        (lambda m: m.predict(np.zeros(2), [0, 1], [2], mass_threshold=0), "mass_threshold"),
        (lambda m: m.predict([np.nan, 0], [0, 1], [2]), "NaN"),
        (lambda m: m.log_predictive(np.zeros((3, 2)), np.zeros((2, 1)), [0, 1], [2]), "rows"),
        (lambda m: m.score_samples(np.zeros(3)), "4 values"),
        (lambda m: m.predict_proba(np.zeros(2), [0, 0]), "repeats"),
    ],
)
def test_bad_queries_are_refused(call, named):
    model = _trained()
    before = _state(model)
    with pytest.raises(ValueError, match=named):
        call(model)
    _assert_same(before, _state(model))


def test_queries_on_an_empty_model_are_refused():
    with pytest.raises(ValueError, match="no components"):
        IncrementalGMM(2, initial_std=1.0).predict([0.0], [0], [1])


@pytest.mark.parametrize(
    ("sp", "means", "covs", "named"),
    [
        ([1.0, -1.0], np.zeros((2, 2)), np.stack([np.eye(2)] * 2), "sp"),
        ([1.0, 1.0], np.zeros((2, 2)), np.stack([np.eye(3)] * 2), "covariances"),
        ([1.0, 1.0], np.zeros((2, 2)), np.stack([np.eye(2), -np.eye(2)]), "positive definite"),
        ([1.0, 1.0], np.zeros((2, 2)), np.stack([np.eye(2), [[1, 0.5], [0, 1]]]), "symmetric"),
        ([1.0, 1.0], np.full((2, 2), np.nan), np.stack([np.eye(2)] * 2), "means"),
        ([1.0], np.zeros(2), np.eye(2)[None], "means"),
    ],
)
def test_from_components_refuses_bad_components(sp, means, covs, named):
    with pytest.raises(ValueError, match=named):
        IncrementalGMM.from_components(sp, means, covs, initial_std=1.0)


@pytest.mark.parametrize(
    "options",
    [{"novelty": "distance"}, {"v_min": 10}, {"screen": "yes"}, {"blocks": 2}, {"dtype": "int8"}],
)
def test_impossible_options_are_invalid_parameter_errors(options):
    with pytest.raises(InvalidParameterError):
        IncrementalGMM(DIM, initial_std=1.0, **options)


@pytest.mark.parametrize(
    "call",
    [
        lambda m: m.learn_one([np.nan, 0, 0, 0]),
        lambda m: m.learn_one(np.zeros(3)),
        lambda m: m.partial_fit(np.zeros((2, 5))),
        lambda m: m.predict([np.inf, 0], [0, 1], [2]),
        lambda m: m.log_predictive(np.zeros((3, 2)), np.zeros((2, 1)), [0, 1], [2]),
        lambda m: IncrementalGMM.from_components(
            [1.0], np.full((1, 2), np.nan), np.eye(2)[None], initial_std=1.0
        ),
    ],
)
def test_unusable_data_is_a_data_error(call):
    with pytest.raises(DataError):
        call(_trained())


def test_bad_query_indices_are_invalid_parameter_errors():
    with pytest.raises(InvalidParameterError, match="repeats"):
        _trained().predict_proba(np.zeros(2), [1, 1])
