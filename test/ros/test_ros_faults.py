"""
The faults of a real link, injected between the nodes on one executor.

Issue: restarts, stalls, lost / duplicated / reordered / stale messages, mismatched nodes.

A crash is ``loop.silence(node)`` (the node stops spinning and is destroyed only at the end,
without a goodbye, so its peers must time it out) followed by a fresh node; a stall is a
node silenced for a while and resumed; message faults go through ``FaultyLink``. Every
test checks the target: no invalid plan, the loss and drop counters account for every
message, and after the fault the rover is back in step (no dilatory ticks) within one
period κ. Measured numbers are printed (``pytest -s``).
"""

from __future__ import annotations

import time

from common import MAPS_DIRECTORY
from diagnostic_msgs.msg import DiagnosticStatus
from psomdp_core.execution.checkin_protocol import DUPLICATE, MISMATCH, NO_COMMAND, OTHER_SESSION
from psomdp_ros import conversions, topics
import pytest

SMALL_MAP = str(MAPS_DIRECTORY / 'rover_4x7.yaml')
KAPPA = 3
PEER_TIMEOUT = 0.5  # wall seconds


def small_loop(loop, tmp_path, rover=None, satellite=None, link=None):
    """rover_4x7 at κ = 3, endless episodes; both nodes started and in step."""
    loop.make_rover(
        map_file=SMALL_MAP, kappa=KAPPA, policy_file=str(tmp_path / 'policy.npz'), **(rover or {})
    )
    remaps = link.SATELLITE_REMAPS if link is not None else ()
    loop.make_satellite(
        map_file=SMALL_MAP, kappa=KAPPA, episodes=0, remaps=remaps, **(satellite or {})
    )
    loop.start()
    return loop.rover, loop.satellite


def assert_back_in_step_within_one_period(loop, what: str, until=None) -> int:
    """
    After a fault.

    One period κ to recover (dilatory ticks allowed), then 2κ ticks without a dilatory tick, in
    step at the end — the rover holds the satellite's latest check-in and every command was
    handled. Each tick waits for ``until`` (default: in step). The dilatory ticks of the
    recovery period, printed and returned.
    """
    rover = loop.rover
    before = rover.runtime.executive.dilatory_ticks
    loop.step(KAPPA, until=until)
    recovery = rover.runtime.executive.dilatory_ticks - before
    loop.step(2 * KAPPA, until=until)
    assert rover.runtime.executive.dilatory_ticks == before + recovery and loop.in_step(), what
    print(
        f'\n{what}: {recovery} dilatory ticks in the period after the fault, none after; '
        f'{rover.runtime.executive.dilatory_ticks} in all'
    )
    return recovery


def assert_commands_accounted(rover, satellite, first_sequence: int = 0) -> None:
    """
    Assert every command the rover issued to this satellite is accounted for.

    Every command from ``first_sequence`` on was applied or counted lost, and none is in flight.
    """
    link = satellite.runtime.link
    assert link.rover == rover.runtime.executive.session
    assert link.last_applied == rover.runtime.executive.next_sequence - 1
    issued = rover.runtime.executive.next_sequence - first_sequence
    assert satellite.world.total_ticks + link.lost_commands == issued


@pytest.mark.parametrize('goodbye', [False, True], ids=['killed', 'clean shutdown'])
def test_a_restarted_satellite_is_followed_within_one_period(loop, tmp_path, goodbye):
    rover, old = small_loop(loop, tmp_path)
    loop.step(2 * KAPPA + 1)  # mid-interval
    loop.destroy(old) if goodbye else loop.silence(old)
    new = loop.make_satellite(map_file=SMALL_MAP, kappa=KAPPA, episodes=0, seed=1)
    executive = rover.runtime.executive
    loop.spin_until(
        lambda: executive.started and executive.anchor.satellite == new.runtime.link.session,
        'a check-in of the new satellite',
    )
    first = rover.runtime.executive.anchor
    assert (
        first.follows == rover.runtime.executive.next_sequence - 1
        and rover.runtime.executive.lateness == 0
    )
    assert_back_in_step_within_one_period(loop, 'satellite restart')
    assert (
        new.runtime.link.checkin.follows - first.follows
    ) % KAPPA == 0  # a check-in every κ commands
    assert rover.runtime.executive.dilatory_ticks == 0
    assert_commands_accounted(rover, new, first.follows + 1)


