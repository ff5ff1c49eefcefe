"""pytest set-up for the whole repository (tests/ and the doctests of src/).

Quiet progress bars and headless MuJoCo for every test and doctest. The doctests are
collected from src/ (``--doctest-modules`` in pyproject.toml); the conftest.py files under
tests/ are plugins, not modules with examples, so they are not collected as doctests (two of
them share the name ``conftest`` and would clash).
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("FLOWAHEAD_NO_PROGRESS", "1")

_TESTS = Path(__file__).resolve().parent / "tests"


def pytest_ignore_collect(collection_path: Path, config) -> bool | None:
    if collection_path.name == "conftest.py" and _TESTS in collection_path.parents:
        return True
    return None
