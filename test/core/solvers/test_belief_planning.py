"""best_sequence_for_belief against brute force over every sequence."""

from __future__ import annotations

from example_models import large_sparse_model, map_model, write_random_grid_map
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core import best_sequence_for_belief, BranchAndBoundSolver, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solvers.belief_planning import reachable_region
import pytest
import reference as ref
from strategies import FAST, small_psomdps, THOROUGH

AGREEMENT = 1e-9


def brute_force(model, belief, length, values):
    """Every sequence's value under ``belief`` (Eq. (4)'s argument averaged over it)."""
    T, R, gamma, _ = ref.model_arrays(model)
    return belief @ ref.sequence_backups(T, R, gamma, length, values)


def check_best(model, belief, length, values, **options) -> None:
    result = best_sequence_for_belief(model, belief, length, values, **options)
    scores = brute_force(model, belief, length, values)
    tolerance = AGREEMENT * (np.abs(scores).max() + 1.0)
    assert result.actions.shape == (length,)
    assert result.actions.dtype == np.int64
    assert abs(result.value - scores.max()) <= tolerance
    # The value is the returned sequence's own, not only the optimum's.
    assert abs(scores[ref.sequence_index(result.actions, model.num_actions)] - result.value) <= (
        tolerance
    )


def beliefs(data, num_states: int) -> np.ndarray:
    """Draw a distribution with a random support (exact zeros are common)."""
    weights = np.array(
        data.draw(
            st.lists(st.integers(0, 3), min_size=num_states, max_size=num_states), label='weights'
        ),
        dtype=np.float64,
    )
    if weights.sum() == 0:
        weights[data.draw(st.integers(0, num_states - 1), label='certain state')] = 1.0
    return weights / weights.sum()


@THOROUGH
@given(small_psomdps(), st.data())
def test_the_best_sequence_for_any_belief_is_the_brute_force_optimum(model, data):
    length = data.draw(st.integers(1, 5), label='length')
    lookahead = data.draw(st.integers(1, 4), label='lookahead')
    belief = beliefs(data, model.num_states)
    values = np.array(
        data.draw(
            st.lists(
                st.sampled_from([-10.0, 0.0, 1.0, 10.0]) | st.floats(-100.0, 100.0),
                min_size=model.num_states,
                max_size=model.num_states,
            ),
            label='terminal values',
        )
    )
    check_best(model, belief, length, values, lookahead=lookahead)


@FAST
@given(st.integers(1, 6), st.integers(0, 2**16))
def test_on_a_map_from_beliefs_spread_over_reachable_cells(length, seed):
    model = map_model('rover_6x11', kappa=6)
    values = solve(BranchAndBoundSolver(), model).values
    rng = np.random.default_rng(seed)
    centre = int(rng.integers(model.num_states))
    support, _ = reachable_region(model, np.array([centre]), int(rng.integers(0, 4)))
    belief = np.zeros(model.num_states)
    belief[support] = rng.random(support.size) + 0.01
    check_best(model, belief / belief.sum(), length, values)


def test_on_a_sparse_model_restricted_to_the_reachable_region(tmp_path):
    world = load_map(write_random_grid_map(tmp_path / 'grid.yaml', 20, seed=3, kappa=5))
    model = world.model  # more than 128 states: sparse belief rows
    values = np.random.default_rng(0).normal(scale=50.0, size=model.num_states)
    support, region = reachable_region(model, np.array([world.start_state]), 2)
    belief = np.zeros(model.num_states)
    belief[support] = 1.0 / support.size
    states, region = reachable_region(model, support, 5)
    assert region.num_states == states.size < model.num_states
    check_best(model, belief, 5, values)
    sparse = large_sparse_model(num_states=300, num_actions=3)
    belief = np.zeros(sparse.num_states)
    belief[[3, 50, 200]] = [0.5, 0.25, 0.25]
    check_best(sparse, belief, 4, np.linspace(-5.0, 5.0, sparse.num_states))


def test_prunes_instead_of_enumerating_every_sequence():
    model = map_model('rover_6x11', kappa=8)
    values = solve(BranchAndBoundSolver(), model).values
    belief = np.zeros(model.num_states)
    belief[[0, 1, 11]] = [0.5, 0.3, 0.2]
    result = best_sequence_for_belief(model, belief, 8, values)
    assert result.scored < model.num_actions**8 / 10
    check_best(model, belief, 8, values)


def test_the_region_holds_exactly_the_states_reachable_in_the_steps():
    model = map_model('rover_6x11')
    T = model.dense_transitions()
    reach = np.zeros(model.num_states, dtype=bool)
    reach[7] = True
    for steps in range(5):
        states, region = reachable_region(model, np.array([7]), steps)
        np.testing.assert_array_equal(states, np.flatnonzero(reach))
        assert region.num_states == states.size
        reach |= (T[:, reach].sum(axis=(0, 1)) > 0)


@pytest.mark.parametrize(
    'belief, length, values, message',
    [
        (np.ones(3) / 3, 2, np.zeros(56), 'belief must hold one probability per state'),
        (np.r_[1.5, -0.5, np.zeros(54)], 2, np.zeros(56), 'non-negative'),
        (np.r_[0.5, np.zeros(55)], 2, np.zeros(56), 'sum to 1'),
        (np.r_[np.nan, np.zeros(55)], 2, np.zeros(56), 'finite'),
        (np.r_[1.0, np.zeros(55)], 0, np.zeros(56), 'length must be an integer >= 1'),
        (np.r_[1.0, np.zeros(55)], 2.5, np.zeros(56), 'length must be an integer'),
        (np.r_[1.0, np.zeros(55)], 40, np.zeros(56), '64-bit codes'),
        (np.r_[1.0, np.zeros(55)], 2, np.zeros(5), 'terminal_values must be 56 finite'),
        (np.r_[1.0, np.zeros(55)], 2, np.full(56, np.inf), r'terminal_values\[0\] is not finite'),
    ],
)
def test_bad_arguments_are_refused_naming_them(belief, length, values, message):
    with pytest.raises(ValueError, match=message):
        best_sequence_for_belief(map_model('rover_6x11'), belief, length, values)
