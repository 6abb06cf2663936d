"""psomdp_core.execution.executive: the rover's end of the check-in protocol, without ROS."""

from __future__ import annotations

import math

from common import MAPS_DIRECTORY, Z_99
import numpy as np
from psomdp_core import NaiveSolver, solve
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    DUPLICATE,
    INVALID,
    MISMATCH,
    ModelIdentity,
    NO_COMMAND,
    NO_ROVER,
    OTHER_SESSION,
    PREVIOUS_WORLD,
    SatelliteLink,
)
from psomdp_core.execution.closed_loop import run_closed_loop
from psomdp_core.execution.executive import RoverExecutive, WAIT
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps.gridworld import load_map, NOOP_ACTION
from psomdp_core.solvers.composition import compose_sequences
import pytest

ROVER, SATELLITE = 7, 11  # session numbers


@pytest.fixture(scope='module')
def small():
    """rover_4x7 at κ=4 and its exact policy."""
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=4)
    return grid, solve(NaiveSolver(), grid.model)


def report(rover, state, index=1, follows=NO_COMMAND, satellite=SATELLITE, lost=0, identity=None):
    """Return a check-in as the satellite sends it (see SatelliteLink), for ``rover``'s session."""
    return CheckinReport(
        satellite=satellite,
        index=index,
        rover=rover.session,
        follows=follows,
        lost_commands=lost,
        identity=identity or rover.identity,
        state=state,
    )


def executive(grid, solution, session=ROVER, **options):
    """Return a RoverExecutive with the solved plans and values."""
    return RoverExecutive(grid.model, (solution.plans,), solution.values[None], session, **options)


def test_rover_waits_for_a_check_in_of_its_own(small):
    grid, solution = small
    rover = executive(grid, solution)
    assert not rover.started and rover.next_action() is None and rover.next_sequence == 0
    foreign = CheckinReport(
        SATELLITE, 0, NO_ROVER, NO_COMMAND, 0, rover.identity, grid.start_state
    )
    reception = rover.receive(foreign)  # e.g. the satellite's latched one, or a dead rover's
    assert reception.dropped == OTHER_SESSION and reception.request and not rover.started
    assert rover.request().next_sequence == 0 and rover.request().rover == ROVER


def test_rover_runs_the_plan_and_its_belief_is_the_composed_distribution(small):
    grid, solution = small
    rover = executive(grid, solution)
    checkin = rover.receive(report(rover, grid.start_state)).accepted
    assert checkin.lateness == 0
    actions = [rover.next_action().action for _ in range(4)]
    assert actions == list(solution.plans[grid.start_state])
    expected, _ = compose_sequences(grid.model, np.array([grid.start_state]), np.array([actions]))
    np.testing.assert_allclose(rover.belief, expected[0], rtol=0, atol=1e-12)


def test_waiting_rover_no_ops_when_the_check_in_is_late_and_truncates_the_late_plan(small):
    grid, solution = small
    rover = executive(grid, solution, on_missed_pass=WAIT)
    rover.receive(report(rover, grid.start_state))
    for _ in range(4):
        rover.next_action()
    belief = rover.belief.copy()
    waiting = [rover.next_action() for _ in range(2)]
    assert [(issued.action, issued.dilatory) for issued in waiting] == [(NOOP_ACTION, True)] * 2
    assert rover.dilatory_ticks == 2
    np.testing.assert_array_equal(rover.belief, belief)
    state = int(np.argmax(belief))
    late = rover.receive(report(rover, state, index=2, follows=3)).accepted  # after command 3
    assert late.lateness == 2
    np.testing.assert_array_equal(rover.belief, np.eye(grid.model.num_states)[state])
    actions = [rover.next_action() for _ in range(3)]
    assert [issued.action for issued in actions[:2]] == list(solution.plans[state][:2])
    assert actions[2].dilatory and rover.dilatory_ticks == 3


def test_a_check_in_after_an_earlier_command_propagates_the_belief_through_the_later_ones(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state))
    issued = [rover.next_action().action for _ in range(3)]
    accepted = rover.receive(report(rover, grid.start_state, index=2, follows=0)).accepted
    assert accepted.lateness == 2
    starts = np.array([grid.start_state])
    expected, _ = compose_sequences(grid.model, starts, np.array([issued[1:]]))
    np.testing.assert_allclose(rover.belief, expected[0], rtol=0, atol=1e-12)


