"""
psomdp_core.execution.simulation: sampling the dynamics.

Episodes open loop and one action at a time.
"""

from __future__ import annotations

import math

from common import MAPS_DIRECTORY, Z_99
import numpy as np
from psomdp_core import NaiveSolver, solve
from psomdp_core.execution.simulation import (
    absorbing_values,
    EpisodeResult,
    monte_carlo_returns,
    run_episode,
    sample_next_state,
    SimulatedWorld,
    step_reward,
    TransitionSampler,
    truncation_bound,
)
from psomdp_core.maps.gridworld import load_map, NOOP_ACTION
from psomdp_core.model import PSOMDP
import pytest
import reference as ref

MAPS = MAPS_DIRECTORY
SEED = 20240611


@pytest.fixture(scope='module')
def world():
    return load_map(MAPS / 'rover_4x7.yaml', kappa=2)


def corridor(kappa: int) -> PSOMDP:
    """
    Three cells in a row: action 0 steps right (deterministically), action 1 stays.

    R[s, a] = 10s + a + 1.
    """
    right = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 1]], dtype=float)
    rewards = 10.0 * np.arange(3)[:, None] + np.array([1.0, 2.0])
    return PSOMDP(np.stack([right, np.eye(3)]), rewards, kappa=kappa, discount=0.5)


def test_empirical_transition_frequencies_match_T(world):
    model = world.model
    draws = 4000
    states = np.repeat(np.arange(model.num_states), model.num_actions * draws)
    actions = np.tile(np.repeat(np.arange(model.num_actions), draws), model.num_states)
    successors = TransitionSampler(model).sample(states, actions, np.random.default_rng(SEED))
    counts = np.zeros((model.num_actions, model.num_states, model.num_states))
    np.add.at(counts, (actions, states, successors), 1)
    probabilities = model.dense_transitions()
    frequencies = counts / draws
    # Five binomial standard deviations per entry; impossible successors are never drawn.
    allowed = 5.0 * np.sqrt(probabilities * (1.0 - probabilities) / draws) + 1e-12
    assert np.all(np.abs(frequencies - probabilities) <= allowed)
    assert np.all(counts[probabilities == 0.0] == 0)


def test_sample_next_state_draws_possible_successors(world):
    rng = np.random.default_rng(SEED)
    start = world.start_state
    successors = {sample_next_state(world.model, start, 0, rng) for _ in range(200)}
    possible = set(world.model.transitions[0][start].indices)
    assert successors == possible
    assert all(isinstance(state, int) for state in successors)


def test_seeded_generators_reproduce_draws(world):
    plans = np.ones((world.model.num_states, 2), dtype=int)
    first = monte_carlo_returns(
        world.model, plans, world.start_state, np.random.default_rng(SEED), 20, 30
    )
    second = monte_carlo_returns(
        world.model, plans, world.start_state, np.random.default_rng(SEED), 20, 30
    )
    np.testing.assert_array_equal(first, second)
    single = run_episode(world.model, plans, world.start_state, np.random.default_rng(SEED), 30)
    assert (
        single.discounted_return
        == monte_carlo_returns(
            world.model, plans, world.start_state, np.random.default_rng(SEED), 1, 30
        )[0]
    )


def test_step_reward_is_R(world):
    assert (
        step_reward(world.model, world.start_state, 2) == world.model.rewards[world.start_state, 2]
    )


def test_plans_run_open_loop_from_the_checkin_state():
    model = corridor(kappa=2)
    plans = np.array([[0, 0], [1, 1], [1, 1]])
    result = run_episode(model, plans, 0, np.random.default_rng(SEED), max_ticks=4)
    # Ticks 0, 1 follow plans[0] (0 → 1 → 2, not plans[1] at tick 1); ticks 2, 3 follow plans[2].
    expected = 1.0 + 0.5 * 11.0 + 0.25 * 22.0 + 0.125 * 22.0
    assert result == EpisodeResult(
        ticks=4, checkins=2, discounted_return=pytest.approx(expected), reached=False
    )


def test_entering_a_goal_ends_the_episode():
    model = corridor(kappa=3)
    plans = np.zeros((3, 3), dtype=int)
    result = run_episode(
        model, plans, 0, np.random.default_rng(SEED), max_ticks=10, goal_states=[2]
    )
    assert result == EpisodeResult(
        ticks=2, checkins=1, discounted_return=pytest.approx(1.0 + 0.5 * 11.0), reached=True
    )


def test_episode_starting_at_a_goal_takes_no_action():
    model = corridor(kappa=2)
    result = run_episode(
        model, np.zeros((3, 2), dtype=int), 2, np.random.default_rng(SEED), 10, goal_states=[2]
    )
    assert result == EpisodeResult(ticks=0, checkins=0, discounted_return=0.0, reached=True)


