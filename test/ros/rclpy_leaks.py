"""
The rclpy objects a test leaves undestroyed: what the leak check of conftest.py looks for.

A node, lifecycle state machine, executor or context that nobody destroyed is finalised by the
garbage collector whenever it next runs, in the middle of a later test. For a node that means
rcl_node_fini and, with its context's last node, deleting the Fast DDS participant (stopping
its threads, announcing the leave) inside the collector, where under load it has spun for
minutes. rclpy's ``LifecycleNode.destroy_node`` leaves its state machine, which holds the rcl
node, undestroyed; :class:`psomdp_ros.managed_node.ManagedNode` destroys it.
"""

from __future__ import annotations

from typing import Iterable, List, Optional, Tuple


def _usable(handle) -> bool:
    """Return whether an rclpy handle is not destroyed (entering a destroyed one raises)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation

    if handle is None:
        return False
    try:
        with handle:
            return True
    except rclpy_implementation.InvalidHandle:
        return False


def undestroyed(objects: Iterable[object]) -> List[Tuple[object, str]]:
    """
    Return each node, state machine, executor or context among ``objects`` not destroyed.

    Each comes with what it is, e.g. ``node 'rover_planner' (RoverPlanner)``.
    """
    found = []
    for thing in objects:
        what = _undestroyed_part(thing)
        if what is not None:
            found.append((thing, what))
    return found


def _undestroyed_part(thing: object) -> Optional[str]:
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.lifecycle import LifecycleNode
    from rclpy.node import Node

    kind = type(thing).__name__
    if isinstance(thing, Node):
        name = thing.get_logger().name
        if _usable(thing.handle):
            return f"node '{name}' ({kind})"
        if isinstance(thing, LifecycleNode) and _usable(thing._state_machine):
            return f"lifecycle state machine (with its rcl node) of node '{name}' ({kind})"
    elif isinstance(thing, Executor) and not thing._is_shutdown:
        return f'executor ({kind}), not shut down'
    elif isinstance(thing, Context) and _usable(thing.handle):
        return 'context, not destroyed'
    return None


def destroy_all(things: Iterable[object]) -> None:
    """Destroy what :func:`undestroyed` found: executors first, then nodes, then contexts."""
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.lifecycle import LifecycleNode
    from rclpy.node import Node

    things = list(things)
    for executor in (thing for thing in things if isinstance(thing, Executor)):
        executor.shutdown(timeout_sec=0)
    for node in (thing for thing in things if isinstance(thing, Node)):
        node.destroy_node()
        if isinstance(node, LifecycleNode):
            node._state_machine.destroy_when_not_in_use()
    for context in (thing for thing in things if isinstance(thing, Context)):
        context.try_shutdown()
        context.destroy()
