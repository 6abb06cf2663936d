"""
Declared parameters that fail cleanly: each with its descriptor, a bad value one StartupError.

A bad parameter or file raises :class:`StartupError`, whose message is one line for the log
(:func:`psomdp_ros.node_runner.run` logs it and exits with code 1).
"""

from __future__ import annotations

import numbers
from typing import Optional, Sequence

from psomdp_ros.topics import OFFERED_LEASE_SECONDS
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node

LARGEST_INTEGER = 2**63 - 1  # of an integer parameter


class StartupError(Exception):
    """A node cannot start: a bad parameter or file. The message is one line for the log."""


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
