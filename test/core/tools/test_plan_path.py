"""Most likely path of a plan: the most likely successor after each action, period after period."""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.maps.gridworld import build_grid_world, GridRewards, load_map, MotionNoise
from psomdp_core.tools.plan_path import most_likely_path, most_likely_successors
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
