"""Prediction metrics against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.errors import DataError
from flowahead.evaluation.prediction_metrics import (
    aae,
    aepe,
    log_likelihood_ratio,
    median_log_likelihood_ratio,
    n_valid,
    relative_reduction,
)
from flowahead.vision import metrics as flow_metrics


def test_aepe_closed_form_and_nan_cells_skipped():
    pred = np.array([[[3.0, 4.0], [0.0, 0.0], [np.nan, 1.0]]])
    true = np.zeros((1, 3, 2))
    assert aepe(pred, true) == pytest.approx(2.5)  # (5 + 0) / 2
    assert n_valid(pred, true) == 2


def test_aae_closed_form():
    # (1, 0, 1) vs (0, 0, 1): 45 degrees; identical vectors: 0
    assert aae(np.array([[1.0, 0.0]]), np.array([[0.0, 0.0]])) == pytest.approx(45.0)
    assert aae(np.array([[2.0, -1.0]]), np.array([[2.0, -1.0]])) == pytest.approx(0.0, abs=1e-6)


def test_reduction_and_ratio():
    assert relative_reduction(1.0, 4.0) == pytest.approx(0.75)
    assert np.isnan(relative_reduction(1.0, 0.0))
    assert log_likelihood_ratio(np.array([1.0, 2.0, np.nan]), np.array([0.0, 0.0, 0.0])) == 1.5
    with pytest.raises(ValueError, match="shape"):
        log_likelihood_ratio(np.zeros(2), np.zeros(3))
    # one overconfident miss drags the mean below zero; the median keeps the typical frame
    model, naive = np.array([3.0, 2.0, 4.0, -100.0, np.inf]), np.zeros(5)
    assert log_likelihood_ratio(model, naive) == pytest.approx(-22.75)
    assert median_log_likelihood_ratio(model, naive) == pytest.approx(2.5)
    assert np.isnan(median_log_likelihood_ratio(np.array([np.nan]), np.zeros(1)))


def test_shape_mismatch_is_refused():
    with pytest.raises(DataError, match="equal shapes"):
        aepe(np.zeros((2, 2)), np.zeros((3, 2)))


def test_one_implementation_two_rules_for_unknown_values():
    # Cells: (3, 4) vs 0 -> 5; (0, 0) vs 0 -> 0; NaN -> left out; (1e10, 0) vs 0 -> 1e10,
    # unless 1e10 is read as Middlebury's unknown marker (the flow-estimation rule).
    pred = np.array([[3.0, 4.0], [0.0, 0.0], [np.nan, 1.0], [1e10, 0.0]])
    true = np.zeros((4, 2))
    assert aepe(pred, true) == pytest.approx((5.0 + 0.0 + 1e10) / 3)
    assert n_valid(pred, true) == 3
    assert flow_metrics.aepe(pred, true) == pytest.approx(2.5)
    assert flow_metrics.n_known(pred, true) == 2
    # AAE: 45 degrees for (1, 0) vs (0, 0); atan(1e10) - 0 -> 90 degrees for the big cell.
    pred = np.array([[1.0, 0.0], [0.0, 0.0], [1e10, 0.0]])
    true = np.zeros((3, 2))
    assert aae(pred, true) == pytest.approx((45.0 + 0.0 + 90.0) / 3)
    assert flow_metrics.aae(pred, true) == pytest.approx(45.0 / 2)
    # inf is unknown under both rules
    inf = np.array([[np.inf, 0.0], [3.0, 4.0]])
    assert aepe(inf, np.zeros((2, 2))) == flow_metrics.aepe(inf, np.zeros((2, 2))) == 5.0
