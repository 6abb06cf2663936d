"""The plan picture: a PNG of U*, first actions, start, goal and path, text and occupancy maps."""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from PIL import Image
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.maps.occupancy import UNKNOWN
from psomdp_core.tools.plan_plot import DPI, DRAWN_PIXELS, drawn_shade, FIGURE_WIDTH, plot_plan
import pytest


@pytest.mark.parametrize('name, kappa', [('rover_4x7', 3), ('crater_field', 2)])
def test_plot_writes_a_png_of_the_map(tmp_path, name, kappa):
    world = load_map(MAPS_DIRECTORY / f'{name}.yaml', kappa=kappa)
    solution = solve(BranchAndBoundSolver(), world.model)
    out = tmp_path / 'plan.png'
    plot_plan(world, solution.phase_values, solution.phase_plans, out)
    with Image.open(out) as image:
        assert image.format == 'PNG'
        assert image.width == round(FIGURE_WIDTH * DPI)
        colours = np.unique(np.asarray(image.convert('RGB')).reshape(-1, 3), axis=0)
    assert len(colours) > 100  # a colour map, not a blank canvas


def test_plot_refuses_values_of_another_model(tmp_path):
    world = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml')
    shapes = r'must have shapes \(m, S\) = \(1, 24\) and \(S, g_i\) = \[\(24, 6\)\]'
    with pytest.raises(ValueError, match=shapes):
        plot_plan(world, np.zeros((1, 5)), [np.zeros((24, 6), dtype=int)], tmp_path / 'plan.png')


def test_an_occupancy_image_is_drawn_whole_up_to_the_drawn_pixels():
    values = np.array([[0, 100, UNKNOWN], [50, 0, 0]], dtype=np.int8)
    shade, block = drawn_shade(values)
    assert block == 1
    np.testing.assert_allclose(shade, [[1.0, 0.0, 0.8], [0.5, 1.0, 1.0]], rtol=1e-6)


def test_a_larger_image_is_drawn_in_blocks_each_its_darkest_pixel():
    height, width = 3000, 2 * DRAWN_PIXELS + 5  # blocks of 3 pixels; the last column padded
    values = np.zeros((height, width), dtype=np.int8)
    values[0, 0] = UNKNOWN
    values[height - 1, width - 1] = 100  # alone in the last block, with two padded columns
    values[1500, 3] = 40
    shade, block = drawn_shade(values)
    assert block == 3
    assert shade.shape == (1000, -(-width // 3)) and max(shade.shape) <= DRAWN_PIXELS
    assert shade[0, 0] == pytest.approx(0.8) and shade[-1, -1] == 0.0
    assert shade[500, 1] == pytest.approx(0.6)
    assert np.count_nonzero(shade != 1.0) == 3


def test_a_map_of_more_pixels_than_drawn_is_plotted(tmp_path):
    pixels = np.full((60, DRAWN_PIXELS + 60), 254, dtype=np.uint8)  # free, as map_saver writes
    pixels[:, 1000:1003] = 0  # a wall with a gap
    pixels[30:, 1000:1003] = 254
    Image.fromarray(pixels).save(tmp_path / 'wide.pgm')
    (tmp_path / 'wide_map.yaml').write_text(
        'image: wide.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n'
        'occupied_thresh: 0.65\nfree_thresh: 0.196\n'
    )
    (tmp_path / 'wide.yaml').write_text(
        'name: wide\noccupancy_map: wide_map.yaml\ncell_size: 1.5\nstart: [0.5, 0.5]\n'
        'goal: [50.0, 0.5]\nnoise: {stay: 0.05, drift_left: 0.05, drift_right: 0.05}\n'
        'rewards: {goal: 100.0, step: -1.0, collision: -10.0}\ndiscount: 0.95\nkappa: 2\n'
    )
    world = load_map(tmp_path / 'wide.yaml', kappa=2)
    solution = solve(BranchAndBoundSolver(), world.model)
    out = tmp_path / 'plan.png'
    plot_plan(world, solution.phase_values, solution.phase_plans, out)
    with Image.open(out) as image:
        assert image.width == round(FIGURE_WIDTH * DPI)
