"""
Grid-world maps.

Hand-computed dynamics, the shipped maps, the map frame and map-file validation.
"""

from __future__ import annotations

from pathlib import Path

from common import MAPS_DIRECTORY
import numpy as np
from PIL import Image
from psomdp_core.maps.gridworld import (
    ACTION_NAMES,
    build_grid_world,
    check_world_size,
    GridRewards,
    GridWorld,
    load_map,
    MapFileError,
    MotionNoise,
    NoFreeCellError,
)
from psomdp_core.maps.occupancy import occupancy_grid_map
import pytest
import yaml

MAPS = MAPS_DIRECTORY
N, E, S, W, NOOP = range(5)
PAPER_NOISE = MotionNoise(stay=0.05, drift_left=0.075, drift_right=0.075)
PAPER_REWARDS = GridRewards(goal=100.0, step=-1.0, collision=-10.0)
HEADINGS = {N: (-1, 0), E: (0, 1), S: (1, 0), W: (0, -1)}
LEFT_OF = {N: W, E: N, S: E, W: S}
RIGHT_OF = {N: E, E: S, S: W, W: N}

VALID_MAP = {
    'name': 'tiny',
    'cell_size': 0.5,
    'grid': 'S.#\n..G\n',
    'noise': {'stay': 0.1, 'drift_left': 0.1, 'drift_right': 0.1},
    'rewards': {'goal': 10.0, 'step': -1.0, 'collision': -5.0},
    'discount': 0.9,
    'kappa': 2,
}


@pytest.fixture(scope='module')
def rover_4x7() -> GridWorld:
    return load_map(MAPS / 'rover_4x7.yaml')


@pytest.fixture(scope='module')
def rover_6x11() -> GridWorld:
    return load_map(MAPS / 'rover_6x11.yaml')


def row_of(world: GridWorld, action: int, row: int, col: int) -> dict:
    """{successor cell: probability} of one action from one cell."""
    matrix = world.model.transitions[action]
    state = world.state_at(row, col)
    start, end = matrix.indptr[state], matrix.indptr[state + 1]
    return {
        tuple(world.cells[s]): p for s, p in zip(matrix.indices[start:end], matrix.data[start:end])
    }


def reference_dynamics(world: GridWorld, noise: MotionNoise, rewards: GridRewards):
    """
    Return dense (A, S, S) transitions and (S, A) rewards, straight from the map semantics.

    They are built cell by cell.
    """
    num_states = len(world.cells)
    transitions = np.zeros((5, num_states, num_states))
    table = np.zeros((num_states, 5))
    for state, (row, col) in enumerate(world.cells):
        if world.rows[row][col] == 'G':
            transitions[:, state, state] = 1.0
            table[state, :] = rewards.goal
            continue
        transitions[NOOP, state, state] = 1.0
        for heading in HEADINGS:
            transitions[heading, state, state] += noise.stay
            table[state, heading] = rewards.step
            intended = 1.0 - noise.stay - noise.drift_left - noise.drift_right
            for direction, probability in (
                (heading, intended),
                (LEFT_OF[heading], noise.drift_left),
                (RIGHT_OF[heading], noise.drift_right),
            ):
                target_row, target_col = row + HEADINGS[direction][0], col + HEADINGS[direction][1]
                inside = 0 <= target_row < world.num_rows and 0 <= target_col < world.num_cols
                if inside and world.rows[target_row][target_col] != '#':
                    transitions[heading, state, world.state_at(target_row, target_col)] += (
                        probability
                    )
                else:
                    transitions[heading, state, state] += probability
                    table[state, heading] += rewards.collision * probability
    return transitions, table


def write_map(directory: Path, document: dict, name: str = 'map.yaml') -> Path:
    path = directory / name
    path.write_text(yaml.safe_dump(document), encoding='utf-8')
    return path


def changed(**changes) -> dict:
    """VALID_MAP with top-level keys replaced (a value of None removes the key)."""
    document = {**VALID_MAP, **changes}
    return {key: value for key, value in document.items() if value is not None}


