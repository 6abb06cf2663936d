"""
Parameters that change at run time, as ``ros2 param set`` changes them.

Ticks, the peer lease and the reporting settings take effect at once; a new map, κ or γ is
solved in the background on the rover and switched to at its next check-in (or tick, while it
has none), and switched to at once on the satellite, whose next check-in tells the rover. A
refused value keeps the old one and says why.
"""

from __future__ import annotations

from common import MAPS_DIRECTORY
from psomdp_core.execution.checkin_protocol import MISMATCH, ModelIdentity
import pytest
from rclpy.parameter import Parameter

SMALL_MAP = str(MAPS_DIRECTORY / 'rover_4x7.yaml')
KAPPA = 3
WAIT_SECONDS = 120.0


def small_loop(loop, tmp_path):
    loop.make_rover(map_file=SMALL_MAP, kappa=KAPPA, policy_file=str(tmp_path / 'policy.npz'))
    loop.make_satellite(map_file=SMALL_MAP, kappa=KAPPA, episodes=0)
    loop.start()
    return loop.rover, loop.satellite


def set_parameter(node, name, value):
    [result] = node.set_parameters([Parameter(name, value=value)])
    return result


def test_ticks_lease_and_reporting_take_effect_at_once(loop, tmp_path):
    rover, satellite = small_loop(loop, tmp_path)
    assert set_parameter(rover, 'tick_period', 2).successful  # an integer for a double
    assert rover.tick_period == 2.0 and rover._tick_timer.timer_period_ns == 2_000_000_000
    assert set_parameter(rover, 'diagnostics_period', 0.25).successful
    assert rover._diagnostics.timer.timer_period_ns == 250_000_000
    assert set_parameter(satellite, 'peer_timeout', 2.5).successful
    lease = satellite._peer.subscription.qos_profile.liveliness_lease_duration
    assert lease.nanoseconds == 2_500_000_000
    assert set_parameter(rover, 'log_throttle', 0.0).successful and rover.log_throttle == 0.0
    loop.tick_seconds = 2.0
    loop.step(2 * KAPPA)  # the loop goes on at the new period
    assert loop.in_step()


@pytest.mark.parametrize(
    'node, name, value, reason',
    [
        ('rover', 'tick_period', 'fast', "parameter tick_period: expected a number, got 'fast'"),
        ('rover', 'tick_period', 0.0, 'out of range'),
        ('rover', 'kappa', 100, 'parameter kappa: sequences of 100 actions over 5 actions'),
        ('rover', 'discount', 1.0, r'parameter discount: discount must lie in [0, 1)'),
        ('satellite', 'map_file', '/nonexistent.yaml', "map_file '/nonexistent.yaml' cannot"),
        ('satellite', 'seed', 3, 'read-only'),
        ('satellite', 'checkin_schedule', [3, 4], 'parameters kappa and checkin_schedule'),
    ],
)
def test_a_refused_value_says_why_and_keeps_the_old_one(loop, tmp_path, node, name, value, reason):
    rover, satellite = small_loop(loop, tmp_path)
    target = rover if node == 'rover' else satellite
    before = target.get_parameter_or(name).value
    result = set_parameter(target, name, value)
    assert not result.successful and reason in result.reason, result.reason
    assert target.get_parameter_or(name).value == before
    assert target.runtime.grid.model.kappa == KAPPA and target.runtime.grid.name == 'rover_4x7'


@pytest.mark.parametrize(
    'name, first, value', [('kappa', 3, 2), ('checkin_schedule', [3, 4], [4, 2])]
)
def test_a_period_the_checkin_grace_does_not_fit_is_refused(loop, tmp_path, name, first, value):
    """It was accepted, then the rover's next tick ended it with a traceback."""
    policy_file = str(tmp_path / 'policy.npz')
    loop.make_rover(map_file=SMALL_MAP, checkin_grace=2, policy_file=policy_file, **{name: first})
    loop.make_satellite(map_file=SMALL_MAP, episodes=0, **{name: first})
    loop.start()
    schedule = loop.rover.runtime.grid.model.schedule
    result = set_parameter(loop.rover, name, value)
    assert not result.successful
    assert 'parameter checkin_grace: checkin_grace must be shorter than the shortest gap' in (
        result.reason
    )
    assert loop.rover.get_parameter_or(name).value == first
    loop.step(2 * sum(schedule))
    assert loop.in_step() and loop.rover.runtime.grid.model.schedule == schedule


def test_kappa_switches_the_satellite_at_once_and_the_rover_after_its_background_solve(
    loop, tmp_path
):
    rover, satellite = small_loop(loop, tmp_path)
    loop.step(KAPPA)
    assert set_parameter(satellite, 'kappa', KAPPA + 1).successful
    assert satellite.runtime.link.identity.kappa == KAPPA + 1  # at once
    loop.spin_until(lambda: rover.runtime.problems, "the rover's refusal of the new model")
    assert rover.runtime.executive.dropped[MISMATCH] >= 1
    assert f'kappa {KAPPA + 1} there, {KAPPA} here' in rover.runtime.problems.summary()
    assert set_parameter(rover, 'kappa', KAPPA + 1).successful
    assert rover.runtime.grid.model.kappa == KAPPA  # solving in the background
    assert rover.runtime.solver.wait(WAIT_SECONDS)
    loop.step(1, until=lambda: True)  # no check-in of its own: it switches at the tick
    loop.spin_until(loop.in_step, 'rover and satellite in step on the new model')
    assert rover.runtime.executive.identity == satellite.runtime.link.identity
    assert rover.runtime.grid.model.kappa == KAPPA + 1 and not rover.runtime.problems
    loop.step(2 * (KAPPA + 1))
    assert loop.in_step() and not satellite.runtime.refusals


