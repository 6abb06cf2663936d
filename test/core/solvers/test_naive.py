"""NaiveSolver against brute force over every deterministic policy of Definition 4."""

from __future__ import annotations

from example_models import (
    coin_flip_model,
    large_sparse_model,
    map_model,
    trivial_model,
    write_random_grid_map,
)
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core import NaiveSolver, PSOMDP, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solvers.operators import belief_operators, SparseOperators
import pytest
import reference as ref
from strategies import FAST, small_psomdps, tiny_psomdps

ALGORITHMS = ['policy_iteration', 'value_iteration']
SMALL_ERROR = 1e-7


scale = ref.value_scale
assert_certified = ref.assert_certified


def assert_plans_well_formed(model, plans: np.ndarray, length: int) -> None:
    plans = np.asarray(plans)
    assert plans.shape == (model.num_states, length)
    assert np.issubdtype(plans.dtype, np.integer)
    assert plans.min() >= 0 and plans.max() < model.num_actions


def assert_plans_optimal(model, plans: np.ndarray, optimum: np.ndarray, tolerance: float) -> None:
    """Repeating plans[s] after every check-in is worth U* (exact linear-solve evaluation)."""
    achieved = ref.evaluate_plans(model, plans)
    np.testing.assert_allclose(achieved, optimum, rtol=0.0, atol=tolerance * scale(optimum))


@pytest.mark.parametrize('algorithm', ALGORITHMS)
@FAST
@given(model=tiny_psomdps())
def test_values_equal_brute_force_over_policies(algorithm, model):
    exact = ref.brute_force_optimum(*ref.composite(model))
    solution = solve(NaiveSolver(algorithm=algorithm), model)
    assert solution.values.shape == (model.num_states,)
    assert_certified(solution, exact, SMALL_ERROR)
    assert_plans_well_formed(model, solution.plans, model.kappa)
    assert_plans_optimal(model, solution.plans, exact, SMALL_ERROR)
    achieved = ref.evaluate_plans(model, solution.plans)
    np.testing.assert_allclose(achieved, solution.values, atol=SMALL_ERROR * scale(exact))


@pytest.mark.parametrize('algorithm', ALGORITHMS)
@FAST
@given(model=small_psomdps())
def test_values_equal_policy_and_value_iteration(algorithm, model):
    P, r, g = ref.composite(model)
    exact = ref.policy_iteration(P, r, g)
    np.testing.assert_allclose(ref.value_iteration(P, r, g), exact, atol=1e-10 * scale(exact))
    solution = solve(NaiveSolver(algorithm=algorithm), model)
    assert_certified(solution, exact, SMALL_ERROR)
    assert_plans_optimal(model, solution.plans, exact, SMALL_ERROR)


@pytest.mark.parametrize('algorithm', ALGORITHMS)
@FAST
@given(model=small_psomdps(), tolerance=st.sampled_from([1e-1, 1e-2, 1e-4]))
def test_error_bound_certifies_a_loose_solve(algorithm, model, tolerance):
    """With a coarse tolerance the error is visible, and error_bound must still cover it."""
    exact = ref.optimal_psomdp_values(model)
    solution = solve(NaiveSolver(tolerance=tolerance, algorithm=algorithm), model)
    assert_certified(solution, exact)
    assert solution.error_bound <= 2 * tolerance + SMALL_ERROR


@FAST
@given(model=tiny_psomdps())
def test_kept_q_values_are_the_optimal_q_values(model):
    q = ref.optimal_q_values(model)
    solution = solve(NaiveSolver(keep_q_values=True), model)
    kept = solution.kept
    assert kept.length == model.kappa
    assert len(kept.states) == model.num_states * model.num_actions**model.kappa
    pairs = set(zip(kept.states.tolist(), kept.codes.tolist()))
    assert len(pairs) == len(kept.states)
    np.testing.assert_allclose(
        kept.q_values, q[kept.states, kept.codes], atol=SMALL_ERROR * scale(q)
    )
    columns = [ref.sequence_index(plan, model.num_actions) for plan in solution.plans]
    np.testing.assert_allclose(
        q[np.arange(model.num_states), columns], q.max(axis=1), atol=SMALL_ERROR * scale(q)
    )


@FAST
@given(model=tiny_psomdps())
def test_default_kept_rows_are_the_plans(model):
    q = ref.optimal_q_values(model)
    solution = solve(NaiveSolver(), model)
    kept = solution.kept
    assert set(kept.states.tolist()) == set(range(model.num_states))
    np.testing.assert_allclose(
        kept.q_values, q[kept.states, kept.codes], atol=SMALL_ERROR * scale(q)
    )
    for state, code in zip(kept.states, kept.codes):
        assert code == ref.sequence_index(solution.plans[state], model.num_actions)


