"""psomdp_core.execution.executive: the rover's end of the check-in protocol, without ROS."""

from __future__ import annotations

import math

from common import MAPS_DIRECTORY, Z_99
import numpy as np
from psomdp_core import best_sequence_for_belief, NaiveSolver, PSOMDP, solve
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
)
from psomdp_core.execution.closed_loop import ClosedLoopRun, run_closed_loop, Z_95
from psomdp_core.execution.executive import RoverExecutive, WAIT
from psomdp_core.maps.gridworld import load_map, NOOP_ACTION
from psomdp_core.solvers.composition import compose_sequences
import pytest

ROVER, SATELLITE = 7, 11  # session numbers


@pytest.fixture(scope='module')
def small():
    """rover_4x7 at κ=4 and its exact policy."""
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=4)
    return grid, solve(NaiveSolver(), grid.model)


def report(
    rover, state, index=1, follows=NO_COMMAND, satellite=SATELLITE, lost=0, identity=None, phase=0
):
    """Return a check-in as the satellite sends it (see SatelliteLink), for ``rover``'s session."""
    return CheckinReport(
        satellite=satellite,
        index=index,
        rover=rover.session,
        follows=follows,
        lost_commands=lost,
        identity=identity or rover.identity,
        state=state,
        phase=phase,
    )


def executive(grid, solution, session=ROVER, **options):
    """Return a RoverExecutive with the solved plans and values."""
    plans, values = solution.phase_plans, solution.phase_values
    return RoverExecutive(grid.model, plans, values, session, **options)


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


@pytest.mark.parametrize('mode', ['continue', WAIT])
def test_after_a_pause_the_check_in_held_is_taken_back_and_the_plan_goes_on(small, mode):
    """It was dropped as invalid for good; in wait mode taken back, the plan restarted."""
    grid, solution = small
    rover = executive(grid, solution, on_missed_pass=mode)
    last = report(rover, grid.start_state)
    rover.receive(last)
    first = [rover.next_action().action for _ in range(2)]
    belief = rover.belief.copy()
    rover.await_checkin()  # paused inside the gap: the satellite in step answers with `last`
    assert not rover.started and rover.next_action() is None
    accepted = rover.receive(last).accepted
    assert accepted is not None and accepted.lateness == 2 and rover.started
    np.testing.assert_array_equal(rover.belief, belief)
    np.testing.assert_array_equal(accepted.plan, solution.plans[grid.start_state][2:])
    rest = [rover.next_action().action for _ in range(2)]
    assert first + rest == list(solution.plans[grid.start_state])
    assert rover.checkins == 1 and rover.late_passes == 0 and rover.belief_plans == 0
    assert rover.dropped[INVALID] == 0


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
    rover.next_action()
    rover.next_action()
    assert rover.receive(report(rover, grid.start_state, index=6, follows=2)).accepted is not None
    assert rover.lost_checkins == 2  # numbers 4 and 5 never arrived


def test_a_copy_numbered_high_is_taken_and_the_next_pass_overtakes_it(small):
    """A forged number does not make the later check-ins look stale, nor count as lost."""
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state, index=3))
    forged = report(rover, grid.start_state, index=10**15)  # the same observation
    assert rover.receive(forged).accepted is not None and rover.lost_checkins == 0
    for _ in range(4):
        rover.next_action()
    state = int(np.argmax(rover.belief))
    assert rover.receive(report(rover, state, index=4, follows=3)).accepted is not None
    assert rover.receive(report(rover, state, index=3, follows=3)).dropped == DUPLICATE
    assert rover.lost_checkins == 0 and rover.passes_missed_in_a_row == 0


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
        solution.phase_plans,
        solution.phase_values,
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


def belief_after(grid, state, actions):
    """Return the belief of a rover seen in ``state`` that then issued ``actions``."""
    belief, _ = compose_sequences(grid.model, np.array([state]), np.array([actions]))
    return belief[0]


