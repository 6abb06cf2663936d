"""
The map a node plans on: map_file, kappa and discount, checked, and the map they describe.

The default map is the package's installed copy (psomdp_ros's share directory), or the
source tree's when the package is not installed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
from psomdp_core.maps.gridworld import GridWorld, load_map, MapFileError
from psomdp_core.solvers.sequences import check_codable
from psomdp_core.validation import validated_discount, validated_kappa
from psomdp_ros.parameters import declare, LARGEST_INTEGER, StartupError
from rclpy.node import Node

PACKAGE = 'psomdp_ros'
DEFAULT_MAP = 'rover_6x11.yaml'


def package_share() -> Path:
    """Return psomdp_ros's installed share directory, or the source tree if not installed."""
    try:
        return Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset (a plain venv)
        return Path(__file__).resolve().parent.parent


def default_map_path() -> Path:
    return package_share() / 'config' / 'maps' / DEFAULT_MAP


def declare_map(node: Node) -> GridWorld:
    """
    Declare map_file, kappa and discount and load the map they describe.

    kappa and discount default to the map file's own values; κ has no ceiling but the
    solver's own (every κ-sequence must have a code, ``check_codable``).
    """
    default = default_map_path()
    map_file = declare(
        node, 'map_file', str(default), f"Grid map YAML file; empty: the package's {DEFAULT_MAP}"
    )
    path = Path(map_file).expanduser() if map_file else default
    grid = _loaded_map(path)
    kappa = declare(
        node,
        'kappa',
        grid.model.kappa,
        "Check-in period κ in ticks (default: the map's kappa)",
        integer_range=(1, LARGEST_INTEGER),
    )
    discount = declare(
        node,
        'discount',
        grid.model.discount,
        "Discount factor γ per tick (default: the map's discount)",
        float_range=(0.0, 1.0),
        constraints='0 <= discount < 1',
    )
    checks = (('kappa', kappa, _solvable_kappa(grid)), ('discount', discount, validated_discount))
    for name, value, check in checks:
        try:
            check(value)
        except ValueError as error:
            raise StartupError(f'parameter {name}: {error}') from None
    if (kappa, discount) != (grid.model.kappa, grid.model.discount):
        grid = _loaded_map(path, kappa=kappa, discount=discount)
    node.get_logger().info(
        f'map {grid.name!r} from {path}: {grid.model.num_states} '
        f'states, kappa={kappa}, discount={discount}'
    )
    if len(grid.goal_states) == 0:
        node.get_logger().warning(
            f"map {grid.name!r} has no goal cell 'G': nothing rewards reaching anywhere"
        )
    return grid


def _solvable_kappa(grid: GridWorld) -> Callable[[int], int]:
    def check(kappa: int) -> int:
        check_codable(grid.model.num_actions, validated_kappa(kappa))
        return kappa

    return check


def _loaded_map(path: Path, **overrides) -> GridWorld:
    try:
        return load_map(path, **overrides)
    except OSError as error:
        raise StartupError(
            f'map_file {str(path)!r} cannot be read: {error.strerror or error}'
        ) from None
    except MapFileError as error:  # the message names the file
        raise StartupError(f'map_file {error}') from None
