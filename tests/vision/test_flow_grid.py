"""Grid sampling against direct per-cell computations."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flowahead.errors import DataError, InvalidParameterError
from flowahead.grid import Grid
from flowahead.vision import sample_grid


def _cells(h, w, rows, cols):
    ys = [round(i * h / rows) for i in range(rows + 1)]
    xs = [round(j * w / cols) for j in range(cols + 1)]
    return ys, xs


def test_piecewise_constant_field_returns_each_cell_value():
    rows, cols = 4, 5
    values = np.arange(rows * cols * 2, dtype=np.float32).reshape(rows, cols, 2)
    flow = np.repeat(np.repeat(values, 12, axis=0), 16, axis=1)  # 48 x 80 field
    for reducer in ("median", "mean", "point"):
        np.testing.assert_array_equal(sample_grid(flow, rows, cols, reducer=reducer), values)


@given(
    h=st.integers(8, 60),
    w=st.integers(8, 60),
    rows=st.integers(1, 6),
    cols=st.integers(1, 7),
    seed=st.integers(0, 1000),
)
def test_median_and_mean_equal_direct_computation(h, w, rows, cols, seed):
    rng = np.random.default_rng(seed)
    flow = rng.normal(size=(h, w, 2)).astype(np.float32)
    flow[rng.random((h, w)) < 0.3] = np.nan
    med = sample_grid(flow, rows, cols, reducer="median", min_valid=0.0)
    mean = sample_grid(flow, rows, cols, reducer="mean", min_valid=0.0)
    ys, xs = _cells(h, w, rows, cols)
    for i in range(rows):
        for j in range(cols):
            block = flow[ys[i] : ys[i + 1], xs[j] : xs[j + 1]]
            with warnings.catch_warnings():  # all-NaN cells warn and give NaN, as expected
                warnings.simplefilter("ignore", RuntimeWarning)
                ref_med = np.nanmedian(block.reshape(-1, 2), axis=0)
                ref_mean = np.nanmean(block.reshape(-1, 2), axis=0)
            np.testing.assert_allclose(med[i, j], ref_med, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(mean[i, j], ref_mean, rtol=1e-5, atol=1e-6)


def test_median_resists_outliers_and_min_valid_blanks_sparse_cells():
    flow = np.ones((40, 50, 2), np.float32)
    flow[:10, :10] = 500.0  # the whole first 10 x 10 cell
    flow[10:13, 10:20] = 500.0  # 30% outliers in cell (1, 1)
    flow[30:, 40:] = np.nan
    flow[30:32, 40:] = 2.0  # 20% valid in the last cell
    out = sample_grid(flow, 4, 5)
    assert out[0, 0, 0] == 500.0  # 100% outliers in that cell
    np.testing.assert_array_equal(out[1:3], 1.0)
    assert np.isnan(out[3, 4]).all()
    assert (sample_grid(flow, 4, 5, min_valid=0.2)[3, 4] == 2.0).all()


def test_point_reducer_samples_a_linear_field_exactly_at_cell_centres():
    h, w, rows, cols = 48, 64, 4, 5
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    flow = np.stack((0.5 * x + 1, -0.25 * y + 3), axis=-1)
    out = sample_grid(flow, rows, cols, reducer="point")
    cx = (np.arange(cols) + 0.5) * w / cols - 0.5
    cy = (np.arange(rows) + 0.5) * h / rows - 0.5
    np.testing.assert_allclose(out[..., 0], np.broadcast_to(0.5 * cx + 1, (rows, cols)), atol=1e-5)
    np.testing.assert_allclose(out[..., 1], np.broadcast_to(-0.25 * cy[:, None] + 3, (rows, cols)))


def test_bad_arguments_raise_value_errors():
    flow = np.zeros((20, 20, 2))
    with pytest.raises(ValueError, match="unknown reducer 'max'"):
        sample_grid(flow, reducer="max")
    with pytest.raises(ValueError, match=r"\(H, W, 2\)"):
        sample_grid(np.zeros((20, 20)))
    with pytest.raises(ValueError, match="does not fit"):
        sample_grid(flow, 30, 2)
    with pytest.raises(ValueError, match="min_valid"):
        sample_grid(flow, min_valid=2)


def test_grid_parse_is_cols_by_rows():
    assert Grid.parse("5x4") == (4, 5)
    assert Grid.parse("8X2") == (2, 8)
    for bad in ("5", "0x4", "ax4", "5x4x2"):
        with pytest.raises(InvalidParameterError, match="COLSxROWS"):
            Grid.parse(bad)


def test_sample_grid_takes_a_grid_or_rows_and_cols():
    flow = np.dstack([np.arange(48.0).reshape(6, 8), np.zeros((6, 8))])
    by_grid = sample_grid(flow, Grid(2, 4))
    assert by_grid.shape == (2, 4, 2)
    np.testing.assert_array_equal(by_grid, sample_grid(flow, 2, 4))
    np.testing.assert_array_equal(by_grid, sample_grid(flow, (2, 4)))
    with pytest.raises(InvalidParameterError, match="positive"):
        sample_grid(flow, 0, 4)
    with pytest.raises(DataError, match="does not fit"):
        sample_grid(flow, Grid(7, 4))


@given(
    rows=st.integers(1, 5),
    cols=st.integers(1, 6),
    ch=st.integers(1, 12),
    cw=st.integers(1, 12),
    nan_share=st.sampled_from([0.0, 0.3, 0.9]),
    min_valid=st.sampled_from([0.0, 0.25, 0.5]),
    inf_share=st.sampled_from([0.0, 0.05]),
    seed=st.integers(0, 1000),
)
def test_equal_cells_reduce_at_once_like_nanmedian_and_nanmean(
    rows, cols, ch, cw, nan_share, min_valid, inf_share, seed
):
    # Image sizes divisible by the grid take the all-cells-at-once path.
    rng = np.random.default_rng(seed)
    flow = rng.normal(size=(rows * ch, cols * cw, 2)).astype(np.float32)
    flow[rng.random(flow.shape[:2]) < nan_share] = np.nan
    flow[rng.random(flow.shape[:2]) < inf_share, 1] = np.inf  # one component unknown
    for reducer, ref in (("median", np.nanmedian), ("mean", np.nanmean)):
        out = sample_grid(flow, rows, cols, reducer=reducer, min_valid=min_valid)
        for i in range(rows):
            for j in range(cols):
                block = flow[i * ch : (i + 1) * ch, j * cw : (j + 1) * cw].reshape(-1, 2)
                block = block[np.isfinite(block).all(axis=1)]
                if block.shape[0] == 0 or block.shape[0] < min_valid * ch * cw:
                    assert np.isnan(out[i, j]).all()
                else:
                    np.testing.assert_allclose(out[i, j], ref(block, axis=0), rtol=1e-5, atol=1e-6)
