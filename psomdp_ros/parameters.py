"""
Declared parameters that fail cleanly: each with its descriptor, a bad value one StartupError.

A bad parameter or file raises :class:`StartupError`, whose message is one line for the log
(:func:`psomdp_ros.node_runner.run` logs it and exits with code 1).
"""

from __future__ import annotations

import numbers
from typing import Any, Optional, Sequence, Tuple

from psomdp_ros.topics import OFFERED_LEASE_SECONDS
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

LARGEST_INTEGER = 2**63 - 1  # of an integer parameter


class StartupError(Exception):
    """Raised when a node cannot start for a bad parameter or file; the message is one line."""


def rcl_reason(error: Exception) -> str:
    """Return rcl's message without the source locations it appends (", at /file.c:123")."""
    return ' '.join(str(error).split(', at /')[0].split())


def descriptor(
    description: str,
    integer_range: Optional[Sequence[int]] = None,
    float_range: Optional[Sequence[float]] = None,
    constraints: str = '',
    dynamic: bool = False,
    double: bool = False,
) -> ParameterDescriptor:
    """
    Return a parameter's descriptor: read-only unless ``dynamic`` (it may change at run time).

    A ``double`` parameter is dynamically typed, so that it also takes an integer
    (``tick_period:=1``) as users type it; :func:`checked_value` checks it is a number.
    """
    described = ParameterDescriptor(
        description=description,
        read_only=not dynamic,
        additional_constraints=constraints,
        dynamic_typing=double,
    )
    if integer_range is not None:
        described.integer_range = [
            IntegerRange(from_value=integer_range[0], to_value=integer_range[1], step=1)
        ]
    if float_range is not None:
        described.floating_point_range = [
            FloatingPointRange(from_value=float_range[0], to_value=float_range[1])
        ]
    return described


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    integer_range: Optional[Sequence[int]] = None,
    float_range: Optional[Sequence[float]] = None,
    constraints: str = '',
    dynamic: bool = False,
) -> Any:
    """
    Declare a parameter with its descriptor; return its value (StartupError if rejected).

    ``default`` None declares it unset (an integer with ``integer_range``, else dynamically
    typed); a ``Parameter.Type`` declares it unset with that type. See :func:`descriptor` for
    ``dynamic`` and double parameters.
    """
    double = isinstance(default, float) or (default is None and integer_range is None)
    described = descriptor(description, integer_range, float_range, constraints, dynamic, double)
    if default is None and integer_range is not None:
        default = Parameter.Type.INTEGER  # unset, statically typed, as a Parameter.Type gives
    try:
        parameter = node.declare_parameter(name, default, described)
    except ParameterException as error:
        reason = str(error.args[0]).removesuffix(f': {name}')
        raise StartupError(f'parameter {name}: {reason}') from None
    return checked_value(node, parameter)


def checked_value(node: Node, parameter: Parameter) -> Any:
    """
    Return the value of ``parameter`` (declared), a double one checked as a number in range.

    The value of an unset parameter is None; a bad double raises StartupError naming it.
    """
    described = node.describe_parameter(parameter.name)
    if parameter.value is None or not described.dynamic_typing:
        return parameter.value
    float_range = None
    if described.floating_point_range:
        bounds = described.floating_point_range[0]
        float_range = (bounds.from_value, bounds.to_value)
    return _double_value(parameter.name, parameter.value, float_range)


def _double_value(name: str, value, float_range: Optional[Sequence[float]]) -> float:
    """Return a double parameter's value, range-checked; it may have been given as an integer."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise StartupError(f'parameter {name}: expected a number, got {value!r}')
    value = float(value)
    if float_range is not None and not float_range[0] <= value <= float_range[1]:
        low, high = float_range
        raise StartupError(f'parameter {name}: {value} is out of range [{low}, {high}]')
    return value


AUTOSTART = True  # autostart's default


def declare_autostart(node: Node) -> bool:
    """Declare autostart: configure and activate at start-up; return its value."""
    return declare(
        node,
        'autostart',
        AUTOSTART,
        'Configure and activate at start-up (false: wait for a lifecycle manager)',
    )


def declare_peer_timeout(node: Node, peer: str) -> float:
    """
    Declare peer_timeout: wall seconds of silence after which the peer counts as gone.

    It may change at run time (the watched subscription is made again with the new lease).
    """
    return declare(
        node,
        'peer_timeout',
        1.0,
        f'Wall seconds without a sign of life from the {peer} before it counts as dead or stalled '
        '(the liveliness lease requested from its publisher)',
        float_range=(OFFERED_LEASE_SECONDS, 3600.0),
        dynamic=True,
    )


def declare_reporting(node: Node) -> Tuple[float, float]:
    """Declare log_throttle and diagnostics_period (both may change at run time); return them."""
    log_throttle = declare(
        node,
        'log_throttle',
        5.0,
        'Wall seconds between two warnings of one kind (repeats in between are dropped)',
        float_range=(0.0, 3600.0),
        dynamic=True,
    )
    diagnostics_period = declare(
        node,
        'diagnostics_period',
        1.0,
        'Wall seconds between two statuses on /diagnostics',
        float_range=(0.01, 3600.0),
        dynamic=True,
    )
    return log_throttle, diagnostics_period


def declare_frame_id(node: Node) -> str:
    """Declare frame_id, the map frame of poses and grids; return it (never empty)."""
    frame_id = declare(
        node,
        'frame_id',
        'map',
        'Frame of poses and grids (the map frame: origin at the lower-left corner)',
    )
    if not frame_id:
        raise StartupError('parameter frame_id: must not be empty')
    return frame_id
