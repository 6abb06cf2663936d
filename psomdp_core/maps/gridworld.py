"""
Grid-world navigation PSO-MDPs (the paper's rover maps, Fig. 3, and its counterexample, Fig. 2).

A map is a rectangle of cells: ``.`` free, ``#`` obstacle, ``G`` goal, ``S`` the start
(a free cell). The states are the non-obstacle cells in row-major order. The actions are
the headings N, E, S, W and a no-op. A move reaches the intended neighbour with
probability ``1 − stay − drift_left − drift_right``, stays put with probability ``stay``
and slips one cell perpendicular to the heading, to its left or right, with
``drift_left`` / ``drift_right``. An outcome that would enter an obstacle or leave the map
leaves the rover in place and costs ``collision`` on top of ``step``, so
``R(s, a) = step + collision · P(blocked | s, a)``. The no-op keeps a non-goal cell in
place with reward 0. Goal cells are absorbing and pay ``goal`` for every action.

A map file gives the cells either as text (``grid``) or as a nav2 map_server occupancy map
(``occupancy_map``, :mod:`psomdp_core.maps.occupancy`) with the start and goal in metres; both
build the same kind of world. Map frame: x along the columns, y up, grid row 0 the top row;
a text map's lower-left corner is the origin, an occupancy map's cells lie where its pixels
do (:mod:`psomdp_core.maps.cell_geometry`).

A world's size is checked before it is built: its number of states against the memory that
building it (:data:`WORLD_BYTES_PER_STATE`) and the least solve of it
(:mod:`psomdp_core.solvers.problem_size`) need, so an unsolvable map is refused in a moment
with one line naming the states and the memory, not after minutes of building.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import numbers
from pathlib import Path
from typing import Mapping, Optional, Sequence, Tuple

import numpy as np
from psomdp_core.files.file_schema import check_keys, PathLike, read_yaml
from psomdp_core.maps.cell_geometry import CellGeometry
from psomdp_core.maps.occupancy import load_occupancy_map, OccupancyMap
from psomdp_core.model import check_reward_range, PSOMDP
from psomdp_core.solvers.problem_size import check_problem_size
from psomdp_core.validation import (
    is_finite_real,
    validated_discount,
    validated_indices,
    validated_period,
)
import scipy.sparse as sp

ACTION_NAMES = ('N', 'E', 'S', 'W', 'noop')
NOOP_ACTION = 4
HEADING_OFFSETS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]])  # (Δrow, Δcol) of N, E, S, W

FREE, OBSTACLE, GOAL, START = '.', '#', 'G', 'S'
MAP_CHARACTERS = FREE + OBSTACLE + GOAL + START

MAP_KEYS = ('name', 'cell_size', 'grid', 'noise', 'rewards', 'discount')
OCCUPANCY_MAP_KEYS = (
    'name',
    'occupancy_map',
    'cell_size',
    'start',
    'goal',
    'noise',
    'rewards',
    'discount',
)
PERIOD_KEYS = ('kappa', 'checkin_schedule')
"""A map gives one of these: the check-in period, or the pass schedule (cyclic gaps)."""
NOISE_KEYS = ('stay', 'drift_left', 'drift_right')
WORLD_BYTES_PER_STATE = 1500  # peak memory of building a grid world, per state (measured: 1300)
REWARD_KEYS = ('goal', 'step', 'collision')


class MapFileError(ValueError):
    """
    Raised for a map file that cannot be read as a grid world.

    The message names the file and the bad value.
    """


class NoFreeCellError(ValueError):
    """Raised for a cell or point that is no state of the map: outside it, or on an obstacle."""


@dataclass(frozen=True)
class MotionNoise:
    """How a move goes astray: stays put, or slips perpendicular to its heading."""

    stay: float
    drift_left: float
    drift_right: float

    def __post_init__(self) -> None:
        for key in NOISE_KEYS:
            probability = getattr(self, key)
            _validated_real(probability, f'noise.{key}')
            if not 0.0 <= probability <= 1.0:
                raise ValueError(
                    f'noise.{key} must be a probability in [0, 1], got {probability!r}'
                )
        total = self.stay + self.drift_left + self.drift_right
        if total > 1.0:
            raise ValueError(
                'noise.stay + noise.drift_left + noise.drift_right must not exceed 1, got '
                f'{total!r}'
            )

    @property
    def intended(self) -> float:
        """Return the probability that a move reaches the intended neighbour (if it is free)."""
        return max(0.0, 1.0 - self.stay - self.drift_left - self.drift_right)


@dataclass(frozen=True)
class GridRewards:
    """Rewards: ``goal`` for an action at a goal, ``step`` per move, ``collision`` per block."""

    goal: float
    step: float
    collision: float

    def __post_init__(self) -> None:
        for key in REWARD_KEYS:
            _validated_real(getattr(self, key), f'rewards.{key}')

    def check_range(self, discount: float) -> None:
        """
        Raise ValueError if a cell's reward may be too large for ``discount``.

        A move's reward is at most ``|step| + |collision|`` in size, a goal's ``|goal|``
        (:func:`~psomdp_core.model.check_reward_range`).
        """
        check_reward_range(self.goal, discount, 'rewards.goal')
        check_reward_range(
            abs(self.step) + abs(self.collision), discount, '|rewards.step| + |rewards.collision|'
        )


@dataclass(frozen=True, eq=False)
class GridWorld:
    """
    A grid map together with its PSO-MDP.

    ``cells[s]`` is the (row, col) of state s. The no-op is ``model.noop``
    (``NOOP_ACTION``): it keeps every cell in place, with reward 0 except at a goal.
    ``geometry`` places the cells in the map frame; ``occupancy`` is the occupancy map the
    cells were made from (None for a text map). ``noise`` and ``rewards`` are kept so that
    the same world can be rebuilt with another goal or on another map. ``sources`` are the
    files a world read by :func:`load_map` came from: its map file, and an occupancy map's
    YAML and image (none for a world built otherwise).
    """

    name: str
    rows: Tuple[str, ...]
    cells: np.ndarray
    start_state: int
    goal_states: np.ndarray
    model: PSOMDP
    noise: MotionNoise
    rewards: GridRewards
    geometry: CellGeometry
    occupancy: Optional[OccupancyMap] = None
    sources: Tuple[Path, ...] = ()
    _state_grid: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        state_grid = _state_grid((len(self.rows), len(self.rows[0])), self.cells)
        for array in (self.cells, self.goal_states, state_grid):
            array.setflags(write=False)
        object.__setattr__(self, '_state_grid', state_grid)

    @property
    def cell_size(self) -> float:
        """Return the side of a cell in metres."""
        return self.geometry.cell_size

    @property
    def num_rows(self) -> int:
        """Return the number of rows of the map."""
        return self._state_grid.shape[0]

    @property
    def num_cols(self) -> int:
        """Return the number of columns of the map."""
        return self._state_grid.shape[1]

    def state_at(self, row: int, col: int) -> int:
        """
        Return the state of cell (row, col).

        Raise NoFreeCellError if the cell is off the map or an obstacle, ValueError if ``row``
        or ``col`` is no integer.
        """
        for name, index in (('row', row), ('col', col)):
            if isinstance(index, bool) or not isinstance(index, numbers.Integral):
                raise ValueError(f'{name} must be an integer, got {index!r}')
        if not (0 <= row < self.num_rows and 0 <= col < self.num_cols):
            raise NoFreeCellError(
                f'cell ({row}, {col}) is outside the '
                f'{self.num_rows}x{self.num_cols} map {self.name!r}'
            )
        state = int(self._state_grid[row, col])
        if state < 0:
            raise NoFreeCellError(f'cell ({row}, {col}) of map {self.name!r} is an obstacle')
        return state

    def placement(self) -> bytes:
        """
        Return where the states lie, as bytes: every state's (row, col) and cell centre (x, y).

        Two worlds of one model whose cells lie elsewhere (a map grown by a border, or moved)
        differ here; the nodes' model identity covers it
        (:meth:`~psomdp_core.execution.checkin_protocol.ModelIdentity.of_world`): check-ins
        name cells by (row, col).
        """
        centres = self.geometry.centres(self.cells)
        cells = np.ascontiguousarray(self.cells, dtype=np.int64)
        return cells.tobytes() + np.ascontiguousarray(centres, dtype=np.float64).tobytes()

    def position_of(self, state: int) -> Tuple[float, float]:
        """Return the map-frame (x, y) in metres of the centre of ``state``'s cell."""
        state = int(validated_indices(np.array([state]), len(self.cells), 'state')[0])
        x, y = self.geometry.centres(self.cells[state])[0]
        return (float(x), float(y))

    def state_at_position(self, x: float, y: float) -> int:
        """
        Return the state whose cell contains the map-frame point (x, y) in metres.

        Raise NoFreeCellError when that cell is outside the map or an obstacle.
        """
        row, col = self.geometry.cell_at(x, y)
        try:
            return self.state_at(row, col)
        except NoFreeCellError as error:
            raise NoFreeCellError(f'position ({x}, {y}) m: {error}') from None

    def with_goal(self, point: Tuple[float, float]) -> 'GridWorld':
        """
        Return the same world with its goal moved to the cell holding the map-frame ``point``.

        Raise ValueError naming the point and the nearest free cell when it is off the map or
        on an obstacle, and when it is the start cell.
        """
        free = self._state_grid >= 0
        rows = _cells_with_marks(free, self.geometry, self._start_point(), [point])
        return _text_world(self, rows)

    def with_map(
        self,
        occupancy: OccupancyMap,
        start: Optional[Tuple[float, float]] = None,
        goals: Optional[Sequence[Tuple[float, float]]] = None,
    ) -> 'GridWorld':
        """
        Return the same world (noise, rewards, κ, γ, cell size) on the occupancy map ``occupancy``.

        The start and goals are the cells holding the map-frame points ``start`` and
        ``goals``, by default this world's start and goal cell centres. ValueError names a
        point off the map or on an obstacle and the nearest free cell; MemoryRefusalError (a
        ValueError) a map whose world could not be built and solved in the available memory.
        """
        free, geometry = occupancy.planning_cells(self.cell_size)
        check_world_size(int(np.count_nonzero(free)), self.model.schedule, self.name)
        start = self._start_point() if start is None else start
        goals = [self.position_of(goal) for goal in self.goal_states] if goals is None else goals
        rows = _cells_with_marks(free, geometry, start, goals)
        return _text_world(self, rows, geometry=geometry, occupancy=occupancy)

    def _start_point(self) -> Tuple[float, float]:
        return self.position_of(self.start_state)


