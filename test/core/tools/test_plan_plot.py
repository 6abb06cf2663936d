"""The plan picture: a PNG of U*, first actions, start, goal and path, text and occupancy maps."""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from PIL import Image
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.tools.plan_plot import DPI, FIGURE_WIDTH, plot_plan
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
