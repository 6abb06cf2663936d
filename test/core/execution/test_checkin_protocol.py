"""
psomdp_core.execution.checkin_protocol: the satellite's end.

Served rover, order, losses, schedule.
"""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinRequest,
    Command,
    DUPLICATE,
    INVALID,
    MAX_COMMAND_GAP,
    miss_generator,
    ModelIdentity,
    NO_COMMAND,
    NO_ROVER,
    OTHER_SESSION,
    SatelliteLink,
    TOO_FAR_AHEAD,
)
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps.gridworld import load_map, NOOP_ACTION
import pytest

ROVER, SATELLITE = 3, 5


@pytest.fixture
def link():
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=3)
    world = SimulatedWorld(
        grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), max_ticks=100
    )
    return SatelliteLink(world, SATELLITE)


def request(link, rover=ROVER, next_sequence=0, identity=None):
    return link.request(CheckinRequest(rover, next_sequence, identity or link.identity))


def test_the_first_check_in_follows_no_rover_and_a_request_starts_serving_one(link):
    first = link.checkin
    assert (first.index, first.rover, first.follows) == (0, NO_ROVER, NO_COMMAND)
    nobody_asked = link.command(Command(ROVER, 0, NOOP_ACTION))
    assert nobody_asked.dropped == OTHER_SESSION
    answer = request(link, next_sequence=4)
    assert (answer.satellite, answer.index, answer.rover, answer.follows) == (
        SATELLITE,
        1,
        ROVER,
        3,
    )
    assert answer.state == link.world.state
    assert request(link, next_sequence=4) is answer  # a repeated request: the same check-in again
    assert link.world.total_ticks == 0


def test_commands_apply_in_sequence_order_with_a_check_in_every_kappa(link):
    request(link)
    checkins = [link.command(Command(ROVER, number, NOOP_ACTION)).checkin for number in range(7)]
    assert [checkin.follows for checkin in checkins if checkin is not None] == [2, 5]
    assert [checkin.index for checkin in checkins if checkin is not None] == [2, 3]
    assert link.world.total_ticks == 7 and link.last_applied == 6


def test_gaps_are_lost_and_duplicates_late_arrivals_and_strangers_are_dropped(link):
    request(link)
    link.command(Command(ROVER, 0, NOOP_ACTION))
    outcome = link.command(Command(ROVER, 3, NOOP_ACTION))  # 1 and 2 never arrived
    assert outcome.lost == 2 and outcome.step is not None and link.lost_commands == 2
    assert link.command(Command(ROVER, 3, NOOP_ACTION)).dropped == DUPLICATE
    assert link.command(Command(ROVER, 2, NOOP_ACTION)).dropped == DUPLICATE  # arrived after 3
    assert link.command(Command(ROVER + 1, 4, NOOP_ACTION)).dropped == OTHER_SESSION
    assert link.command(Command(ROVER, 4, 99)).dropped == INVALID
    assert link.dropped == {DUPLICATE: 2, OTHER_SESSION: 1, INVALID: 1}
    checkin = link.command(Command(ROVER, 5, NOOP_ACTION)).checkin  # the third command applied
    assert checkin.follows == 5 and checkin.lost_commands == 2
    assert link.world.total_ticks == 3


def test_a_command_too_far_ahead_is_dropped_and_a_request_catches_up_a_long_outage(link):
    request(link)
    link.command(Command(ROVER, 0, NOOP_ACTION))
    forged = link.command(Command(ROVER, 2**62, NOOP_ACTION))
    assert forged.dropped == TOO_FAR_AHEAD and link.last_applied == 0 and link.lost_commands == 0
    assert link.command(Command(ROVER, 1 + MAX_COMMAND_GAP, NOOP_ACTION)).lost == MAX_COMMAND_GAP
    beyond = 2 + 3 * MAX_COMMAND_GAP  # an outage longer than the gap: the rover asks
    assert link.command(Command(ROVER, beyond, NOOP_ACTION)).dropped == TOO_FAR_AHEAD
    answer = request(link, next_sequence=beyond)  # counts at most MAX_COMMAND_GAP more lost
    assert answer.follows == beyond - 1 and link.lost_commands == 2 * MAX_COMMAND_GAP
    assert link.command(Command(ROVER, beyond, NOOP_ACTION)).step is not None


def test_a_request_of_the_rover_served_sets_no_applied_command_back(link):
    request(link)
    for number in range(5):
        link.command(Command(ROVER, number, NOOP_ACTION))
    latest = link.checkin
    stale = request(link, next_sequence=2)  # sent before commands 2 to 4, handled after them
    assert stale is latest and link.last_applied == 4 and link.lost_commands == 0
    assert request(link, next_sequence=5) is latest  # in step: nothing to set right
    assert link.command(Command(ROVER, 5, NOOP_ACTION)).lost == 0
    again = link.request(CheckinRequest(ROVER, 3, link.identity))  # queued behind a newer one
    assert again is link.checkin and link.last_applied == 5