def build_grid_world(
    rows: Sequence[str],
    noise: MotionNoise,
    rewards: GridRewards,
    kappa: Optional[int],
    discount: float,
    name: str = 'grid',
    cell_size: float = 1.0,
    geometry: Optional[CellGeometry] = None,
    occupancy: Optional[OccupancyMap] = None,
    schedule: Optional[Sequence[int]] = None,
) -> GridWorld:
    """
    Return the grid world of the text ``rows`` (one string per map row, top row first).

    ``geometry`` places the cells in the map frame (default: squares of ``cell_size`` from
    the origin; when given, ``cell_size`` is ignored); ``occupancy`` is the occupancy map
    the rows were made from, if any. Check-ins come every ``kappa`` ticks, or after the
    gaps of ``schedule`` (then ``kappa`` is None).
    """
    rows = _validated_rows(rows)
    rewards.check_range(validated_discount(discount))
    states = sum(len(row) - row.count(OBSTACLE) for row in rows)
    check_world_size(states, validated_period(kappa, schedule), name)
    if geometry is None:
        _validated_real(cell_size, 'cell_size')
        if not cell_size > 0.0:
            raise ValueError(f'cell_size must be positive, got {cell_size!r}')
        geometry = CellGeometry.squares(len(rows), len(rows[0]), cell_size)
    elif geometry.shape != (len(rows), len(rows[0])):
        raise ValueError(
            f'geometry of {geometry.shape} cells for a grid of {len(rows)}x{len(rows[0])}'
        )
    characters = np.array([list(row) for row in rows])
    cells = np.argwhere(characters != OBSTACLE)
    state_characters = characters[cells[:, 0], cells[:, 1]]
    goal_mask = state_characters == GOAL
    transitions, reward_table = _grid_dynamics(
        _state_grid(characters.shape, cells), cells, goal_mask, noise, rewards
    )
    model = PSOMDP(
        transitions,
        reward_table,
        kappa=kappa,
        discount=discount,
        noop=NOOP_ACTION,
        state_names=[f'({row},{col})' for row, col in cells],
        action_names=ACTION_NAMES,
        schedule=schedule,
    )
    return GridWorld(
        name=str(name),
        rows=rows,
        cells=cells,
        start_state=int(np.flatnonzero(state_characters == START)[0]),
        goal_states=np.flatnonzero(goal_mask),
        model=model,
        noise=noise,
        rewards=rewards,
        geometry=geometry,
        occupancy=occupancy,
    )


