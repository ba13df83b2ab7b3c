"""Grid geometry with grid_map's conventions (docs/design.md), ROS-free.

- ``center`` is the map centre in the map frame; there is no rotation.
- rows run along x, columns along y (``rows = length_x / resolution``).
- index (0, 0) is the (+x, +y) corner; the row index grows toward -x, the column index toward -y.
- layers are numpy arrays of shape ``(rows, cols)``; NaN marks an invalid cell.

The C++ twin is ``include/hdif/grid.hpp``; both must agree cell for cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridGeometry:
    resolution: float  # metres per cell
    rows: int  # cells along x
    cols: int  # cells along y
    center_x: float = 0.0
    center_y: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"GridGeometry: resolution must be finite and > 0, got {self.resolution}")
        if self.rows < 0 or self.cols < 0:
            raise ValueError(f"GridGeometry: rows/cols must be >= 0, got {self.rows}x{self.cols}")

    @property
    def length_x(self) -> float:
        return self.rows * self.resolution

    @property
    def length_y(self) -> float:
        return self.cols * self.resolution

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def position(self, row, col):
        """Centre of cell (row, col); accepts scalars or arrays."""
        row = np.asarray(row, dtype=np.float64)
        col = np.asarray(col, dtype=np.float64)
        x = self.center_x + 0.5 * self.length_x - (row + 0.5) * self.resolution
        y = self.center_y + 0.5 * self.length_y - (col + 0.5) * self.resolution
        return x, y

    def index(self, x, y):
        """Cell (row, col) containing each position and a mask of those inside the map."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        fr = (self.center_x + 0.5 * self.length_x - x) / self.resolution
        fc = (self.center_y + 0.5 * self.length_y - y) / self.resolution
        inside = (fr >= 0) & (fc >= 0) & (fr < self.rows) & (fc < self.cols)
        row = np.floor(np.where(inside, fr, 0)).astype(np.int64)
        col = np.floor(np.where(inside, fc, 0)).astype(np.int64)
        return row, col, inside

    def moved_to(self, center_x: float, center_y: float) -> GridGeometry:
        return GridGeometry(self.resolution, self.rows, self.cols, center_x, center_y)