def test_at_a_missed_pass_the_rover_plans_the_gap_from_its_belief(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state))
    issued = [rover.next_action().action for _ in range(4)]
    missed = rover.next_action()  # the pass after command 3 did not come
    belief = belief_after(grid, grid.start_state, issued)
    best = best_sequence_for_belief(grid.model, belief, 4, solution.values)
    assert missed.missed_phase == 0 and not missed.dilatory
    np.testing.assert_array_equal(missed.plan, best.actions)
    rest = [rover.next_action() for _ in range(3)]
    assert [missed.action] + [issued.action for issued in rest] == list(best.actions)
    assert all(issued.missed_phase is None for issued in rest)
    assert (rover.missed_passes, rover.dilatory_ticks, rover.belief_plans) == (1, 0, 1)
    expected = belief_after(grid, grid.start_state, issued + list(best.actions))
    np.testing.assert_allclose(rover.belief, expected, rtol=0, atol=1e-12)


def test_after_several_misses_in_a_row_the_rover_keeps_planning_from_its_belief(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state))
    issued = [rover.next_action() for _ in range(4 * 4)]  # three passes missed
    assert [tick.missed_phase is not None for tick in issued] == [False, False, False, False] + [
        True,
        False,
        False,
        False,
    ] * 3
    assert rover.missed_passes == 3 and rover.dilatory_ticks == 0
    actions = [tick.action for tick in issued]
    for start in (4, 8, 12):
        belief = belief_after(grid, grid.start_state, actions[:start])
        best = best_sequence_for_belief(grid.model, belief, 4, solution.values)
        np.testing.assert_array_equal(issued[start].plan, best.actions)
        assert actions[start: start + 4] == list(best.actions)


def test_a_late_check_in_replans_the_ticks_left_from_the_observed_cell(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state))
    actions = [rover.next_action().action for _ in range(6)]  # a miss after command 3
    observed = 9
    late = rover.receive(report(rover, observed, index=2, follows=3)).accepted
    assert late.late and late.lateness == 2
    assert (rover.missed_passes, rover.late_passes) == (1, 1)
    belief = belief_after(grid, observed, actions[4:])
    np.testing.assert_allclose(rover.belief, belief, rtol=0, atol=1e-12)
    best = best_sequence_for_belief(grid.model, belief, 2, solution.values)  # commands 6, 7
    np.testing.assert_array_equal(late.plan, best.actions)
    assert [rover.next_action().action for _ in range(2)] == list(best.actions)
    assert rover.next_action().missed_phase == 0  # the pass after command 7 did not come
    assert rover.dilatory_ticks == 0


def test_a_check_in_within_the_grace_is_on_time_and_the_rover_waited_for_it(small):
    grid, solution = small
    rover = executive(grid, solution, checkin_grace=1)
    rover.receive(report(rover, grid.start_state))
    for _ in range(4):
        rover.next_action()
    waiting = rover.next_action()
    assert waiting.dilatory and waiting.action == NOOP_ACTION and waiting.missed_phase is None
    accepted = rover.receive(report(rover, 9, index=2, follows=3)).accepted
    assert not accepted.late and accepted.lateness == 1 and rover.missed_passes == 0
    # Planned from cell 9 (the no-op kept it there) for the three ticks left.
    certain = np.eye(grid.model.num_states)[9]
    best = best_sequence_for_belief(grid.model, certain, 3, solution.values)
    np.testing.assert_array_equal(accepted.plan, best.actions)


def test_a_check_in_later_than_a_whole_gap_plans_the_gap_the_rover_is_in(small):
    grid, solution = small
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state))
    actions = [rover.next_action().action for _ in range(10)]  # misses after commands 3, 7
    accepted = rover.receive(report(rover, 9, index=2, follows=3)).accepted
    assert accepted.late and accepted.lateness == 6
    belief = belief_after(grid, 9, actions[4:])
    best = best_sequence_for_belief(grid.model, belief, 2, solution.values)  # commands 10, 11
    np.testing.assert_array_equal(accepted.plan, best.actions)


