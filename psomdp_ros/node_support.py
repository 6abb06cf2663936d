"""What both nodes share: the map parameters, declared parameters that fail cleanly, and ``main``.

A bad parameter or file raises :class:`StartupError` from the node's constructor; ``run``
logs its message as one error line and returns exit code 1.
"""

from __future__ import annotations

import faulthandler
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from psomdp_core.gridworld import GridWorld, load_map
from psomdp_core.model import validated_discount, validated_kappa

PACKAGE = "psomdp_ros"
DEFAULT_MAP = "rover_6x11.yaml"
MAX_KAPPA = 12


class StartupError(Exception):
    """A node cannot start: a bad parameter or file. The message is one line for the log."""


def package_share() -> Path:
    """The installed share directory of psomdp_ros, or the source tree when it is not installed."""
    try:
        return Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset (a plain venv)
        return Path(__file__).resolve().parent.parent


def default_map_path() -> Path:
    return package_share() / "config" / "maps" / DEFAULT_MAP


def declare(
    node: Node,
    name: str,
    default,
    description: str,
    integer_range: Optional[Sequence[int]] = None,
    float_range: Optional[Sequence[float]] = None,
    constraints: str = "",
):
    """Declare a read-only parameter with its descriptor and return its value (StartupError if rejected)."""
    descriptor = ParameterDescriptor(description=description, read_only=True, additional_constraints=constraints)
    if integer_range is not None:
        descriptor.integer_range = [IntegerRange(from_value=integer_range[0], to_value=integer_range[1], step=1)]
    if float_range is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float_range[0], to_value=float_range[1])]
    try:
        return node.declare_parameter(name, default, descriptor).value
    except ParameterException as error:
        reason = str(error.args[0]).removesuffix(f": {name}")
        raise StartupError(f"parameter {name}: {reason}") from None


def declare_map(node: Node) -> GridWorld:
    """Declare map_file, kappa and discount and load the map they describe.

    kappa and discount default to the map file's own values.
    """
    default = default_map_path()
    map_file = declare(node, "map_file", str(default), f"Grid map YAML file; empty: the package's {DEFAULT_MAP}")
    path = Path(map_file).expanduser() if map_file else default
    grid = _loaded_map(path)
    kappa = declare(
        node,
        "kappa",
        grid.model.kappa,
        "Check-in period κ in ticks (default: the map's kappa)",
        integer_range=(1, MAX_KAPPA),
    )
    discount = declare(
        node,
        "discount",
        grid.model.discount,
        "Discount factor γ per tick (default: the map's discount)",
        float_range=(0.0, 1.0),
        constraints="0 <= discount < 1",
    )
    for name, value, check in (("kappa", kappa, validated_kappa), ("discount", discount, validated_discount)):
        try:
            check(value)
        except ValueError as error:
            raise StartupError(f"parameter {name}: {error}") from None
    if (kappa, discount) != (grid.model.kappa, grid.model.discount):
        grid = _loaded_map(path, kappa=kappa, discount=discount)
    node.get_logger().info(
        f"map {grid.name!r} from {path}: {grid.model.num_states} states, kappa={kappa}, discount={discount}"
    )
    return grid


def _loaded_map(path: Path, **overrides) -> GridWorld:
    try:
        return load_map(path, **overrides)
    except OSError as error:
        raise StartupError(f"map_file {str(path)!r} cannot be read: {error.strerror or error}") from None
    except ValueError as error:  # MapFileError: the message names the file
        raise StartupError(f"map_file {error}") from None


def declare_frame_id(node: Node) -> str:
    frame_id = declare(
        node, "frame_id", "map", "Frame of poses and grids (the map frame: origin at the lower-left corner)"
    )
    if not frame_id:
        raise StartupError("parameter frame_id: must not be empty")
    return frame_id


def run(node_class: Callable[[], Node], name: str, args=None) -> int:
    """Spin one node until shutdown; exit code 0, or 1 with one error line when it cannot start.

    SIGUSR1 prints every thread's Python stack to stderr (how a supervisor that finds the
    node stuck, like ``psomdp_ros.demo``, shows where).
    """
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    rclpy.init(args=args)
    node = None
    try:
        node = node_class()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as error:
        rclpy.logging.get_logger(name).error(str(error))
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def remove_stale_shared_memory() -> None:
    """Fast DDS's own clean-up of shared-memory segments left by processes that died
    without closing them (``fastdds shm clean``; segments still in use are kept).

    Stale segments from killed processes can stall a later participant on the same
    domain; the demo and the test session run this before they start nodes. Without the
    ``fastdds`` tool (a ROS installation puts it on PATH, the venv next to python) it does
    nothing.
    """
    search_path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    tool = shutil.which("fastdds", path=search_path)
    if tool is not None:
        subprocess.run([tool, "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)

