"""
Launch-free ROS 2 fixtures: every test gets its own domain, Context and executor.

Nodes are constructed in the test process on a fresh Context and spun by one
SingleThreadedExecutor; ``loop`` is the harness of harness.py (simulated time, one tick per
clock step), ``make_node`` a node with parameter overrides.
"""

from __future__ import annotations

from harness import LoopHarness, NODE_OPTIONS
import pytest


@pytest.fixture(scope='session', autouse=True)
def _no_stale_dds_segments():
    """Start and end the session without Fast DDS segments of dead processes."""
    from psomdp_ros.shared_memory import remove_stale_shared_memory

    remove_stale_shared_memory()
    yield
    remove_stale_shared_memory()


@pytest.fixture
def ros_domain_id():
    """Yield a ROS_DOMAIN_ID that no other test process uses while the test runs."""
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


@pytest.fixture
def make_node(ros_context):
    """
    Construct a node class with parameter overrides on the test's context.

    Destroyed afterwards.
    """
    nodes = []

    def make(node_class, **parameters):
        node = node_class(
            context=ros_context,
            parameter_overrides=LoopHarness.parameter_list(parameters),
            **NODE_OPTIONS,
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