def test_open_cell_moves_and_slips_by_hand(rover_4x7):
    # (3, 0) is the bottom-left start: west is off the map, north (2, 0) and east (3, 1) are free.
    assert row_of(rover_4x7, N, 3, 0) == pytest.approx(
        {(2, 0): 0.8, (3, 0): 0.05 + 0.075, (3, 1): 0.075}
    )
    assert row_of(rover_4x7, E, 3, 0) == pytest.approx(
        {(3, 1): 0.8, (2, 0): 0.075, (3, 0): 0.05 + 0.075}
    )
    assert row_of(rover_4x7, S, 3, 0) == pytest.approx({(3, 0): 0.05 + 0.8 + 0.075, (3, 1): 0.075})
    assert row_of(rover_4x7, W, 3, 0) == pytest.approx({(3, 0): 0.05 + 0.8 + 0.075, (2, 0): 0.075})


def test_blocked_outcomes_cost_a_collision_each(rover_4x7):
    start = rover_4x7.state_at(3, 0)
    rewards = rover_4x7.model.rewards[start]
    assert rewards[N] == pytest.approx(-1.0 - 10.0 * 0.075)
    assert rewards[E] == pytest.approx(-1.0 - 10.0 * 0.075)
    assert rewards[S] == pytest.approx(-1.0 - 10.0 * (0.8 + 0.075))
    assert rewards[W] == pytest.approx(-1.0 - 10.0 * (0.8 + 0.075))
    assert rewards[NOOP] == 0.0


def test_obstacle_ahead_blocks_the_intended_move(rover_6x11):
    # East of (3, 4) is the obstacle (3, 5); its left (2, 4) and right (4, 4) are free.
    assert row_of(rover_6x11, E, 3, 4) == pytest.approx(
        {(3, 4): 0.05 + 0.8, (2, 4): 0.075, (4, 4): 0.075}
    )
    assert rover_6x11.model.rewards[rover_6x11.state_at(3, 4), E] == pytest.approx(
        -1.0 - 10.0 * 0.8
    )


def test_goal_is_absorbing_and_pays_for_every_action(rover_6x11):
    (goal,) = rover_6x11.goal_states
    assert tuple(rover_6x11.cells[goal]) == (2, 10)
    for action in range(5):
        assert row_of(rover_6x11, action, 2, 10) == {(2, 10): 1.0}
    np.testing.assert_array_equal(rover_6x11.model.rewards[goal], 100.0)


@pytest.mark.parametrize('name', ['rover_6x11', 'rover_4x7', 'counterexample'])
def test_dynamics_match_a_cell_by_cell_reference(name):
    world = load_map(MAPS / f'{name}.yaml')
    document = yaml.safe_load((MAPS / f'{name}.yaml').read_text())
    transitions, rewards = reference_dynamics(
        world, MotionNoise(**document['noise']), GridRewards(**document['rewards'])
    )
    np.testing.assert_allclose(world.model.dense_transitions(), transitions, atol=1e-15)
    np.testing.assert_allclose(world.model.rewards, rewards, atol=1e-12)


def test_every_shipped_map_loads():
    paths = sorted(MAPS.glob('*.yaml'))
    assert {path.stem for path in paths} >= {'rover_6x11', 'rover_4x7', 'counterexample'}
    for path in paths:
        world = load_map(path)
        assert world.name == path.stem
        assert world.model.action_names == ACTION_NAMES
        assert (
            world.rows[world.cells[world.start_state][0]][world.cells[world.start_state][1]] == 'S'
        )


@pytest.mark.parametrize(
    'name, states, kappa, discount, start, goal',
    [
        ('rover_6x11', 56, 6, 0.95, (3, 0), (2, 10)),
        ('rover_4x7', 24, 6, 0.95, (3, 0), (0, 6)),
        ('counterexample', 59, 3, 0.99, (2, 0), (2, 12)),
    ],
)
def test_shipped_map_sizes(name, states, kappa, discount, start, goal):
    world = load_map(MAPS / f'{name}.yaml')
    assert (world.model.num_states, world.model.num_actions) == (states, 5)
    assert (world.model.kappa, world.model.discount) == (kappa, discount)
    assert tuple(world.cells[world.start_state]) == start
    assert [tuple(world.cells[g]) for g in world.goal_states] == [goal]