def test_a_request_numbered_far_ahead_is_set_right_by_the_next_real_one(link):
    request(link)
    link.command(Command(ROVER, 0, NOOP_ACTION))
    request(link, next_sequence=10**15)  # forged: the real commands now look old
    assert link.command(Command(ROVER, 1, NOOP_ACTION)).dropped == DUPLICATE
    assert link.lost_commands == MAX_COMMAND_GAP  # at most that many counted for one request
    answer = request(link, next_sequence=2)  # the rover's, after its missed passes
    assert answer.follows == 1 and link.last_applied == 1
    assert link.command(Command(ROVER, 2, NOOP_ACTION)).step is not None


def test_a_request_numbered_far_ahead_before_any_command_is_set_right_by_the_rovers_own(link):
    """Before: the rover, not yet acting, got answers after command 10^15 - 1 for good."""
    request(link, next_sequence=10**15)  # forged, of the rover's session
    answer = request(link, next_sequence=0)
    assert answer.follows == NO_COMMAND and link.last_applied == NO_COMMAND
    assert link.command(Command(ROVER, 0, NOOP_ACTION)).step is not None


def test_queued_requests_handled_newest_first_never_set_the_count_back(link):
    """Before: the older request set it back, and commands under an answer were applied."""
    request(link)
    link.command(Command(ROVER, 0, NOOP_ACTION))
    newer = request(link, next_sequence=18)  # the stall's requests, the newer handled first
    assert newer.follows == 17 and link.lost_commands == 17
    assert request(link, next_sequence=15) is newer and link.last_applied == 17
    assert link.command(Command(ROVER, 15, NOOP_ACTION)).dropped == DUPLICATE


def test_a_request_that_overtook_the_command_before_it_changes_nothing(link):
    request(link)
    link.command(Command(ROVER, 0, NOOP_ACTION))
    latest = link.checkin
    assert request(link, next_sequence=2) is latest  # command 1 still on its way
    assert link.command(Command(ROVER, 1, NOOP_ACTION)).step is not None
    assert link.lost_commands == 0 and link.last_applied == 1


def test_a_new_rover_session_takes_over_and_the_old_ones_commands_are_dropped(link):
    request(link)
    link.command(Command(ROVER, 0, NOOP_ACTION))
    answer = request(link, rover=ROVER + 1)
    assert (answer.rover, answer.follows, answer.index) == (ROVER + 1, NO_COMMAND, 2)
    assert link.world.ticks_since_pass == 0  # the schedule restarts at the extra check-in
    assert link.command(Command(ROVER, 1, NOOP_ACTION)).dropped == OTHER_SESSION
    assert link.command(Command(ROVER + 1, 0, NOOP_ACTION)).step is not None


def test_a_rover_on_another_model_is_refused(link):
    identity = link.identity
    other = ModelIdentity(kappa=4, discount=identity.discount, fingerprint=identity.fingerprint)
    with pytest.raises(ValueError, match='^kappa 4 there, 3 here$'):
        request(link, identity=other)
    assert link.rover == NO_ROVER
    with pytest.raises(ValueError, match='session'):
        SatelliteLink(link.world, NO_ROVER)


def faulty_link(miss_probability=0.0, pass_delay=0, seed=0, episodes=1, max_ticks=100):
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=3)
    world = SimulatedWorld(
        grid.model,
        grid.start_state,
        grid.goal_states,
        np.random.default_rng(seed),
        max_ticks=max_ticks,
        episodes=episodes,
    )
    return SatelliteLink(world, SATELLITE, miss_probability, pass_delay, miss_generator(seed))


def test_a_missed_pass_publishes_nothing_and_is_counted():
    link = faulty_link(miss_probability=1.0)
    request(link)
    outcomes = [link.command(Command(ROVER, sequence, NOOP_ACTION)) for sequence in range(9)]
    assert all(outcome.checkin is None for outcome in outcomes)
    assert link.missed_passes == 3 and link.late_passes == 0
    assert link.world.checkins_published == 4  # the passes happened: the start and three