def occupancy_world(
    occupancy: OccupancyMap,
    cell_size: float,
    start: Tuple[float, float],
    goal: Tuple[float, float],
    noise: MotionNoise,
    rewards: GridRewards,
    kappa: Optional[int],
    discount: float,
    name: str = 'grid',
    schedule: Optional[Sequence[int]] = None,
) -> GridWorld:
    """
    Return the grid world of an occupancy map.

    The cells are ``cell_size`` metres wide, ``start`` and ``goal`` are map-frame points in
    metres, and check-ins come every ``kappa`` ticks or after the gaps of ``schedule``.

    ValueError names a cell size that is not a whole number of pixels, and a start or goal
    off the map or in an obstacle cell (with the nearest free cell); MemoryRefusalError (a
    ValueError) names a world too large to build and solve in the available memory.
    """
    free, geometry = occupancy.planning_cells(cell_size)
    check_world_size(int(np.count_nonzero(free)), validated_period(kappa, schedule), name)
    rows = _cells_with_marks(free, geometry, start, [goal])
    return build_grid_world(
        rows,
        noise,
        rewards,
        kappa,
        discount,
        name,
        geometry=geometry,
        occupancy=occupancy,
        schedule=schedule,
    )


def check_world_size(num_states: int, schedule: Sequence[int], name: str) -> None:
    """
    Raise MemoryRefusalError unless a grid world of ``num_states`` states can be built and solved.

    ``schedule`` holds the gaps between check-ins ((κ,) for a period). The size is checked
    against the available memory before anything is built; the error names the map, the
    states, the estimate and the limit.
    """
    period = f'kappa {schedule[0]}' if len(schedule) == 1 else f'checkin_schedule {list(schedule)}'
    check_problem_size(
        num_states,
        len(ACTION_NAMES),
        schedule,
        f'map {name!r}: a grid world of {num_states} states at {period} (built and solved)',
        extra_bytes=WORLD_BYTES_PER_STATE * num_states,
    )