def test_states_are_free_cells_in_row_major_order(rover_4x7):
    expected = [
        (r, c) for r, row in enumerate(rover_4x7.rows) for c, ch in enumerate(row) if ch != '#'
    ]
    assert [tuple(cell) for cell in rover_4x7.cells] == expected
    assert rover_4x7.model.state_names[0] == '(0,0)'


def test_noop_keeps_every_cell_in_place(rover_4x7):
    assert rover_4x7.model.noop == NOOP
    np.testing.assert_array_equal(rover_4x7.model.transitions[NOOP].toarray(), np.eye(24))
    free = np.setdiff1d(np.arange(24), rover_4x7.goal_states)
    np.testing.assert_array_equal(rover_4x7.model.rewards[free, NOOP], 0.0)


def test_map_without_goal():
    world = build_grid_world(['S..', '.#.'], PAPER_NOISE, PAPER_REWARDS, kappa=2, discount=0.9)
    assert world.goal_states.size == 0
    assert world.model.num_states == 5


def test_map_frame_positions_round_trip(rover_4x7):
    assert rover_4x7.position_of(rover_4x7.state_at(3, 0)) == (0.5, 0.5)
    assert rover_4x7.position_of(rover_4x7.state_at(0, 6)) == (6.5, 3.5)
    for state in range(rover_4x7.model.num_states):
        assert rover_4x7.state_at_position(*rover_4x7.position_of(state)) == state
    assert rover_4x7.state_at_position(0.01, 0.99) == rover_4x7.state_at(3, 0)


def test_map_frame_scales_with_cell_size(tmp_path):
    world = load_map(write_map(tmp_path, VALID_MAP))
    assert (world.num_rows, world.num_cols) == (2, 3)
    assert world.position_of(world.start_state) == (0.25, 0.75)
    assert world.state_at_position(1.4, 0.1) == world.state_at(1, 2)


@pytest.mark.parametrize(
    'call, message',
    [
        (lambda w: w.state_at(0, 4), r'cell \(0, 4\) of map .rover_4x7. is an obstacle'),
        (lambda w: w.state_at(4, 0), r'cell \(4, 0\) is outside the 4x7 map'),
        (lambda w: w.state_at_position(-0.1, 0.5), r'position \(-0.1, 0.5\) m'),
        (lambda w: w.state_at_position(4.5, 3.5), r'cell \(0, 4\) .* obstacle'),
        (lambda w: w.position_of(24), r'state must lie in \[0, 24\), got 24'),
        (
            lambda w: w.state_at_position(float('inf'), 0.5),
            r'position \(inf, 0.5\) m is not finite',
        ),
    ],
)
def test_lookups_outside_the_free_cells_are_refused(rover_4x7, call, message):
    with pytest.raises(ValueError, match=message):
        call(rover_4x7)


def test_kappa_and_discount_arguments_override_the_file():
    world = load_map(MAPS / 'rover_4x7.yaml', kappa=3, discount=0.5)
    assert (world.model.kappa, world.model.discount) == (3, 0.5)


@pytest.mark.parametrize(
    'arguments, message', [({'kappa': 0}, 'kappa'), ({'discount': 1.0}, 'discount')]
)
def test_bad_overrides_are_argument_errors_not_file_errors(arguments, message):
    with pytest.raises(ValueError, match=message) as raised:
        load_map(MAPS / 'rover_4x7.yaml', **arguments)
    assert not isinstance(raised.value, MapFileError)