def test_an_episode_counts_only_the_check_ins_that_reached_the_rover():
    """Every pass counted before: `check-ins=4` in the demo's summary with every pass lost."""
    link = faulty_link(miss_probability=1.0, max_ticks=9)
    request(link)  # right after the start's pass: that check-in, not another
    outcomes = [link.command(Command(ROVER, sequence, NOOP_ACTION)) for sequence in range(9)]
    assert link.missed_passes == 3 and outcomes[-1].step.finished.checkins == 1
    held = faulty_link(pass_delay=5, max_ticks=8)
    request(held)
    for sequence in range(7):  # passes after commands 2 and 5, both held back
        assert held.command(Command(ROVER, sequence, NOOP_ACTION)).checkin is None
    request(held, rover=ROVER + 1)  # a new rover: the held-back check-ins are dropped
    last = held.command(Command(ROVER + 1, 7, NOOP_ACTION))
    assert held.missed_passes == 2 and last.step.finished.checkins == 2  # the start, the request


@pytest.mark.parametrize('faults', [{'miss_probability': 1.0}, {'pass_delay': 5}])
def test_a_request_answered_right_after_a_pass_taken_back_counts_its_answer(faults):
    """The answer reached the rover, yet neither it nor the pass's check-in was counted."""
    link = faulty_link(max_ticks=6, **faults)
    request(link)
    for sequence in range(3):  # the pass after command 2 is missed, or held back
        assert link.command(Command(ROVER, sequence, NOOP_ACTION)).checkin is None
    request(link, rover=ROVER + 1, next_sequence=3)  # right after that pass: published
    for sequence in range(3, 6):
        last = link.command(Command(ROVER + 1, sequence, NOOP_ACTION))
    assert last.step.finished.checkins == 2  # the start's and the answer


def test_a_delayed_check_in_is_the_observation_at_the_pass_published_later():
    link = faulty_link(pass_delay=2)
    request(link)
    checkins = {}
    for sequence in range(8):
        outcome = link.command(Command(ROVER, sequence, NOOP_ACTION))
        if outcome.checkin is not None:
            checkins[sequence] = outcome.checkin
    # Passes after commands 2 and 5, published two commands later; phase 0 of one gap.
    assert sorted(checkins) == [4, 7]
    assert [checkins[4].follows, checkins[7].follows] == [2, 5]
    assert [checkins[4].index, checkins[7].index] == [2, 3]
    assert {report.phase for report in checkins.values()} == {0}
    assert link.late_passes == 2 and link.missed_passes == 0 and link.checkin is checkins[7]


def test_the_pass_that_starts_a_new_episode_is_published_at_once():
    """The rover is put back at the start there: held back, it planned from its old belief."""
    link = faulty_link(pass_delay=2, episodes=2, max_ticks=2)
    request(link)
    outcomes = [link.command(Command(ROVER, sequence, NOOP_ACTION)) for sequence in range(8)]
    published = {sequence: o.checkin for sequence, o in enumerate(outcomes) if o.checkin}
    assert outcomes[2].step.new_episode and sorted(published) == [2, 7]  # the next one: delayed
    assert published[2].follows == 2 and published[2].state == link.world.start_state
    assert link.late_passes == 1


def test_a_check_in_held_back_past_an_episode_start_is_a_missed_pass_and_its_number_reused():
    """It counted late though never published, and the gap in numbers a lost check-in."""
    link = faulty_link(pass_delay=4, episodes=2, max_ticks=4)
    request(link)  # check-in 1
    outcomes = [link.command(Command(ROVER, sequence, NOOP_ACTION)) for sequence in range(6)]
    published = [(sequence, o.checkin) for sequence, o in enumerate(outcomes) if o.checkin]
    [(sequence, checkin)] = published  # the pass after command 2 was held until tick 7
    assert sequence == 5 and checkin.follows == 5 and checkin.index == 2
    assert link.late_passes == 0 and link.missed_passes == 1


def test_misses_are_drawn_per_pass_from_their_own_seeded_generator():
    counts = []
    for _ in range(2):
        link = faulty_link(miss_probability=0.5, seed=4)
        request(link)
        for sequence in range(300):
            link.command(Command(ROVER, sequence, NOOP_ACTION))
        counts.append((link.missed_passes, link.world.state))
    assert counts[0] == counts[1] and 30 < counts[0][0] < 70  # 100 passes, p = 1/2
    still = faulty_link(seed=4)  # no misses: the dynamics draw the same numbers
    request(still)
    for sequence in range(300):
        still.command(Command(ROVER, sequence, NOOP_ACTION))
    assert still.world.state == counts[0][1]


def test_bad_pass_faults_are_refused_naming_them(link):
    world = link.world
    for probability in (-0.1, 1.5, float('nan'), True):
        with pytest.raises(ValueError, match='miss_probability must be a probability in'):
            SatelliteLink(world, SATELLITE, probability, 0, miss_generator(0))
    with pytest.raises(ValueError, match='pass_delay must be an integer >= 0'):
        SatelliteLink(world, SATELLITE, 0.0, -1)
    with pytest.raises(ValueError, match='needs a miss_rng'):
        SatelliteLink(world, SATELLITE, 0.5, 0)
