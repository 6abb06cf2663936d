"""
What both nodes share: the map parameters, declared parameters that fail cleanly, and ``main``.

A bad parameter or file raises :class:`StartupError` from the node's constructor; ``run``
logs its message as one error line and returns exit code 1. A SIGINT or SIGTERM while the
node starts (a long solve) stops it at once, with exit code 0.
"""

from __future__ import annotations

import faulthandler
import numbers
import os
from pathlib import Path
import secrets
import shutil
import signal
import subprocess
import sys
from typing import Callable, Optional, Sequence

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from psomdp_core.maps.gridworld import GridWorld, load_map
from psomdp_core.maps.live_world import LiveWorld
from psomdp_core.maps.occupancy import DEFAULT_FREE_THRESH
from psomdp_core.solvers.sequences import check_codable
from psomdp_core.validation import validated_discount, validated_kappa
from psomdp_ros import topics
from psomdp_ros.topics import OFFERED_LEASE_SECONDS
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.signals import install_signal_handlers, SignalHandlerOptions

PACKAGE = 'psomdp_ros'
DEFAULT_MAP = 'rover_6x11.yaml'
LARGEST_INTEGER = 2**63 - 1  # of an integer parameter


class StartupError(Exception):
    """A node cannot start: a bad parameter or file. The message is one line for the log."""


def package_share() -> Path:
    """Return psomdp_ros's installed share directory, or the source tree if not installed."""
    try:
        return Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset (a plain venv)
        return Path(__file__).resolve().parent.parent


def default_map_path() -> Path:
    return package_share() / 'config' / 'maps' / DEFAULT_MAP


def declare(
    node: Node,
    name: str,
    default,
    description: str,
    integer_range: Optional[Sequence[int]] = None,
    float_range: Optional[Sequence[float]] = None,
    constraints: str = '',
):
    """
    Declare a read-only parameter with its descriptor; its value (StartupError if rejected).

    A double parameter also takes an integer (``tick_period:=1``), as users type it.
    """
    descriptor = ParameterDescriptor(
        description=description, read_only=True, additional_constraints=constraints
    )
    if integer_range is not None:
        descriptor.integer_range = [
            IntegerRange(from_value=integer_range[0], to_value=integer_range[1], step=1)
        ]
    if float_range is not None:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float_range[0], to_value=float_range[1])
        ]
    descriptor.dynamic_typing = isinstance(default, float)
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except ParameterException as error:
        reason = str(error.args[0]).removesuffix(f': {name}')
        raise StartupError(f'parameter {name}: {reason}') from None
    if isinstance(default, float):
        return _double_value(name, value, float_range)
    return value