def load_map(
    path: PathLike,
    kappa: Optional[int] = None,
    discount: Optional[float] = None,
    schedule: Optional[Sequence[int]] = None,
) -> GridWorld:
    """
    Return the grid world of a map YAML file; the arguments given override the file's values.

    ``kappa`` or ``schedule`` (not both) replaces the file's ``kappa`` or
    ``checkin_schedule``. Raises MapFileError for a file that is not a valid map (also when
    its occupancy map cannot be read or its world would not fit in memory), ValueError for a
    bad override, OSError when the map file itself cannot be read.
    """
    path = Path(path)
    overrides = {}
    if kappa is not None or schedule is not None:
        overrides.update(_period_arguments(validated_period(kappa, schedule)))
    if discount is not None:
        overrides['discount'] = validated_discount(discount)
    try:
        document = read_yaml(path)
    except ValueError as error:
        raise MapFileError(f'{path}: {error}') from None
    try:
        if isinstance(document, Mapping) and 'occupancy_map' in document:
            arguments = _occupancy_map_arguments(document, path.parent)
            world = occupancy_world(**{**arguments, **overrides})
        else:
            world = build_grid_world(**{**_map_arguments(document), **overrides})
    except ValueError as error:
        raise MapFileError(f'{path}: {error}') from None
    except OSError as error:  # the occupancy map or its image
        reason = error.strerror or error
        raise MapFileError(f'{path}: cannot read {error.filename}: {reason}') from None
    occupancy_files = () if world.occupancy is None else world.occupancy.sources
    return replace(world, sources=(path, *occupancy_files))


def _map_arguments(document: object) -> dict:
    """Return the build_grid_world arguments of a parsed map document, checking its schema."""
    section = _validated_section(document, 'the map', MAP_KEYS, PERIOD_KEYS)
    grid = section['grid']
    if not isinstance(grid, str):
        raise ValueError(f'grid must be a block of text rows, got {grid!r}')
    return dict(rows=grid.splitlines(), cell_size=section['cell_size'], **_world_settings(section))


