"""
Both nodes as managed nodes, driven exactly as nav2_lifecycle_manager drives them.

Started with ``autostart:=false``, each node waits unconfigured until the test (the manager)
calls its ``change_state`` service; ``get_state`` says where it is. No launch file, no manager
process: the harness's node is the manager's client.
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
import time

from common import MAPS_DIRECTORY
from lifecycle_msgs.msg import Transition
from psomdp_ros import topics
import pytest
from rclpy.parameter import Parameter

SMALL_MAP = str(MAPS_DIRECTORY / 'rover_4x7.yaml')
KAPPA = 3
ROVER, SATELLITE = 'rover_planner', 'satellite_checkin'
NODES = (SATELLITE, ROVER)  # nav2's node_names order: brought up in order, down in reverse
QUIET_SECONDS = 0.5  # wall seconds of spinning in which a paused node must stay silent


def managed_pair(loop, tmp_path, **rover):
    parameters = {'map_file': SMALL_MAP, 'kappa': KAPPA, 'autostart': False}
    loop.make_rover(policy_file=str(tmp_path / 'policy.npz'), **{**parameters, **rover})
    loop.make_satellite(episodes=0, **parameters)
    return loop.rover, loop.satellite, loop.lifecycle_manager()


def diagnostic_values(diagnostics, node) -> dict:
    statuses = [status for _, array in diagnostics for status in array.status]
    last = [status for status in statuses if node.get_name() in status.name][-1]
    return {value.key: value.value for value in last.values}


@pytest.mark.parametrize('ticks_before_pause', [2 * KAPPA, 2 * KAPPA + 1])
def test_the_manager_brings_the_pair_up_pauses_the_rover_and_takes_both_down(
    loop, tmp_path, ticks_before_pause
):
    commands = loop.record(topics.ACTION)
    diagnostics = loop.record(topics.DIAGNOSTICS)
    rover, satellite, manager = managed_pair(loop, tmp_path)
    assert [manager.state(name) for name in NODES] == ['unconfigured'] * 2
    assert rover.runtime is None and satellite.runtime is None
    assert all(manager.change(name, Transition.TRANSITION_CONFIGURE) for name in NODES)
    assert [manager.state(name) for name in NODES] == ['inactive'] * 2
    assert (tmp_path / 'policy.npz').exists()  # configure solved and cached the policy
    loop.advance()
    loop.spin_for(QUIET_SECONDS)
    assert commands == [] and satellite.checkins_published == 0  # configured, not active
    assert all(manager.change(name, Transition.TRANSITION_ACTIVATE) for name in NODES)
    loop.start()
    loop.step(ticks_before_pause)  # the loop closes; paused at a pass or inside a gap
    assert loop.in_step() and rover.runtime.executive.checkins >= 2

    assert manager.change(ROVER, Transition.TRANSITION_DEACTIVATE)
    assert manager.state(ROVER) == 'inactive'
    issued, executive = rover.runtime.executive.next_sequence, rover.runtime.executive
    for _ in range(KAPPA):
        loop.advance()
    loop.spin_for(QUIET_SECONDS)
    assert executive.next_sequence == issued and len(commands) == issued  # no command
    assert rover.runtime.executive is executive and executive.checkins >= 2  # state kept
    loop.spin_until(
        lambda: diagnostic_values(diagnostics, rover).get('lifecycle state') == 'inactive',
        "the rover's lifecycle state on /diagnostics",
    )

    assert manager.change(ROVER, Transition.TRANSITION_ACTIVATE)
    loop.step(KAPPA, until=lambda: True)  # within one period
    loop.spin_until(loop.in_step, 'rover and satellite in step again')
    # The satellite answers with the check-in the rover held, which it takes back and goes on
    # with its plan (inside a gap it was dropped as invalid, again and again).
    assert executive.anchor.follows >= issued - KAPPA and executive.checkins >= 2
    assert executive.next_sequence > issued and executive.dilatory_ticks == 0
    loop.step(2 * KAPPA)
    assert loop.in_step()

    for name in reversed(NODES):
        assert manager.change(name, Transition.TRANSITION_DEACTIVATE)
    for name in reversed(NODES):
        assert manager.change(name, Transition.TRANSITION_CLEANUP)
    assert [manager.state(name) for name in NODES] == ['unconfigured'] * 2
    assert rover.runtime is None and satellite.runtime is None
    for name in reversed(NODES):
        assert manager.change(name, Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert [manager.state(name) for name in NODES] == ['finalized'] * 2


def test_a_failed_configure_leaves_the_node_unconfigured_until_the_parameter_is_fixed(
    loop, tmp_path
):
    from rclpy.parameter import Parameter

    rover, _, manager = managed_pair(loop, tmp_path, map_file=str(tmp_path / 'missing.yaml'))
    assert not manager.change(ROVER, Transition.TRANSITION_CONFIGURE)
    assert manager.state(ROVER) == 'unconfigured' and rover.runtime is None
    [result] = rover.set_parameters([Parameter('map_file', value=SMALL_MAP)])
    assert result.successful, result.reason
    assert manager.change(ROVER, Transition.TRANSITION_CONFIGURE)
    assert manager.state(ROVER) == 'inactive' and rover.runtime.grid.name == 'rover_4x7'


@pytest.mark.parametrize('stop', [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize('node', [ROVER, SATELLITE])
def test_an_unconfigured_node_stops_at_a_signal(ros_context, ros_domain_id, node, stop):
    """With no timer to wait for, the spin waited in rcl for good, deaf to signals."""
    from lifecycle_msgs.srv import GetState

    with node_process(ros_context, ros_domain_id, node, ['autostart:=false']) as running:
        process, manager, executor = running
        client = manager.create_client(GetState, f'/{node}/get_state')
        assert wait_for(client, executor, process), f'exit code {process.poll()}'
        process.send_signal(stop)
        output, _ = process.communicate(timeout=10)
    assert process.returncode == 0 and 'Traceback' not in output, output


@pytest.mark.parametrize('node', [ROVER, SATELLITE])
def test_a_node_configured_again_after_cleanup_starts_afresh(loop, tmp_path, node):
    managed_pair(loop, tmp_path)
    manager = loop.lifecycle_manager()
    target = loop.rover if node == ROVER else loop.satellite
    assert manager.change(node, Transition.TRANSITION_CONFIGURE)
    first = target.runtime
    assert manager.change(node, Transition.TRANSITION_CLEANUP)
    assert manager.change(node, Transition.TRANSITION_CONFIGURE)
    assert target.runtime is not None and target.runtime is not first
    assert manager.change(node, Transition.TRANSITION_ACTIVATE)
    assert manager.state(node) == 'active'


@contextlib.contextmanager
def node_process(ros_context, ros_domain_id, node, parameters):
    """
    Run ``node`` as ``ros2 run`` does, with ``-p`` ``parameters``; yield it, a client, an executor.

    The client node (a lifecycle manager's stand-in) spins on ``executor``; all of it is
    stopped on the way out.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    process = subprocess.Popen(
        [sys.executable, '-m', f'psomdp_ros.{node}', '--ros-args',
         *(part for parameter in parameters for part in ('-p', parameter))],
        env={**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)},
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    manager = rclpy.create_node('manager', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(manager)
    try:
        yield process, manager, executor
    finally:
        process.kill()
        executor.shutdown()
        manager.destroy_node()


def wait_for(client, executor, process) -> bool:
    """Spin until ``client``'s service is ready (a minute at most, while ``process`` runs)."""
    deadline = time.monotonic() + 60.0
    while not client.service_is_ready() and process.poll() is None:
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.1)
    return client.service_is_ready()


def test_sigterm_during_a_managed_configure_stops_the_solve_at_once(
    ros_context, ros_domain_id, tmp_path
):
    """A manager's configure of kappa 22 on the default map (about 10 s of solve): SIGTERM."""
    from lifecycle_msgs.srv import ChangeState

    policy = tmp_path / 'p.npz'
    parameters = ['autostart:=false', 'kappa:=22', f'policy_file:={policy}']
    with node_process(ros_context, ros_domain_id, ROVER, parameters) as running:
        process, manager, executor = running
        lines = queue.Queue()
        threading.Thread(target=lambda: lines.put(process.stdout.readline()), daemon=True).start()
        client = manager.create_client(ChangeState, f'/{ROVER}/change_state')
        configure = ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))
        line = None
        for _ in range(12):  # a request sent as the service matches can be lost: send again
            ready = wait_for(client, executor, process)
            assert ready, f'no change_state service (node exit code {process.poll()})'
            client.call_async(configure)
            with contextlib.suppress(queue.Empty):
                line = lines.get(timeout=5.0)
                break
        assert line is not None and "map 'rover_6x11'" in line, line or process.poll()
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=30)
    assert process.returncode == 0 and 'Traceback' not in output, line + output
    assert not policy.exists()  # stopped before the solve could finish