def test_zero_ticks_is_an_empty_episode():
    result = run_episode(
        corridor(2), np.zeros((3, 2), dtype=int), 0, np.random.default_rng(SEED), 0
    )
    assert result == EpisodeResult(ticks=0, checkins=0, discounted_return=0.0, reached=False)


def test_monte_carlo_mean_matches_the_exact_value_of_the_plans(world):
    model = world.model
    plans = np.tile([1, 0], (model.num_states, 1))  # E then N after every check-in
    exact = ref.evaluate_plans(model, plans)[world.start_state]
    max_ticks = 300
    returns = monte_carlo_returns(
        model, plans, world.start_state, np.random.default_rng(SEED), 4000, max_ticks
    )
    standard_error = returns.std(ddof=1) / np.sqrt(returns.size)
    assert abs(returns.mean() - exact) <= 4.0 * standard_error + truncation_bound(model, max_ticks)


def test_truncation_bound():
    assert truncation_bound(corridor(2), 3) == pytest.approx(0.5**3 * 22.0 / 0.5)


STAY = np.zeros((3, 2), dtype=int)


@pytest.mark.parametrize(
    'call, message',
    [
        (
            lambda m, rng: run_episode(m, np.zeros((3, 3), dtype=int), 0, rng, 5),
            r'plans must be .* = \(3, 2\)',
        ),
        (
            lambda m, rng: run_episode(m, np.zeros((3, 2)), 0, rng, 5),
            'plans must be integer actions .* got float64',
        ),
        (
            lambda m, rng: run_episode(m, np.full((3, 2), 2), 0, rng, 5),
            r'plan action must lie in \[0, 2\), got 2',
        ),
        (
            lambda m, rng: run_episode(m, STAY, 3, rng, 5),
            r'start_state must lie in \[0, 3\), got 3',
        ),
        (
            lambda m, rng: run_episode(m, STAY, 0, rng, -1),
            'max_ticks must be an integer >= 0, got -1',
        ),
        (
            lambda m, rng: run_episode(m, STAY, 0, rng, 5, goal_states=[7]),
            r'goal state must lie in \[0, 3\), got 7',
        ),
        (
            lambda m, rng: monte_carlo_returns(m, STAY, 0, rng, 0, 5),
            'episodes must be an integer >= 1, got 0',
        ),
        (
            lambda m, rng: sample_next_state(m, 1.5, 0, rng),
            'state must be an integer index, got float64',
        ),
        (lambda m, rng: sample_next_state(m, 0, -1, rng), r'action must lie in \[0, 2\), got -1'),
        (lambda m, rng: step_reward(m, 4, 0), r'state must lie in \[0, 3\), got 4'),
    ],
)
def test_bad_arguments_are_refused(call, message):
    with pytest.raises(ValueError, match=message):
        call(corridor(2), np.random.default_rng(SEED))


@pytest.fixture(scope='module')
def small():
    """rover_4x7 at κ=4 and its exact policy."""
    grid = load_map(MAPS / 'rover_4x7.yaml', kappa=4)
    return grid, solve(NaiveSolver(), grid.model)


def test_goal_tail_is_the_exact_absorbing_value(small):
    grid, _ = small
    values = absorbing_values(grid.model)
    assert np.allclose(values[grid.goal_states], 100.0 / (1.0 - grid.model.discount))
    others = np.setdiff1d(np.arange(grid.model.num_states), grid.goal_states)
    assert np.isnan(values[others]).all()


def test_world_checks_in_every_kappa_ticks_and_accounts_the_return(small):
    grid, solution = small
    model = grid.model
    world = SimulatedWorld(
        model, grid.start_state, grid.goal_states, np.random.default_rng(3), max_ticks=500
    )
    plan_state, total, weight, checkin_ticks, result = world.state, 0.0, 1.0, [0], None
    for tick in range(200):
        action = int(solution.plans[plan_state][tick % model.kappa])
        if result is None:
            total += weight * model.rewards[world.state, action]
            weight *= model.discount
        step = world.apply(action)
        if step.finished is not None:
            result = step.finished
            total += weight * 100.0 / (1.0 - model.discount)
        if step.checkin_state is not None:
            checkin_ticks.append(tick + 1)
            plan_state = step.checkin_state
    assert checkin_ticks == list(range(0, 201, model.kappa))
    assert result.reached and world.goal_reached
    assert result.checkins == math.ceil(result.ticks / model.kappa)
    assert result.discounted_return == pytest.approx(total, rel=1e-12)


