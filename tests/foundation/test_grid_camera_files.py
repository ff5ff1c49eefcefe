"""The foundation types every room shares: Grid, Intrinsics, atomic files, JSON values."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from flowahead.camera import Intrinsics
from flowahead.errors import FlowaheadError, InvalidParameterError
from flowahead.files import atomic_path, load_npz, save_npz, to_jsonable, write_json
from flowahead.grid import DEFAULT_GRID, Grid


def test_grid_cell_centres_split_the_image_evenly():
    x, y = Grid(4, 5).cell_centres(320, 240)
    np.testing.assert_allclose(x, [31.5, 95.5, 159.5, 223.5, 287.5])
    np.testing.assert_allclose(y, [29.5, 89.5, 149.5, 209.5])
    # the centres' mean is the image centre with pixel centres at integers
    assert x.mean() == pytest.approx((320 - 1) / 2) and y.mean() == pytest.approx((240 - 1) / 2)


@pytest.mark.parametrize("value", ["5x4", (4, 5), [4, 5], np.array([4, 5]), Grid(4, 5)])
def test_grid_is_made_once_from_any_spelling_and_behaves_as_the_pair(value):
    g = Grid.of(value)
    assert g == DEFAULT_GRID == (4, 5) and tuple(g) == (4, 5)
    assert json.loads(json.dumps(g)) == [4, 5]
    assert (g.rows, g.cols, g.n_cells, g.n_features, str(g)) == (4, 5, 20, 40, "5x4")


@pytest.mark.parametrize("bad", ["5", "0x4", "ax4", (4,), (4, 0), (4.5, 5), (1, 2, 3)])
def test_bad_grids_are_user_errors(bad):
    with pytest.raises(InvalidParameterError, match="grid"):
        Grid.of(bad)


def test_intrinsics_from_fov_match_the_pinhole_formula():
    cam = Intrinsics.from_fov(320, 240, fovy_deg=60.0)
    assert cam.fy == pytest.approx(120.0 / math.tan(math.radians(30.0)))
    assert (cam.cx, cam.cy) == (159.5, 119.5)
    h = Intrinsics.from_fov(640, 480, hfov_deg=90.0)
    assert h.fx == pytest.approx(320.0) and h.fx == h.fy
    assert Intrinsics.from_attrs(cam.as_attrs()) == cam
    np.testing.assert_allclose(cam.matrix() @ [0.0, 0.0, 1.0], [159.5, 119.5, 1.0])


def test_atomic_path_leaves_the_old_file_when_writing_fails(tmp_path):
    target = tmp_path / "m.json"
    write_json(target, {"a": 1})
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert json.loads(target.read_text()) == {"a": 1}
    assert os.listdir(tmp_path) == ["m.json"]  # no temporary left behind


def test_npz_round_trip_and_json_values(tmp_path):
    save_npz(tmp_path / "a.npz", x=np.arange(3), y=np.eye(2, dtype=np.float32))
    back = load_npz(tmp_path / "a.npz")
    np.testing.assert_array_equal(back["x"], np.arange(3))
    assert back["y"].dtype == np.float32
    assert to_jsonable([np.int8(3), np.inf, np.bool_(True)]) == [3, None, True]
    with pytest.raises(TypeError):  # an internal bug, not a user error
        to_jsonable(object())
    assert not issubclass(TypeError, FlowaheadError)