def test_a_rover_alone_on_another_model_says_why_it_waits(loop, tmp_path):
    """It only waited, WARN on /diagnostics, while the satellite logged the refusal."""
    rover, satellite = small_loop(loop, tmp_path)
    loop.step(KAPPA)
    assert set_parameter(rover, 'kappa', KAPPA + 1).successful
    assert rover.runtime.solver.wait(WAIT_SECONDS)
    loop.step(KAPPA, until=lambda: True)  # it switches at its next check-in, then asks
    loop.spin_until(lambda: rover.runtime.problems, "the rover's refusal of the satellite's model")
    assert f'kappa {KAPPA} there, {KAPPA + 1} here' in rover.runtime.problems.summary()
    assert satellite.runtime.refusals


@pytest.mark.parametrize('name, value', [('kappa', KAPPA), ('map_file', SMALL_MAP)])
def test_a_change_to_the_world_a_node_runs_changes_nothing(loop, tmp_path, name, value):
    """
    ``ros2 param load`` of a node's own values started a new episode and a new solve.

    The parameter takes its value; the satellite stays in its episode, the rover in its
    session, and the loop in step.
    """
    rover, satellite = small_loop(loop, tmp_path)
    loop.step(KAPPA)
    link, session = satellite.runtime.link, rover.runtime.executive.session
    for node in (satellite, rover):
        assert set_parameter(node, name, value).successful
    assert satellite.runtime.link is link and not rover.runtime.solver.pending
    applied = satellite.runtime.world.total_ticks
    loop.step(2 * KAPPA)
    assert loop.in_step() and satellite.runtime.world.total_ticks == applied + 2 * KAPPA
    assert rover.runtime.executive.session == session


def test_the_newest_change_wins_while_a_solve_is_running(loop, tmp_path):
    rover, satellite = small_loop(loop, tmp_path)
    assert set_parameter(rover, 'discount', 0.9).successful
    assert set_parameter(rover, 'discount', 0.8).successful  # the first still solving or queued
    assert rover.runtime.solver.wait(WAIT_SECONDS)
    assert set_parameter(satellite, 'discount', 0.8).successful
    loop.step(KAPPA, until=lambda: True)
    loop.spin_until(loop.in_step, 'rover and satellite in step on the newest model')
    assert rover.runtime.grid.model.discount == 0.8
    assert rover.runtime.executive.identity == ModelIdentity.of_world(satellite.runtime.grid)


def test_a_new_map_file_is_switched_to_on_both(loop, tmp_path):
    rover, satellite = small_loop(loop, tmp_path)
    other = str(MAPS_DIRECTORY / 'counterexample.yaml')
    assert set_parameter(satellite, 'map_file', other).successful
    assert satellite.runtime.grid.name == 'counterexample'  # at once
    assert set_parameter(rover, 'map_file', other).successful
    assert rover.runtime.solver.wait(WAIT_SECONDS)
    loop.step(KAPPA, until=lambda: True)
    loop.spin_until(loop.in_step, 'rover and satellite in step on the new map')
    assert rover.runtime.grid.name == 'counterexample'
    assert rover.live_map.targets.template is rover.runtime.grid


def test_a_checkin_schedule_switches_the_satellite_at_once(make_node):
    from psomdp_ros.satellite_checkin import SatelliteCheckin

    satellite = make_node(SatelliteCheckin, map_file=SMALL_MAP)  # the map's own period
    assert set_parameter(satellite, 'checkin_schedule', [3, 4]).successful
    assert satellite.runtime.grid.model.schedule == (3, 4)
    assert satellite.runtime.link.identity == ModelIdentity.of_world(satellite.runtime.grid)


def test_an_empty_checkin_schedule_at_run_time_is_the_maps_own_period_again(make_node):
    """Refused before (a non-empty list was asked for): a live schedule could not be left."""
    from psomdp_ros.satellite_checkin import SatelliteCheckin

    satellite = make_node(SatelliteCheckin, map_file=SMALL_MAP)
    own = satellite.runtime.grid.model.schedule
    assert set_parameter(satellite, 'checkin_schedule', [3, 4]).successful
    for empty in Parameter.Type.BOOL_ARRAY, Parameter.Type.INTEGER_ARRAY:
        # ros2 param set NODE checkin_schedule "[]" sends an empty bool array
        assert set_parameter(satellite, 'checkin_schedule', [3, 4]).successful
        [result] = satellite.set_parameters([Parameter('checkin_schedule', empty, [])])
        assert result.successful, result.reason
        assert satellite.runtime.grid.model.schedule == own
    assert set_parameter(satellite, 'kappa', 2).successful  # no longer both
    assert satellite.runtime.grid.model.schedule == (2,)
    [result] = satellite.set_parameters(
        [Parameter('checkin_schedule', Parameter.Type.BOOL_ARRAY, [])]
    )
    assert result.successful  # kappa's holds
    assert satellite.runtime.grid.model.schedule == (2,)


@pytest.mark.parametrize('name', ['discount', 'tick_period', 'peer_timeout', 'log_throttle'])
def test_a_parameter_set_to_not_set_is_refused_and_kept(loop, tmp_path, name):
    """It was undeclared by rclpy: every later change, and configure, failed until a restart."""
    rover, satellite = small_loop(loop, tmp_path)
    for node in (rover, satellite):
        if not node.has_parameter(name):
            continue
        [result] = node.set_parameters([Parameter(name, Parameter.Type.NOT_SET)])
        assert not result.successful and 'cannot be unset at run time' in result.reason
        assert node.has_parameter(name)
    assert set_parameter(rover, 'kappa', KAPPA + 1).successful  # discount still there