def test_world_starts_the_next_episode_at_a_check_in_and_truncates_at_max_ticks(small):
    grid, _ = small
    world = SimulatedWorld(
        grid.model,
        grid.start_state,
        grid.goal_states,
        np.random.default_rng(0),
        max_ticks=6,
        episodes=2,
    )
    steps = [world.apply(NOOP_ACTION) for _ in range(16)]
    finished = [
        (tick, step.episode, step.finished) for tick, step in enumerate(steps, 1) if step.finished
    ]
    assert [(tick, episode) for tick, episode, _ in finished] == [(6, 0), (14, 1)]
    assert all(
        result.ticks == 6 and not result.reached and result.discounted_return == 0.0
        for _, _, result in finished
    )
    assert [tick for tick, step in enumerate(steps, 1) if step.new_episode] == [8]
    assert world.finished_episodes == 2 and world.episode_index == 1


def test_with_a_schedule_every_episode_starts_at_a_pass_of_phase_0():
    """An episode started at another phase is worth that phase's value, not U*(start)."""
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', schedule=[2, 3])
    world = SimulatedWorld(
        grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), 1, episodes=3
    )
    steps = [world.apply(NOOP_ACTION) for _ in range(12)]
    started = [(tick, s.checkin_phase) for tick, s in enumerate(steps, 1) if s.new_episode]
    assert started == [(5, 0), (10, 0)]  # not at tick 2, a pass of phase 1


def test_reanchor_restarts_the_schedule(small):
    grid, _ = small
    world = SimulatedWorld(
        grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), max_ticks=50
    )
    world.apply(NOOP_ACTION)
    assert world.reanchor() == grid.start_state and world.ticks_since_pass == 0
    steps = [world.apply(NOOP_ACTION) for _ in range(4)]
    assert [step.checkin_state is not None for step in steps] == [False, False, False, True]
    assert world.checkins_published == 3


def test_open_loop_episodes_add_the_exact_goal_tail(small):
    grid, solution = small
    model = grid.model
    returns = monte_carlo_returns(
        model,
        solution.plans,
        grid.start_state,
        np.random.default_rng(SEED),
        2000,
        600,
        goal_states=grid.goal_states,
    )
    half_width = Z_99 * returns.std(ddof=1) / math.sqrt(returns.size)
    assert (
        abs(returns.mean() - solution.values[grid.start_state]) <= half_width
    )  # no truncation bias


def test_bad_world_arguments_are_rejected(small):
    grid, _ = small
    with pytest.raises(ValueError, match='max_ticks'):
        SimulatedWorld(grid.model, 0, grid.goal_states, np.random.default_rng(0), max_ticks=0)
    world = SimulatedWorld(grid.model, 0, grid.goal_states, np.random.default_rng(0), max_ticks=5)
    with pytest.raises(ValueError, match='action'):
        world.apply(grid.model.num_actions)


def absorbing_goal_model() -> PSOMDP:
    """State 1 is an absorbing goal paying 2 for every action; state 0 steps into it or stays."""
    step = np.array([[0.0, 1.0], [0.0, 1.0]])
    rewards = np.array([[0.0, 0.0], [2.0, 2.0]])
    return PSOMDP(np.stack([step, np.eye(2)]), rewards, kappa=1, discount=0.9)


def test_an_episode_that_starts_in_a_goal_earns_the_goals_rest():
    """It ended at once with return 0, where the goal is worth 2 / (1 - 0.9) = 20."""
    model = absorbing_goal_model()
    plans = np.zeros((2, 1), dtype=np.int64)
    episode = run_episode(model, plans, 1, np.random.default_rng(SEED), 10, goal_states=[1])
    assert (episode.ticks, episode.reached) == (0, True)
    assert episode.discounted_return == pytest.approx(20.0)
    returns = monte_carlo_returns(model, plans, 1, np.random.default_rng(SEED), 3, 10, [1])
    np.testing.assert_allclose(returns, 20.0)


@pytest.mark.parametrize('goals', [np.arange(2) == 1, [0.9]])
def test_goal_states_must_be_state_indices(goals):
    """A boolean mask was read as the states 0 and 1, a float 0.9 as state 0."""
    model = absorbing_goal_model()
    plans = np.zeros((2, 1), dtype=np.int64)
    with pytest.raises(ValueError, match='goal state must be an integer index'):
        run_episode(model, plans, 0, np.random.default_rng(SEED), 10, goal_states=goals)
    with pytest.raises(ValueError, match='goal state must be an integer index'):
        SimulatedWorld(model, 0, goals, np.random.default_rng(SEED), max_ticks=10)


@pytest.mark.parametrize(
    'action, message',
    [(1.5, 'action must be an integer index, got float64'), (True, 'got bool'), (2, r'\[0, 2\)')],
)
def test_a_world_refuses_an_action_that_is_no_action_index(action, message):
    """1.5 raised numpy's IndexError; True was taken as action 1."""
    world = SimulatedWorld(absorbing_goal_model(), 0, [1], np.random.default_rng(SEED), 10)
    with pytest.raises(ValueError, match=message):
        world.apply(action)