@pytest.mark.parametrize(
    'document, message',
    [
        (changed(colour='red'), r'unknown key\(s\) in the map: colour'),
        (changed(kappa=None), r'missing key\(s\) in the map: kappa'),
        (changed(noise=None, rewards=None), r'missing key\(s\) in the map: noise, rewards'),
        (
            changed(noise={'stay': 0.1, 'drift_left': 0.1}),
            r'missing key\(s\) in noise: drift_right',
        ),
        (changed(noise={**VALID_MAP['noise'], 'slip': 0.1}), r'unknown key\(s\) in noise: slip'),
        (
            changed(rewards={**VALID_MAP['rewards'], 'bonus': 1.0}),
            r'unknown key\(s\) in rewards: bonus',
        ),
        (changed(noise=[0.1, 0.1, 0.1]), r'noise must be a mapping .*\[0.1, 0.1, 0.1\]'),
        (changed(grid='S.#\n..\n'), r"not rectangular: row 1 '\.\.' has 2 cells, row 0 has 3"),
        (changed(grid='S.#\n\n..G\n'), r"not rectangular: row 1 '' has 0 cells"),
        (changed(grid=''), 'at least one non-empty row'),
        (changed(grid=12), 'grid must be a block of text rows, got 12'),
        (changed(grid='..#\n..G\n'), r"exactly one start cell 'S', found 0"),
        (changed(grid='S.#\n.SG\n'), r"exactly one start cell 'S', found 2 at \(0, 0\), \(1, 1\)"),
        (changed(grid='S.#\n.xG\n'), r"unknown character 'x' at row 1, column 1"),
        (changed(grid='S.# \n..G \n'), r"unknown character ' ' at row 0, column 3"),
        (
            changed(noise={**VALID_MAP['noise'], 'stay': -0.1}),
            r'noise.stay must be a probability in \[0, 1\], got -0.1',
        ),
        (changed(noise={**VALID_MAP['noise'], 'drift_left': 1.5}), r'noise.drift_left .* got 1.5'),
        (
            changed(noise={'stay': 0.5, 'drift_left': 0.3, 'drift_right': 0.3}),
            'must not exceed 1, got 1.1',
        ),
        (
            changed(noise={**VALID_MAP['noise'], 'drift_right': 'high'}),
            "noise.drift_right must be a finite number, got 'high'",
        ),
        (
            changed(rewards={**VALID_MAP['rewards'], 'goal': float('nan')}),
            'rewards.goal must be a finite number, got nan',
        ),
        (
            changed(rewards={**VALID_MAP['rewards'], 'step': True}),
            'rewards.step must be a finite number, got True',
        ),
        (
            changed(rewards={**VALID_MAP['rewards'], 'goal': 10**400}),
            'rewards.goal must be a finite number, got 10000000000',
        ),
        (changed(cell_size=0.0), 'cell_size must be positive, got 0.0'),
        (changed(cell_size=-2), 'cell_size must be positive, got -2'),
        (changed(cell_size='1m'), "cell_size must be a finite number, got '1m'"),
        (changed(discount=1.0), r'discount must lie in \[0, 1\), got 1.0'),
        (changed(discount='high'), 'discount must be a number in'),
        (changed(kappa=0), 'kappa must be a positive integer, got 0'),
        (changed(kappa=2.5), 'kappa must be a positive integer, got 2.5'),
        (changed(name=''), "name must be a non-empty string, got ''"),
        (changed(name=7), 'name must be a non-empty string, got 7'),
        (['not', 'a', 'mapping'], r'the map must be a mapping'),
    ],
)
def test_invalid_map_files_name_the_file_and_the_bad_value(tmp_path, document, message):
    path = write_map(tmp_path, document)
    with pytest.raises(MapFileError, match=message) as raised:
        load_map(path)
    assert str(raised.value).startswith(f'{path}: ')


@pytest.mark.parametrize(
    'content, message',
    [(b'name: [unclosed\n', 'not valid YAML'), (b'name: caf\xe9\n', 'not UTF-8 text')],
)
def test_unreadable_text_names_the_file(tmp_path, content, message):
    path = tmp_path / 'map.yaml'
    path.write_bytes(content)
    with pytest.raises(MapFileError, match=rf'^{path}: {message}'):
        load_map(path)


def test_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_map(tmp_path / 'absent.yaml')


def test_map_file_errors_are_value_errors():
    assert issubclass(MapFileError, ValueError)


def test_noise_and_rewards_validate_when_built_directly():
    with pytest.raises(ValueError, match='noise.stay'):
        MotionNoise(stay=2.0, drift_left=0.0, drift_right=0.0)
    with pytest.raises(ValueError, match='rewards.collision'):
        GridRewards(goal=1.0, step=0.0, collision=float('inf'))
    assert MotionNoise(stay=0.2, drift_left=0.3, drift_right=0.5).intended == 0.0


# Occupancy maps: a nav2 map_server map drawn by the test, 3 x 3 pixels of 0.1 m per cell.
OCCUPANCY_ORIGIN = (2.0, -1.0)
PIXELS_PER_CELL = 3


