"""psomdp_core.closed_loop and psomdp_core.policy_cache, without ROS."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common import MAPS_DIRECTORY, Z_99
from psomdp_core import NaiveSolver, solve
from psomdp_core.closed_loop import RoverExecutive, SimulatedWorld, absorbing_values
from psomdp_core.composition import compose_sequences
from psomdp_core.gridworld import NOOP_ACTION, load_map
from psomdp_core.policy_cache import CACHE, SOLVED, load_or_solve
from psomdp_core.policy_io import PolicyMismatchError, load_policy

MAPS = MAPS_DIRECTORY


@pytest.fixture(scope="module")
def small():
    """rover_4x7 at κ=4 and its exact policy."""
    grid = load_map(MAPS / "rover_4x7.yaml", kappa=4)
    return grid, solve(NaiveSolver(), grid.model)


def closed_loop_returns(grid, solution, episodes, seed, max_ticks=600):
    """Episode returns of a RoverExecutive driving a SimulatedWorld directly (no messages)."""
    world = SimulatedWorld(grid.model, grid.start_state, grid.goal_states, np.random.default_rng(seed),
                           max_ticks=max_ticks, episodes=episodes)
    rover = RoverExecutive(grid.model, solution.plans, NOOP_ACTION)
    rover.check_in(world.state)
    returns = []
    while world.finished_episodes < episodes:
        step = world.apply(rover.next_action().action)
        if step.finished is not None:
            returns.append(step.finished.discounted_return)
        if step.checkin_state is not None:
            assert rover.check_in(step.checkin_state) is not None
    assert rover.dilatory_ticks == 0
    return np.array(returns)


def test_rover_waits_for_its_first_check_in(small):
    grid, solution = small
    rover = RoverExecutive(grid.model, solution.plans, NOOP_ACTION)
    assert not rover.started and rover.next_action() is None and rover.ticks == 0


def test_rover_runs_the_plan_and_its_belief_is_the_composed_distribution(small):
    grid, solution = small
    rover = RoverExecutive(grid.model, solution.plans, NOOP_ACTION)
    checkin = rover.check_in(grid.start_state)
    assert (checkin.tick, checkin.lateness) == (0, 0)
    actions = [rover.next_action().action for _ in range(4)]
    assert actions == list(solution.plans[grid.start_state])
    expected, _ = compose_sequences(grid.model, np.array([grid.start_state]), np.array([actions]))
    np.testing.assert_allclose(rover.belief, expected[0], rtol=0, atol=1e-12)


def test_rover_no_ops_when_the_check_in_is_late_and_truncates_the_late_plan(small):
    grid, solution = small
    rover = RoverExecutive(grid.model, solution.plans, NOOP_ACTION)
    rover.check_in(grid.start_state)
    for _ in range(4):
        rover.next_action()
    belief = rover.belief.copy()
    waiting = [rover.next_action() for _ in range(2)]
    assert [(issued.action, issued.dilatory) for issued in waiting] == [(NOOP_ACTION, True)] * 2
    assert rover.dilatory_ticks == 2
    np.testing.assert_array_equal(rover.belief, belief)
    state = int(np.argmax(belief))
    late = rover.check_in(state)
    assert (late.tick, late.lateness) == (4, 2)
    np.testing.assert_array_equal(rover.belief, np.eye(grid.model.num_states)[state])
    actions = [rover.next_action() for _ in range(3)]
    assert [issued.action for issued in actions[:2]] == list(solution.plans[state][:2])
    assert actions[2].dilatory and rover.dilatory_ticks == 3


def test_a_repeated_check_in_is_ignored(small):
    grid, solution = small
    rover = RoverExecutive(grid.model, solution.plans, NOOP_ACTION)
    rover.check_in(grid.start_state)
    rover.next_action()
    assert rover.check_in(grid.start_state) is None
    assert rover.checkins == 1


def test_goal_tail_is_the_exact_absorbing_value(small):
    grid, _ = small
    values = absorbing_values(grid.model)
    assert np.allclose(values[grid.goal_states], 100.0 / (1.0 - grid.model.discount))
    others = np.setdiff1d(np.arange(grid.model.num_states), grid.goal_states)
    assert np.isnan(values[others]).all()


def test_world_checks_in_every_kappa_ticks_and_accounts_the_return(small):
    grid, solution = small
    model = grid.model
    world = SimulatedWorld(model, grid.start_state, grid.goal_states, np.random.default_rng(3), max_ticks=500)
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
    world = SimulatedWorld(grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0),
                           max_ticks=6, episodes=2)
    steps = [world.apply(NOOP_ACTION) for _ in range(16)]
    finished = [(tick, step.episode, step.finished) for tick, step in enumerate(steps, 1) if step.finished]
    assert [(tick, episode) for tick, episode, _ in finished] == [(6, 0), (14, 1)]
    assert all(result.ticks == 6 and not result.reached and result.discounted_return == 0.0
               for _, _, result in finished)
    assert [tick for tick, step in enumerate(steps, 1) if step.new_episode] == [8]
    assert world.finished_episodes == 2 and world.episode_index == 1


def test_reanchor_restarts_the_schedule(small):
    grid, _ = small
    world = SimulatedWorld(grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), max_ticks=50)
    world.apply(NOOP_ACTION)
    assert world.reanchor() == grid.start_state and world.phase == 0
    steps = [world.apply(NOOP_ACTION) for _ in range(4)]
    assert [step.checkin_state is not None for step in steps] == [False, False, False, True]
    assert world.checkins_published == 3


def test_bad_world_and_executive_arguments_are_rejected(small):
    grid, solution = small
    with pytest.raises(ValueError, match="max_ticks"):
        SimulatedWorld(grid.model, 0, grid.goal_states, np.random.default_rng(0), max_ticks=0)
    world = SimulatedWorld(grid.model, 0, grid.goal_states, np.random.default_rng(0), max_ticks=5)
    with pytest.raises(ValueError, match="action"):
        world.apply(grid.model.num_actions)
    with pytest.raises(ValueError, match="plans"):
        RoverExecutive(grid.model, solution.plans[:-1], NOOP_ACTION)


def test_monte_carlo_mean_return_matches_the_value_without_ros(small):
    grid, solution = small
    returns = closed_loop_returns(grid, solution, episodes=1000, seed=11)
    half_width = Z_99 * returns.std(ddof=1) / math.sqrt(returns.size)
    assert abs(returns.mean() - solution.values[grid.start_state]) <= half_width


def test_policy_cache_hit_mismatch_and_refusal(small, tmp_path, monkeypatch):
    grid, _ = small
    path = tmp_path / "cache" / "policy.npz"
    first = load_or_solve(grid.model, path, grid.cells)
    assert first.source == SOLVED and first.rejected is None and path.exists()
    assert list(tmp_path.joinpath("cache").iterdir()) == [path]  # no temporary file left behind

    def no_solve(*_):
        raise AssertionError("solved although the cache matches")

    with monkeypatch.context() as patch:
        patch.setattr("psomdp_core.policy_cache.solve", no_solve)
        hit = load_or_solve(grid.model, path, grid.cells)
    assert hit.source == CACHE
    np.testing.assert_array_equal(hit.policy.plans, first.policy.plans)

    other = grid.model.with_kappa(3)
    before = path.read_bytes()
    with pytest.raises(PolicyMismatchError, match="kappa 4 in the file, 3 in the model"):
        load_or_solve(other, path, grid.cells, resolve_on_mismatch=False)
    assert path.read_bytes() == before
    resolved = load_or_solve(other, path, grid.cells)
    assert resolved.source == SOLVED and "kappa" in resolved.rejected
    assert load_policy(path, other).kappa == 3


def test_policy_cache_without_a_path_or_with_an_unwritable_one(small, tmp_path):
    grid, _ = small
    assert load_or_solve(grid.model, "").source == SOLVED
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    cached = load_or_solve(grid.model, blocker / "policy.npz")
    assert cached.source == SOLVED and "cannot write" in cached.write_error
