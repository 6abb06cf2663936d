"""The live map and goal of a node: its parameters, subscriptions and the target worlds."""

from __future__ import annotations

from typing import Callable, Tuple

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import LiveWorld, UnusableTargetError
from psomdp_core.maps.occupancy import DEFAULT_FREE_THRESH
from psomdp_ros import conversions, topics
from psomdp_ros.parameters import declare
from rclpy.node import Node


def declare_live_map(node: Node) -> Tuple[str, float]:
    """Declare map_topic and free_thresh; return their values."""
    map_topic = declare(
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
    return map_topic, free_thresh


class LiveMapInput:
    """
    The subscriptions to a node's live map (on ``map_topic``, if set) and to ``goal_pose``.

    Each usable map or goal retargets ``targets`` and calls ``on_target(world, what)`` with the
    new target world; an unusable one (another frame, a goal in an obstacle or off the map, a
    map that makes the start an obstacle) is refused with one warning and changes nothing.
    ``subscriptions`` lists what it subscribed to; ``targets`` may be replaced (a new map file).
    """

    def __init__(
        self,
        node: Node,
        targets: LiveWorld,
        map_topic: str,
        frame_id: str,
        on_target: Callable[[GridWorld, str], None],
    ) -> None:
        self._node, self._frame_id, self._on_target = node, frame_id, on_target
        self.targets = targets
        self.map_topic = map_topic
        self.subscriptions = [topics.subscription(node, topics.GOAL_POSE, self._on_goal_message)]
        if map_topic:
            self.subscriptions.append(
                topics.map_subscription(node, map_topic, self._on_map_message)
            )

    def _on_map_message(self, message: OccupancyGrid) -> None:
        fields = conversions.occupancy_fields(message)
        self._retarget(
            message.header.frame_id,
            lambda: self.targets.receive_map(*fields),
            f'map {message.info.width}x{message.info.height} on {self.map_topic}',
        )

    def _on_goal_message(self, message: PoseStamped) -> None:
        x, y = message.pose.position.x, message.pose.position.y
        self._retarget(
            message.header.frame_id,
            lambda: self.targets.receive_goal(x, y),
            f'goal ({x:g}, {y:g}) m',
        )

    def _retarget(self, frame_id: str, build: Callable[[], GridWorld], what: str) -> None:
        if frame_id != self._frame_id:
            self._node.get_logger().warning(
                f'refusing the {what}: frame {frame_id!r}, expected {self._frame_id!r}'
            )
            return
        try:
            world = build()
        except UnusableTargetError as error:
            self._node.get_logger().warning(f'refusing the {what}: {error}')
            return
        self._on_target(world, what)