def draw_occupancy_map(directory: Path, rows, start, goal, changes=None) -> Path:
    """
    Return a psomdp map file over a map_server map of the text ``rows``.

    In the image, '#' cells get one black pixel in a white block. Start and goal are in metres;
    ``changes`` replace top-level keys.
    """
    k = PIXELS_PER_CELL
    pixels = np.full((len(rows) * k, len(rows[0]) * k), 254, dtype=np.uint8)
    for row, text in enumerate(rows):
        for col, character in enumerate(text):
            if character == '#':
                pixels[row * k + 1, col * k + 2] = 0
    (directory / 'maps').mkdir(exist_ok=True)
    Image.fromarray(pixels, mode='L').save(directory / 'maps' / 'field.pgm')
    (directory / 'maps' / 'field.yaml').write_text(
        'image: field.pgm\nresolution: 0.1\n'
        f'origin: [{OCCUPANCY_ORIGIN[0]}, {OCCUPANCY_ORIGIN[1]}, 0.0]\n'
        'negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n',
        encoding='utf-8',
    )
    document = {
        'name': 'field',
        'occupancy_map': 'maps/field.yaml',
        'cell_size': 0.3,
        'start': list(start),
        'goal': list(goal),
        'noise': {'stay': 0.05, 'drift_left': 0.075, 'drift_right': 0.075},
        'rewards': {'goal': 100.0, 'step': -1.0, 'collision': -10.0},
        'discount': 0.95,
        'kappa': 6,
        **(changes or {}),
    }
    kept = {key: value for key, value in document.items() if value is not None}
    return write_map(directory, kept)


def centre_of(row: int, col: int, num_rows: int) -> tuple:
    """Map-frame centre of cell (row, col) of a drawn occupancy map of ``num_rows`` cell rows."""
    origin_x, origin_y = OCCUPANCY_ORIGIN
    return (origin_x + 0.3 * col + 0.15, origin_y + 0.3 * (num_rows - row) - 0.15)


@pytest.fixture()
def drawn_4x7(tmp_path, rover_4x7) -> GridWorld:
    """rover_4x7 drawn as an occupancy map; the goal point lies off-centre in cell (0, 6)."""
    rows = [text.replace('S', '.').replace('G', '.') for text in rover_4x7.rows]
    goal = (OCCUPANCY_ORIGIN[0] + 0.3 * 6 + 0.01, OCCUPANCY_ORIGIN[1] + 1.2 - 0.01)
    return load_map(draw_occupancy_map(tmp_path, rows, centre_of(3, 0, 4), goal))


def test_occupancy_map_gives_the_world_of_the_same_text_map(drawn_4x7, rover_4x7):
    assert drawn_4x7.rows == rover_4x7.rows
    np.testing.assert_array_equal(drawn_4x7.cells, rover_4x7.cells)
    assert drawn_4x7.start_state == rover_4x7.start_state
    assert list(drawn_4x7.goal_states) == list(rover_4x7.goal_states)
    for drawn, text in zip(drawn_4x7.model.transitions, rover_4x7.model.transitions):
        np.testing.assert_array_equal(drawn.toarray(), text.toarray())
    np.testing.assert_array_equal(drawn_4x7.model.rewards, rover_4x7.model.rewards)
    assert drawn_4x7.cell_size == pytest.approx(0.3)
    assert drawn_4x7.occupancy is not None and drawn_4x7.occupancy.values.shape == (12, 21)


def test_occupancy_map_cells_lie_on_the_pixels(drawn_4x7):
    for state, (row, col) in enumerate(drawn_4x7.cells):
        assert drawn_4x7.position_of(state) == pytest.approx(centre_of(row, col, 4))
        assert drawn_4x7.state_at_position(*centre_of(row, col, 4)) == state
    assert drawn_4x7.geometry.grid_origin == OCCUPANCY_ORIGIN
    outside = r'position \(1.99, -0.5\) m: cell \(2, -1\) is outside'
    with pytest.raises(NoFreeCellError, match=outside):
        drawn_4x7.state_at_position(1.99, -0.5)


