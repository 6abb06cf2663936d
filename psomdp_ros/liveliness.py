"""
Liveliness of the protocol topics: the heartbeat that asserts it and the watch that hears it.

Commands and check-ins are published with liveliness ``MANUAL_BY_TOPIC``, asserted by a
steady-clock heartbeat (:class:`Heartbeat`): a subscriber that requests a lease
(:func:`watched`, :class:`LeasedSubscription`) hears of a dead or stalled peer when the lease
runs out (:class:`PeerWatch`).
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Sequence

from psomdp_ros.node_entities import NodeEntities
from psomdp_ros.topics import (
    alive_qos,
    HEARTBEAT_SECONDS,
    OFFERED_LEASE_SECONDS,
    SPECS,
    subscription as subscription_to,
)
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import (
    QoSLivelinessChangedInfo,
    QoSSubscriptionMatchedInfo,
    SubscriptionEventCallbacks,
)
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.timer import Timer


def watched(topic: str, timeout_seconds: float) -> QoSProfile:
    """
    Return the topic's QoS for a subscriber that is told of a silent publisher.

    The subscriber is told once the publisher has been silent for ``timeout_seconds``.
    """
    if not timeout_seconds >= OFFERED_LEASE_SECONDS:
        raise ValueError(
            'a liveliness timeout must be at least '
            f'{OFFERED_LEASE_SECONDS} s, got {timeout_seconds}'
        )
    return alive_qos(SPECS[topic][1], timeout_seconds)


class Heartbeat:
    """
    Asserts the liveliness of ``publishers`` every HEARTBEAT_SECONDS of steady (wall) time.

    Liveliness leases are wall-clock in DDS, also under simulated time; a node whose
    executor stops (a crash, a stall) stops asserting, and its watchers hear of it.
    """

    def __init__(self, node: Node, publishers: Sequence[Publisher]) -> None:
        self._publishers = list(publishers)
        self.timer = steady_timer(node, HEARTBEAT_SECONDS, self.beat)
        self.beat()

    def beat(self) -> None:
        """Assert the liveliness of every publisher now."""
        for publisher in self._publishers:
            publisher.assert_liveliness()


class PeerWatch:
    """
    The liveliness of the ``peer`` publishing ``topic``, from a watched subscription's events.

    ``alive`` says whether a publisher is alive, ``gone_silent`` counts those whose lease ran
    out; each change is logged and ``on_change`` called.

    A subscription made again in the same process (a cleanup and configure) gets no liveliness
    event for a publisher its process already counts alive: Fast DDS keeps liveliness per
    participant, and the node said its peer was silent for good while check-ins flowed. So a
    publisher matched before any liveliness event counts alive (:meth:`on_matched`); its lease
    running out later still reaches this subscription.
    """

    def __init__(self, node: Node, peer: str, topic: str, on_change: Callable[[], None]) -> None:
        self._logger = node.get_logger()
        self._peer = peer
        self._topic = topic
        self._on_change = on_change
        self.alive = False
        self.gone_silent = 0
        self._heard = False  # a liveliness event came

    def on_matched(self, info: QoSSubscriptionMatchedInfo) -> None:
        """Serve as the ``matched`` callback: a publisher matched first counts alive."""
        if not self._heard and info.current_count > 0 and not self.alive:
            self.alive = True
            self._logger.info(f'a {self._peer} publishes on {self._topic}')
            self._on_change()

    def on_liveliness(self, info: QoSLivelinessChangedInfo) -> None:
        """Serve as the ``liveliness`` callback of SubscriptionEventCallbacks."""
        self._heard = True
        self.alive = info.alive_count > 0
        if info.not_alive_count_change > 0:
            self.gone_silent += info.not_alive_count_change
            self._logger.warning(
                f'a {self._peer} went silent on {self._topic} (no liveliness within '
                f'peer_timeout); {info.alive_count} still alive'
            )
        elif info.alive_count_change > 0:
            self._logger.info(f'a {self._peer} is alive on {self._topic}')
        self._on_change()


class LeasedSubscription:
    """
    A subscription to a peer's ``topic`` that requests a lease (:func:`watched`).

    :meth:`renew` subscribes again with a new lease (the ``peer_timeout`` parameter changed),
    through ``entities`` (:class:`psomdp_ros.node_entities.NodeEntities`), which let go of the
    previous subscription. ``event_callbacks`` are SubscriptionEventCallbacks' arguments.
    """

    def __init__(
        self,
        node: Node,
        entities: NodeEntities,
        topic: str,
        callback: Callable,
        event_callbacks: Dict[str, Callable],
    ) -> None:
        self._node, self._entities = node, entities
        self._topic, self._callback, self._event_callbacks = topic, callback, event_callbacks
        self._subscription = None

    def renew(self, timeout_seconds: float) -> None:
        """Subscribe with a lease of ``timeout_seconds``, in place of any earlier subscription."""
        subscription = subscription_to(
            self._node,
            self._topic,
            self._callback,
            watched(self._topic, timeout_seconds),
            event_callbacks=SubscriptionEventCallbacks(**self._event_callbacks),
        )
        self._subscription = self._entities.replaced(self._subscription, subscription)

    @property
    def subscription(self) -> Optional[Subscription]:
        """Return the subscription with the current lease, None before the first renew."""
        return self._subscription


def steady_timer(node: Node, seconds: float, callback: Callable[[], None]) -> Timer:
    """Return a timer on the steady clock (wall time, also under use_sim_time)."""
    return node.create_timer(seconds, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
