"""Checks of options and inputs: every problem becomes one ValueError that names it.

Impossible options raise :class:`~flowahead.errors.InvalidParameterError`, unusable data
(NaN or infinite values, a wrong number of values) :class:`~flowahead.errors.DataError`;
both are ValueErrors.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flowahead.errors import DataError, InvalidParameterError

NOVELTY_RULES = ("chi2", "likelihood")
COVARIANCE_MODES = ("full", "block")
SUPPORTED_DTYPES = (np.dtype(np.float64), np.dtype(np.float32))

BlockSelector = slice | np.ndarray


def check_dim(dim: Any) -> int:
    """Return ``dim`` as a positive int, or raise InvalidParameterError."""
    if isinstance(dim, bool) or not isinstance(dim, int | np.integer) or dim < 1:
        raise InvalidParameterError(f"dim must be a positive integer, got {dim!r}")
    return int(dim)


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise InvalidParameterError naming it."""
    if value not in choices:
        raise InvalidParameterError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")
    return str(value)


def check_dtype(dtype: Any) -> np.dtype:
    """Return the numpy dtype for ``dtype`` (float64 or float32 only)."""
    try:
        resolved = np.dtype(dtype)
    except TypeError:
        raise InvalidParameterError(f"dtype must be float64 or float32, got {dtype!r}") from None
    if resolved not in SUPPORTED_DTYPES:
        raise InvalidParameterError(f"dtype must be float64 or float32, got {resolved}")
    return resolved


def check_initial_std(initial_std: Any, dim: int) -> np.ndarray:
    """Return ``initial_std`` as a length-``dim`` float64 vector of positive finite numbers."""
    try:
        std = np.asarray(initial_std, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"initial_std must be a number or {dim} numbers") from None
    if std.ndim == 0:
        std = np.full(dim, float(std))
    if std.shape != (dim,):
        raise InvalidParameterError(
            f"initial_std must be a scalar or have length {dim}, got shape {std.shape}"
        )
    if not np.all(np.isfinite(std)) or np.any(std <= 0):
        raise InvalidParameterError("initial_std must be positive and finite in every dimension")
    return std


def check_probability(name: str, value: Any, *, allow_one: bool = False) -> float:
    """Return ``value`` as a float in (0, 1) (or (0, 1] with ``allow_one``)."""
    try:
        p = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a number, got {value!r}") from None
    upper_ok = p <= 1 if allow_one else p < 1
    if not (np.isfinite(p) and p > 0 and upper_ok):
        interval = "(0, 1]" if allow_one else "(0, 1)"
        raise InvalidParameterError(f"{name} must lie in {interval}, got {value!r}")
    return p


def check_positive(name: str, value: Any, *, integer: bool = False, allow_zero: bool = False):
    """Return ``value`` as a positive (or non-negative) finite number, int when ``integer``."""
    kinds = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    if isinstance(value, bool) or not isinstance(value, kinds) or not np.isfinite(value):
        kind = "an integer" if integer else "a number"
        raise InvalidParameterError(f"{name} must be {kind}, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise InvalidParameterError(
            f"{name} must be {'non-negative' if allow_zero else 'positive'}, got {value!r}"
        )
    return int(value) if integer else float(value)


def parse_blocks(covariance: str, blocks: Any, dim: int) -> list[np.ndarray]:
    """Turn the ``blocks`` option into a partition of ``range(dim)`` (one block in full mode).

    ``blocks`` is a split point ``s`` (blocks ``[0, s)`` and ``[s, dim)``) or a sequence of
    index arrays that together cover every dimension exactly once.
    """
    if covariance == "full":
        if blocks is not None:
            raise InvalidParameterError("blocks is only used with covariance='block'")
        return [np.arange(dim)]
    if blocks is None:
        raise InvalidParameterError(
            "covariance='block' needs blocks (a split point or index arrays)"
        )
    if isinstance(blocks, int | np.integer) and not isinstance(blocks, bool):
        split = int(blocks)
        if not 0 < split < dim:
            raise InvalidParameterError(f"block split point must lie in 1..{dim - 1}, got {split}")
        return [np.arange(split), np.arange(split, dim)]
    try:
        parts = [np.asarray(b) for b in blocks]
    except TypeError:
        raise InvalidParameterError(
            f"blocks must be a split point or index arrays, got {blocks!r}"
        ) from None
    if not parts or any(p.ndim != 1 or p.size == 0 or p.dtype.kind not in "iu" for p in parts):
        raise InvalidParameterError("blocks must be non-empty 1-d integer index arrays")
    joined = np.concatenate(parts)
    if joined.size != dim or not np.array_equal(np.sort(joined), np.arange(dim)):
        raise InvalidParameterError(f"blocks must cover each of the {dim} dimensions exactly once")
    return [p.astype(np.intp) for p in parts]


def block_selector(index: np.ndarray) -> BlockSelector:
    """A slice when ``index`` is a contiguous ascending run (a view, no copy), else the index."""
    if np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


def as_samples(z: Any, dim: int, dtype: np.dtype, *, name: str = "sample") -> np.ndarray:
    """Return ``z`` as a finite ``(n, dim)`` array; a 1-d ``z`` becomes one row."""
    arr = _as_real(z, name, dtype)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise DataError(f"{name} must have {dim} values per row, got shape {np.shape(z)}")
    _check_finite(arr, name)
    return arr


def as_sample(z: Any, dim: int, dtype: np.dtype) -> np.ndarray:
    """Return one sample as a finite ``(dim,)`` array."""
    arr = _as_real(z, "sample", dtype)
    if arr.shape != (dim,):
        raise DataError(f"sample must have length {dim}, got shape {arr.shape}")
    _check_finite(arr, "sample")
    return arr


def check_indices(input_idx: Any, output_idx: Any, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate disjoint, in-range, non-empty index lists for conditioning."""
    pair = []
    for name, idx in (("input_idx", input_idx), ("output_idx", output_idx)):
        pair.append(check_index_list(name, idx, dim))
    if np.intersect1d(pair[0], pair[1]).size:
        raise InvalidParameterError("input_idx and output_idx must not share dimensions")
    return pair[0], pair[1]


def check_index_list(name: str, idx: Any, dim: int) -> np.ndarray:
    """Validate one non-empty list of distinct dimension indices in ``range(dim)``."""
    arr = np.asarray(idx)
    if arr.ndim != 1 or arr.size == 0 or arr.dtype.kind not in "iu":
        raise InvalidParameterError(f"{name} must be a non-empty 1-d list of integer indices")
    if arr.min() < 0 or arr.max() >= dim:
        raise InvalidParameterError(f"{name} has an index outside 0..{dim - 1}")
    if np.unique(arr).size != arr.size:
        raise InvalidParameterError(f"{name} repeats an index")
    return arr.astype(np.intp)


def _as_real(z: Any, name: str, dtype: np.dtype) -> np.ndarray:
    try:
        raw = np.asarray(z)
    except (TypeError, ValueError):
        raise DataError(f"{name} must be numeric") from None
    if raw.dtype.kind not in "biuf":
        raise DataError(f"{name} must be real numbers, got dtype {raw.dtype}")
    return raw.astype(dtype, copy=False)


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{name} contains NaN or infinite values")
