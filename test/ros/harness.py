"""
The launch-free loop harness: nodes on one executor, ticked by a simulated clock, and a relay.

``LoopHarness`` drives the nodes on simulated time (use_sim_time, /clock published by the
test), so a tick happens exactly when the test advances the clock and the test waits until
every message of that tick has been handled. ``FaultyLink`` relays the protocol topics
between rover and satellite with faults (``Relay``: drop, hold, duplicate, reorder, inject).
"""

from __future__ import annotations

import time
from typing import Callable, Dict, List, Sequence, Tuple

TICK_SECONDS = 1.0  # simulated seconds per tick in the loop harness
SPIN_TIMEOUT = 10.0  # wall seconds to wait for one tick's messages
RECORDER_DEPTH = 10000  # the harness's subscriptions queue this many samples: it never misses one
# Fewer entities per node make every executor wait set smaller, and ticks faster.
NODE_OPTIONS = {'start_parameter_services': False, 'enable_rosout': False}


class LoopHarness:
    """
    Nodes on one executor, ticked by publishing /clock; records topics labelled by tick.

    ``ticks`` is how many times the clock has been advanced; a message recorded with
    label k arrived after the k-th advance (and before the next). ``rover`` and
    ``satellite`` are the nodes made last; ``silence(node)`` takes a node off the executor
    without destroying it — a crashed or stopped process, whose peers must time it out.
    """

    def __init__(self, context) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock

        self.context = context
        self.tick_seconds = TICK_SECONDS
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes: List = []
        self.ticks = 0
        self.records: Dict[str, List[Tuple[int, object]]] = {}
        self.rover = None
        self.satellite = None
        self._harness_node = self._add(self._node('harness'))
        self._clock_pub = self._harness_node.create_publisher(Clock, '/clock', 10)

    def _node(self, name):
        import rclpy

        return rclpy.create_node(name, context=self.context, **NODE_OPTIONS)

    def _add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    @staticmethod
    def parameter_list(parameters: dict) -> list:
        from rclpy.parameter import Parameter

        return [Parameter(name, value=value) for name, value in parameters.items()]

    def _overrides(self, parameters: dict) -> list:
        return self.parameter_list(
            {'use_sim_time': True, 'start_type_description_service': False, **parameters}
        )

    def make_rover(self, quiet: bool = False, remaps: Sequence[str] = (), **parameters):
        from psomdp_ros.rover_planner import RoverPlanner

        parameters = {'tick_period': self.tick_seconds, **parameters}
        self.rover = self._make(RoverPlanner, quiet, remaps, parameters)
        return self.rover

    def make_satellite(self, quiet: bool = False, remaps: Sequence[str] = (), **parameters):
        from psomdp_ros.satellite_checkin import SatelliteCheckin

        self.satellite = self._make(SatelliteCheckin, quiet, remaps, parameters)
        return self.satellite

    def _make(self, node_class, quiet: bool, remaps: Sequence[str], parameters: dict):
        overrides = self._overrides(parameters)
        rules = [part for rule in remaps for part in ('-r', rule)]
        arguments = ['--ros-args', *rules] if rules else None
        node = self._add(
            node_class(
                context=self.context,
                parameter_overrides=overrides,
                cli_args=arguments,
                **NODE_OPTIONS,
            )
        )
        if quiet:
            self._quiet(node)
        return node

    def silence(self, node) -> None:
        """Stop spinning ``node`` (no callbacks, no heartbeat) without destroying it."""
        self.executor.remove_node(node)

    def destroy(self, node) -> None:
        """Destroy ``node`` (a clean shutdown: DDS tells its peers at once)."""
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def resume(self, node) -> None:
        """Spin a silenced node again: its queued messages are handled."""
        self.executor.add_node(node)

    def lifecycle_manager(self) -> 'LifecycleManager':
        """Return clients of the nodes' lifecycle services, as nav2_lifecycle_manager uses them."""
        return LifecycleManager(self)

    def link(self) -> 'FaultyLink':
        """
        Return a fault-injecting relay for the protocol topics.

        Pass ``FaultyLink.SATELLITE_REMAPS`` to make_satellite so that the satellite talks
        through it.
        """
        return FaultyLink(self._harness_node)

    @staticmethod
    def _quiet(node) -> None:
        from rclpy.logging import LoggingSeverity

        node.get_logger().set_level(LoggingSeverity.WARN)

    def record(self, topic: str) -> List[Tuple[int, object]]:
        """Record every message on one of psomdp_ros.topics as (tick label, message)."""
        from psomdp_ros import topics

        records = self.records.setdefault(topic, [])
        topics.subscription(
            self._harness_node,
            topic,
            lambda message: records.append((self.ticks, message)),
            topics.reliable_qos(RECORDER_DEPTH, topics.SPECS[topic][1].durability),
        )
        return records

    def listen(self, topic: str, name: str = None) -> List[Tuple[int, object]]:
        """
        Record the messages of ``topic`` as (tick label, message), outside the ``settled`` checks.

        ``topic`` is a key of psomdp_ros.topics.SPECS; the messages are published on ``name``, by
        default the same.
        """
        from psomdp_ros import topics

        message_type, qos = topics.SPECS[topic]
        records: List[Tuple[int, object]] = []
        self._harness_node.create_subscription(
            message_type,
            name or topic,
            lambda message: records.append((self.ticks, message)),
            topics.reliable_qos(RECORDER_DEPTH, qos.durability),
        )
        return records

    def publisher(self, topic: str, name: str = None):
        """
        Return a publisher of the harness node on ``topic``.

        Type and QoS from psomdp_ros.topics.
        """
        from psomdp_ros import topics

        message_type, qos = topics.SPECS[topic]
        return self._harness_node.create_publisher(message_type, name or topic, qos)

    def spin_until(
        self, condition: Callable[[], bool], what: str, timeout: float = SPIN_TIMEOUT
    ) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(
                    f'timed out after {timeout} s waiting for {what} (tick {self.ticks})'
                )
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` of wall time (liveliness leases run on wall time)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def advance(self) -> None:
        """Advance the simulated clock by one tick."""
        self.ticks += 1
        nanoseconds = round(self.ticks * self.tick_seconds * 1e9)
        self.publish_clock(*divmod(nanoseconds, 10**9))

    def publish_clock(self, seconds: int, nanoseconds: int = 0) -> None:
        """Publish one /clock message (``advance`` publishes the tick's)."""
        from rosgraph_msgs.msg import Clock

        message = Clock()
        message.clock.sec, message.clock.nanosec = seconds, nanoseconds
        self._clock_pub.publish(message)

    def expected_counts(self) -> Dict[str, int]:
        """How many messages each recorded topic should have carried by now."""
        from psomdp_core.execution.executive import CONTINUE
        from psomdp_ros import topics

        counts = {}
        if self.rover is not None:
            executive = self.rover.runtime.executive
            # A plan per accepted check-in, and per missed pass when the rover plans through it.
            planned = executive.missed_passes if executive.on_missed_pass == CONTINUE else 0
            counts.update(
                {
                    topics.ACTION: executive.next_sequence,
                    topics.PLAN: executive.checkins + planned,
                    topics.BELIEF: executive.next_sequence + executive.checkins,
                    topics.BELIEF_PROBABILITIES: executive.next_sequence + executive.checkins,
                }
            )
        if self.satellite is not None:
            counts.update(
                {
                    topics.CHECKIN: self.satellite.checkins_published,
                    topics.CHECKIN_POSE: self.satellite.checkins_published,
                    topics.EPISODE_SUMMARY: self.satellite.world.finished_episodes,
                }
            )
        return counts

    def in_step(self) -> bool:
        """
        Return whether rover and satellite are in step.

        They are when the satellite serves the rover, has applied every command it issued, and the
        rover holds the satellite's latest check-in.
        """
        executive, link = self.rover.runtime.executive, self.satellite.runtime.link
        return (
            link.rover == executive.session
            and link.last_applied == executive.next_sequence - 1
            and executive.anchor == link.checkin
        )

    def settled(self) -> bool:
        """Every recorded topic has all its messages, and rover and satellite are in step."""
        expected = self.expected_counts()
        if any(
            len(records) != expected[topic]
            for topic, records in self.records.items()
            if topic in expected
        ):
            return False
        return self.rover is None or self.satellite is None or self.in_step()

    def start(self) -> None:
        """Wait until the rover has a check-in of its own and its commands are heard."""
        self.spin_until(lambda: self.rover.ready and self.settled(), 'the first check-in')

    def step(self, count: int = 1, until: Callable[[], bool] = None) -> None:
        """
        ``count`` ticks.

        Advance the clock, wait until the rover has handled the tick and ``until`` holds
        (default: ``settled``, every message of the tick handled).
        """
        condition = until or self.settled
        for _ in range(count):
            rover = self.rover
            target = rover.runtime.ticks + 1
            self.advance()
            self.spin_until(
                lambda: rover.runtime.ticks >= target and condition(), "the tick's messages"
            )

    def close(self) -> None:
        for node in self.nodes:
            if node in self.executor.get_nodes():
                self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


class LifecycleManager:
    """
    Calls ``change_state`` and ``get_state`` of managed nodes by name, as nav2's manager does.

    Each call waits (spinning the harness's executor) for the answer.
    """

    def __init__(self, loop: LoopHarness) -> None:
        self._loop = loop
        self._clients: Dict[Tuple[str, str], object] = {}

    def _call(self, node_name: str, service: str, service_type, request):
        key = (node_name, service)
        if key not in self._clients:
            name = f'/{node_name}/{service}'
            self._clients[key] = self._loop._harness_node.create_client(service_type, name)
        client = self._clients[key]
        self._loop.spin_until(client.service_is_ready, f'the service {node_name}/{service}')
        future = client.call_async(request)
        self._loop.spin_until(future.done, f'the answer of {node_name}/{service}')
        return future.result()

    def change(self, node_name: str, transition: int) -> bool:
        """Request lifecycle ``transition`` (a lifecycle_msgs/Transition id); return success."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        request = ChangeState.Request(transition=Transition(id=transition))
        return self._call(node_name, 'change_state', ChangeState, request).success

    def state(self, node_name: str) -> str:
        """Return the label of the node's lifecycle state: unconfigured, inactive, active ..."""
        from lifecycle_msgs.srv import GetState

        answer = self._call(node_name, 'get_state', GetState, GetState.Request())
        return answer.current_state.label


class FaultyLink:
    """
    A relay between rover and satellite that can drop, hold, duplicate and reorder messages.

    It acts on their protocol messages (holding one delays it) and counts what it did.

    The satellite is remapped onto ``link/…`` names (``SATELLITE_REMAPS``); the relay forwards
    commands and check-in requests from the rover to it, and check-ins back. Each direction
    is a ``Relay``: ``commands``, ``requests``, ``checkins``.
    """

    INNER = 'link/'
    SATELLITE_REMAPS = tuple(
        f'{topic}:=link/{topic}'
        for topic in ('rover/action', 'rover/checkin_request', 'satellite/checkin')
    )

    def __init__(self, node) -> None:
        from psomdp_ros import topics

        self.commands = Relay(node, topics.ACTION, topics.ACTION, self.INNER + topics.ACTION)
        self.requests = Relay(
            node,
            topics.CHECKIN_REQUEST,
            topics.CHECKIN_REQUEST,
            self.INNER + topics.CHECKIN_REQUEST,
        )
        self.checkins = Relay(node, topics.CHECKIN, self.INNER + topics.CHECKIN, topics.CHECKIN)


class Relay:
    """Forwards one topic from ``source`` to ``target`` (the topic's type and QoS), with faults."""

    def __init__(self, node, topic: str, source: str, target: str) -> None:
        from psomdp_ros import topics

        message_type, qos = topics.SPECS[topic]
        self._publisher = node.create_publisher(message_type, target, qos)
        recorder_qos = topics.reliable_qos(RECORDER_DEPTH, qos.durability)
        node.create_subscription(message_type, source, self._on_message, recorder_qos)
        self.received: List = []
        self.held: List = []
        self.holding = False
        self.to_drop = 0
        self.to_duplicate = 0
        self.forwarded = self.dropped = self.duplicated = 0
        self.last_forwarded = None

    def _on_message(self, message) -> None:
        self.received.append(message)
        if self.to_drop:
            self.to_drop -= 1
            self.dropped += 1
        elif self.holding:
            self.held.append(message)
        else:
            self._forward(message)
            if self.to_duplicate:
                self.to_duplicate -= 1
                self.duplicated += 1
                self._forward(message)

    def _forward(self, message) -> None:
        self._publisher.publish(message)
        self.forwarded += 1
        self.last_forwarded = message

    def release(self, reverse: bool = False) -> None:
        """Stop holding; forward the held messages (in reverse order: reordered)."""
        held, self.held, self.holding = self.held, [], False
        for message in reversed(held) if reverse else held:
            self._forward(message)

    def inject(self, message) -> None:
        """Deliver a message of the test's own: an old copy arriving late, or a forged one."""
        self._forward(message)
