"""
Draw the crater-field occupancy maps shipped in config/maps/ (seeded: reruns write the same).

Each map is a nav2 map_server map, a trinary PGM as map_saver writes them (254 free, 205
unknown, 0 occupied) with its YAML under ``config/maps/occupancy/``, and a psomdp map file
``config/maps/<name>.yaml`` pointing at it. Craters have an occupied rim around an unknown
floor, boulders are small occupied discs, and the free ground carries faint dust that stays
free. Craters keep clear of the start and the goal, and the script checks that the goal's
planning cell is reachable from the start's.

    .venv/bin/python tools/make_crater_field.py
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Tuple

import numpy as np
from PIL import Image
from psomdp_core.maps.occupancy import load_occupancy_map
from scipy import ndimage

MAPS = Path(__file__).resolve().parent.parent / 'config' / 'maps'
RESOLUTION = 0.05  # metres per pixel
CELL_SIZE = 0.5  # metres per planning cell: 10 x 10 pixels
FREE_GREY, UNKNOWN_GREY, OCCUPIED_GREY = 254, 205, 0
DUST_GREY = 232  # p = 23/255 = 0.09 < free_thresh: still free
RIM_WIDTH = 0.15  # metres
CLEARANCE = 0.6  # metres between a crater or boulder and the start or goal
BOULDER_RADIUS = (0.1, 0.25)  # metres, smallest and largest


@dataclass(frozen=True)
class CraterField:
    """One map to draw: its size in cells, origin, start, goal (metres) and what to scatter."""

    name: str
    cells: Tuple[int, int]  # (rows, cols)
    origin: Tuple[float, float]
    start: Tuple[float, float]
    goal: Tuple[float, float]
    craters: int
    radius: Tuple[float, float]  # metres, smallest and largest
    boulders: int
    seed: int
    description: str
    kappa: int = 6
    discount: float = 0.95


FIELDS = (
    CraterField(
        name='crater_field',
        cells=(10, 20),
        origin=(-5.0, -2.5),
        start=(-4.25, -0.25),
        goal=(4.25, 1.25),
        craters=6,
        radius=(0.5, 1.1),
        boulders=6,
        seed=7,
        description='a small crater field (10 x 20 cells of 0.5 m) for quick runs',
    ),
    CraterField(
        name='crater_field_60x30',
        cells=(30, 60),
        origin=(0.0, 0.0),
        start=(1.25, 7.75),
        goal=(28.25, 6.75),
        craters=12,
        radius=(0.6, 1.6),
        boulders=30,
        seed=11,
        description='the rover-sized target: 30 x 60 cells of 0.5 m, about 1500 of them free '
        '(slow discount: the goal is worth the long way round)',
        discount=0.99,
    ),
)


def draw(field: CraterField) -> np.ndarray:
    """Return the field's grey image, row 0 at the top."""
    rng = np.random.default_rng(field.seed)
    height, width = (count * round(CELL_SIZE / RESOLUTION) for count in field.cells)
    columns, rows = np.meshgrid(np.arange(width), np.arange(height))
    x = field.origin[0] + (columns + 0.5) * RESOLUTION  # pixel centres in the map frame
    y = field.origin[1] + (height - rows - 0.5) * RESOLUTION
    image = np.full((height, width), FREE_GREY, dtype=np.uint8)
    image[rng.random((height, width)) < 0.08] = DUST_GREY
    kept_clear = (field.start, field.goal)
    scatter = ((field.radius, field.craters, True), (BOULDER_RADIUS, field.boulders, False))
    for radius_range, count, floor in scatter:
        placed = 0
        while placed < count:
            radius = rng.uniform(*radius_range)
            centre = (rng.uniform(x.min(), x.max()), rng.uniform(y.min(), y.max()))
            clearance = min(np.hypot(centre[0] - px, centre[1] - py) for px, py in kept_clear)
            if clearance < radius + CLEARANCE:
                continue
            distance = np.hypot(x - centre[0], y - centre[1])
            if floor:
                image[distance < radius - RIM_WIDTH] = UNKNOWN_GREY
                image[(distance >= radius - RIM_WIDTH) & (distance < radius)] = OCCUPIED_GREY
            else:
                image[distance < radius] = OCCUPIED_GREY
            placed += 1
    return image


def write(field: CraterField) -> None:
    occupancy_directory = MAPS / 'occupancy'
    occupancy_directory.mkdir(exist_ok=True)
    Image.fromarray(draw(field), mode='L').save(occupancy_directory / f'{field.name}.pgm')
    nav2_yaml = occupancy_directory / f'{field.name}.yaml'
    nav2_yaml.write_text(
        f'image: {field.name}.pgm\n'
        'mode: trinary\n'
        f'resolution: {RESOLUTION}\n'
        f'origin: [{field.origin[0]}, {field.origin[1]}, 0.0]\n'
        'negate: 0\n'
        'occupied_thresh: 0.65\n'
        'free_thresh: 0.196\n',
        encoding='utf-8',
    )
    (MAPS / f'{field.name}.yaml').write_text(
        f'# {field.description[0].upper()}{field.description[1:]}.\n'
        '# Drawn by tools/make_crater_field.py; the nav2 map_server map is occupancy/'
        f'{field.name}.yaml.\n'
        f'name: {field.name}\n'
        f'occupancy_map: occupancy/{field.name}.yaml   # nav2 map_server YAML, relative path\n'
        f'cell_size: {CELL_SIZE}            # metres per planning cell: 10 x 10 pixels\n'
        f'start: [{field.start[0]}, {field.start[1]}]       # metres in the map frame\n'
        f'goal: [{field.goal[0]}, {field.goal[1]}]\n'
        'noise: {stay: 0.05, drift_left: 0.075, drift_right: 0.075}\n'
        'rewards: {goal: 100.0, step: -1.0, collision: -10.0}\n'
        f'discount: {field.discount}\n'
        f'kappa: {field.kappa}\n',
        encoding='utf-8',
    )
    free, geometry = load_occupancy_map(nav2_yaml).planning_cells(CELL_SIZE)
    labels, _ = ndimage.label(free)
    start = geometry.free_cell_at(field.start, free, 'start')
    goal = geometry.free_cell_at(field.goal, free, 'goal')
    if labels[start] != labels[goal]:
        raise SystemExit(f'{field.name}: the goal cell {goal} is not reachable from {start}')
    rows, cols = free.shape
    free_count = int(free.sum())
    print(f'{field.name}: {rows} x {cols} cells, {free_count} free, start {start}, goal {goal}')


if __name__ == '__main__':
    for crater_field in FIELDS:
        write(crater_field)