def _occupancy_map_arguments(document: Mapping, directory: Path) -> dict:
    """Return the occupancy_world arguments of a parsed map document with an ``occupancy_map``."""
    section = _validated_section(document, 'the map', OCCUPANCY_MAP_KEYS, PERIOD_KEYS)
    reference = section['occupancy_map']
    if not isinstance(reference, str) or not reference:
        raise ValueError(
            f'occupancy_map must be the path of a map_server YAML file, got {reference!r}'
        )
    return dict(
        occupancy=load_occupancy_map(directory / reference),
        cell_size=section['cell_size'],
        start=_validated_point(section['start'], 'start'),
        goal=_validated_point(section['goal'], 'goal'),
        **_world_settings(section),
    )


def _world_settings(section: Mapping) -> dict:
    """
    Return the keys both kinds of map file share.

    They are the name, noise, rewards, discount, and kappa or checkin_schedule (the gaps).
    """
    name = section['name']
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f'name must be a non-empty string, got {name!r}')
    noise = _validated_section(section['noise'], 'noise', NOISE_KEYS)
    rewards = _validated_section(section['rewards'], 'rewards', REWARD_KEYS)
    if not any(key in section for key in PERIOD_KEYS):
        raise ValueError(f'missing key(s) in the map: {" or ".join(PERIOD_KEYS)}')
    schedule = validated_period(section.get('kappa'), section.get('checkin_schedule'))
    return {
        'noise': MotionNoise(**noise),
        'rewards': GridRewards(**rewards),
        'discount': validated_discount(section['discount']),
        'name': name,
        **_period_arguments(schedule),
    }


def _period_arguments(schedule: Tuple[int, ...]) -> dict:
    """Return a schedule as the ``kappa`` and ``schedule`` arguments of the world builders."""
    if len(schedule) == 1:
        return {'kappa': schedule[0], 'schedule': None}
    return {'kappa': None, 'schedule': schedule}


def _validated_point(point: object, what: str) -> Tuple[float, float]:
    if isinstance(point, (str, bytes)) or not isinstance(point, Sequence) or len(point) != 2:
        raise ValueError(f'{what} must be [x, y] in metres, got {point!r}')
    for value in point:
        _validated_real(value, what)
    return (float(point[0]), float(point[1]))


def _cells_with_marks(
    free: np.ndarray,
    geometry: CellGeometry,
    start: Tuple[float, float],
    goals: Sequence[Tuple[float, float]],
) -> list:
    """Return text rows of the free-cell mask, with S and G at the start and goal cells."""
    characters = np.where(free, FREE, OBSTACLE)
    start_cell = geometry.free_cell_at(start, free, 'start')
    for goal in goals:
        goal_cell = geometry.free_cell_at(goal, free, 'goal')
        if goal_cell == start_cell:
            raise ValueError(
                f'goal ({goal[0]:g}, {goal[1]:g}) m is in the start cell {start_cell}'
            )
        characters[goal_cell] = GOAL
    characters[start_cell] = START
    return [''.join(row) for row in characters]


def _text_world(world: GridWorld, rows: list, **placement) -> GridWorld:
    """
    Return a world with ``world``'s settings on the text ``rows``.

    It is placed like ``world`` unless ``placement`` says otherwise.
    """
    placement = {'geometry': world.geometry, 'occupancy': world.occupancy, **placement}
    model = world.model
    return build_grid_world(
        rows,
        world.noise,
        world.rewards,
        discount=model.discount,
        name=world.name,
        **_period_arguments(model.schedule),
        **placement,
    )


def _validated_section(
    section: object, what: str, keys: Tuple[str, ...], optional: Tuple[str, ...] = ()
) -> Mapping:
    if not isinstance(section, Mapping):
        raise ValueError(f'{what} must be a mapping with keys {", ".join(keys)}, got {section!r}')
    check_keys(section, required=keys, optional=optional, what=what)
    return section


def _validated_real(value: object, what: str) -> None:
    if not is_finite_real(value):
        raise ValueError(f'{what} must be a finite number, got {value!r}')