@pytest.mark.parametrize('node', [ROVER, SATELLITE])
def test_a_transition_not_available_now_is_refused_and_the_node_stays(loop, tmp_path, node):
    """Jazzy's rclpy ended the node instead (RCLError out of spin; ros2/rclpy#1209)."""
    managed_pair(loop, tmp_path)
    manager = loop.lifecycle_manager()
    assert not manager.change(node, Transition.TRANSITION_ACTIVATE)
    assert manager.state(node) == 'unconfigured'
    assert manager.change(node, Transition.TRANSITION_CONFIGURE)
    for unavailable in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_DEACTIVATE, 99):
        assert not manager.change(node, unavailable)
    assert manager.state(node) == 'inactive'
    assert manager.change(node, Transition.TRANSITION_ACTIVATE)
    assert manager.state(node) == 'active'


@pytest.mark.parametrize('node', [ROVER, SATELLITE])
def test_a_configure_that_raises_lets_go_of_what_it_made(loop, tmp_path, node, monkeypatch):
    managed_pair(loop, tmp_path)
    manager = loop.lifecycle_manager()
    target = loop.rover if node == ROVER else loop.satellite
    configure = type(target).configure

    def entity_counts():
        return len(list(target.publishers)), len(list(target.timers))

    def configure_then_fail(self):
        configure(self)
        raise RuntimeError('broken after making everything')

    unconfigured, threads = entity_counts(), threading.active_count()
    monkeypatch.setattr(type(target), 'configure', configure_then_fail)
    for _ in range(2):
        assert not manager.change(node, Transition.TRANSITION_CONFIGURE)
        assert manager.state(node) == 'unconfigured' and target.runtime is None
        assert entity_counts() == unconfigured
        loop.spin_until(lambda: threading.active_count() == threads, 'its threads to end')
    monkeypatch.undo()
    assert manager.change(node, Transition.TRANSITION_CONFIGURE)
    assert manager.state(node) == 'inactive'


