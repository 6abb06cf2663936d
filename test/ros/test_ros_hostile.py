"""
Hostile messages on the DDS domain: none takes a node down or holds up its loop.

Issue #18's probes, published into a running pair on crater_field with a live map on ``map``:
goals at 1e308 m and NaN, maps with an origin at 1e308 m, a resolution of 5e-7 m (10⁶ pixels
per cell), a NaN resolution, an orientation whose square overflows, data of the wrong size and
a 1000 × 1000 grid. Each is refused and counted on /diagnostics by both nodes, and the loop
ticks through all of them: the conversions wait on the nodes' live-input threads while every
tick's command is issued and applied.
"""

from __future__ import annotations

import math
import threading

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.execution.checkin_protocol import CheckinRequest, Command
from psomdp_core.execution.rover_runtime import RESYNC_MISSED_PASSES
from psomdp_core.maps.occupancy import OCCUPIED
from psomdp_ros import conversions, topics
from psomdp_ros.message_guard import GuardedCallback
import pytest
from test_ros_faults import last_status
from test_ros_live_map import goal_message, map_server_message

CRATER_MAP = str(MAPS_DIRECTORY / 'crater_field.yaml')
SMALL_MAP = str(MAPS_DIRECTORY / 'rover_4x7.yaml')
KAPPA = 3
WAIT_SECONDS = 60.0  # a safety net for the held conversions, never reached


def crater_message(rover):
    """Return the rover's own occupancy map as map_server publishes it."""
    occupancy = rover.runtime.grid.occupancy
    return map_server_message(occupancy.values, occupancy.resolution, occupancy.origin)


def hostile_messages(rover):
    """Return (kind, message) of every hostile map and goal, and the counts each kind adds."""
    far_origin = crater_message(rover)
    far_origin.info.origin.position.x = 1e308
    tiny = crater_message(rover)
    tiny.info.resolution = 5e-7
    not_a_number = crater_message(rover)
    not_a_number.info.resolution = math.nan
    overflowing = crater_message(rover)
    overflowing.info.origin.orientation.z = 1e200  # z**2 overflows
    wrong_size = crater_message(rover)
    wrong_size.info.width = wrong_size.info.height = 2**32 - 1
    large = map_server_message(np.full((1000, 1000), OCCUPIED, dtype=np.int8), 0.5, (-5.0, -2.5))
    maps = [far_origin, tiny, not_a_number, overflowing, wrong_size, large]
    goals = [goal_message(1e308, 0.0), goal_message(math.nan, math.nan), goal_message(0.0, 1e308)]
    return [('map', message) for message in maps] + [('goal', message) for message in goals]


def held(release: threading.Event):
    """Return a live-input change that waits for ``release``, then is refused."""

    def change(live):
        release.wait(WAIT_SECONDS)
        raise ValueError('held by the test')

    return change


def test_hostile_maps_and_goals_are_refused_while_the_loop_ticks_on(loop, tmp_path):
    diagnostics = loop.record(topics.DIAGNOSTICS)
    loop.record(topics.ACTION)  # settled(): every issued command arrives, one per tick
    rover = loop.make_rover(
        map_file=CRATER_MAP, kappa=KAPPA, map_topic='map', policy_file=str(tmp_path / 'p.npz')
    )
    satellite = loop.make_satellite(map_file=CRATER_MAP, kappa=KAPPA, map_topic='map')
    nodes = (rover, satellite)
    publishers = {'map': loop.publisher(topics.MAP), 'goal': loop.publisher(topics.GOAL_POSE)}
    loop.start()

    # Each node's live-input thread is held: the hostile messages wait behind it, converted
    # only after the ticks below, so the ticks cannot have waited for any of them.
    release = threading.Event()
    for node in nodes:
        node.live_map.inputs.submit('held', held(release), 'change the test holds')
    messages = hostile_messages(rover)
    for count, (kind, message) in enumerate(messages, start=1):
        publishers[kind].publish(message)  # the map topic keeps the last message only: one by one
        loop.spin_until(
            lambda: all(node.live_map.inputs.waiting == count for node in nodes),
            f'hostile message {count} handed to both live-input threads',
        )
    issued = rover.runtime.executive.next_sequence
    loop.step(3 * KAPPA)  # each step: the tick's command issued, applied, in step
    assert rover.runtime.executive.next_sequence == issued + 3 * KAPPA
    assert all(node.live_map.inputs.waiting == len(messages) for node in nodes)

    release.set()
    expected = {
        f'{kind}s refused': str(sum(1 for each, _ in messages if each == kind))
        for kind in ('map', 'goal')
    }

    def counted(node) -> bool:
        statuses = [status for _, array in diagnostics for status in array.status]
        if not any(node.get_name() in status.name for status in statuses):
            return False
        values = {value.key: value.value for value in last_status(diagnostics, node).values}
        return all(values.get(key) == count for key, count in expected.items())

    loop.spin_until(lambda: all(counted(node) for node in nodes), 'the refusals on /diagnostics')
    template = rover.runtime.grid
    assert rover.live_map.targets.target is template and not rover.runtime.solver.pending
    assert satellite.live_map.targets.target is satellite.runtime.grid
    loop.step(KAPPA)
    assert rover.runtime.executive.next_sequence == issued + 4 * KAPPA
    assert rover.runtime.executive.dilatory_ticks == 0