def test_a_restarted_rover_ignores_the_stale_latched_check_in(loop, tmp_path):
    old, satellite = small_loop(loop, tmp_path, satellite={'peer_timeout': PEER_TIMEOUT})
    loop.step(2 * KAPPA + 2)  # the satellite moved the rover twice since the last check-in
    stale = satellite.runtime.link.checkin
    loop.silence(old)
    silenced = time.monotonic()
    new = loop.make_rover(
        map_file=SMALL_MAP, kappa=KAPPA, policy_file=str(tmp_path / 'policy.npz')
    )
    assert new.runtime.cached.source == 'cache'
    loop.spin_until(lambda: new.runtime.executive.started, "the new rover's own check-in")
    first = new.runtime.executive.anchor
    # The latched check-in of the old session is dropped if it arrives before the answer to
    # the new rover's request (on discovery either may come first).
    assert set(new.runtime.executive.dropped) <= {OTHER_SESSION}
    assert first.rover == new.runtime.executive.session and first.follows == NO_COMMAND
    assert first.index > stale.index
    assert first.state == satellite.world.state  # the cell now, not the stale one
    assert list(new.runtime.executive.plan) == list(
        new.runtime.cached.policy.plans[satellite.world.state]
    )
    assert_back_in_step_within_one_period(loop, 'rover restart')
    assert new.runtime.executive.dilatory_ticks == 0
    # The deadline is no timing target, only half of DDS's default 20 s lease; the seconds
    # measured (about peer_timeout) are printed.
    loop.spin_until(
        lambda: satellite.rover_watch.gone_silent >= 1,
        'the satellite noticing the dead rover',
        timeout=10,
    )
    print(
        f'the satellite noticed the dead rover {time.monotonic() - silenced:.2f} s after it '
        f'stopped (peer_timeout {PEER_TIMEOUT} s)'
    )


def last_status(diagnostics, node) -> DiagnosticStatus:
    """Return the latest status ``node`` published on /diagnostics."""
    statuses = [status for _, array in diagnostics for status in array.status]
    return [status for status in statuses if node.get_name() in status.name][-1]


@pytest.mark.parametrize('peer', ['satellite', 'rover'])
def test_a_silent_peer_is_noticed_in_about_its_timeout(loop, tmp_path, peer):
    diagnostics = loop.record(topics.DIAGNOSTICS)
    timeouts = {'peer_timeout': PEER_TIMEOUT}
    rover, satellite = small_loop(loop, tmp_path, rover=timeouts, satellite=timeouts)
    loop.step(2)
    both_alive = lambda: rover.satellite_watch.alive and satellite.rover_watch.alive  # noqa: E731
    loop.spin_until(both_alive, 'both peers alive')
    silent, watcher = (satellite, rover) if peer == 'satellite' else (rover, satellite)
    watch = rover.satellite_watch if peer == 'satellite' else satellite.rover_watch
    silenced = time.monotonic()
    loop.silence(silent)
    # As for a dead rover: 10 s is half of DDS's default lease, the seconds taken are printed.
    loop.spin_until(lambda: watch.gone_silent == 1, f'the {peer} noticed silent', timeout=10)
    seconds = time.monotonic() - silenced
    print(f'\nsilent {peer} noticed after {seconds:.2f} s (peer_timeout {PEER_TIMEOUT} s)')
    loop.spin_until(
        lambda: last_status(diagnostics, watcher).message.endswith('is silent'), 'the status'
    )
    assert last_status(diagnostics, watcher).level == DiagnosticStatus.WARN
    loop.resume(silent)
    loop.spin_until(both_alive, 'both peers alive again')
    assert_back_in_step_within_one_period(loop, f'{peer} silent and back')


@pytest.mark.parametrize(
    'stall', [2 * KAPPA + 1, 130], ids=['short stall', 'stall longer than the queue']
)
def test_a_stalled_satellite_loses_no_step(loop, tmp_path, stall):
    rover, satellite = small_loop(loop, tmp_path)
    loop.step(KAPPA + 1)
    loop.silence(satellite)  # SIGSTOP: its callbacks are withheld
    loop.step(stall, until=lambda: True)
    issued = rover.runtime.executive.next_sequence
    loop.resume(satellite)
    loop.spin_until(
        lambda: satellite.runtime.link.last_applied == issued - 1 and loop.in_step(), 'the backlog'
    )
    lost = satellite.runtime.link.lost_commands
    assert satellite.world.total_ticks + lost == issued  # every command applied or counted lost
    assert rover.runtime.executive.lost_commands == lost  # the rover learns it from the check-in
    print(
        f'\nstall of {stall} ticks: {issued} commands issued, {satellite.world.total_ticks} '
        f'applied, {lost} lost (counted by both ends), {rover.runtime.executive.dilatory_ticks} '
        'dilatory ticks during the stall'
    )
    if stall > topics.COMMAND_QOS.depth:
        assert lost > 0
    assert_back_in_step_within_one_period(loop, f'stall of {stall} ticks')


