"""The live map and goal of a node: its parameters, subscriptions and the target worlds."""

from __future__ import annotations

from typing import Callable, Dict, Tuple

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import Change, LiveInputs, LiveWorld
from psomdp_core.maps.occupancy import DEFAULT_FREE_THRESH
from psomdp_core.validation import shown
from psomdp_ros import conversions, topics
from psomdp_ros.log_lines import NodeLog, warning
from psomdp_ros.message_guard import MessageGuard
from psomdp_ros.parameters import declare, rcl_reason, StartupError
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node

MAP, GOAL = 'map', 'goal'  # the kinds of live input, as refusals count them


def declare_live_map(node: Node) -> Tuple[str, float]:
    """
    Declare map_topic and free_thresh; return their values.

    StartupError names a map_topic that is not a topic name this node can resolve.
    """
    map_topic = declare(
        node,
        'map_topic',
        '',
        'nav_msgs/OccupancyGrid topic of a live map (reliable, transient local, as map_server '
        'publishes it); empty: the map_file map only',
    )
    if map_topic:
        try:
            node.resolve_topic_name(map_topic)
        except rclpy_implementation.RCLError as error:
            reason = rcl_reason(error).removeprefix('failed to resolve name: ')
            raise StartupError(
                f'parameter map_topic: {map_topic!r} is not a topic name ({reason})'
            ) from None
    free_thresh = declare(
        node,
        'free_thresh',
        DEFAULT_FREE_THRESH,
        "A live map's cell is free when its occupancy value is below free_thresh * 100",
        float_range=(0.0, 1.0),
    )
    return map_topic, free_thresh


class LiveMapInput:
    """
    The subscriptions to a node's live map (on ``map_topic``, if set) and to ``goal_pose``.

    A callback only hands its message to ``inputs`` (a
    :class:`psomdp_core.maps.live_world.LiveInputs` on ``targets``), which converts it and builds
    the world on its own thread, in arrival order: the executor never waits for a large map.
    Each usable map or goal calls ``on_target(world, what)`` with the new target world (on that
    thread); an unusable one (another frame, a goal in an obstacle or off the map, a map that
    makes the start an obstacle, a value out of range, a grid too large) is refused with one
    warning on ``log`` (throttled per kind: a map, a goal), counted in ``refused_counts`` and
    changes nothing. The callbacks run under
    ``guard`` (:class:`psomdp_ros.message_guard.MessageGuard`). ``subscriptions`` lists what it
    subscribed to, destroyed by :meth:`close`; :meth:`replace_targets` starts over from a new
    map file's world.
    """

    def __init__(
        self,
        node: Node,
        targets: LiveWorld,
        map_topic: str,
        frame_id: str,
        on_target: Callable[[GridWorld, str], None],
        guard: MessageGuard,
        log: NodeLog,
    ) -> None:
        self._node, self._frame_id, self._log = node, frame_id, log
        self.targets = targets
        self.map_topic = map_topic
        self.inputs = LiveInputs(targets, on_target, self._on_refused)
        goal = guard.wrap(topics.GOAL_POSE, self._on_goal_message)
        self.subscriptions = [topics.subscription(node, topics.GOAL_POSE, goal)]
        if map_topic:
            live_map = guard.wrap(map_topic, self._on_map_message)
            self.subscriptions.append(topics.map_subscription(node, map_topic, live_map))

    def replace_targets(self, targets: LiveWorld) -> None:
        """Derive the next maps and goals from ``targets`` (a new map, κ or γ)."""
        self.targets = self.inputs.live = targets

    def close(self) -> None:
        """Stop converting (the waiting maps and goals are dropped) and unsubscribe."""
        self.inputs.close()
        for subscription in self.subscriptions:
            self._node.destroy_subscription(subscription)
        self.subscriptions.clear()

    def refused_counts(self) -> Dict[str, int]:
        """Return ``maps refused`` and ``goals refused`` for /diagnostics."""
        return {f'{kind}s refused': self.inputs.refused[kind] for kind in (MAP, GOAL)}

    def _on_map_message(self, message: OccupancyGrid) -> None:
        info = message.info
        self._submit(
            MAP,
            message.header.frame_id,
            lambda live: live.receive_map(*conversions.occupancy_fields(message)),
            f'map {info.width}x{info.height} on {self.map_topic}',
        )

    def _on_goal_message(self, message: PoseStamped) -> None:
        position = message.pose.position
        self._submit(
            GOAL,
            message.header.frame_id,
            lambda live: live.receive_goal(position.x, position.y),
            f'goal ({position.x:g}, {position.y:g}) m',
        )

    def _submit(self, kind: str, frame_id: str, change: Change, what: str) -> None:
        if frame_id != self._frame_id:
            error = ValueError(f'frame {shown(frame_id)}, expected {self._frame_id!r}')
            self.inputs.refuse(kind, what, error)
            return
        self.inputs.submit(kind, change, what)

    def _on_refused(self, kind: str, what: str, error: Exception) -> None:
        named = isinstance(error, ValueError)  # the checks' errors name the bad value
        reason = str(error) if named else f'{type(error).__name__}: {error}'
        # One warning per kind per log_throttle seconds: a flood of refused goals wrote one line
        # each (the counts on /diagnostics keep every one).
        self._log.emit(warning(f'refusing the {what}: {reason}', kind=f'{kind} refused'))
