"""
What a node makes while configuring (publishers, subscriptions, timers, inputs), let go together.

Cleanup, shutdown, a failed configure and the node's destruction each let go of all of it
(:meth:`NodeEntities.release_all`); an entity replaced at run time (a timer with a new period,
a subscription with a new lease) is let go of at once (:meth:`NodeEntities.replaced`).
"""

from __future__ import annotations

from typing import List, Optional, TypeVar

from rclpy.lifecycle import LifecycleNode
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.timer import Timer

Entity = TypeVar('Entity')


class NodeEntities:
    """
    The entities ``node`` made, let go of in the reverse order of their making.

    A timer, subscription or (lifecycle) publisher is destroyed through the node; any other
    entity is closed (it has a ``close`` method, as the live map input has).
    """

    def __init__(self, node: LifecycleNode) -> None:
        self._node = node
        self._made: List[object] = []

    def made(self, entity: Entity) -> Entity:
        """Return ``entity``, let go of by :meth:`release_all`."""
        self._made.append(entity)
        return entity

    def replaced(self, old: Optional[object], new: Optional[Entity]) -> Optional[Entity]:
        """Let go of ``old`` (made here, or None); return ``new`` (or None), made here."""
        if old is not None:
            self._made.remove(old)
            self._release(old)
        return None if new is None else self.made(new)

    def release_all(self) -> None:
        """Let go of every entity made here, the last made first."""
        for entity in reversed(self._made):
            self._release(entity)
        self._made.clear()

    def _release(self, entity: object) -> None:
        if isinstance(entity, Timer):
            self._node.destroy_timer(entity)
        elif isinstance(entity, Subscription):
            self._node.destroy_subscription(entity)
        elif isinstance(entity, Publisher):
            self._node.destroy_lifecycle_publisher(entity)
        else:
            entity.close()