def test_without_misses_continue_and_wait_run_the_same_loop_and_every_miss_is_counted(small):
    grid, solution = small
    runs = {}
    for mode, probability, delay in [
        ('continue', 0.0, 0),
        ('wait', 0.0, 0),
        ('continue', 0.3, 0),
        ('wait', 0.3, 0),
        ('continue', 0.3, 1),
    ]:
        runs[mode, probability, delay] = run = run_closed_loop(
            grid.model,
            solution.phase_plans,
            solution.phase_values,
            grid.start_state,
            grid.goal_states,
            episodes=60,
            seed=3,
            miss_probability=probability,
            pass_delay=delay,
            on_missed_pass=mode,
        )
        assert run.rover_missed_passes == run.missed_passes + run.late_passes
        assert run.rover_late_passes == run.late_passes
        assert run.reached.all()
    np.testing.assert_array_equal(
        runs['continue', 0.0, 0].returns, runs['wait', 0.0, 0].returns
    )
    assert runs['continue', 0.3, 0].missed_passes > 0 and runs['continue', 0.3, 1].late_passes > 0
    for key in [('continue', 0.3, 0), ('continue', 0.3, 1)]:
        assert runs[key].dilatory_ticks == 0 and runs[key].belief_plans > 0
    assert runs['wait', 0.3, 0].dilatory_ticks > 0 and runs['wait', 0.3, 0].belief_plans == 0


def test_with_a_schedule_a_missed_pass_plans_its_own_gap_towards_the_next_phase():
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', schedule=[2, 3])
    solution = solve(NaiveSolver(), grid.model)
    rover = executive(grid, solution)
    rover.receive(report(rover, grid.start_state))  # phase 0: a gap of 2
    issued = [rover.next_action() for _ in range(2 + 3 + 2)]
    actions = [tick.action for tick in issued]
    assert actions[:2] == list(solution.phase_plans[0][grid.start_state])
    # The pass of phase 1 is missed: 3 ticks towards U_0; then the one of phase 0: 2 towards U_1.
    for start, phase, gap in [(2, 1, 3), (5, 0, 2)]:
        assert issued[start].missed_phase == phase and rover.schedule[phase] == gap
        belief = belief_after(grid, grid.start_state, actions[:start])
        following = solution.phase_values[(phase + 1) % 2]
        best = best_sequence_for_belief(grid.model, belief, gap, following)
        np.testing.assert_array_equal(issued[start].plan, best.actions)
        assert actions[start: start + gap] == list(best.actions)
    # A check-in of the pass of phase 1 after command 1, arriving after command 6: the rover is
    # at the end of phase 0's gap, and at the next tick plans phase 1's gap from cell 4.
    late = rover.receive(report(rover, 4, index=2, follows=1, phase=1)).accepted
    assert late.late and late.lateness == 5 and rover.phase == 0 and late.plan.size == 0
    belief = belief_after(grid, 4, actions[2:])
    best = best_sequence_for_belief(grid.model, belief, 3, solution.phase_values[0])
    missed = rover.next_action()
    assert missed.missed_phase == 1
    np.testing.assert_array_equal(missed.plan, best.actions)
    assert (rover.missed_passes, rover.late_passes, rover.dilatory_ticks) == (3, 1, 0)


@pytest.mark.parametrize('scale', [1.0, 1e300, -1e300])
def test_the_half_width_of_returns_near_the_largest_values_is_finite(scale):
    """Squared, returns near VALUE_LIMIT overflowed: psomdp simulate printed ci95=inf."""
    returns = scale * np.array([0.5, 1.0, 0.75, 0.25])
    run = ClosedLoopRun(returns, np.ones(4, dtype=bool), 0, 0, 0, 0, 0, 0)
    expected = Z_95 * 0.3227486121839514 * abs(scale) / 2.0  # std(ddof=1) of the fractions
    assert run.half_width == pytest.approx(expected, rel=1e-12)


def test_a_long_blackout_keeps_the_belief_a_distribution_on_a_model_of_rounded_rows():
    """Rows summing to 1 + 9e-10 (accepted) drifted the belief: refused after ~1100 ticks."""
    rng = np.random.default_rng(0)
    transitions = rng.random((3, 4, 4)) ** 3
    transitions /= transitions.sum(axis=2, keepdims=True)
    transitions[2] = np.eye(4)
    transitions[:2] *= 1 + 9e-10
    model = PSOMDP(transitions, rng.normal(size=(4, 3)), kappa=4, discount=0.9, noop=2)
    solution = solve(NaiveSolver(), model)
    rover = RoverExecutive(model, solution.phase_plans, solution.phase_values, ROVER)
    rover.receive(report(rover, 0))
    for _ in range(1500):  # every pass missed: plans from the belief, gap after gap
        rover.next_action()
    assert rover.belief_plans > 300 and abs(rover.belief.sum() - 1.0) < 1e-12
