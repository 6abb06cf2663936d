#!/usr/bin/env python3
"""
Seeded random grid maps for the map-size scaling phase of the benchmark.

A ``rows`` × ``cols`` grid gets exactly round(15% · rows · cols) obstacles drawn uniformly
(never on the start, the middle of the left edge, nor on the goal, the middle of the right
edge); a draw whose goal is not 4-connected to its start is drawn again from the next
sub-seed, so the same (rows, cols, seed) always gives the same map. The map file uses the
shipped maps' noise, rewards and γ = 0.95 (docs/maps.md).

    random_maps.py ROWS [COLS] [--seed N] [--out FILE]    (prints the map without --out)
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Sequence, Tuple

import numpy as np
from scipy import ndimage

OBSTACLE_FRACTION = 0.15
NOISE = {'stay': 0.05, 'drift_left': 0.075, 'drift_right': 0.075}
REWARDS = {'goal': 100.0, 'step': -1.0, 'collision': -10.0}
DISCOUNT = 0.95
KAPPA = 6
SEED = 1
MAX_DRAWS = 1000
FOUR_NEIGHBOURS = ndimage.generate_binary_structure(2, 1)


def bench_name(rows: int, cols: int) -> str:
    """Return the benchmark's name for a random map of this size (the seed is in its file)."""
    return f'random_{rows}x{cols}'


def start_and_goal(rows: int, cols: int) -> Tuple[Tuple[int, int], Tuple[int, int]]:
    """Return the start (middle of the left edge) and the goal (middle of the right edge)."""
    return (rows // 2, 0), (rows // 2, cols - 1)


def connected(free: np.ndarray, first: Tuple[int, int], second: Tuple[int, int]) -> bool:
    """Whether two free cells of the boolean grid ``free`` are 4-connected through free cells."""
    labels, _ = ndimage.label(free, structure=FOUR_NEIGHBOURS)
    return bool(labels[first] and labels[first] == labels[second])


def random_grid(
    rows: int, cols: int, seed: int, obstacle_fraction: float = OBSTACLE_FRACTION
) -> Tuple[str, ...]:
    """Return the map rows ('.' free, '#' obstacle, 'S' start, 'G' goal) of one seeded draw."""
    if isinstance(rows, bool) or not isinstance(rows, int) or rows < 1:
        raise ValueError(f'rows must be a positive integer, got {rows!r}')
    if isinstance(cols, bool) or not isinstance(cols, int) or cols < 2:
        raise ValueError(f'cols must be an integer of at least 2, got {cols!r}')
    if not 0.0 <= obstacle_fraction < 1.0:
        raise ValueError(f'obstacle_fraction must lie in [0, 1), got {obstacle_fraction!r}')
    start, goal = start_and_goal(rows, cols)
    count = round(obstacle_fraction * rows * cols)
    cells = np.arange(rows * cols)
    candidates = cells[
        (cells != np.ravel_multi_index(start, (rows, cols)))
        & (cells != np.ravel_multi_index(goal, (rows, cols)))
    ]
    if count > len(candidates):
        raise ValueError(
            f'{count} obstacles do not fit a {rows}x{cols} grid beside start and goal'
        )
    for draw in range(MAX_DRAWS):
        generator = np.random.default_rng([seed, rows, cols, draw])
        free = np.ones(rows * cols, dtype=bool)
        free[generator.choice(candidates, size=count, replace=False)] = False
        free = free.reshape(rows, cols)
        if connected(free, start, goal):
            characters = np.where(free, '.', '#')
            characters[start], characters[goal] = 'S', 'G'
            return tuple(''.join(row) for row in characters)
    raise ValueError(
        f'no draw of {MAX_DRAWS} connects start and goal on a {rows}x{cols} grid '
        f'with obstacle fraction {obstacle_fraction}'
    )


def map_document(grid_rows: Sequence[str], name: str) -> str:
    """Return the map YAML text (docs/maps.md) of ``grid_rows``."""

    def inline(mapping: dict) -> str:
        return '{' + ', '.join(f'{key}: {value}' for key, value in mapping.items()) + '}'

    return '\n'.join(
        [
            f'name: {name}',
            'cell_size: 1.0',
            'grid: |',
            *(f'  {row}' for row in grid_rows),
            f'noise: {inline(NOISE)}',
            f'rewards: {inline(REWARDS)}',
            f'discount: {DISCOUNT}',
            f'kappa: {KAPPA}',
            '',
        ]
    )


def write_random_map(path: Path, rows: int, cols: int, seed: int) -> Path:
    """Write the seeded rows × cols map to ``path``; returns ``path``."""
    grid_rows = random_grid(rows, cols, seed)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        map_document(grid_rows, f'{bench_name(rows, cols)}_seed{seed}'), encoding='utf-8'
    )
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('rows', type=int)
    parser.add_argument('cols', type=int, nargs='?', help='default: as many as rows')
    parser.add_argument('--seed', type=int, default=SEED, help=f"default {SEED}, the benchmark's")
    parser.add_argument('--out', type=Path, default=None, help='map file (default: stdout)')
    args = parser.parse_args(argv)
    cols = args.rows if args.cols is None else args.cols
    try:
        if args.out is None:
            name = f'{bench_name(args.rows, cols)}_seed{args.seed}'
            print(map_document(random_grid(args.rows, cols, args.seed), name), end='')
        else:
            write_random_map(args.out, args.rows, cols, args.seed)
    except ValueError as error:
        print(f'random_maps.py: error: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
