"""
bench/random_maps.py.

Seeded, start and goal where promised, goal reachable, 15% obstacles, and files that load as map
files.
"""

from __future__ import annotations

from bench.random_maps import (
    connected,
    main,
    map_document,
    OBSTACLE_FRACTION,
    random_grid,
    start_and_goal,
    write_random_map,
)
import numpy as np
from psomdp_core.maps.gridworld import load_map
import pytest


def free_mask(rows):
    return np.array([[character != '#' for character in row] for row in rows])


def test_the_same_seed_draws_the_same_map_and_another_seed_another():
    assert random_grid(20, 20, seed=1) == random_grid(20, 20, seed=1)
    assert random_grid(20, 20, seed=1) != random_grid(20, 20, seed=2)


@pytest.mark.parametrize('rows, cols, seed', [(20, 20, 1), (30, 30, 1), (7, 12, 5), (50, 50, 3)])
def test_start_goal_obstacles_and_reachability(rows, cols, seed):
    grid_rows = random_grid(rows, cols, seed)
    assert len(grid_rows) == rows and {len(row) for row in grid_rows} == {cols}
    start, goal = start_and_goal(rows, cols)
    assert grid_rows[start[0]][start[1]] == 'S' and grid_rows[goal[0]][goal[1]] == 'G'
    assert ''.join(grid_rows).count('S') == 1 and ''.join(grid_rows).count('G') == 1
    assert ''.join(grid_rows).count('#') == round(OBSTACLE_FRACTION * rows * cols)
    assert connected(free_mask(grid_rows), start, goal)
    assert reachable_by_search(grid_rows, start, goal)


def test_connected_sees_a_wall_and_a_gap():
    wall = ('...#...', '...#...', '...#...')
    assert not connected(free_mask(wall), (1, 0), (1, 6))
    gap = ('...#...', '.......', '...#...')
    assert connected(free_mask(gap), (1, 0), (1, 6))
    assert not connected(free_mask(gap), (0, 3), (1, 0))


def reachable_by_search(rows, start, goal):
    """Breadth-first search over free 4-neighbours: the reference for ``connected``."""
    frontier, seen = [start], {start}
    while frontier:
        row, col = frontier.pop()
        for step_row, step_col in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            cell = (row + step_row, col + step_col)
            if (
                0 <= cell[0] < len(rows)
                and 0 <= cell[1] < len(rows[0])
                and rows[cell[0]][cell[1]] != '#'
                and cell not in seen
            ):
                seen.add(cell)
                frontier.append(cell)
    return goal in seen


@pytest.mark.parametrize('seed', range(8))
def test_dense_obstacles_still_give_a_reachable_goal(seed):
    """At 40% obstacles on 3 rows most draws wall the goal off and are drawn again."""
    grid_rows = random_grid(3, 12, seed=seed, obstacle_fraction=0.4)
    assert reachable_by_search(grid_rows, *start_and_goal(3, 12))
    assert ''.join(grid_rows).count('#') == round(0.4 * 36)


@pytest.mark.parametrize(
    'arguments, message',
    [
        ((0, 5, 1), 'rows'),
        ((5, 1, 1), 'cols'),
        ((5, 5, 1, 1.0), 'obstacle_fraction'),
        ((2, 2, 1, 0.9), 'do not fit'),
    ],
)
def test_bad_arguments_name_the_value(arguments, message):
    with pytest.raises(ValueError, match=message):
        random_grid(*arguments)


def test_the_written_file_loads_with_the_promised_model(tmp_path):
    path = write_random_map(tmp_path / 'maps' / 'm.yaml', 20, 20, seed=1)
    grid = load_map(path)
    rows = random_grid(20, 20, seed=1)
    assert grid.rows == rows
    assert grid.model.num_states == 400 - ''.join(rows).count('#')
    assert grid.model.discount == 0.95 and grid.model.kappa == 6
    assert tuple(grid.cells[grid.start_state]) == start_and_goal(20, 20)[0]
    assert [tuple(grid.cells[state]) for state in grid.goal_states] == [start_and_goal(20, 20)[1]]
    assert map_document(rows, 'x') == path.read_text(encoding='utf-8').replace(
        'random_20x20_seed1', 'x'
    )


def test_command_line_writes_stdout_or_a_file_and_reports_bad_sizes(tmp_path, capsys):
    assert main(['9', '--seed', '2']) == 0
    assert capsys.readouterr().out == map_document(random_grid(9, 9, 2), 'random_9x9_seed2')
    assert main(['6', '8', '--out', str(tmp_path / 'x.yaml')]) == 0
    assert load_map(tmp_path / 'x.yaml').num_cols == 8
    assert main(['0']) == 2
    assert 'rows must be a positive integer, got 0' in capsys.readouterr().err
