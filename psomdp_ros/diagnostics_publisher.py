"""
A node's /diagnostics publisher: its status at each change it reports, and every period.

The publisher is made when the node starts configuring (a failed configure has nothing else to
release it with), the period's timer once the node is configured; both go to the node's
:class:`psomdp_ros.node_entities.NodeEntities`.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional

from psomdp_core.execution.status import Status
from psomdp_ros import conversions, topics
from psomdp_ros.liveliness import steady_timer
from psomdp_ros.node_entities import NodeEntities
from rclpy.node import Node
from rclpy.timer import Timer


class DiagnosticsPublisher:
    """Publishes ``node``'s status on /diagnostics; its entities go to ``entities``."""

    def __init__(self, node: Node, entities: NodeEntities) -> None:
        self._node, self._entities = node, entities
        self._publisher = entities.made(topics.publisher(node, topics.DIAGNOSTICS))
        self.timer: Optional[Timer] = None

    def publish(self, status: Status, values: Dict[str, object]) -> None:
        """Publish ``status`` with ``values`` (by name) as the node's DiagnosticStatus."""
        self._publisher.publish(conversions.diagnostics_message(self._node, status, values))

    def every(self, seconds: float, diagnose: Callable[[], None]) -> None:
        """Call ``diagnose`` every ``seconds`` (steady clock), in place of any earlier period."""
        timer = steady_timer(self._node, seconds, diagnose)
        self.timer = self._entities.replaced(self.timer, timer)
