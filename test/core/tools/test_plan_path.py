"""Most likely path of a plan: the most likely successor after each action, period after period."""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core import BranchAndBoundSolver, PSOMDP, solve
from psomdp_core.maps.gridworld import build_grid_world, GridRewards, load_map, MotionNoise
from psomdp_core.tools.plan_path import _row_argmax, most_likely_path, most_likely_successors
import pytest

N, E, S, W, NOOP = range(5)
REWARDS = GridRewards(goal=10.0, step=-1.0, collision=-5.0)
NOISE = MotionNoise(stay=0.1, drift_left=0.05, drift_right=0.05)


def corridor(noise: MotionNoise = NOISE, kappa: int = 2):
    """Two rows: 'S...G' over '.....'; states 0..4 the top row, 5..9 the bottom."""
    return build_grid_world(['S...G', '.....'], noise, REWARDS, kappa=kappa, discount=0.9)


def test_successors_are_the_intended_cells_unless_staying_is_likelier():
    world = corridor()
    successors = most_likely_successors(world.model)
    assert successors.shape == (5, 10)
    assert list(successors[E, :4]) == [1, 2, 3, 4]
    assert successors[N, 0] == 0  # off the map: blocked, stays
    assert successors[S, 0] == 5
    assert list(successors[NOOP]) == list(range(10))
    assert successors[E, 4] == 4  # the goal is absorbing
    sticky = corridor(MotionNoise(stay=0.5, drift_left=0.1, drift_right=0.1))
    assert most_likely_successors(sticky.model)[E, 0] == 0


def test_ties_go_to_the_lowest_state():
    # north from (1, 1) (state 6): intended (0, 1) 0.4 ties with staying 0.4; drifts 0.1 each.
    world = corridor(MotionNoise(stay=0.4, drift_left=0.1, drift_right=0.1))
    north = world.model.transitions[N]
    assert north[6, 1] == north[6, 6] == pytest.approx(0.4)
    assert most_likely_successors(world.model)[N, 6] == 1


def test_successors_are_scipys_argmax_on_random_models_with_ties_and_unsorted_entries():
    """The vectorised argmax (SciPy's took 4 s a check-in on a 160 000-state map)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        count = int(rng.integers(1, 30))
        dense = np.round(rng.random((2, count, count)), 1) * (rng.random((2, count, count)) < 0.4)
        dense[:, np.arange(count), rng.integers(0, count, count)] += 0.5  # ties with 0.5 abound
        dense /= dense.sum(axis=2, keepdims=True)
        model = PSOMDP(list(dense), np.zeros((count, 2)), kappa=1, discount=0.5)
        shuffled = model.transitions[0].copy()
        for row in range(count):  # the same matrix with its rows' entries stored reversed
            entries = slice(shuffled.indptr[row], shuffled.indptr[row + 1])
            shuffled.indices[entries] = shuffled.indices[entries][::-1]
            shuffled.data[entries] = shuffled.data[entries][::-1]
        expected = [np.asarray(matrix.argmax(axis=1)).ravel() for matrix in model.transitions]
        np.testing.assert_array_equal(most_likely_successors(model), expected)
        np.testing.assert_array_equal(_row_argmax(shuffled), expected[0])


def test_path_follows_each_checkin_plan_and_stops_at_a_repeat():
    world = corridor()
    plans = np.full((10, 2), E)
    plans[:, 1] = NOOP
    one = most_likely_path(world.model, plans, state=0)
    assert list(one) == [0, 1, 1]
    many = most_likely_path(world.model, plans, state=0, periods=10)
    assert list(many) == [0, 1, 1, 2, 2, 3, 3, 4, 4, 4, 4]  # the goal repeats: stop
    plans[:] = NOOP
    assert list(most_likely_path(world.model, plans, state=6, periods=10)) == [6, 6, 6]


def test_solved_path_reaches_the_goal_of_the_default_map():
    world = load_map(MAPS_DIRECTORY / 'rover_6x11.yaml')
    solution = solve(BranchAndBoundSolver(), world.model)
    periods = world.model.num_states
    path = most_likely_path(world.model, solution.plans, world.start_state, periods=periods)
    assert path[0] == world.start_state and path[-1] in world.goal_states
    assert (len(path) - 1) % world.model.kappa == 0


@pytest.mark.parametrize(
    'plans, state, periods, message',
    [
        (np.zeros((3, 2), dtype=int), 0, 1, r'plans must have shape \(S, kappa\) with S = 10'),
        (np.zeros((10, 2), dtype=int), 10, 1, r'state must lie in \[0, 10\), got 10'),
        (np.zeros((10, 2), dtype=int), 0, 0, r'periods must be at least 1, got 0'),
    ],
)
def test_bad_arguments_are_refused(plans, state, periods, message):
    with pytest.raises(ValueError, match=message):
        most_likely_path(corridor().model, plans, state, periods)