def _double_value(name: str, value, float_range: Optional[Sequence[float]]) -> float:
    """Return a double parameter's value, range-checked; it may have been given as an integer."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise StartupError(f'parameter {name}: expected a number, got {value!r}')
    value = float(value)
    if float_range is not None and not float_range[0] <= value <= float_range[1]:
        low, high = float_range
        raise StartupError(f'parameter {name}: {value} is out of range [{low}, {high}]')
    return value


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


def declare_peer_timeout(node: Node, peer: str) -> float:
    """Declare peer_timeout: wall seconds of silence after which the peer counts as gone."""
    return declare(
        node,
        'peer_timeout',
        1.0,
        f'Wall seconds without a sign of life from the {peer} before it counts as dead or stalled '
        '(the liveliness lease requested from its publisher)',
        float_range=(OFFERED_LEASE_SECONDS, 3600.0),
    )


def new_session() -> int:
    """Return a random session number for this run of a node (positive, exact as a double)."""
    return secrets.randbelow(2**31 - 1) + 1


def _loaded_map(path: Path, **overrides) -> GridWorld:
    try:
        return load_map(path, **overrides)
    except OSError as error:
        raise StartupError(
            f'map_file {str(path)!r} cannot be read: {error.strerror or error}'
        ) from None
    except ValueError as error:  # MapFileError: the message names the file
        raise StartupError(f'map_file {error}') from None


class LiveMapInput:
    """
    The live map and goal of a node.

    Parameters ``map_topic`` and ``free_thresh``, the subscriptions to the map (if
    ``map_topic`` is set) and to ``goal_pose``, and the psomdp_core.maps.live_world.LiveWorld they
    retarget, starting from the map-file world.

    Each usable map or goal calls ``on_target(world, reason)`` with the new target world; an
    unusable one (another frame, a goal in an obstacle or off the map, a map that makes the
    start an obstacle) is refused with one warning and changes nothing.
    """

    def __init__(
        self,
        node: Node,
        template: GridWorld,
        frame_id: str,
        on_target: Callable[[GridWorld, str], None],
    ) -> None:
        self._node, self._frame_id, self._on_target = node, frame_id, on_target
        self.map_topic = declare(
            node,
            'map_topic',
            '',
            'nav_msgs/OccupancyGrid topic of a live map (reliable, transient local, as map_server '
            'publishes it); empty: the map_file map only',
        )
        free_thresh = declare(
            node,
            'free_thresh',
            DEFAULT_FREE_THRESH,
            "A live map's cell is free when its occupancy value is below free_thresh * 100",
            float_range=(0.0, 1.0),
        )
        self.live = LiveWorld(template, free_thresh)
        if self.map_topic:
            topics.map_subscription(node, self.map_topic, self._on_map)
        topics.subscription(node, topics.GOAL_POSE, self._on_goal)

    def _on_map(self, message: OccupancyGrid) -> None:
        fields = topics.occupancy_fields(message)
        self._retarget(
            message.header.frame_id,
            lambda: self.live.on_map(*fields),
            f'map {message.info.width}x{message.info.height} on {self.map_topic}',
        )

    def _on_goal(self, message: PoseStamped) -> None:
        x, y = message.pose.position.x, message.pose.position.y
        self._retarget(
            message.header.frame_id, lambda: self.live.on_goal(x, y), f'goal ({x:g}, {y:g}) m'
        )

    def _retarget(self, frame_id: str, build: Callable[[], GridWorld], what: str) -> None:
        if frame_id != self._frame_id:
            self._node.get_logger().warning(
                f'refusing the {what}: frame {frame_id!r}, expected {self._frame_id!r}'
            )
            return
        try:
            world = build()
        except ValueError as error:
            self._node.get_logger().warning(f'refusing the {what}: {error}')
            return
        self._on_target(world, what)


def declare_frame_id(node: Node) -> str:
    frame_id = declare(
        node,
        'frame_id',
        'map',
        'Frame of poses and grids (the map frame: origin at the lower-left corner)',
    )
    if not frame_id:
        raise StartupError('parameter frame_id: must not be empty')
    return frame_id


def run(node_class: Callable[[], Node], name: str, args=None) -> int:
    """
    Spin one node until shutdown; exit code 0, or 1 with one error line when it cannot start.

    SIGUSR1 prints every thread's Python stack to stderr (how a supervisor that finds the
    node stuck, like ``psomdp_ros.demo``, shows where).
    """
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_implementation.RCLError as error:
        print(f'[ERROR] [{name}]: bad command line: {_rcl_reason(error)}', file=sys.stderr)
        return 1
    node = None
    try:
        with _interrupted_by_sigterm():
            node = node_class()
        install_signal_handlers(SignalHandlerOptions.ALL)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as error:
        rclpy.logging.get_logger(name).error(str(error))
        return 1
    except rclpy_implementation.RCLError as error:  # e.g. a parameter override of the wrong form
        rclpy.logging.get_logger(name).error(f'cannot start: {_rcl_reason(error)}')
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _rcl_reason(error: Exception) -> str:
    """Return rcl's message without the source locations it appends (", at /file.c:123")."""
    return ' '.join(str(error).split(', at /')[0].split())


class _interrupted_by_sigterm:
    """
    While the node starts, SIGTERM interrupts like SIGINT (Python's KeyboardInterrupt).

    rclpy's own handlers are installed only afterwards: during a long start-up (a solve)
    they would only mark the context as shut down and let the solve run on.
    """

    def __enter__(self):
        self._previous = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)

    def __exit__(self, *_):
        signal.signal(signal.SIGTERM, self._previous)


def _raise_keyboard_interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def remove_stale_shared_memory() -> None:
    """
    Run Fast DDS's own clean-up of stale shared-memory segments (``fastdds shm clean``).

    It removes the segments left by processes that died without closing them; segments still in use
    are kept.

    Stale segments from killed processes can stall a later participant on the same
    domain; the demo and the test session run this before they start nodes. Without the
    ``fastdds`` tool (a ROS installation puts it on PATH, the venv next to python) it does
    nothing.
    """
    search_path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get('PATH', '')])
    tool = shutil.which('fastdds', path=search_path)
    if tool is not None:
        subprocess.run(
            [tool, 'shm', 'clean'],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            check=False,
        )
