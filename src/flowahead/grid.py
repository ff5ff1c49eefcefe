"""The flow grid: one small frozen type from simulation to report.

A Grid is made once where it enters (a ``--grid 5x4`` option, a Recording's ``grid``
attribute, a setting) and travels as itself. It is a named tuple ``(rows, cols)``, so it
unpacks, compares and serialises like the plain pair it replaces.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from flowahead.errors import InvalidParameterError


class _GridFields(NamedTuple):
    rows: int
    cols: int


class Grid(_GridFields):
    """An N x M flow grid: ``rows`` by ``cols`` cells, each with one flow vector.

    Examples
    --------
    >>> g = Grid.parse("5x4")            # COLSxROWS, as on the command line
    >>> g
    Grid(rows=4, cols=5)
    >>> rows, cols = g
    >>> g.n_cells, g.n_features, str(g)
    (20, 40, '5x4')
    >>> Grid.of([4, 5]) == DEFAULT_GRID
    True
    >>> xs, ys = g.cell_centres(320, 240)
    >>> xs.tolist(), ys.tolist()
    ([31.5, 95.5, 159.5, 223.5, 287.5], [29.5, 89.5, 149.5, 209.5])
    """

    __slots__ = ()

    def __new__(cls, rows: int, cols: int) -> Grid:
        try:
            r, c = int(rows), int(cols)
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"grid: rows and cols must be integers, got {rows!r}, {cols!r}"
            ) from None
        if r != rows or c != cols or r < 1 or c < 1:
            raise InvalidParameterError(
                f"grid: rows and cols must be positive integers, got {rows!r}, {cols!r}"
            )
        return super().__new__(cls, r, c)

    @classmethod
    def of(cls, value: Grid | Iterable[int]) -> Grid:
        """A Grid from a Grid, a ``(rows, cols)`` pair or a ``"COLSxROWS"`` string."""
        if isinstance(value, Grid):
            return value
        if isinstance(value, str):
            return cls.parse(value)
        items = np.asarray(value).ravel().tolist()
        if len(items) != 2:
            raise InvalidParameterError(f"grid: expected (rows, cols), got {value!r}")
        return cls(*items)

    @classmethod
    def parse(cls, text: str) -> Grid:
        """Parse ``COLSxROWS`` (``"5x4"`` = 5 columns, 4 rows)."""
        match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
        if match is None or int(match[1]) < 1 or int(match[2]) < 1:
            raise InvalidParameterError(
                f"grid must be COLSxROWS with positive integers, e.g. 5x4; got {text!r}"
            )
        return cls(int(match[2]), int(match[1]))

    @property
    def n_cells(self) -> int:
        """rows * cols."""
        return self.rows * self.cols

    @property
    def n_features(self) -> int:
        """Numbers in one grid flow (two per cell)."""
        return 2 * self.n_cells

    def cell_centres(self, width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
        """Pixel x of each column's centre and y of each row's centre (pixel centres at
        integers, so the image spans -0.5 .. size - 0.5)."""
        return cell_centres(width, self.cols), cell_centres(height, self.rows)

    def __str__(self) -> str:
        return f"{self.cols}x{self.rows}"


def cell_centres(size: float, n: int) -> np.ndarray:
    """Pixel coordinates of the centres of ``n`` equal cells over ``size`` pixels.

    >>> cell_centres(4, 2).tolist()
    [0.5, 2.5]
    """
    return (np.arange(n) + 0.5) * size / n - 0.5


DEFAULT_GRID = Grid(4, 5)
"""The paper's grid: 5 columns by 4 rows."""