def test_a_satellite_configured_again_publishes_its_latched_goal_flag(loop, tmp_path):
    """After cleanup, configure and activate a late subscriber got no flag: it was not sent."""
    _, satellite, manager = managed_pair(loop, tmp_path)
    up = (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE)
    down = (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP)
    for transition in (*up, *down, *up):
        assert manager.change(SATELLITE, transition)
    late = loop.listen(topics.GOAL_REACHED)
    loop.spin_until(lambda: late, 'the latched goal flag')
    assert [message.data for _, message in late] == [False]


def test_an_inactive_satellite_counts_no_checkin_it_does_not_publish(loop, tmp_path):
    """A switch while inactive counted a check-in on /diagnostics that never left the node."""
    _, satellite, manager = managed_pair(loop, tmp_path)
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        assert manager.change(SATELLITE, transition)
    published = satellite.checkins_published
    assert manager.change(SATELLITE, Transition.TRANSITION_DEACTIVATE)
    for kappa in (KAPPA + 1, KAPPA):
        [result] = satellite.set_parameters([Parameter('kappa', value=kappa)])
        assert result.successful
    assert satellite.checkins_published == published
    assert manager.change(SATELLITE, Transition.TRANSITION_ACTIVATE)
    assert satellite.checkins_published == published + 1  # the latest, at activation


@pytest.mark.parametrize('node', [ROVER, SATELLITE])
def test_a_node_configured_again_sees_its_peer_alive_and_then_silent(loop, tmp_path, node):
    """After cleanup and configure it said its peer was silent for good while the loop ran."""
    rover, satellite, manager = managed_pair(loop, tmp_path)
    for name in (ROVER, SATELLITE):
        assert manager.change(name, Transition.TRANSITION_CONFIGURE)
        assert manager.change(name, Transition.TRANSITION_ACTIVATE)
    loop.step(2 * KAPPA)
    for transition in (
        Transition.TRANSITION_DEACTIVATE,
        Transition.TRANSITION_CLEANUP,
        Transition.TRANSITION_CONFIGURE,
        Transition.TRANSITION_ACTIVATE,
    ):
        assert manager.change(node, transition)
    loop.step(4 * KAPPA)
    cycled, peer = (rover, satellite) if node == ROVER else (satellite, rover)
    watch = cycled.satellite_watch if node == ROVER else cycled.rover_watch
    loop.spin_until(lambda: watch.alive, 'the peer alive to the node configured again')
    loop.silence(peer)
    loop.spin_until(lambda: not watch.alive, 'the peer silent to it', timeout=10)
    assert watch.gone_silent == 1
