"""
``main`` of both nodes: spin one node, one error line and exit code 1 when it cannot start.

A SIGINT or SIGTERM stops it at once, also in the middle of a long solve, with exit code 0.
A ROS_HOME (or ROS_LOG_DIR) where ROS cannot make its log directory is named in that line.
"""

from __future__ import annotations

import errno
import faulthandler
import os
import signal
import sys
from typing import Callable, List, Optional

from psomdp_ros.managed_node import ConfigureFailed
from psomdp_ros.parameters import AUTOSTART, rcl_reason, StartupError
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

HELP_OPTIONS = {'-h', '--help'}
SIGNAL_CHECK_SECONDS = 0.1
"""The longest the spin waits in rcl before Python runs a pending signal's handler: a node with
nothing to wait for (unconfigured, finalized: no timer) otherwise waited in rcl for good, deaf
to SIGINT and SIGTERM."""


def run(node_class: Callable[[], Node], name: str, args: Optional[List[str]] = None) -> int:
    """
    Spin one node until shutdown; return exit code 0, or 1 with one error line if it cannot start.

    SIGINT and SIGTERM raise KeyboardInterrupt in the main thread for the whole run, so they
    stop a long solve (a start-up configure, or one a lifecycle manager asked for) at once,
    and no signal is lost between the start-up and the spin. SIGUSR1 prints every thread's
    Python stack to stderr (how a supervisor that finds the node stuck, like
    ``psomdp_ros.demo``, shows where).
    """
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    if HELP_OPTIONS & set(_own_arguments(sys.argv if args is None else args)):
        print(node_help(node_class, name))
        return 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_implementation.RCLError as error:
        print(f'[ERROR] [{name}]: {_init_failure(rcl_reason(error))}', file=sys.stderr)
        return 1
    except rclpy_implementation.UnknownROSArgsError as error:  # not an RCLError
        reason = f'bad command line: unknown ROS arguments {error}'
        print(f'[ERROR] [{name}]: {reason}', file=sys.stderr)
        return 1
    stopped: List[int] = []

    def stop(signum: int, frame: object) -> None:
        stopped.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    node = executor = None
    try:
        try:
            node = node_class()
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            while executor.context.ok():
                executor.spin_once(timeout_sec=SIGNAL_CHECK_SECONDS)
        except Exception:
            # The KeyboardInterrupt raised inside rclpy's C++ (converting a message being taken)
            # comes out as another exception (pybind11's RuntimeError 'Unable to convert call
            # argument'): after a signal, it is the signal.
            if stopped:
                raise KeyboardInterrupt from None
            raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigureFailed:  # its error line is logged
        return 1
    except StartupError as error:
        rclpy.logging.get_logger(name).error(str(error))
        return 1
    except rclpy_implementation.RCLError as error:  # e.g. a parameter override of the wrong form
        if node is not None and not node.context.ok():
            return 0  # the spin's wait set found the context already shut down: a shutdown
        rclpy.logging.get_logger(name).error(f'cannot start: {rcl_reason(error)}')
        return 1
    finally:
        if executor is not None:
            # A signal between two callbacks leaves the executor's wait holding the node's
            # handles in use: destroy_node then waited for them for good, at 100 % CPU.
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _own_arguments(args: List[str]) -> List[str]:
    """Return the arguments that are not ROS's: none where those are malformed (init says so)."""
    try:
        return remove_ros_args(args)[1:]
    except (rclpy_implementation.RCLError, rclpy_implementation.UnknownROSArgsError):
        return []


def node_help(node_class: Callable[..., Node], name: str) -> str:
    """
    Return the usage of node ``name`` and its parameters: defaults, ranges, descriptions.

    They are read from a node made on a context of its own with ``autostart`` false (nothing
    is loaded or solved, and no parameter service is offered; its default is shown):
    ``--help`` started the node.
    """
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = node_class(
            context=context,
            parameter_overrides=[Parameter('autostart', value=False)],
            start_parameter_services=False,
            enable_rosout=False,
        )
        try:
            names = sorted(node.list_parameters([], 0).names)
            described = zip(names, node.describe_parameters(names))
            lines = [_parameter_help(node, name, descriptor) for name, descriptor in described]
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    usage = (
        f'usage: ros2 run psomdp_ros {name} [--ros-args -p NAME:=VALUE ... '
        '| --params-file FILE]\n\n'
        f'parameters of {name} (default; "live": may change at run time):'
    )
    return '\n'.join([usage, *lines])


def _parameter_help(node: Node, name: str, descriptor) -> str:
    """Return one parameter's lines: name, live or not, default; its description below."""
    value = AUTOSTART if name == 'autostart' else node.get_parameter_or(name).value
    default = 'unset' if value is None else repr(value)
    live = '' if descriptor.read_only else ' (live)'
    return f'  {name}{live} = {default}\n      {descriptor.description}'


def _init_failure(reason: str) -> str:
    """
    Return why rclpy.init failed: a bad command line, or a log directory it cannot make.

    rcl names the directory and ends with a bare errno (": 20"); that becomes its text, with
    the variables that choose the directory.
    """
    if not reason.startswith('failed to initialize logging'):
        return f'bad command line: {reason}'
    text, _, code = reason.rpartition(': ')
    if code.isdigit() and int(code) in errno.errorcode:
        reason = f'{text}: {os.strerror(int(code))}'
    where = ', '.join(
        f'{variable}={os.environ[variable]!r}'
        for variable in ('ROS_LOG_DIR', 'ROS_HOME')
        if variable in os.environ
    )
    return f'cannot start: {reason}' + (f' ({where})' if where else '')
