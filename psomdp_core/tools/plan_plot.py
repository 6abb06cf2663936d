"""
A picture of a solved policy on its map, for people who would rather look than read.

U*(s) (the optimal value at a check-in, Definition 1 and Eq. (4); for a pass schedule U_i(s)
at a check-in of the phase drawn) is drawn as a colour map over the free cells, on top of the
occupancy image when the map has one; obstacle cells are dark. Each free cell shows the first
action of its plan π(s) as an arrow (a dot for the no-op), the start and goals are marked,
and the most likely path from the start (:mod:`psomdp_core.tools.plan_path`) is drawn
through the cell centres. Everything is placed in the map frame by the map's cell geometry,
so the axes are metres as in RViz. Drawn with matplotlib's Agg canvas: no display needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Sequence, Tuple

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np
from psomdp_core.files.file_schema import PathLike
from psomdp_core.maps.gridworld import GridWorld, HEADING_OFFSETS, NOOP_ACTION
from psomdp_core.maps.occupancy import UNKNOWN
from psomdp_core.tools.plan_path import most_likely_path

FIGURE_WIDTH = 9.0  # inches
DPI = 120
UNKNOWN_GREY = 0.8  # how the occupancy image shows unknown pixels (1 white, 0 black)
LEGEND_MARGIN = 0.06  # of the figure's height kept for the legend below (matplotlib < 3.7)
DRAWN_PIXELS = 1024
"""The most pixels per side of the occupancy image as drawn (the axes are about 850 pixels
wide): a larger image is drawn in blocks of its pixels, each the shade of its darkest pixel. A
13000 × 13000 pixel map drawn whole took 12 GB, 75 bytes per pixel."""


def plot_plan(
    world: GridWorld,
    phase_values: np.ndarray,
    phase_plans: Sequence[np.ndarray],
    out: PathLike,
    phase: int = 0,
) -> None:
    """
    Draw the values and plans of schedule phase ``phase`` of ``world`` into ``out``.

    ``phase_values`` (m, S) are U_i per phase and state, ``phase_plans`` the plans (S, g_i)
    of each phase (m = 1 for a periodic model). The path starts at a check-in of ``phase``
    and follows the phases after it. The file type follows ``out``'s suffix (e.g. ``.png``).
    A suffix that names no image format raises ValueError (see :func:`plot_format`), and a
    file that cannot be written OSError.
    """
    model = world.model
    phase_values = np.asarray(phase_values, dtype=np.float64)
    shapes = [np.shape(plans) for plans in phase_plans]
    expected = [(model.num_states, gap) for gap in model.schedule]
    if phase_values.shape != (model.num_phases, model.num_states) or shapes != expected:
        raise ValueError(
            f'values and plans must have shapes (m, S) = {(model.num_phases, model.num_states)} '
            f'and (S, g_i) = {expected}, got {phase_values.shape} and {shapes}'
        )
    if not 0 <= phase < model.num_phases:
        raise ValueError(f'phase must lie in [0, {model.num_phases}), got {phase!r}')
    values = phase_values[phase]
    following = [np.asarray(plans) for plans in [*phase_plans[phase:], *phase_plans[:phase]]]
    geometry = world.geometry
    low_x, low_y = geometry.grid_origin
    grid_extent = (
        low_x,
        low_x + geometry.num_cols * geometry.cell_size,
        low_y,
        low_y + geometry.num_rows * geometry.cell_size,
    )
    aspect = geometry.num_rows / geometry.num_cols
    figure = Figure(figsize=(FIGURE_WIDTH, FIGURE_WIDTH * aspect + 1.2), layout='constrained')
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    overlay_alpha = 1.0
    if world.occupancy is not None:
        _draw_occupancy(axes, world)
        overlay_alpha = 0.65
    value_grid = np.full(geometry.shape, np.nan)
    value_grid[world.cells[:, 0], world.cells[:, 1]] = values
    image = axes.imshow(
        value_grid,
        extent=grid_extent,
        origin='upper',
        cmap='viridis',
        alpha=overlay_alpha,
        interpolation='nearest',
    )
    obstacles = np.ones(geometry.shape)
    obstacles[world.cells[:, 0], world.cells[:, 1]] = np.nan
    axes.imshow(
        obstacles,
        extent=grid_extent,
        origin='upper',
        cmap='gray',
        vmin=0.0,
        vmax=4.0,
        alpha=0.5 if world.occupancy is not None else 1.0,
        interpolation='nearest',
    )
    figure.colorbar(image, ax=axes, label='U* at a check-in', shrink=0.8)
    _draw_first_actions(axes, world, following[0])
    _draw_path_and_marks(axes, world, following)
    axes.set_xlim(grid_extent[0], grid_extent[1])
    axes.set_ylim(grid_extent[2], grid_extent[3])
    axes.set_xlabel('x (m, map frame)')
    axes.set_ylabel('y (m, map frame)')
    if model.num_phases == 1:
        period = f'κ = {model.kappa}'
    else:
        period = f'phase {phase} (gap {model.schedule[phase]}) of schedule {list(model.schedule)}'
    axes.set_title(f"{world.name}: U* and each cell's first planned action, {period}")
    _legend_below(figure)
    figure.savefig(out, dpi=DPI, format=plot_format(out))


def _legend_below(figure: Figure) -> None:
    """
    Draw the legend below the axes, outside them.

    Matplotlib 3.7 places it there in the constrained layout ('outside lower center');
    Ubuntu 24.04's 3.6 refused the location, so there it goes into the figure's bottom
    margin, which the layout keeps free for it.
    """
    try:
        figure.legend(loc='outside lower center', ncol=4, frameon=False)
    except ValueError:  # matplotlib < 3.7
        figure.get_layout_engine().set(rect=(0.0, LEGEND_MARGIN, 1.0, 1.0 - LEGEND_MARGIN))
        figure.legend(loc='lower center', ncol=4, frameon=False)


def _draw_occupancy(axes, world: GridWorld) -> None:
    """
    Draw the occupancy image in grey (free white, occupied black, unknown light grey).

    Beyond ``DRAWN_PIXELS`` pixels a side it is drawn in blocks (:func:`drawn_shade`).
    """
    occupancy = world.occupancy
    shade, block = drawn_shade(occupancy.values)
    height = occupancy.values.shape[0]
    left, bottom = occupancy.origin
    size = occupancy.resolution
    top = bottom + height * size  # the blocks start at the image's top-left pixel
    extent = (left, left + shade.shape[1] * block * size, top - shade.shape[0] * block * size, top)
    axes.imshow(
        shade,
        extent=extent,
        origin='upper',
        cmap='gray',
        vmin=0.0,
        vmax=1.0,
        interpolation='nearest',
    )


def drawn_shade(values: np.ndarray) -> Tuple[np.ndarray, int]:
    """
    Return the shades to draw of occupancy ``values`` (H, W) and the pixels a side of each.

    Each shade is that of the darkest pixel of a block of b × b pixels from the top-left one,
    b the least with at most ``DRAWN_PIXELS`` blocks a side: an occupied pixel stays visible
    however large the map. The blocks past the image's edge are padded with free pixels.
    """
    height, width = values.shape
    block = max(1, -(-max(height, width) // DRAWN_PIXELS))
    if block == 1:
        return _shade(values), 1
    rows, cols = -(-height // block), -(-width // block)
    shade = np.empty((rows, cols), dtype=np.float32)
    padded = np.ones((block, cols * block), dtype=np.float32)
    for row in range(rows):  # a strip of pixel rows at a time: a few bytes per pixel at most
        strip = _shade(values[row * block: (row + 1) * block])
        padded[:] = 1.0
        padded[: strip.shape[0], :width] = strip
        shade[row] = padded.reshape(block, cols, block).min(axis=(0, 2))
    return shade, block


def _shade(values: np.ndarray) -> np.ndarray:
    """Return the grey of each occupancy value: 1 − value/100, ``UNKNOWN_GREY`` for unknown."""
    values = np.asarray(values, dtype=np.float32)
    return np.where(values == UNKNOWN, np.float32(UNKNOWN_GREY), 1.0 - values / 100.0)


def _draw_first_actions(axes, world: GridWorld, plans: np.ndarray) -> None:
    """Draw an arrow per free non-goal cell for its first action, a dot for the no-op."""
    moving = np.setdiff1d(np.arange(world.model.num_states), world.goal_states)
    first = plans[moving, 0]
    centres = world.geometry.centres(world.cells[moving])
    heading = first != NOOP_ACTION
    offsets = HEADING_OFFSETS[first[heading]]
    length = 0.6 * world.cell_size
    axes.quiver(
        centres[heading, 0] - 0.5 * length * offsets[:, 1],
        centres[heading, 1] + 0.5 * length * offsets[:, 0],
        length * offsets[:, 1],
        -length * offsets[:, 0],
        angles='xy',
        scale_units='xy',
        scale=1.0,
        color='white',
        edgecolor='black',
        linewidth=0.4,
        width=0.003,
        headwidth=3.5,
        headlength=3.5,
        headaxislength=3.0,
    )
    axes.plot(centres[~heading, 0], centres[~heading, 1], '.', color='white', markersize=3)


def _draw_path_and_marks(axes, world: GridWorld, phase_plans: List[np.ndarray]) -> None:
    """
    Draw the most likely path from the start, and the start and goal cells.

    ``phase_plans`` are the plans of consecutive phases, the first at the start's check-in.
    """
    model = world.model
    path = most_likely_path(model, phase_plans, world.start_state, periods=model.num_states)
    points = world.geometry.centres(world.cells[path])
    gaps = [phase_plans[period % len(phase_plans)].shape[1] for period in range(len(path))]
    checkin_steps = np.cumsum([0, *gaps])
    checkin_steps = checkin_steps[checkin_steps < len(path)]
    axes.plot(
        points[:, 0],
        points[:, 1],
        '-',
        color='orangered',
        linewidth=2.0,
        label='most likely path',
    )
    checkins = points[checkin_steps]
    axes.plot(
        checkins[:, 0],
        checkins[:, 1],
        'o',
        color='orangered',
        markeredgecolor='black',
        markersize=7,
        label='expected check-ins',
    )
    start = world.geometry.centres(world.cells[world.start_state])
    axes.plot(
        start[:, 0],
        start[:, 1],
        's',
        color='deepskyblue',
        markeredgecolor='black',
        markersize=11,
        label='start',
    )
    if len(world.goal_states):
        goals = world.geometry.centres(world.cells[world.goal_states])
        axes.plot(
            goals[:, 0],
            goals[:, 1],
            '*',
            color='gold',
            markeredgecolor='black',
            markersize=16,
            label='goal',
        )


def plot_format(out: PathLike) -> str:
    """Return the image format that ``out``'s suffix names, or raise ValueError naming it."""
    formats = FigureCanvasAgg(Figure()).get_supported_filetypes()
    suffix = Path(out).suffix.lower().lstrip('.')
    if suffix not in formats:
        raise ValueError(
            f'cannot write {out}: the suffix must name an image format '
            f"({', '.join('.' + name for name in sorted(formats))}), got {suffix or 'none'!r}"
        )
    return suffix