def test_information_has_value_by_hand():
    """
    The coin flip, worked out by hand: with κ = 1 the agent always guesses right.

    With κ = 2 it must commit blind to the second action and earns 1/2 per visit instead of 1.
    """
    gamma = 0.9
    informed = coin_flip_model(kappa=1, discount=gamma)
    blind = informed.with_kappa(2)
    # κ = 1: V0 = γ V1, V1 = 1 + γ V0  →  V0 = γ / (1 − γ²).
    np.testing.assert_allclose(
        solve(NaiveSolver(), informed).values[0], gamma / (1 - gamma**2), atol=1e-9
    )
    # κ = 2 from state 0: reward γ·1/2 over two steps, back in state 0 after two steps.
    np.testing.assert_allclose(
        solve(NaiveSolver(), blind).values[0], gamma * 0.5 / (1 - gamma**2), atol=1e-9
    )


def test_discount_zero_is_the_best_first_reward():
    T = np.array([np.eye(2), np.eye(2)[::-1]])
    R = np.array([[1.0, 2.0], [-3.0, -4.0]])
    for kappa in (1, 2, 3):
        solution = solve(NaiveSolver(), PSOMDP(T, R, kappa=kappa, discount=0.0))
        np.testing.assert_allclose(solution.values, [2.0, -3.0], atol=1e-12)
        assert solution.plans[0, 0] == 1 and solution.plans[1, 0] == 0


@pytest.mark.parametrize('algorithm', ALGORITHMS)
@pytest.mark.parametrize('kappa', [1, 2, 3])
def test_map_values_are_certified_by_the_bellman_residual(algorithm, kappa):
    model = map_model('rover_4x7', kappa=kappa)
    solution = solve(NaiveSolver(algorithm=algorithm), model)
    distance = ref.certified_distance_to_optimum(model, solution.values)
    assert distance <= SMALL_ERROR * scale(solution.values)
    assert_plans_optimal(model, solution.plans, solution.values, SMALL_ERROR)


@pytest.mark.parametrize(
    'arguments',
    [
        {'tolerance': -1e-9},
        {'tolerance': 0.0},
        {'tolerance': float('nan')},
        {'tolerance': float('-inf')},
        {'tolerance': '1e-9'},
        {'tolerance': None},
        {'algorithm': 'simplex'},
        {'algorithm': ''},
        {'keep_q_values': 'yes'},
    ],
)
def test_invalid_configuration_raises_value_error(arguments):
    model = trivial_model(2)
    with pytest.raises(ValueError):
        solve(NaiveSolver(**arguments), model)


def test_invalid_models_raise_value_error():
    with pytest.raises(ValueError):
        PSOMDP(np.array([[[0.5, 0.6], [0.0, 1.0]]]), np.zeros((2, 1)), kappa=2, discount=0.5)
    with pytest.raises(ValueError):
        trivial_model(0)
    with pytest.raises(ValueError):
        PSOMDP(np.array([np.eye(2)]), np.zeros((2, 1)), kappa=2, discount=1.0)


@pytest.mark.parametrize('algorithm', ALGORITHMS)
@pytest.mark.parametrize('kappa', [1, 2])
def test_large_sparse_model_is_certified_by_the_bellman_residual(algorithm, kappa):
    model = large_sparse_model(kappa=kappa)
    solution = solve(NaiveSolver(algorithm=algorithm), model)
    assert ref.certified_distance_to_optimum(model, solution.values) <= SMALL_ERROR * scale(
        solution.values
    )
    assert_plans_optimal(model, solution.plans, solution.values, SMALL_ERROR)


@FAST
@given(model=small_psomdps(), sweeps=st.integers(0, 5))
def test_warm_started_policy_iteration(model, sweeps):
    solution = solve(NaiveSolver(warm_start_sweeps=sweeps), model)
    exact = ref.optimal_psomdp_values(model)
    assert_certified(solution, exact, SMALL_ERROR)
    assert_plans_optimal(model, solution.plans, exact, SMALL_ERROR)


# ----------------------------------------------------------------------------------------
# Models large enough for the sparse layout: exact against brute force


@pytest.mark.parametrize('algorithm', ['policy_iteration', 'value_iteration'])
def test_sparse_grid_map_is_exact(tmp_path, algorithm):
    world = load_map(write_random_grid_map(tmp_path / 'grid.yaml', 15, seed=1, kappa=4))
    assert isinstance(belief_operators(world.model), SparseOperators)
    solution = solve(NaiveSolver(algorithm=algorithm), world.model)
    sampled = np.random.default_rng(4).choice(world.model.num_states, size=40, replace=False)
    ref.assert_exact_plan_values(world.model, solution, np.append(sampled, world.start_state))
