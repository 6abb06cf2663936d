"""Cell geometry: squares of text maps, pixel blocks of occupancy maps, layers, point errors."""

from __future__ import annotations

import numpy as np
from psomdp_core.maps.cell_geometry import CellGeometry
import pytest

# 3 x 2 cells of 4 x 4 pixels of 0.25 m over an image of 10 rows, origin (-1, 2): the bottom
# row of blocks hangs 2 pixels (0.5 m) below the image.
BLOCKS = CellGeometry(
    num_rows=3, num_cols=2, resolution=0.25, pixels_per_cell=4, image_rows=10, origin=(-1.0, 2.0)
)


def test_squares_are_the_text_map_frame():
    squares = CellGeometry.squares(4, 7, 1.0)
    assert squares.grid_origin == (0.0, 0.0)
    np.testing.assert_array_equal(squares.centres([[3, 0], [0, 6]]), [[0.5, 0.5], [6.5, 3.5]])
    assert squares.cell_at(0.01, 0.99) == (3, 0)
    assert squares.cell_at(-0.01, 0.5) == (3, -1)


def test_pixel_blocks_follow_the_image_rows():
    assert BLOCKS.cell_size == 1.0
    assert BLOCKS.grid_origin == (-1.0, 1.5)
    # cell (0, 0) is pixel rows 0..3: y from 2 + (10 − 4)·0.25 = 3.5 to 4.5
    np.testing.assert_allclose(BLOCKS.centres([[0, 0], [2, 1]]), [[-0.5, 4.0], [0.5, 2.0]])
    assert BLOCKS.cell_at(-0.5, 4.0) == (0, 0)
    assert BLOCKS.cell_at(-1.0, 4.4999) == (0, 0)  # the left and bottom edges belong to the cell
    assert BLOCKS.cell_at(-1.0, 3.5) == (0, 0)
    assert BLOCKS.cell_at(-1.0, 3.4999) == (1, 0)
    assert BLOCKS.cell_at(0.99, 1.5) == (2, 1)
    for row in range(3):
        for col in range(2):
            assert BLOCKS.cell_at(*BLOCKS.centres([[row, col]])[0]) == (row, col)


def test_layer_is_in_occupancy_grid_order():
    layer = BLOCKS.layer(np.array([[0, 0], [2, 1]]), np.array([7, 9]))
    assert layer.dtype == np.int8
    np.testing.assert_array_equal(layer, [[-1, 9], [-1, -1], [7, -1]])


def test_free_cell_at_names_the_point_and_the_nearest_free_cell():
    free = np.array([[True, False], [False, False], [False, True]])
    assert BLOCKS.free_cell_at((-0.5, 4.0), free, 'goal') == (0, 0)
    with pytest.raises(
        ValueError,
        match=r'^goal \(0.5, 4\) m is in obstacle cell \(0, 1\); '
        r'nearest free cell \(0, 0\), centre \(-0.5, 4\) m$',
    ):
        BLOCKS.free_cell_at((0.5, 4.0), free, 'goal')
    with pytest.raises(
        ValueError,
        match=r'^start \(5, 1\) m is outside the 3x2 grid '
        r'\(x in \[-1, 1\), y in \[1.5, 4.5\) m\); nearest free cell \(2, 1\)',
    ):
        BLOCKS.free_cell_at((5.0, 1.0), free, 'start')
    with pytest.raises(ValueError, match='the map has no free cell'):
        BLOCKS.free_cell_at((5.0, 1.0), np.zeros((3, 2), dtype=bool), 'start')
    with pytest.raises(ValueError, match=r'position \(nan, 1.0\) m is not finite'):
        BLOCKS.free_cell_at((float('nan'), 1.0), free, 'goal')


def test_bad_geometry_is_refused():
    with pytest.raises(ValueError, match='resolution must be a positive number, got 0.0'):
        CellGeometry(1, 1, 0.0, 1, 1, (0.0, 0.0))
    with pytest.raises(ValueError, match='origin must be finite'):
        CellGeometry(1, 1, 1.0, 1, 1, (float('inf'), 0.0))


@pytest.mark.parametrize(
    'point, cell',
    [
        ((1e308, 4.0), (0, 3)),
        ((-1e308, 4.0), (0, -4)),
        ((-0.5, 1e308), (-2, 0)),
        ((-0.5, -1.7e308), (5, 0)),
    ],
)
def test_a_point_however_far_is_a_cell_just_off_the_grid(point, cell):
    """No OverflowError from math.floor(inf): x = 1e308 is a column a little past the last."""
    assert BLOCKS.cell_at(*point) == cell and not BLOCKS.contains(*cell)


def test_a_far_point_is_refused_with_the_grid_it_missed():
    free = np.ones(BLOCKS.shape, dtype=bool)
    with pytest.raises(ValueError, match=r'goal \(1e\+308, 4\) m is outside the 3x2 grid '
                       r'\(x in \[-1, 1\), y in \[1.5, 4.5\) m\); nearest free cell \(0, 1\)'):
        BLOCKS.free_cell_at((1e308, 4.0), free, 'goal')


@pytest.mark.parametrize(
    'geometry',
    [
        {'resolution': 1e300, 'origin': (0.0, 0.0)},
        {'resolution': 0.25, 'origin': (0.0, 2e9)},
    ],
)
def test_a_map_beyond_the_coordinate_limit_is_refused(geometry):
    arguments = dict(num_rows=3, num_cols=2, pixels_per_cell=4, image_rows=10, **geometry)
    with pytest.raises(ValueError, match=r'the map spans .* beyond the ±1e\+09 m a map may reach'):
        CellGeometry(**arguments)