def test_occupancy_map_overrides_and_partial_edges(tmp_path):
    # 2 x 3 cells, but the image is cut 1 pixel short on the right: the last column is unknown.
    path = draw_occupancy_map(tmp_path, ['...', '...'], centre_of(1, 0, 2), centre_of(0, 1, 2))
    image_path = tmp_path / 'maps' / 'field.pgm'
    Image.open(image_path).crop((0, 0, 8, 6)).save(image_path)
    world = load_map(path, kappa=3, discount=0.9)
    assert world.rows == ('.G#', 'S.#')
    assert (world.model.kappa, world.model.discount) == (3, 0.9)


@pytest.mark.parametrize(
    'changes, message',
    [
        (
            {'goal': [2.4, -0.85]},
            r'goal \(2.4, -0.85\) m is in obstacle cell \(3, 1\); '
            r'nearest free cell \(3, 0\), centre \(2.15, -0.85\) m',
        ),
        (
            {'start': [1.0, 0.0]},
            r'start \(1, 0\) m is outside the 4x7 grid \(x in \[2, 4.1\), y in \[-1, 0.2\) m\)',
        ),
        ({'goal': [2.15, -0.85]}, r'goal \(2.15, -0.85\) m is in the start cell \(3, 0\)'),
        ({'cell_size': 0.25}, r'cell_size 0.25 m must be a whole multiple of the map resolution'),
        ({'start': 'here'}, r"start must be \[x, y\] in metres, got 'here'"),
        ({'goal': [1.0, 'b']}, r"goal must be a finite number, got 'b'"),
        ({'grid': 'S.'}, r'unknown key\(s\) in the map: grid'),
        ({'occupancy_map': 3}, r'occupancy_map must be the path of a map_server YAML file, got 3'),
        ({'occupancy_map': 'absent.yaml'}, r'cannot read .*absent.yaml: No such file'),
        (
            {'goal': [1.0e308, 0.0]},
            r'goal \(1e\+308, 0\) m is outside the 4x7 grid '
            r'\(x in \[2, 4.1\), y in \[-1, 0.2\) m\)',
        ),
        (
            {'cell_size': 50000.0},
            r'cell_size 50000.0 m is 500000 pixels of the map resolution 0.1 m, more than the '
            r"21 pixels of the map's longer side",
        ),
    ],
)
def test_bad_occupancy_map_files_name_the_point_or_value(tmp_path, rover_4x7, changes, message):
    rows = [text.replace('S', '.').replace('G', '.') for text in rover_4x7.rows]
    rows[3] = '.#.....'
    path = draw_occupancy_map(tmp_path, rows, centre_of(3, 0, 4), centre_of(0, 6, 4), changes)
    with pytest.raises(MapFileError, match=message) as raised:
        load_map(path)
    assert str(raised.value).startswith(f'{path}: ')


def test_occupancy_map_round_trips_through_the_published_grid(drawn_4x7):
    """Map file → model → the OccupancyGrid data the rover publishes → the same cells."""
    geometry = drawn_4x7.geometry
    layer = geometry.layer(drawn_4x7.cells, np.zeros(len(drawn_4x7.cells), dtype=np.int8))
    grid_x, grid_y = geometry.grid_origin
    published = occupancy_grid_map(
        layer.ravel().tolist(),
        geometry.num_cols,
        geometry.num_rows,
        geometry.cell_size,
        (grid_x, grid_y, 0.0),
    )
    again = drawn_4x7.with_map(published)
    assert again.rows == drawn_4x7.rows
    np.testing.assert_array_equal(again.cells, drawn_4x7.cells)
    for state in range(drawn_4x7.model.num_states):
        assert again.position_of(state) == pytest.approx(drawn_4x7.position_of(state))
    np.testing.assert_array_equal(again.model.rewards, drawn_4x7.model.rewards)


def test_text_map_round_trips_through_the_published_grid(rover_6x11):
    zeros = np.zeros(len(rover_6x11.cells), dtype=np.int8)
    layer = rover_6x11.geometry.layer(rover_6x11.cells, zeros)
    published = occupancy_grid_map(layer.ravel().tolist(), 11, 6, 1.0, (0.0, 0.0, 0.0))
    assert rover_6x11.with_map(published).rows == rover_6x11.rows


