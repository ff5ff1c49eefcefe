"""Streaming grid flow, frame by frame."""

from __future__ import annotations

import numpy as np
import pytest
from flow_synthetic import intrinsics, pose, render_wall, rot_y

from flowahead.vision import GridFlowExtractor, aepe, ground_truth_flow, sample_grid

K = intrinsics(160, 120)


def _poses(n):
    return [pose(R=rot_y(np.radians(0.8 * i)), t=(0, 0, 0.04 * i)) for i in range(n)]


def test_first_frame_is_nan_then_flow_follows_the_camera():
    ext = GridFlowExtractor("dis", grid=(4, 5))
    poses = _poses(4)
    frames = [render_wall(p, K, (120, 160), 2.0) for p in poses]
    flow0, gt0 = ext.step(frames[0][0], frames[0][1], poses[0], K)
    assert flow0.shape == (4, 5, 2) and np.isnan(flow0).all() and np.isnan(gt0).all()
    assert ext.last_dense_ is None
    for n in range(1, 4):
        flow, gt = ext.step(frames[n][0], frames[n][1], poses[n], K)
        dense_gt = ground_truth_flow(
            frames[n - 1][1], poses[n - 1], poses[n], K, depth1=frames[n][1]
        )
        np.testing.assert_array_equal(gt, sample_grid(dense_gt, 4, 5))
        np.testing.assert_array_equal(flow, sample_grid(ext.last_dense_, 4, 5))
        np.testing.assert_array_equal(ext.last_dense_gt_, dense_gt)
        assert aepe(flow, gt) < 0.3
    assert ext.n_frames_ == 4 and ext.method == "dis-fast"


def test_without_depth_there_is_no_ground_truth_and_reset_restarts():
    ext = GridFlowExtractor("farneback", grid=(2, 3), reducer="mean")
    img0, _ = render_wall(pose(), K, (120, 160), 2.0)
    img1, _ = render_wall(pose(t=(0.02, 0, 0)), K, (120, 160), 2.0)
    assert ext.step(np.stack([img0] * 3, -1))[1] is None  # RGB frames are accepted
    flow, gt = ext.step(np.stack([img1] * 3, -1))
    assert gt is None and flow.shape == (2, 3, 2) and np.isfinite(flow).all()
    assert np.all(flow[..., 0] < 0)  # camera moves right, the wall slides left
    ext.reset()
    assert np.isnan(ext.step(img1)[0]).all()


def test_frame_size_change_and_bad_grid_are_refused():
    ext = GridFlowExtractor()
    ext.step(np.zeros((120, 160), np.uint8))
    with pytest.raises(ValueError, match="frame size changed"):
        ext.step(np.zeros((100, 160), np.uint8))
    with pytest.raises(ValueError, match="grid"):
        GridFlowExtractor(grid=(0, 5))
    with pytest.raises(ValueError, match="unknown flow method"):
        GridFlowExtractor("nope")


def test_large_frames_are_estimated_at_the_working_size_in_frame_pixels():
    """A 1280x720 view sliding 8 px per frame: estimated on a 320-wide copy, the flow is
    scaled back to the frame's pixels; small frames are untouched."""
    rng = np.random.default_rng(2)
    base = rng.integers(0, 255, (90, 200), dtype=np.uint8)
    import cv2

    scene = cv2.resize(base, (1400, 720), interpolation=cv2.INTER_CUBIC)
    ext = GridFlowExtractor("dis", grid=(2, 3))
    ext.step(scene[:, 40:1320])
    flow, _ = ext.step(scene[:, 48:1328])
    assert ext.last_dense_.shape == (180, 320, 2)  # the working size
    np.testing.assert_allclose(np.median(flow[..., 0]), -8.0, atol=0.8)
    small = GridFlowExtractor("dis", grid=(2, 3), working_width=None)
    small.step(scene[:, 40:1320])
    small.step(scene[:, 48:1328])
    assert small.last_dense_.shape == (720, 1280, 2)


def test_a_cropped_view_of_a_frame_is_a_frame():
    """A strided (non-contiguous) grey crop once made DIS fail with a misleading message."""
    rng = np.random.default_rng(3)
    big = rng.integers(0, 255, (130, 210), dtype=np.uint8)
    ext = GridFlowExtractor("dis", grid=(2, 3))
    ext.step(big[:, 5:205])
    flow, _ = ext.step(big[:, 7:207])
    assert np.isfinite(flow).all()
