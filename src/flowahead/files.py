"""Files that are never half-written, and plain JSON values.

Every writer in flowahead (Recordings, models, .flo files, stage caches, metrics and results)
writes to a temporary file in the destination folder and renames it into place, so an
interrupted run leaves the previous file, or none, never a torn one.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def temp_path(path: str | os.PathLike[str]) -> Path:
    """A hidden temporary name beside ``path``, unique to this process and thread."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{threading.get_ident()}")


def check_output_file(path: str | os.PathLike[str]) -> Path:
    """Refuse, before any work, a file path that cannot be written: an existing folder, a
    file where one of its folders should be, a folder this process may not write in.
    Makes nothing.

    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> check_output_file(folder / "new" / "a.json") == folder / "new" / "a.json"
    True
    >>> check_output_file(folder)
    Traceback (most recent call last):
    ...
    flowahead.errors.InvalidParameterError: cannot write ... it is a folder; give a file name
    """
    from flowahead.errors import InvalidParameterError

    path = Path(path)
    if path.is_dir():
        raise InvalidParameterError(f"cannot write {path}: it is a folder; give a file name")
    above = path.absolute().parent
    while not above.exists():  # the nearest folder that exists, to make the others in
        above = above.parent
    if not above.is_dir():
        raise InvalidParameterError(f"cannot write {path}: {above} is a file, not a folder")
    if not os.access(above, os.W_OK | os.X_OK):
        raise InvalidParameterError(f"cannot write {path}: no permission to write in {above}")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, make_folder: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    ``make_folder=False`` leaves making ``path``'s folder to the writer inside (so that a
    failure before it writes leaves no empty folder behind).

    >>> import tempfile
    >>> target = Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_path(target) as tmp:
    ...     _ = tmp.write_text("done")
    >>> target.read_text()
    'done'
    """
    path = check_output_file(path)
    if make_folder:
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def to_jsonable(value: Any) -> Any:
    """Plain JSON values: numpy scalars and arrays to Python, NaN and inf to None.

    >>> to_jsonable({"a": np.float32(0.5), "b": np.array([1, 2]), "c": float("nan")})
    {'a': 0.5, 'b': [1, 2], 'c': None}
    """
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        items = value.tolist() if isinstance(value, np.ndarray) else value
        return [to_jsonable(v) for v in items]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(float(value)) else None
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"value of type {type(value).__name__} is not JSON")


def write_json(path: str | os.PathLike[str], data: Any, *, indent: int | None = 1) -> Path:
    """Write ``to_jsonable(data)`` as JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(to_jsonable(data), indent=indent))
    return Path(path)


def read_json(path: str | os.PathLike[str]) -> Any:
    """Read a JSON file."""
    return json.loads(Path(path).read_text())


def save_npz(path: str | os.PathLike[str], **arrays: np.ndarray) -> Path:
    """Write arrays as a compressed .npz, atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return Path(path)


def load_npz(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Every array of an .npz file, read into memory."""
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}