def link_quiet(loop, link) -> bool:
    """Everything the relays forwarded has been handled, and nothing is in flight."""
    rover, satellite = loop.rover, loop.satellite
    commands, checkins = link.commands, link.checkins
    last = rover.runtime.executive.last_received
    if checkins.last_forwarded is not None:
        forwarded = conversions.checkin_of(checkins.last_forwarded, rover.runtime.grid)
        if last is None or (last.satellite, last.index) != (forwarded.satellite, forwarded.index):
            return False
    return (
        len(commands.received) == rover.runtime.executive.next_sequence
        and satellite.runtime.link.received == commands.forwarded
        and len(checkins.received) == satellite.checkins_published
    )


def test_lost_duplicated_and_reordered_commands_are_counted_and_the_loop_recovers(loop, tmp_path):
    link = loop.link()
    rover, satellite = small_loop(loop, tmp_path, link=link)
    quiet = lambda: link_quiet(loop, link)  # noqa: E731
    loop.step(KAPPA + 1)
    link.commands.to_drop = 2
    loop.step(2, until=quiet)
    assert (
        satellite.runtime.link.lost_commands == 0
    )  # not yet known: the gap shows at the next command
    loop.step(1, until=quiet)
    assert satellite.runtime.link.lost_commands == 2
    assert_back_in_step_within_one_period(loop, '2 lost commands', quiet)
    # The pass came two commands after the rover expected it (the world ticks per applied
    # command): counted missed at its deadline, the rover drove on from its belief, and the
    # check-in, prompt after its own observation, re-anchored it.
    executive = rover.runtime.executive
    assert executive.lost_commands == 2 and executive.dilatory_ticks == 0
    assert (executive.missed_passes, executive.late_passes) == (1, 0)

    link.commands.to_duplicate = 3
    loop.step(3, until=quiet)
    assert satellite.runtime.link.dropped[DUPLICATE] == 3 and link.commands.duplicated == 3

    link.commands.holding = True
    loop.step(2, until=quiet)
    link.commands.release(reverse=True)  # the later command arrives first
    loop.spin_until(quiet, 'the reordered commands')
    assert (
        satellite.runtime.link.dropped[DUPLICATE] == 4
        and satellite.runtime.link.lost_commands == 3
    )
    assert_back_in_step_within_one_period(loop, 'duplicated and reordered commands', quiet)
    issued = rover.runtime.executive.next_sequence
    assert satellite.world.total_ticks + satellite.runtime.link.lost_commands == issued
    assert satellite.runtime.link.received == issued - 2 + 3  # 2 dropped by the link, 3 duplicated
    print(
        f'commands: {issued} issued, {satellite.world.total_ticks} applied, '
        f'{satellite.runtime.link.lost_commands} lost, '
        f'{satellite.runtime.link.dropped[DUPLICATE]} dropped as duplicate or late; '
        f'dilatory ticks {rover.runtime.executive.dilatory_ticks}'
    )


def test_duplicated_stale_and_lost_check_ins_are_counted_and_the_loop_recovers(loop, tmp_path):
    link = loop.link()
    rover, satellite = small_loop(loop, tmp_path, link=link)
    quiet = lambda: link_quiet(loop, link)  # noqa: E731
    loop.step(KAPPA)
    duplicates = rover.runtime.executive.dropped[DUPLICATE]  # a repeated request is answered twice
    loop.step(KAPPA, until=quiet)
    link.checkins.inject(link.checkins.last_forwarded)  # a duplicate
    loop.spin_until(
        lambda: rover.runtime.executive.dropped[DUPLICATE] == duplicates + 1, 'the duplicate'
    )
    link.checkins.inject(link.checkins.received[-2])  # a stale copy arriving late
    loop.spin_until(
        lambda: rover.runtime.executive.dropped[DUPLICATE] == duplicates + 2, 'the stale check-in'
    )
    assert rover.runtime.executive.dilatory_ticks == 0
    assert loop.in_step()
    checkins_before = rover.runtime.executive.checkins
    link.checkins.to_drop = 1
    loop.step(KAPPA, until=quiet)
    assert rover.runtime.executive.checkins == checkins_before  # nothing acted on
    assert_back_in_step_within_one_period(loop, 'a lost check-in', quiet)
    executive = rover.runtime.executive
    assert executive.lost_checkins == 1 and executive.dilatory_ticks == 0
    assert executive.missed_passes == 1 and executive.belief_plans == 1
    executive = rover.runtime.executive
    print(
        f'check-ins: {executive.received} received, {executive.checkins} accepted, '
        f'dropped {dict(executive.dropped)}, lost {executive.lost_checkins}'
    )


