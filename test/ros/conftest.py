"""Launch-free ROS 2 fixtures: every test gets its own domain, Context and executor.

Nodes are constructed in the test process on a fresh Context and spun by one
SingleThreadedExecutor. ``loop`` drives the nodes on simulated time (use_sim_time, /clock
published by the test), so a tick happens exactly when the test advances the clock and the
test waits until every message of that tick has been handled.
"""

from __future__ import annotations

import time
from typing import Callable, Dict, List, Tuple

import pytest

TICK_SECONDS = 1.0  # simulated seconds per tick in the loop harness
SPIN_TIMEOUT = 10.0  # wall seconds to wait for one tick's messages
RECORDER_DEPTH = 10000  # the harness's subscriptions queue this many samples: it never misses one
# Fewer entities per node make every executor wait set smaller, and ticks faster.
NODE_OPTIONS = dict(start_parameter_services=False, enable_rosout=False)


@pytest.fixture(scope="session", autouse=True)
def _no_stale_dds_segments():
    """Start and end the session without Fast DDS segments of dead processes."""
    from psomdp_ros.node_support import remove_stale_shared_memory

    remove_stale_shared_memory()
    yield
    remove_stale_shared_memory()


@pytest.fixture
def ros_domain_id():
    """A ROS_DOMAIN_ID that no other test process uses while the test runs."""
    import domain_coordinator

    with domain_coordinator.domain_id() as domain:
        yield domain


@pytest.fixture
def ros_context(ros_domain_id):
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    yield context
    rclpy.try_shutdown(context=context)


class LoopHarness:
    """Nodes on one executor, ticked by publishing /clock; records topics labelled by tick.

    ``ticks`` is how many times the clock has been advanced; a message recorded with
    label k arrived after the k-th advance (and before the next).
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
        self._harness_node = self._add(self._node("harness"))
        self._clock_pub = self._harness_node.create_publisher(Clock, "/clock", 10)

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
        return self.parameter_list({"use_sim_time": True, "start_type_description_service": False, **parameters})

    def make_rover(self, quiet: bool = False, **parameters):
        from psomdp_ros.rover_planner import RoverPlanner

        self.rover = self._make(RoverPlanner, quiet, {"tick_period": self.tick_seconds, **parameters})
        return self.rover

    def make_satellite(self, quiet: bool = False, **parameters):
        from psomdp_ros.satellite_checkin import SatelliteCheckin

        self.satellite = self._make(SatelliteCheckin, quiet, parameters)
        return self.satellite

    def _make(self, node_class, quiet: bool, parameters: dict):
        overrides = self._overrides(parameters)
        node = self._add(node_class(context=self.context, parameter_overrides=overrides, **NODE_OPTIONS))
        if quiet:
            self._quiet(node)
        return node

    @staticmethod
    def _quiet(node) -> None:
        from rclpy.logging import LoggingSeverity

        node.get_logger().set_level(LoggingSeverity.WARN)

    def record(self, topic: str) -> List[Tuple[int, object]]:
        """Record every message on one of psomdp_ros.topics as (tick label, message)."""
        from psomdp_ros import topics

        records = self.records.setdefault(topic, [])
        topics.subscription(
            self._harness_node, topic, lambda message: records.append((self.ticks, message)),
            topics.reliable_qos(RECORDER_DEPTH, topics.SPECS[topic][1].durability),
        )
        return records

    def publisher(self, topic: str):
        from psomdp_ros import topics

        return topics.publisher(self._harness_node, topic)

    def spin_until(self, condition: Callable[[], bool], what: str, timeout: float = SPIN_TIMEOUT) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what} (tick {self.ticks})")
            self.executor.spin_once(timeout_sec=0.05)

    def advance(self) -> None:
        """Advance the simulated clock by one tick."""
        from rosgraph_msgs.msg import Clock

        self.ticks += 1
        nanoseconds = round(self.ticks * self.tick_seconds * 1e9)
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(nanoseconds, 10**9)
        self._clock_pub.publish(message)

    def expected_counts(self) -> Dict[str, int]:
        """How many messages each recorded topic should have carried by now."""
        from psomdp_ros import topics

        counts = {}
        if self.rover is not None:
            executive = self.rover.executive
            counts.update(
                {
                    topics.ACTION: executive.ticks,
                    topics.PLAN: executive.checkins,
                    topics.BELIEF: executive.ticks + executive.checkins,
                    topics.BELIEF_PROBABILITIES: executive.ticks + executive.checkins,
                }
            )
        if self.satellite is not None:
            world = self.satellite.world
            counts.update({topics.CHECKIN: world.checkins_published, topics.EPISODE_SUMMARY: world.finished_episodes})
        return counts

    def settled(self) -> bool:
        """Every recorded topic has all its messages, and rover and satellite agree on ticks and check-ins."""
        expected = self.expected_counts()
        if any(len(records) != expected[topic] for topic, records in self.records.items() if topic in expected):
            return False
        if self.rover is None or self.satellite is None:
            return True
        executive, world = self.rover.executive, self.satellite.world
        return executive.ticks == world.total_ticks and executive.checkins == world.checkins_published

    def start(self) -> None:
        """Wait until the rover has its first check-in and its commands are heard."""
        self.spin_until(lambda: self.rover.ready and self.settled(), "the first check-in")

    def step(self, count: int = 1) -> None:
        """``count`` closed-loop ticks: advance the clock, wait until the tick's messages are handled."""
        for _ in range(count):
            target = self.ticks + 1
            self.advance()
            self.spin_until(lambda: self.rover.executive.ticks == target and self.settled(), "the tick's messages")

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def make_node(ros_context):
    """Construct a node class with parameter overrides on the test's context; destroyed afterwards."""
    nodes = []

    def make(node_class, **parameters):
        node = node_class(
            context=ros_context, parameter_overrides=LoopHarness.parameter_list(parameters), **NODE_OPTIONS
        )
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


@pytest.fixture
def loop(ros_context):
    harness = LoopHarness(ros_context)
    yield harness
    harness.close()
