"""Streaming grid flow: frame by frame, at camera rate, for the simulator and live robots."""

from __future__ import annotations

from typing import Any

import numpy as np

from flowahead.errors import DataError, InvalidParameterError
from flowahead.grid import DEFAULT_GRID, Grid
from flowahead.vision.estimators import FlowEstimator, make_estimator
from flowahead.vision.frames import to_gray
from flowahead.vision.grid import sample_grid
from flowahead.vision.ground_truth import ground_truth_flow

WORKING_WIDTH = 320
"""Frames wider than this are resized to it before flow is estimated (GridFlowExtractor)."""


class GridFlowExtractor:
    """Turn a stream of frames into grid flow (and ground-truth grid flow when possible).

    Parameters
    ----------
    method : str or FlowEstimator
        Estimator name for :func:`~flowahead.vision.make_estimator`, or an estimator.
    grid : Grid or (rows, cols)
        Grid size (default :data:`~flowahead.grid.DEFAULT_GRID`, 4 rows x 5 columns);
        stored as a :class:`~flowahead.grid.Grid`.
    reducer, min_valid
        Passed to :func:`~flowahead.vision.sample_grid`.
    working_width : int or None
        Frames wider than this are resized (area-averaged, aspect kept) to this width
        before the flow is estimated, and the flow is scaled back to the frame's pixels:
        a 1280x720 camera costs about what a 320x180 one does, and flow stays in pixels
        per frame of the frame given (default 320, the paper's image width; None: never).
    **options
        Estimator options when ``method`` is a name.

    Attributes
    ----------
    last_dense_ : ndarray or None
        Dense (H, W, 2) flow of the last step (None before the second frame).
    last_dense_gt_ : ndarray or None
        Dense ground-truth flow of the last step, when depth, pose and K were given.
    n_frames_ : int
        Frames seen since construction or :meth:`reset`.

    Examples
    --------
    A textured view that slides 2 px to the left between two frames:

    >>> y, x = np.mgrid[0:96, 0:130]
    >>> scene = (127 + 60 * np.sin(x / 3) * np.cos(y / 4)).astype(np.uint8)
    >>> ext = GridFlowExtractor("farneback", grid=(2, 3))
    >>> ext.grid
    Grid(rows=2, cols=3)
    >>> first, _ = ext.step(scene[:, :128])  # the first frame has no flow yet
    >>> flow, _ = ext.step(scene[:, 2:130])
    >>> bool(np.isnan(first).all()), flow.shape
    (True, (2, 3, 2))
    >>> (np.median(flow, axis=(0, 1)).round(1) + 0).tolist()  # (u, v) in pixels
    [-2.0, 0.0]
    """

    def __init__(
        self,
        method: str | FlowEstimator = "dis",
        grid: Grid | tuple[int, int] = DEFAULT_GRID,
        *,
        reducer: str = "median",
        min_valid: float = 0.25,
        working_width: int | None = WORKING_WIDTH,
        **options: Any,
    ) -> None:
        if working_width is not None and working_width < 16:
            raise InvalidParameterError(f"working_width must be at least 16, got {working_width}")
        self.working_width = working_width
        self.grid = Grid.of(grid)
        self.estimator = make_estimator(method, **options) if isinstance(method, str) else method
        self.reducer = reducer
        self.min_valid = min_valid
        self.reset()

    @property
    def method(self) -> str:
        """Name of the estimator in use."""
        return self.estimator.name

    def reset(self) -> None:
        """Forget the previous frame; the next step is a first frame again."""
        self._prev: np.ndarray | None = None
        self._prev_depth: np.ndarray | None = None
        self._prev_pose: np.ndarray | None = None
        self.last_dense_: np.ndarray | None = None
        self.last_dense_gt_: np.ndarray | None = None
        self.n_frames_ = 0

    def _working(self, gray: np.ndarray) -> tuple[np.ndarray, float]:
        """The frame at the working size, and frame pixels per working pixel."""
        w = gray.shape[1]
        if self.working_width is None or w <= self.working_width:
            return gray, 1.0
        import cv2

        h = max(1, int(round(gray.shape[0] * self.working_width / w)))
        small = cv2.resize(gray, (self.working_width, h), interpolation=cv2.INTER_AREA)
        return small, w / self.working_width

    def _grid(self, dense: np.ndarray) -> np.ndarray:
        return sample_grid(dense, self.grid, reducer=self.reducer, min_valid=self.min_valid)

    def step(
        self,
        image: np.ndarray,
        depth: np.ndarray | None = None,
        pose: np.ndarray | None = None,
        K: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Flow from the previous frame to this one, on the grid.

        Parameters
        ----------
        image : ndarray
            (H, W, 3) RGB or (H, W) grey frame.
        depth, pose, K : ndarray, optional
            Metric depth, camera-to-world pose and intrinsics of this frame; with all
            three the ground-truth grid flow is returned as well.

        Returns
        -------
        (flow_grid, flow_gt_grid)
            (rows, cols, 2) float32 each, NaN at the first frame; ``flow_gt_grid`` is None
            without depth, pose and K.
        """
        full = to_gray(image)
        if self._prev is not None and full.shape != self._size:
            raise DataError(f"frame size changed from {self._size} to {full.shape}")
        self._size = full.shape
        gray, scale = self._working(full)
        truth = depth is not None and pose is not None and K is not None
        nan_grid = np.full((*self.grid, 2), np.nan, dtype=np.float32)
        flow_grid, gt_grid = nan_grid, (nan_grid.copy() if truth else None)
        if self._prev is not None:
            self.last_dense_ = self.estimator(self._prev, gray)
            if scale != 1.0:  # back to pixels of the frame given
                self.last_dense_ = self.last_dense_ * np.float32(scale)
            flow_grid = self._grid(self.last_dense_)
            self.last_dense_gt_ = None
            if truth and self._prev_depth is not None and self._prev_pose is not None:
                self.last_dense_gt_ = ground_truth_flow(
                    self._prev_depth, self._prev_pose, pose, K, depth1=depth
                )
                gt_grid = self._grid(self.last_dense_gt_)
        self._prev = gray
        self._prev_depth = None if depth is None else np.asarray(depth)
        self._prev_pose = None if pose is None else np.asarray(pose)
        self.n_frames_ += 1
        return flow_grid, gt_grid
