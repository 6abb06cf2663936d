"""
The rover's start-up policy: policy_file and resolve_on_mismatch, the cache or a solve, its log.

The policy comes from psomdp_core.files.policy_cache.load_or_solve; each reason it cannot be
had is one StartupError line. The default cache file stays in $ROS_HOME/psomdp whatever the
map's name (psomdp_core.files.policy_cache.default_policy_path); a policy_file that is one of
the map's own files is refused, never overwritten.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Tuple

from psomdp_core.files.file_schema import check_output_not_input
from psomdp_core.files.policy_cache import (
    CACHE,
    CachedPolicy,
    default_policy_path,
    load_or_solve,
    SOLVED,
)
from psomdp_core.files.policy_io import PolicyMismatchError
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.progress import per_round
from psomdp_core.solvers.memory import MemoryRefusalError
from psomdp_ros.parameters import declare, StartupError
from rclpy.node import Node


def default_policy_file(map_name: str, schedule: Tuple[int, ...]) -> Path:
    """
    Return $ROS_HOME/psomdp/<map>_kappa<κ>.npz, <map> sanitised (ROS_HOME defaults to ~/.ros).

    For a pass schedule of several gaps, <map>_schedule<g0>-<g1>-….npz.
    """
    ros_home = Path(os.environ.get('ROS_HOME') or Path.home() / '.ros')
    return default_policy_path(ros_home, map_name, schedule)


def declare_policy_file(node: Node) -> Tuple[str, bool]:
    """Declare policy_file and resolve_on_mismatch; return their values."""
    policy_file = declare(
        node,
        'policy_file',
        '',
        'Policy cache (.npz); empty: $ROS_HOME/psomdp/<map>_kappa<kappa>.npz '
        '(<map>_schedule<g0>-<g1>-….npz for a pass schedule)',
    )
    resolve_on_mismatch = declare(
        node,
        'resolve_on_mismatch',
        True,
        'A policy_file solved for another map, kappa or discount, or not a valid policy: '
        're-solve and overwrite it (true) or refuse to start (false)',
    )
    return policy_file, resolve_on_mismatch


def policy_path(policy_file: str, grid: GridWorld) -> Path:
    """
    Return the policy cache: ``policy_file``, or by default the map's and schedule's.

    Raise StartupError when it is one of the files ``grid`` was read from (never overwritten).
    """
    path = Path(policy_file).expanduser() if policy_file else None
    path = path or default_policy_file(grid.name, grid.model.schedule)
    try:
        check_output_not_input(path, grid.sources)
    except ValueError as error:
        raise StartupError(f'policy_file: {error}') from None
    return path


def load_policy_logged(
    node: Node, grid: GridWorld, path: Path, resolve_on_mismatch: bool
) -> CachedPolicy:
    """
    Return ``grid``'s policy from the cache at ``path`` or solved, logging where it came from.

    It logs one progress line per policy-iteration round while it solves. It raises
    StartupError when the file cannot be read or is for another model (unless
    ``resolve_on_mismatch``) and when the solve does not fit in memory.
    """
    logger = node.get_logger()
    try:
        cached = load_or_solve(
            grid.model, path, grid.cells, resolve_on_mismatch, progress=per_round(logger.info)
        )
    except PolicyMismatchError as error:
        raise StartupError(
            f'policy_file: {error} (set resolve_on_mismatch:=true to re-solve)'
        ) from None
    except OSError as error:
        reason = error.strerror or error
        raise StartupError(f'policy_file {str(path)!r} cannot be read: {reason}') from None
    except MemoryRefusalError as error:
        raise StartupError(f'cannot solve the policy: {error}') from None
    except MemoryError:
        raise StartupError(
            'cannot solve the policy: out of memory (a smaller map or kappa)'
        ) from None
    if cached.rejected:
        logger.warning(f'policy cache rejected, re-solving: {cached.rejected}')
    if cached.source == CACHE:
        logger.info(f'policy loaded from cache {path}')
    else:
        logger.info(f'policy solved by branch and bound in {cached.seconds:.2f} s')
    if cached.write_error:
        logger.warning(f'policy not cached: {cached.write_error}')
    elif cached.source == SOLVED:
        logger.info(f'policy cached in {path}')
    start = grid.start_state
    logger.info(f'U*(start) = {cached.policy.values[start]:.6f} at state {start}')
    return cached
