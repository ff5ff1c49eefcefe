"""Sampling a dense flow field onto the learner's coarse grid (default 5 columns x 4 rows).

The grid itself is :class:`flowahead.grid.Grid`; this module only samples onto it.
"""

from __future__ import annotations

import numpy as np

from flowahead.errors import DataError, InvalidParameterError
from flowahead.grid import DEFAULT_GRID, Grid

REDUCERS = ("median", "mean", "point")


def cell_bounds(size: int, n: int) -> np.ndarray:
    """Integer edges of ``n`` near-equal cells over ``size`` pixels (n + 1 values)."""
    return np.round(np.linspace(0, size, n + 1)).astype(int)


def _check(flow: np.ndarray, grid: Grid, reducer: str, min_valid: float) -> None:
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise DataError(f"sample_grid: flow must have shape (H, W, 2), got {flow.shape}")
    rows, cols = grid
    if rows > flow.shape[0] or cols > flow.shape[1]:
        raise DataError(
            f"sample_grid: grid {rows} rows x {cols} cols does not fit a "
            f"{flow.shape[1]}x{flow.shape[0]} flow field"
        )
    if reducer not in REDUCERS:
        raise InvalidParameterError(
            f"unknown reducer {reducer!r}; choose one of {', '.join(REDUCERS)}"
        )
    if not 0.0 <= min_valid <= 1.0:
        raise InvalidParameterError(f"min_valid must lie in [0, 1], got {min_valid}")


def _bilinear(flow: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Bilinear samples at (y, x); NaN wherever one of the four neighbours is NaN."""
    h, w = flow.shape[:2]
    y0 = np.clip(np.floor(y).astype(int), 0, h - 2) if h > 1 else np.zeros_like(y, dtype=int)
    x0 = np.clip(np.floor(x).astype(int), 0, w - 2) if w > 1 else np.zeros_like(x, dtype=int)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    fy, fx = (y - y0)[..., None], (x - x0)[..., None]
    top = flow[y0, x0] * (1 - fx) + flow[y0, x1] * fx
    bottom = flow[y1, x0] * (1 - fx) + flow[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def sample_grid(
    flow: np.ndarray,
    grid: Grid | tuple[int, int] | int = DEFAULT_GRID,
    cols: int | None = None,
    *,
    reducer: str = "median",
    min_valid: float = 0.25,
) -> np.ndarray:
    """Reduce a dense flow field to a ``rows`` x ``cols`` grid of flow vectors.

    The image is split into ``rows`` x ``cols`` near-equal cells. ``"median"`` (robust to
    outliers) and ``"mean"`` reduce each cell's valid pixels, component by component;
    ``"point"`` takes the bilinear value at each cell centre.

    Parameters
    ----------
    flow : ndarray
        (H, W, 2) flow in pixels; NaN marks unknown pixels.
    grid : Grid or (rows, cols)
        Grid size (default :data:`~flowahead.grid.DEFAULT_GRID`, 4 rows x 5 columns, the
        paper's grid). ``sample_grid(flow, rows, cols)`` is accepted too.
    reducer : {"median", "mean", "point"}
        How a cell's pixels become one vector.
    min_valid : float
        Cells with fewer than this share of valid pixels are NaN (ignored by ``"point"``).

    Returns
    -------
    ndarray
        (rows, cols, 2) float32.
    """
    grid = Grid.of(grid if cols is None else (grid, cols))
    rows, cols = grid
    flow = np.asarray(flow, dtype=np.float32)
    _check(flow, grid, reducer, min_valid)
    h, w = flow.shape[:2]
    if reducer == "point":
        xs, ys = grid.cell_centres(w, h)
        yy, xx = np.meshgrid(ys, xs, indexing="ij")
        return _bilinear(flow, yy, xx).astype(np.float32)
    # A pixel is valid only with both components known (np.all over a last axis of 2 is
    # slow: combine the two planes instead).
    valid = np.isfinite(flow[..., 0]) & np.isfinite(flow[..., 1])
    if h % rows == 0 and w % cols == 0:
        return _equal_cells(flow, valid, grid, reducer, min_valid)
    ys, xs = cell_bounds(h, rows), cell_bounds(w, cols)
    planes = np.where(valid, np.moveaxis(flow, -1, 0), np.float32(np.nan))  # (2, H, W)
    out = np.full((rows, cols, 2), np.nan, dtype=np.float32)
    for i in range(rows):
        for j in range(cols):
            n_valid = int(np.count_nonzero(valid[ys[i] : ys[i + 1], xs[j] : xs[j + 1]]))
            size = (ys[i + 1] - ys[i]) * (xs[j + 1] - xs[j])
            if n_valid == 0 or n_valid < min_valid * size:
                continue
            cell = planes[:, ys[i] : ys[i + 1], xs[j] : xs[j + 1]].reshape(2, -1)
            out[i, j] = _reduce(cell, np.array(n_valid), reducer)
    return out


def _reduce(cells: np.ndarray, n_valid: np.ndarray, reducer: str) -> np.ndarray:
    """Median or mean of the valid values of ``cells`` (..., 2, n), NaN-padded, whose
    valid counts are ``n_valid`` (...,); shape (..., 2)."""
    if reducer == "mean":
        return np.nansum(cells, axis=-1, dtype=np.float64) / n_valid[..., None]
    # NumPy orders NaN after every number, so the median of a cell's n valid values sits at
    # positions (n - 1) // 2 and n // 2 of its ordered row. A partial sort (introselect) at
    # n // 2 puts that value in place and the smaller ones before it, whose largest is the
    # value at (n - 1) // 2 when n is even; all the cells with the same n at once (most
    # often every cell is fully valid: one call; a fully known 320 x 240 field on the 5 x 4
    # grid in 1.8 ms instead of 4.8 with a full sort, benchmarks/bench_flow.py).
    rows = cells.reshape(-1, cells.shape[-1])
    counts = np.broadcast_to(np.asarray(n_valid)[..., None], cells.shape[:-1]).reshape(-1)
    out = np.empty(rows.shape[0], dtype=cells.dtype)
    for n in np.unique(counts):
        same = counts == n
        hi = n // 2
        part = np.partition(rows[same], hi, axis=-1)
        lo = part[:, hi] if n % 2 else part[:, :hi].max(axis=-1)
        out[same] = 0.5 * (lo + part[:, hi])
    return out.reshape(cells.shape[:-1])


def _equal_cells(
    flow: np.ndarray, valid: np.ndarray, grid: Grid, reducer: str, min_valid: float
) -> np.ndarray:
    """sample_grid where every cell has the same size: all cells reduced at once."""
    rows, cols = grid
    h, w = valid.shape
    ch, cw = h // rows, w // cols
    planes = flow if valid.all() else np.where(valid[..., None], flow, np.float32(np.nan))
    # (rows, ch, cols, cw, 2) -> (rows, cols, 2, ch * cw): one row of values per cell.
    cells = planes.reshape(rows, ch, cols, cw, 2).transpose(0, 2, 4, 1, 3)
    cells = cells.reshape(rows, cols, 2, ch * cw)
    n_valid = valid.reshape(rows, ch, cols, cw).sum(axis=(1, 3))
    enough = (n_valid > 0) & (n_valid >= min_valid * ch * cw)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = _reduce(cells, np.maximum(n_valid, 1), reducer).astype(np.float32)
    out[~enough] = np.nan
    return out