def test_every_subscription_of_both_nodes_runs_guarded(loop, tmp_path):
    """A message no check foresaw is one throttled warning and a count, never a crash."""
    rover = loop.make_rover(map_topic='map', policy_file=str(tmp_path / 'p.npz'))
    satellite = loop.make_satellite(map_topic='map')
    for node in (rover, satellite):
        callbacks = {
            subscription.topic_name: subscription.callback for subscription in node.subscriptions
        }
        assert {'/goal_pose', '/map', '/clock'} <= set(callbacks)  # /clock: rclpy's own
        unguarded = [
            name for name, callback in callbacks.items()
            if not isinstance(callback, GuardedCallback)
        ]
        assert unguarded == []


def test_a_clock_message_before_the_epoch_is_refused_and_the_loop_ticks_on(loop, tmp_path):
    """A negative /clock made rclpy's own callback raise ValueError: both nodes ended."""
    rover = loop.make_rover(policy_file=str(tmp_path / 'p.npz'))
    satellite = loop.make_satellite()
    loop.start()
    loop.step(4)
    loop.publish_clock(-1)
    loop.spin_until(
        lambda: all(node.guard.refused['/clock'] == 1 for node in (rover, satellite)),
        'the /clock message refused by both nodes',
    )
    loop.step(4)
    assert loop.in_step()


def forged_message(forgery, rover, satellite):
    """Return (topic, message) of one forged protocol message with a huge number in it."""
    executive = rover.runtime.executive
    if forgery == 'check-in number':  # a copy of the latest check-in, numbered 1e15
        latest = satellite.runtime.link.checkin
        message = conversions.checkin_message(satellite.runtime.grid, latest)
        message.data[conversions.CHECKIN_FIELDS.index('checkin')] = 1e15
        return topics.CHECKIN, message
    if forgery == 'command number':  # a command of the rover's session, numbered 2^62
        command = Command(executive.session, 2**62, rover.runtime.grid.model.noop)
        return topics.ACTION, conversions.command_message(command)
    request = CheckinRequest(executive.session, 10**15, executive.identity)
    return topics.CHECKIN_REQUEST, conversions.request_message(request)


@pytest.mark.parametrize('forgery', ['check-in number', 'command number', 'request number'])
def test_one_forged_protocol_message_puts_the_pair_out_of_step_for_a_few_passes_at_most(
    loop, tmp_path, forgery
):
    """
    Before: the rover took every later check-in for a stale one, or the satellite every command.

    A forged check-in is overtaken by the next pass (it follows no later command), a command
    too far ahead is dropped; after a forged request the satellite applies nothing, and the
    rover's request after RESYNC_MISSED_PASSES missed passes sets it right.
    """
    loop.make_rover(map_file=SMALL_MAP, kappa=KAPPA, policy_file=str(tmp_path / 'p.npz'))
    loop.make_satellite(map_file=SMALL_MAP, kappa=KAPPA, episodes=0)
    loop.start()
    rover, satellite = loop.rover, loop.satellite
    loop.step(KAPPA + 1)
    topic, message = forged_message(forgery, rover, satellite)
    loop.publisher(topic).publish(message)
    loop.spin_for(0.3)
    loop.step((RESYNC_MISSED_PASSES + 2) * KAPPA, until=lambda: True)
    loop.spin_until(loop.in_step, 'rover and satellite in step again')
    applied = satellite.runtime.world.total_ticks
    loop.step(2 * KAPPA)
    assert loop.in_step() and satellite.runtime.world.total_ticks == applied + 2 * KAPPA
