"""
The map a node plans on: map_file, kappa or checkin_schedule, discount, and the map they describe.

The default map is the package's installed copy (psomdp_ros's share directory, see
:func:`package_share`), or the source tree's when the package is not installed.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path
from typing import Optional, Sequence

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
from psomdp_core.maps.gridworld import GridWorld, load_map, MapFileError
from psomdp_core.solvers.sequences import check_codable
from psomdp_core.validation import validated_discount, validated_period
from psomdp_ros.parameters import checked_value, declare, LARGEST_INTEGER, StartupError
from rclpy.node import Node
from rclpy.parameter import Parameter

PACKAGE = 'psomdp_ros'
DEFAULT_MAP = 'rover_6x11.yaml'


def package_share() -> Path:
    """
    Return psomdp_ros's share directory: where its maps, parameter files and RViz config are.

    The ament index's (a colcon or ROS install), else the one pip installed the data files of
    the installed distribution into (``<prefix>/share/psomdp_ros`` of a plain ``pip install .``,
    ``--prefix`` or ``--user``: only ``sys.prefix`` was looked in, so a ``--user`` install did
    not find its map), else the source tree (an editable install has no data files).
    """
    try:
        return Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset (a plain venv)
        pass
    return _installed_share() or Path(__file__).resolve().parent.parent


def _installed_share() -> Optional[Path]:
    """Return the share directory of the installed distribution's data files, or None."""
    try:
        files = metadata.distribution(PACKAGE).files or ()
    except metadata.PackageNotFoundError:
        return None
    for file in files:
        if file.parts[-3:] == ('share', PACKAGE, 'package.xml'):
            marker = Path(file.locate())
            if marker.is_file():
                return marker.resolve().parent
    return None


def default_map_path() -> Path:
    """Return the path of the package's default map file."""
    return package_share() / 'config' / 'maps' / DEFAULT_MAP


MAP_PARAMETERS = ('map_file', 'kappa', 'checkin_schedule', 'discount')


def declare_map_parameters(node: Node) -> None:
    """
    Declare map_file, kappa, checkin_schedule and discount; all may change at run time.

    kappa (a period K, the schedule [K]) or checkin_schedule (the gaps between passes) replaces
    the map file's period, not both. While both are unset (an empty checkin_schedule is unset)
    the map file's period holds, and while discount is unset the map file's discount.
    The longest gap has no ceiling but the solver's own (every sequence of it must have a
    code, ``check_codable``).
    """
    default = default_map_path()
    description = f"Grid map YAML file; empty: the package's {DEFAULT_MAP}"
    declare(node, 'map_file', str(default), description, dynamic=True)
    declare(
        node,
        'kappa',
        None,
        "Check-in period κ in ticks (unset: the map's period); not with checkin_schedule",
        integer_range=(1, LARGEST_INTEGER),
        dynamic=True,
    )
    declare(
        node,
        'checkin_schedule',
        Parameter.Type.INTEGER_ARRAY,
        'Ticks between consecutive passes, repeating cyclically, phase 0 at the start '
        "(unset: the map's period); not with kappa",
        dynamic=True,
    )
    # The node's only pre-set callback: rclpy joins the lists every one of them returns.
    node.add_pre_set_parameters_callback(empty_schedule_as_integers)
    declare(
        node,
        'discount',
        None,
        "Discount factor γ per tick (unset: the map's discount)",
        float_range=(0.0, 1.0),
        constraints='0 <= discount < 1',
        dynamic=True,
    )


ARRAY_TYPES = (
    Parameter.Type.BYTE_ARRAY,
    Parameter.Type.BOOL_ARRAY,
    Parameter.Type.INTEGER_ARRAY,
    Parameter.Type.DOUBLE_ARRAY,
    Parameter.Type.STRING_ARRAY,
)


def empty_schedule_as_integers(parameters: Sequence[Parameter]) -> list:
    """
    Return ``parameters`` with an empty checkin_schedule array of any type an integer one.

    ``ros2 param set NODE checkin_schedule "[]"``, the way to unset a schedule, sends an empty
    bool array (an empty YAML list has no element type), which rclpy refused as the wrong type.
    """
    return [
        Parameter(parameter.name, Parameter.Type.INTEGER_ARRAY, [])
        if parameter.name == 'checkin_schedule'
        and parameter.type_ in ARRAY_TYPES
        and len(parameter.value) == 0
        else parameter
        for parameter in parameters
    ]


def map_from_parameters(node: Node, changed: Sequence[Parameter] = ()) -> GridWorld:
    """
    Return the map that map_file, kappa, checkin_schedule and discount describe.

    ``changed`` values replace the node's (a change being checked). It raises StartupError
    naming the parameter or file when the map cannot be loaded.
    """
    values = {name: node.get_parameter_or(name) for name in MAP_PARAMETERS}  # may be unset
    values.update((parameter.name, parameter) for parameter in changed)
    map_file, kappa, schedule, discount = (
        checked_value(node, values[name]) for name in MAP_PARAMETERS
    )
    if schedule is not None and len(schedule) == 0:
        schedule = None  # unset: at run time too, where it was refused (and kappa with it)
    path = Path(map_file).expanduser() if map_file else default_map_path()
    grid = _loaded_map(path)
    period = grid.model.schedule
    if kappa is not None or schedule is not None:
        period = _checked_period(grid, kappa, None if schedule is None else list(schedule))
    discount = grid.model.discount if discount is None else discount
    try:
        validated_discount(discount)
    except ValueError as error:  # the core's validators refuse a value with ValueError
        raise StartupError(f'parameter discount: {error}') from None
    if (period, discount) != (grid.model.schedule, grid.model.discount):
        grid = _loaded_map(path, schedule=period, discount=discount)
    node.get_logger().info(
        f'map {grid.name!r} from {path}: {grid.model.num_states} '
        f'states, {grid.model.period_label()}, discount={discount}'
    )
    if len(grid.goal_states) == 0:
        node.get_logger().warning(
            f"map {grid.name!r} has no goal cell 'G': nothing rewards reaching anywhere"
        )
    return grid


def changed_map(node: Node, parameters: Sequence[Parameter]) -> Optional[GridWorld]:
    """Return the map after a change of ``parameters``, or None if none of them is a map's."""
    changed = [parameter for parameter in parameters if parameter.name in MAP_PARAMETERS]
    return map_from_parameters(node, changed) if changed else None


def _checked_period(grid: GridWorld, kappa, schedule) -> tuple:
    """
    Return the schedule the kappa or checkin_schedule parameter gives.

    Raise StartupError naming the parameter when the value is bad.
    """
    names = ' and '.join(
        name for name, value in (('kappa', kappa), ('checkin_schedule', schedule)) if value
    )
    names = names or 'checkin_schedule'
    try:
        period = validated_period(kappa, schedule)
        check_codable(grid.model.num_actions, max(period))
    except ValueError as error:
        label = 'parameters' if ' and ' in names else 'parameter'
        raise StartupError(f'{label} {names}: {error}') from None
    return period


def _loaded_map(path: Path, **overrides) -> GridWorld:
    try:
        return load_map(path, **overrides)
    except OSError as error:
        raise StartupError(
            f'map_file {str(path)!r} cannot be read: {error.strerror or error}'
        ) from None
    except MapFileError as error:  # the message names the file
        raise StartupError(f'map_file {error}') from None
