"""
Where the planning cells of a map lie in the map frame (metres), in one place.

A grid map's cells are squares of ``cell_size`` from the map frame's origin. An occupancy
map's cells are blocks of k × k pixels of a nav2 map_server image (``occupancy_map`` files,
:mod:`psomdp_core.maps.occupancy`): pixel (i, j) of an image of H rows covers
x ∈ [origin_x + j·res, origin_x + (j+1)·res), y ∈ [origin_y + (H−1−i)·res,
origin_y + (H−i)·res), and planning cell (r, c) is the block of pixels starting at image
row r·k, column c·k. A grid map is the special case k = 1, res = cell_size, H = rows,
origin (0, 0). Grid row 0 is the top row.

The satellite's check-in poses (cell centres), the rover's reading of them, every published
grid (origin, resolution, cell order) and the plan path all come from :class:`CellGeometry`,
so RViz overlays the belief and value grids on the nav2 map exactly.

A map lies within ±:data:`COORDINATE_LIMIT` metres of the map frame's origin (checked when the
geometry is made, so no position computed from it overflows). A point may lie anywhere: one
off the grid, however far (1e308 m), is a cell off the grid.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Tuple

import numpy as np

COORDINATE_LIMIT = 1e9
"""How far from the map frame's origin, in metres, a map may reach: a million kilometres, where a
double still resolves a tenth of a micrometre."""


@dataclass(frozen=True)
class CellGeometry:
    """
    The planning grid of ``num_rows`` × ``num_cols`` cells of k × k pixels.

    ``resolution`` is the pixel size in metres, ``pixels_per_cell`` is k, ``image_rows`` the
    image's height H in pixels and ``origin`` the map-frame (x, y) of the lower-left corner
    of the image (map_server's ``origin``).
    """

    num_rows: int
    num_cols: int
    resolution: float
    pixels_per_cell: int
    image_rows: int
    origin: Tuple[float, float]

    def __post_init__(self) -> None:
        if not (self.resolution > 0.0 and math.isfinite(self.resolution)):
            raise ValueError(f'resolution must be a positive number, got {self.resolution!r}')
        if not all(math.isfinite(value) for value in self.origin):
            raise ValueError(f'origin must be finite, got {self.origin!r}')
        low_x, low_y = self.grid_origin
        high_x = low_x + self.num_cols * self.cell_size
        high_y = low_y + self.num_rows * self.cell_size
        if max(abs(low_x), abs(low_y), abs(high_x), abs(high_y)) > COORDINATE_LIMIT:
            raise ValueError(
                f'the map spans x in [{low_x:g}, {high_x:g}), y in [{low_y:g}, {high_y:g}) m, '
                f'beyond the ±{COORDINATE_LIMIT:g} m a map may reach'
            )

    @classmethod
    def squares(cls, num_rows: int, num_cols: int, cell_size: float) -> 'CellGeometry':
        """Return the geometry of cells of ``cell_size`` metres from the origin (lower left)."""
        return cls(num_rows, num_cols, float(cell_size), 1, num_rows, (0.0, 0.0))

    @property
    def shape(self) -> Tuple[int, int]:
        """Return the grid's (num_rows, num_cols)."""
        return (self.num_rows, self.num_cols)

    @property
    def cell_size(self) -> float:
        """Return the side of a planning cell in metres: k · resolution."""
        return self.pixels_per_cell * self.resolution

    @property
    def grid_origin(self) -> Tuple[float, float]:
        """
        Return the map-frame (x, y) of the grid's lower-left corner (of cell (num_rows − 1, 0)).

        It lies below the image's origin by the part of the bottom row's blocks that lies past
        the image's edge.
        """
        overhang = self.num_rows * self.pixels_per_cell - self.image_rows
        return (self.origin[0], self.origin[1] - overhang * self.resolution)

    def centres(self, cells: np.ndarray) -> np.ndarray:
        """Return the (N, 2) map-frame (x, y) of the centres of the (row, col) ``cells``."""
        cells = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        k = self.pixels_per_cell
        x = self.origin[0] + (cells[:, 1] * k + k / 2) * self.resolution
        y = self.origin[1] + (self.image_rows - cells[:, 0] * k - k / 2) * self.resolution
        return np.stack([x, y], axis=1)

    def cell_at(self, x: float, y: float) -> Tuple[int, int]:
        """
        Return the (row, col) of the cell whose square holds (x, y), which may be off the grid.

        A point far off the grid (up to the largest double) gives a cell just off it; a
        coordinate that is not finite raises ValueError.
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f'position ({x}, {y}) m is not finite')
        # Pixel coordinates, clamped to a pixel or two past the grid: floor stays finite.
        reach = float(max(self.num_rows, self.num_cols) * self.pixels_per_cell + 2)
        along_x = min(max((x - self.origin[0]) / self.resolution, -reach), reach)
        along_y = min(max((y - self.origin[1]) / self.resolution, -reach), reach)
        pixel_col = math.floor(along_x)
        pixel_row = self.image_rows - 1 - math.floor(along_y)
        return (pixel_row // self.pixels_per_cell, pixel_col // self.pixels_per_cell)

    def contains(self, row: int, col: int) -> bool:
        """Return whether (row, col) is a cell of the grid."""
        return 0 <= row < self.num_rows and 0 <= col < self.num_cols

    def free_cell_at(
        self, point: Tuple[float, float], free: np.ndarray, what: str
    ) -> Tuple[int, int]:
        """
        Return the cell holding ``point``, which must be free in the (rows, cols) mask ``free``.

        Otherwise raise ValueError naming ``what``, the point and the nearest free cell.
        """
        x, y = (float(value) for value in point)
        row, col = self.cell_at(x, y)
        if self.contains(row, col) and free[row, col]:
            return (row, col)
        low_x, low_y = self.grid_origin
        where = (
            f'in obstacle cell ({row}, {col})'
            if self.contains(row, col)
            else f'outside the {self.num_rows}x{self.num_cols} grid '
            f'(x in [{low_x:g}, {low_x + self.num_cols * self.cell_size:g}), '
            f'y in [{low_y:g}, {low_y + self.num_rows * self.cell_size:g}) m)'
        )
        raise ValueError(f'{what} ({x:g}, {y:g}) m is {where}; {self._nearest_free(x, y, free)}')

    def layer(self, cells: np.ndarray, values: np.ndarray, fill: int = -1) -> np.ndarray:
        """
        Return a (num_rows, num_cols) int8 array of ``values`` at ``cells``, ``fill`` elsewhere.

        The array is in OccupancyGrid order: array row 0 is the bottom grid row, so ``ravel()`` is
        the message's data for origin ``grid_origin`` and resolution ``cell_size``.
        """
        cells = np.asarray(cells).reshape(-1, 2)
        layer = np.full(self.shape, fill, dtype=np.int8)
        layer[self.num_rows - 1 - cells[:, 0], cells[:, 1]] = values
        return layer

    def _nearest_free(self, x: float, y: float, free: np.ndarray) -> str:
        cells = np.argwhere(free)
        if not len(cells):
            return 'the map has no free cell'
        # A point far off the grid is measured from the grid's edge (distances stay finite).
        low_x, low_y = self.grid_origin
        x = min(max(x, low_x), low_x + self.num_cols * self.cell_size)
        y = min(max(y, low_y), low_y + self.num_rows * self.cell_size)
        centres = self.centres(cells)
        nearest = int(np.argmin(np.hypot(centres[:, 0] - x, centres[:, 1] - y)))
        (row, col), (centre_x, centre_y) = cells[nearest], centres[nearest]
        return f'nearest free cell ({row}, {col}), centre ({centre_x:g}, {centre_y:g}) m'
