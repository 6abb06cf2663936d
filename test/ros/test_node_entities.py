"""What a node made while configuring is let go of together, the last made first."""

from __future__ import annotations

from psomdp_ros import topics
from psomdp_ros.node_entities import NodeEntities
from rclpy_leaks import destroy_all


class Input:
    """An entity that is neither a timer, a subscription nor a publisher: it is closed."""

    def __init__(self, closed):
        self.closed = closed

    def close(self):
        self.closed.append(self)


def test_entities_are_destroyed_or_closed_and_a_replaced_one_at_once(ros_context):
    from rclpy.lifecycle import LifecycleNode

    node = LifecycleNode('entities', context=ros_context, enable_rosout=False)
    try:
        entities, closed = NodeEntities(node), []
        publisher = entities.made(topics.lifecycle_publisher(node, topics.ACTION))
        first = entities.made(node.create_timer(10.0, lambda: None))
        second = entities.replaced(first, node.create_timer(20.0, lambda: None))
        assert list(node.timers) == [second]
        early, late = entities.made(Input(closed)), entities.made(Input(closed))
        assert entities.replaced(second, None) is None and not list(node.timers)
        assert publisher in node.publishers
        entities.release_all()
        assert publisher not in node.publishers and closed == [late, early]
        entities.release_all()  # nothing is let go of twice
        assert closed == [late, early]
    finally:
        destroy_all([node])  # with its lifecycle state machine
