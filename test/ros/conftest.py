"""
Launch-free ROS 2 fixtures: every test gets its own domain, Context and executor.

Nodes are constructed in the test process on a fresh Context and spun by one
SingleThreadedExecutor; ``loop`` is the harness of harness.py (simulated time, one tick per
clock step), ``make_node`` a node with parameter overrides.
"""

from __future__ import annotations

import gc

from harness import LoopHarness, NODE_OPTIONS
import pytest
from rclpy_leaks import destroy_all, undestroyed


@pytest.fixture(scope='session', autouse=True)
def _no_stale_dds_segments():
    """Start and end the session without Fast DDS segments of dead processes."""
    from psomdp_ros.shared_memory import remove_stale_shared_memory

    remove_stale_shared_memory()
    yield
    remove_stale_shared_memory()


@pytest.fixture(autouse=True)
def _nothing_left_to_the_garbage_collector():
    """
    Fail a test that leaves a node, state machine, executor or context undestroyed.

    The objects made before the test are frozen out of the collector, and what the test's
    own garbage collections find is kept (DEBUG_SAVEALL), so that at its end every object the
    test made is checked: reachable still, or garbage already. What is found is destroyed
    here, not by a collection in a later test (rclpy_leaks.py says why that can hang).
    """
    debug, saved = gc.get_debug(), len(gc.garbage)
    gc.freeze()
    gc.set_debug(debug | gc.DEBUG_SAVEALL)
    yield
    gc.collect()
    gc.set_debug(debug)
    garbage = {id(thing) for thing in gc.garbage[saved:]}
    found = undestroyed(gc.get_objects())
    leaks = []
    for thing, what in found:
        left = 'left to the garbage collector' if id(thing) in garbage else 'still referenced'
        leaks.append(f'{what}: {left}')
    destroy_all(thing for thing, _ in found)
    del found, gc.garbage[saved:]
    gc.collect()  # the test's garbage, while the objects made before it are still frozen out
    gc.unfreeze()
    assert not leaks, 'the test did not destroy: ' + '; '.join(leaks)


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
    context.destroy()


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