def test_with_goal_moves_the_goal(rover_4x7, drawn_4x7):
    moved = rover_4x7.with_goal((3.5, 0.5))
    assert [tuple(moved.cells[goal]) for goal in moved.goal_states] == [(3, 3)]
    assert moved.rows[0] == '....#..' and moved.rows[3] == 'S..G...'
    assert moved.start_state == rover_4x7.start_state
    assert moved.model.kappa == rover_4x7.model.kappa
    drawn = drawn_4x7.with_goal(centre_of(1, 1, 4))
    assert [tuple(drawn.cells[goal]) for goal in drawn.goal_states] == [(1, 1)]
    assert drawn.geometry == drawn_4x7.geometry and drawn.occupancy is drawn_4x7.occupancy


@pytest.mark.parametrize(
    'point, message',
    [
        ((4.5, 3.5), r'goal \(4.5, 3.5\) m is in obstacle cell \(0, 4\); nearest free cell'),
        ((7.5, 0.5), r'goal \(7.5, 0.5\) m is outside the 4x7 grid'),
        ((0.5, 0.5), r'goal \(0.5, 0.5\) m is in the start cell \(3, 0\)'),
    ],
)
def test_with_goal_refuses_bad_points(rover_4x7, point, message):
    with pytest.raises(ValueError, match=message):
        rover_4x7.with_goal(point)


def test_a_map_file_that_is_a_device_is_never_read(tmp_path):
    link = tmp_path / 'map.yaml'
    link.symlink_to('/dev/zero')
    with pytest.raises(MapFileError, match=rf'^{link}: not a regular file \(a character device'):
        load_map(link)


def test_an_occupancy_map_file_that_is_a_device_is_never_read(tmp_path, rover_4x7):
    rows = [text.replace('S', '.').replace('G', '.') for text in rover_4x7.rows]
    path = draw_occupancy_map(tmp_path, rows, centre_of(3, 0, 4), centre_of(0, 6, 4))
    (tmp_path / 'maps' / 'field.yaml').unlink()
    (tmp_path / 'maps' / 'field.yaml').symlink_to('/dev/zero')
    with pytest.raises(MapFileError, match=r'field.yaml: not a regular file'):
        load_map(path)


def test_a_text_map_longer_than_the_limit_is_refused_unread(tmp_path, monkeypatch):
    path = write_map(tmp_path, VALID_MAP)
    size = path.stat().st_size
    monkeypatch.setattr('psomdp_core.files.file_schema.MAX_TEXT_BYTES', size - 1)
    with pytest.raises(MapFileError, match=rf'longer than the {size - 1} bytes'):
        load_map(path)


def test_map_server_numbers_in_a_map_file(tmp_path, rover_4x7):
    rows = [text.replace('S', '.').replace('G', '.') for text in rover_4x7.rows]
    path = draw_occupancy_map(tmp_path, rows, centre_of(3, 0, 4), centre_of(0, 6, 4))
    path.write_text(path.read_text().replace('cell_size: 0.3', 'cell_size: 3e-1'))
    assert load_map(path).rows == rover_4x7.rows


def test_a_world_too_large_to_solve_is_refused_before_it_is_built(tmp_path):
    """
    A 6000 × 6000 image of free pixels (a sparse PGM of zeros, negated) at one pixel per cell.

    36 million states need hundreds of GiB at least: refused from the free-cell count, before
    any model is built (assumes a machine with less than 400 GiB of memory).
    """
    directory = tmp_path / 'maps'
    directory.mkdir()
    header = b'P5\n6000 6000\n255\n'
    with open(directory / 'field.pgm', 'wb') as image:
        image.write(header)
        image.truncate(len(header) + 6000 * 6000)
    (directory / 'field.yaml').write_text(
        'image: field.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n'
        'negate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\n',
        encoding='utf-8',
    )
    document = {
        **{key: VALID_MAP[key] for key in ('noise', 'rewards', 'discount', 'kappa')},
        'name': 'vast',
        'occupancy_map': 'maps/field.yaml',
        'cell_size': 0.1,
        'start': [0.05, 0.05],
        'goal': [1.05, 0.05],
    }
    with pytest.raises(MapFileError, match=r"map 'vast': a grid world of 36000000 states at "
                       r'kappa \d+ \(built and solved\) needs about .* GiB, more than the'):
        load_map(write_map(tmp_path, document))


