"""The leak check names the nodes, state machines, executors and contexts not destroyed."""

from __future__ import annotations

import gc

from harness import LoopHarness, NODE_OPTIONS
from psomdp_ros.parameters import StartupError
from psomdp_ros.satellite_checkin import SatelliteCheckin
import pytest
from rclpy_leaks import destroy_all, undestroyed


def named(objects) -> list:
    return [what for _, what in undestroyed(objects)]


def test_a_node_executor_and_context_nobody_destroyed_are_named_then_destroyed(ros_domain_id):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = rclpy.create_node('forgotten', context=context, **NODE_OPTIONS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    assert named([node, 'not rclpy', executor, context]) == [
        "node 'forgotten' (Node)",
        'executor (SingleThreadedExecutor), not shut down',
        'context, not destroyed',
    ]
    destroy_all([context, node, executor])  # in any order: the executor first, the context last
    assert named([node, executor, context]) == []


def test_rclpys_lifecycle_node_leaves_its_state_machine_and_a_managed_node_does_not(ros_context):
    from rclpy.lifecycle import LifecycleNode

    plain = LifecycleNode('plain', context=ros_context, **NODE_OPTIONS)
    plain.destroy_node()
    assert named([plain]) == [
        "lifecycle state machine (with its rcl node) of node 'plain' (LifecycleNode)"
    ]
    destroy_all([plain])
    assert named([plain]) == []
    managed = SatelliteCheckin(
        context=ros_context,
        parameter_overrides=LoopHarness.parameter_list({'autostart': False}),
        **NODE_OPTIONS,
    )
    assert named([managed]) == ["node 'satellite_checkin' (SatelliteCheckin)"]
    managed.destroy_node()
    assert named([managed]) == []


@pytest.mark.parametrize(
    'parameters, message',
    [
        ({'kappa': 0}, 'parameter kappa:.*out of range'),  # refused where it is declared
        ({'max_ticks': 0}, 'parameter max_ticks:.*out of range'),  # a satellite's own one
        ({'map_file': '/nonexistent.yaml'}, "map_file '/nonexistent.yaml' cannot be read"),
    ],
)
def test_a_node_whose_constructor_raises_has_destroyed_itself(ros_context, parameters, message):
    with pytest.raises(StartupError, match=message) as error:
        SatelliteCheckin(
            context=ros_context,
            parameter_overrides=LoopHarness.parameter_list(parameters),
            **NODE_OPTIONS,
        )
    made = [thing for thing in gc.get_objects() if isinstance(thing, SatelliteCheckin)]
    assert made and named(made) == [], error.value  # the traceback still holds the node