@pytest.mark.parametrize(
    'rover_parameters, problem',
    [
        ({'kappa': 4}, 'kappa 3 there, 4 here'),
        ({'map_file': str(MAPS_DIRECTORY / 'rover_6x11.yaml')}, 'model fingerprint'),
    ],
    ids=['other kappa', 'other map'],
)
def test_nodes_on_another_model_refuse_each_other_with_the_reason(
    loop, tmp_path, rover_parameters, problem
):
    diagnostics = loop.record(topics.DIAGNOSTICS)
    plans = loop.record(topics.PLAN)
    actions = loop.record(topics.ACTION)
    parameters = {'map_file': SMALL_MAP, 'kappa': KAPPA, **rover_parameters}
    rover = loop.make_rover(policy_file=str(tmp_path / 'policy.npz'), **parameters)
    satellite = loop.make_satellite(map_file=SMALL_MAP, kappa=KAPPA)
    loop.spin_until(
        lambda: rover.runtime.executive.dropped[MISMATCH] >= 1 and satellite.runtime.refusals,
        'the refusal',
    )
    loop.step(2 * KAPPA, until=lambda: True)
    assert not rover.runtime.executive.started and rover.runtime.executive.next_sequence == 0
    assert plans == [] and actions == [] and satellite.world.total_ticks == 0
    assert len(rover.runtime.problems) == 1 and problem in next(iter(rover.runtime.problems))
    loop.spin_until(
        lambda: diagnostics and problem in last_status(diagnostics, rover).message,
        "the rover's error on /diagnostics",
    )
    assert last_status(diagnostics, rover).level == DiagnosticStatus.ERROR
    refused = next(iter(satellite.runtime.refusals))
    assert (
        refused.rover == rover.runtime.executive.session
        and satellite.runtime.refused_requests >= 1
    )


def test_the_satellite_error_clears_once_a_rover_on_its_model_is_served(loop, tmp_path):
    diagnostics = loop.record(topics.DIAGNOSTICS)
    wrong = loop.make_rover(policy_file=str(tmp_path / 'wrong.npz'), map_file=SMALL_MAP, kappa=4)
    satellite = loop.make_satellite(map_file=SMALL_MAP, kappa=KAPPA)
    loop.spin_until(lambda: satellite.runtime.refusals, 'the refusal')

    def satellite_level():
        published = any(
            satellite.get_name() in status.name
            for _, array in diagnostics
            for status in array.status
        )
        return last_status(diagnostics, satellite).level if published else None

    loop.spin_until(
        lambda: satellite_level() == DiagnosticStatus.ERROR,
        "the satellite's error on /diagnostics",
    )
    loop.destroy(wrong)
    loop.make_rover(policy_file=str(tmp_path / 'right.npz'), map_file=SMALL_MAP, kappa=KAPPA)
    loop.start()
    assert not satellite.runtime.refusals
    loop.spin_until(
        lambda: satellite_level() == DiagnosticStatus.OK, "the satellite's OK on /diagnostics"
    )


def test_malformed_protocol_messages_are_dropped_and_counted(loop, tmp_path):
    from std_msgs.msg import Float64MultiArray, Int64MultiArray

    link = loop.link()
    rover, satellite = small_loop(loop, tmp_path, link=link)
    loop.step(KAPPA)
    bad_command = Int64MultiArray(
        data=[rover.runtime.executive.session, 99]
    )  # no layout, a field short
    link.commands.inject(bad_command)
    link.requests.inject(Float64MultiArray(data=[1.0]))
    bad_checkin = conversions.checkin_message(rover.runtime.grid, satellite.runtime.link.checkin)
    bad_checkin.data[5] = float('nan')  # the row
    link.checkins.inject(bad_checkin)
    loop.spin_until(
        lambda: satellite.reader.malformed == 2 and rover.reader.malformed == 1,
        'the malformed messages',
    )
    assert_back_in_step_within_one_period(loop, 'malformed messages')
    assert rover.runtime.executive.dilatory_ticks == 0
