"""An IncrementalGMM's state as named arrays, and as one versioned .npz file (exact round trip).

The state is the constructor options (JSON), the learning counters and every per-component
array exactly as stored (covariances and tracked precisions alike), so a model rebuilt from
it continues learning bit for bit like the one saved. :func:`state_arrays` turns a
component store, the options and the counters into a dict of arrays; :func:`read_options`
and :func:`restore_components` read them back. That dict, written by :func:`save` with
``numpy.savez``, is the file: an owner that keeps several things in one .npz (the
forecasters) stores the same arrays under a key prefix. :func:`save` writes through
:func:`flowahead.files.atomic_path`, so a failed save leaves nothing half-written.

Every problem found in the arrays is a :class:`~flowahead.errors.DataError` (a ValueError)
naming the file, when there is one, and the array.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flowahead.errors import DataError
from flowahead.files import atomic_path
from flowahead.mixture.store import ComponentStore

FORMAT_NAME = "flowahead.IncrementalGMM"
FORMAT_VERSION = 1
_VECTORS = ("mean", "sp", "age", "ids", "stamp", "since_refresh")
_PER_BLOCK = ("cov", "prec", "logdet")

Source = str | os.PathLike[str] | None


@dataclass(frozen=True)
class Counters:
    """The learner's state besides its options and components."""

    next_id: int
    tick: int
    n_samples_seen: int
    last_posterior: np.ndarray | None = None
    screen_waste: float = 0.0  # saved so that a resumed run screens (and rounds) identically


def state_arrays(
    store: ComponentStore, options: Mapping[str, Any], counters: Counters
) -> dict[str, np.ndarray]:
    """The arrays that describe a model: the live components of ``store``, the JSON-able
    constructor ``options`` and the ``counters``; copies, independent of the store."""
    k = store.k
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION),
        "options": np.array(json.dumps(dict(options))),
        "counters": np.array([counters.next_id, counters.tick, counters.n_samples_seen], np.int64),
    }
    for name in _VECTORS:
        arrays[name] = store.get(name)[:k].copy()
    for name in _PER_BLOCK:
        for b in range(len(store.blocks)):
            arrays[f"{name}_{b}"] = store.get(name, b)[:k].copy()
    if counters.last_posterior is not None:
        arrays["last_posterior"] = np.array(counters.last_posterior)
    arrays["screen_waste"] = np.array(counters.screen_waste)
    return arrays


def read_options(arrays: Mapping[str, np.ndarray], source: Source = None) -> dict[str, Any]:
    """The constructor options stored in ``arrays``, after checking the format marker and
    version (``source`` names the file in error messages)."""
    if str(arrays.get("format", "")) != FORMAT_NAME:
        raise file_error(source, f"not an IncrementalGMM file (no '{FORMAT_NAME}' marker)")
    version = int(arrays.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise file_error(
            source,
            f"IncrementalGMM format version {version} is not supported "
            f"(this flowahead reads version {FORMAT_VERSION})",
        )
    try:
        options = json.loads(str(_field(arrays, "options", source)))
    except ValueError as exc:
        raise invalid_options(source, exc) from None
    if not isinstance(options, dict):
        raise file_error(source, "invalid model options (not a JSON object)")
    return options


def invalid_options(source: Source, exc: Exception) -> DataError:
    """The error for stored options that the constructor (or JSON) refuses."""
    return file_error(source, f"invalid model options ({exc})")


def restore_components(
    store: ComponentStore, arrays: Mapping[str, np.ndarray], source: Source = None
) -> Counters:
    """Fill the empty ``store`` (built from :func:`read_options`) with the components of
    ``arrays``, checking the shape, dtype and finiteness of each; return the counters."""
    k = _field(arrays, "sp", source).shape[0]
    store.reserve(k)
    for name in _VECTORS:
        _fill(arrays, name, store.get(name), k, source)
    for name in _PER_BLOCK:
        for b in range(len(store.blocks)):
            _fill(arrays, f"{name}_{b}", store.get(name, b), k, source)
    store.k = k
    store.sync_diag(slice(0, k))
    counters = _field(arrays, "counters", source)
    if counters.shape != (3,) or counters.dtype.kind not in "iu":
        raise file_error(source, "array 'counters' must hold 3 integers")
    next_id, tick, n_samples_seen = (int(c) for c in counters)
    last = arrays.get("last_posterior")
    waste = arrays.get("screen_waste")  # absent from files of earlier versions of this format
    return Counters(
        next_id,
        tick,
        n_samples_seen,
        last_posterior=None if last is None else np.array(last),
        screen_waste=0.0 if waste is None else float(waste),
    )


def save(path: str | os.PathLike[str], arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` (from :func:`state_arrays`) to the .npz file ``path``, atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)


def load(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Every array of the .npz file ``path``, read into memory (see :func:`save`)."""
    source = Path(path)
    if not source.exists():
        raise FileNotFoundError(f"model file not found: {source}")
    try:
        data = np.load(source, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("one .npy array, not an .npz archive")
        with data:
            return {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise file_error(source, f"not an IncrementalGMM file ({exc})") from None


def file_error(source: Source, message: str) -> DataError:
    """``message``, prefixed with the file it concerns when there is one."""
    return DataError(message if source is None else f"{source}: {message}")


def _field(arrays: Mapping[str, np.ndarray], name: str, source: Source) -> np.ndarray:
    if name not in arrays:
        raise file_error(source, f"missing array '{name}'")
    return np.asarray(arrays[name])


def _fill(arrays: Mapping[str, np.ndarray], name: str, dest: np.ndarray, k: int, source: Source):
    """Copy array ``name`` into the first ``k`` rows of ``dest``, if it fits them exactly."""
    arr = _field(arrays, name, source)
    shape = (k, *dest.shape[1:])
    if arr.shape != shape or arr.dtype != dest.dtype:
        raise file_error(
            source,
            f"array '{name}' has shape {arr.shape} and dtype {arr.dtype}, "
            f"expected {shape} and {dest.dtype}",
        )
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise file_error(source, f"array '{name}' contains NaN or infinite values")
    dest[:k] = arr