def test_the_size_check_names_the_states_and_the_memory():
    with pytest.raises(ValueError, match=r"^map 'huge': a grid world of 1000000000000 states at "
                       r'kappa 6 \(built and solved\) needs about .* GiB, more than the .* GiB'):
        check_world_size(10**12, (6,), 'huge')
    check_world_size(10**4, (6,), 'small')
    with pytest.raises(ValueError, match=r'at checkin_schedule \[3, 5\] \(built and solved\)'):
        check_world_size(10**12, (3, 5), 'huge')


def test_a_map_file_takes_a_pass_schedule_instead_of_kappa(tmp_path):
    world = load_map(write_map(tmp_path, changed(kappa=None, checkin_schedule=[4, 8, 6])))
    assert world.model.schedule == (4, 8, 6)
    one_gap = load_map(write_map(tmp_path, changed(kappa=None, checkin_schedule=[2]), 'one.yaml'))
    assert one_gap.model.schedule == (2,) and one_gap.model.kappa == 2


def test_schedule_overrides_replace_the_files_period(tmp_path):
    path = write_map(tmp_path, changed(kappa=None, checkin_schedule=[4, 8, 6]))
    assert load_map(path, kappa=3).model.schedule == (3,)
    assert load_map(MAPS / 'rover_4x7.yaml', schedule=[2, 5]).model.schedule == (2, 5)
    with pytest.raises(ValueError, match='not both') as raised:
        load_map(MAPS / 'rover_4x7.yaml', kappa=2, schedule=[2, 5])
    assert not isinstance(raised.value, MapFileError)


def test_a_schedule_world_keeps_its_schedule_with_another_goal(rover_6x11):
    scheduled = load_map(MAPS / 'rover_6x11.yaml', schedule=[3, 5])
    moved = scheduled.with_goal(rover_6x11.position_of(int(rover_6x11.goal_states[0]) - 1))
    assert moved.model.schedule == (3, 5)


@pytest.mark.parametrize(
    'document, message',
    [
        (changed(checkin_schedule=[4, 8]), r'not both: got kappa 2 and checkin_schedule \[4, 8\]'),
        (changed(kappa=None), r'missing key\(s\) in the map: kappa or checkin_schedule'),
        (changed(kappa=None, checkin_schedule=[]), r'checkin_schedule must .*, got \[\]'),
        (changed(kappa=None, checkin_schedule=[4, 0]), r'got \[4, 0\]: 0 is not one'),
        (changed(kappa=None, checkin_schedule=[4, -1]), r'got \[4, -1\]: -1 is not one'),
        (changed(kappa=None, checkin_schedule=[4, 2.5]), r'got \[4, 2.5\]: 2.5 is not one'),
        (changed(kappa=None, checkin_schedule='4,8'), r"checkin_schedule must .*, got '4,8'"),
        (changed(kappa=None, checkin_schedule=[2**62, 2**62]), r'must total at most 2\^63 - 1'),
    ],
)
def test_bad_schedules_in_map_files_name_the_file_and_the_value(tmp_path, document, message):
    path = write_map(tmp_path, document)
    with pytest.raises(MapFileError, match=message) as raised:
        load_map(path)
    assert str(raised.value).startswith(f'{path}: ')


@pytest.mark.parametrize(
    'rewards, named',
    [
        ({'goal': 1e299, 'step': -1.0, 'collision': -10.0}, r'rewards\.goal = 1e\+299'),
        (
            {'goal': 1.0, 'step': -1.7e308, 'collision': -1.7e308},
            r'\|rewards\.step\| \+ \|rewards\.collision\| = inf',
        ),
    ],
)
def test_rewards_too_large_for_the_discount_are_refused_by_key(rewards, named):
    with pytest.raises(ValueError, match=named + ' is too large for discount 0.95'):
        build_grid_world(
            ['S.G'], MotionNoise(0.0, 0.0, 0.0), GridRewards(**rewards), kappa=2, discount=0.95
        )


def test_cells_and_states_are_asked_for_by_integer_index():
    """0.5 and 1.5 raised numpy's IndexError, naming neither."""
    world = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml')
    with pytest.raises(ValueError, match='row must be an integer, got 0.5'):
        world.state_at(0.5, 0)
    with pytest.raises(ValueError, match='state must be an integer index, got float64'):
        world.position_of(1.5)
    assert world.position_of(np.int64(0)) == world.position_of(0)