def test_duplicate_stale_and_impossible_check_ins_are_dropped_and_counted(small):
    grid, solution = small
    rover = executive(grid, solution)
    first = report(rover, grid.start_state, index=3)
    rover.receive(first)
    rover.next_action()
    assert rover.receive(first).dropped == DUPLICATE
    assert rover.receive(report(rover, grid.start_state, index=2)).dropped == DUPLICATE  # older
    never_issued = report(rover, grid.start_state, index=4, follows=5)
    assert rover.receive(never_issued).dropped == INVALID
    assert rover.receive(report(rover, None, index=4)).dropped == INVALID  # not a cell of this map
    assert rover.checkins == 1 and rover.started
    assert rover.dropped == {DUPLICATE: 2, INVALID: 2}
    assert rover.receive(report(rover, grid.start_state, index=6, follows=0)).accepted is not None
    assert rover.lost_checkins == 2  # numbers 4 and 5 never arrived


def test_a_check_in_not_handed_to_receive_is_still_counted(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.drop(PREVIOUS_WORLD)
    assert rover.dropped == {PREVIOUS_WORLD: 1} and rover.received == 0 and not rover.started


def test_a_restarted_satellite_or_another_rover_ends_the_hold_and_the_rover_asks_again(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state, index=5))
    rover.next_action()
    old = CheckinReport(SATELLITE, 4, ROVER + 1, 9, 0, rover.identity, 0)  # older than accepted
    assert rover.receive(old).dropped == OTHER_SESSION and rover.started
    restarted = CheckinReport(SATELLITE + 1, 0, NO_ROVER, NO_COMMAND, 0, rover.identity, 0)
    reception = rover.receive(restarted)
    assert reception.dropped == OTHER_SESSION and reception.request and not rover.started
    assert rover.next_action() is None and rover.request().next_sequence == 1
    answer = rover.receive(report(rover, 0, satellite=SATELLITE + 1, index=1, follows=0))
    assert answer.accepted is not None and answer.accepted.lateness == 0


def test_a_satellite_on_another_model_is_refused_with_the_reason(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state))
    other = ModelIdentity.of(grid.model.with_kappa(6))
    reception = rover.receive(report(rover, grid.start_state, index=2, identity=other))
    assert reception.dropped == MISMATCH and not reception.request and not rover.started
    assert reception.problem.startswith('kappa 6 there, 4 here')
    discount = ModelIdentity.of(grid.model.with_discount(0.9))
    problem = rover.receive(report(rover, 0, index=3, identity=discount)).problem
    assert 'discount 0.9 there, 0.95 here' in problem
    other_map = ModelIdentity.of(load_map(MAPS_DIRECTORY / 'rover_6x11.yaml', kappa=4).model)
    problem = rover.receive(report(rover, 0, index=4, identity=other_map)).problem
    assert problem.startswith('model fingerprint')


def test_bad_executive_arguments_are_rejected(small):
    grid, solution = small
    values = solution.values[None]
    with pytest.raises(ValueError, match='plans'):
        RoverExecutive(grid.model, (solution.plans[:-1],), values, ROVER)
    with pytest.raises(ValueError, match=r'actions in \[0, 5\)'):
        RoverExecutive(grid.model, (np.full_like(solution.plans, 9),), values, ROVER)
    with pytest.raises(ValueError, match='one plan table per gap'):
        RoverExecutive(grid.model, (solution.plans, solution.plans), values, ROVER)
    with pytest.raises(ValueError, match=r'phase_values must be finite values of shape'):
        RoverExecutive(grid.model, (solution.plans,), solution.values, ROVER)
    with pytest.raises(ValueError, match='session'):
        executive(grid, solution, session=NO_ROVER)
    with pytest.raises(ValueError, match='on_missed_pass must be one of continue, wait'):
        executive(grid, solution, on_missed_pass='hope')
    with pytest.raises(ValueError, match=r'checkin_grace must be shorter .* \(4 ticks\), got 4'):
        executive(grid, solution, checkin_grace=4)
    with pytest.raises(ValueError, match='checkin_grace must be an integer >= 0'):
        executive(grid, solution, checkin_grace=-1)


def test_monte_carlo_mean_return_matches_the_value_without_ros(small):
    grid, solution = small
    run = run_closed_loop(
        grid.model,
        (solution.plans,),
        solution.values[None],
        grid.start_state,
        grid.goal_states,
        episodes=1000,
        seed=11,
        max_ticks=600,
    )
    assert run.dilatory_ticks == 0 and run.missed_passes == run.rover_missed_passes == 0
    returns = run.returns
    half_width = Z_99 * returns.std(ddof=1) / math.sqrt(returns.size)
    assert abs(returns.mean() - solution.values[grid.start_state]) <= half_width
