"""Doctests of src/: quiet progress bars, headless MuJoCo (as tests/conftest.py)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("FLOWAHEAD_NO_PROGRESS", "1")