def _validated_rows(rows: Sequence[str]) -> Tuple[str, ...]:
    rows = tuple(rows)
    if not any(rows):
        raise ValueError('grid must have at least one non-empty row')
    for index, row in enumerate(rows):
        if len(row) != len(rows[0]):
            raise ValueError(
                f'grid is not rectangular: row {index} {row!r} has '
                f'{len(row)} cells, row 0 has {len(rows[0])}'
            )
        for col, character in enumerate(row):
            if character not in MAP_CHARACTERS:
                raise ValueError(
                    f'unknown character {character!r} at row {index}, column {col} '
                    f'(allowed: {" ".join(MAP_CHARACTERS)})'
                )
    starts = [
        (index, col)
        for index, row in enumerate(rows)
        for col, character in enumerate(row)
        if character == START
    ]
    if len(starts) != 1:
        where = ' at ' + ', '.join(f'({row}, {col})' for row, col in starts) if starts else ''
        raise ValueError(
            f'grid must have exactly one start cell {START!r}, found {len(starts)}{where}'
        )
    return rows


def _grid_dynamics(
    state_grid: np.ndarray,
    cells: np.ndarray,
    goal_mask: np.ndarray,
    noise: MotionNoise,
    rewards: GridRewards,
) -> Tuple[list, np.ndarray]:
    """Return the per-action CSR transitions and the (S, A) reward table of the grid world."""
    num_states = len(cells)
    num_headings = len(HEADING_OFFSETS)
    states = np.arange(num_states)
    moving = states[~goal_mask]
    goals = states[goal_mask]
    # neighbours[d, i]: the state one step in direction d from moving state i, -1 if blocked.
    neighbours = np.stack(
        [_neighbour_states(state_grid, cells[moving], offset) for offset in HEADING_OFFSETS]
    )
    headings = np.arange(num_headings)
    directions = (headings[:, None] + np.array([0, -1, 1])) % num_headings  # intended, left, right
    probabilities = np.array([noise.intended, noise.drift_left, noise.drift_right])
    outcomes = neighbours[directions]  # (heading, outcome, moving state)
    blocked = outcomes < 0
    blocked_probability = np.einsum('k,hkm->hm', probabilities, blocked)
    # Rows of the (headings·S, S) stack: heading h, state s is row h·S + s.
    sources = [np.repeat(headings * num_states, moving.size) + np.tile(moving, num_headings)] * (
        1 + len(probabilities)
    )
    targets = [np.tile(moving, num_headings)] + [
        np.where(blocked[:, k], moving, outcomes[:, k]).ravel() for k in range(len(probabilities))
    ]
    weights = [np.full(num_headings * moving.size, noise.stay)] + [
        np.full(num_headings * moving.size, probability) for probability in probabilities
    ]
    sources.append(np.repeat(headings * num_states, goals.size) + np.tile(goals, num_headings))
    targets.append(np.tile(goals, num_headings))
    weights.append(np.ones(num_headings * goals.size))
    stacked = sp.csr_matrix(
        (np.concatenate(weights), (np.concatenate(sources), np.concatenate(targets))),
        shape=(num_headings * num_states, num_states),
    )
    transitions = [
        stacked[heading * num_states: (heading + 1) * num_states] for heading in headings
    ]
    transitions.append(sp.identity(num_states, format='csr'))
    reward_table = np.zeros((num_states, len(ACTION_NAMES)))
    reward_table[goals, :] = rewards.goal
    reward_table[moving, :num_headings] = (
        rewards.step + rewards.collision * blocked_probability
    ).T
    return transitions, reward_table


def _neighbour_states(state_grid: np.ndarray, cells: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """
    Return the state of the cell at ``offset`` from each of ``cells``.

    The state is -1 where that cell is off the map or on an obstacle.
    """
    neighbours = cells + offset
    inside = np.all((neighbours >= 0) & (neighbours < state_grid.shape), axis=1)
    states = np.full(len(cells), -1, dtype=np.int64)
    states[inside] = state_grid[neighbours[inside, 0], neighbours[inside, 1]]
    return states


def _state_grid(shape: Tuple[int, int], cells: np.ndarray) -> np.ndarray:
    """Return the (rows, cols) array of the state of each cell, -1 on obstacles."""
    state_grid = np.full(shape, -1, dtype=np.int64)
    state_grid[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    return state_grid
