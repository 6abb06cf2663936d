"""BranchAndBoundSolver (Algorithm 1) against the naive solver and brute force."""

from __future__ import annotations

from example_models import (
    large_sparse_model,
    map_model,
    map_world,
    trivial_model,
    two_state_model,
    write_local_sparse_archive,
    write_random_grid_map,
)
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core import BranchAndBoundSolver, NaiveSolver, PSOMDP, solve
from psomdp_core.files.problem import load_problem
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solution import LevelStatistics
from psomdp_core.solvers import operators, seeding
from psomdp_core.solvers.composition import compose_rows
from psomdp_core.solvers.operators import belief_operators, SparseOperators
import pytest
import reference as ref
from strategies import FAST, psomdps, small_psomdps, THOROUGH, tiny_psomdps

AGREEMENT = 1e-7


scale = ref.value_scale


def check_solution(model, solution, exact) -> None:
    """Values certified against ``exact``, plans optimal, per-level statistics consistent."""
    assert solution.values.shape == (model.num_states,)
    ref.assert_certified(solution, exact, AGREEMENT)
    plans = np.asarray(solution.plans)
    assert plans.shape == (model.num_states, model.kappa)
    assert plans.min() >= 0 and plans.max() < model.num_actions
    achieved = ref.evaluate_plans(model, plans)
    np.testing.assert_allclose(achieved, exact, rtol=0.0, atol=AGREEMENT * scale(exact))
    check_levels(model, solution.levels)
    check_kept(model, solution, exact)


def check_levels(model, levels) -> None:
    """
    Levels 1, 2, … are searched one at a time; the last one, κ, scores completions.

    A state leaves the levels when its completions are scored (no more than the lookahead of
    4 before κ), and the last round searches only the states whose plan can still change.
    """
    lengths = [level.prefix_length for level in levels]
    assert lengths[:-1] == list(range(1, len(levels))) and lengths[-1] == model.kappa
    nothing_searched = len(levels) == 1 and levels[0].survivors == 0
    assert (
        model.kappa - (len(levels) - 1) <= BranchAndBoundSolver().lookahead
        or len(levels) == model.kappa
        or nothing_searched
    )
    previous = None
    for level in levels:
        assert isinstance(level, LevelStatistics)
        per_state = np.asarray(level.survivors_per_state)
        assert per_state.shape == (model.num_states,) and np.all(per_state >= 0), level
        assert per_state.sum() == level.survivors <= level.candidates
        assert level.seconds >= 0.0 and level.gap >= 0.0
        if previous is not None and level.prefix_length < model.kappa:
            assert np.all(per_state[previous == 0] == 0)
            assert level.candidates <= previous.sum() * model.num_actions
        previous = per_state
    assert levels[-1].gap == 0.0
    assert np.all(levels[-1].survivors_per_state <= 2)


def check_kept(model, solution, exact) -> None:
    """
    Check that the surviving rows are κ-sequences sorted by state, with an optimal one each.

    Each state keeps a sequence worth U*(s): pruning never discards every optimal sequence.
    """
    kept = solution.kept
    assert kept.length == model.kappa
    assert len(kept.states) >= solution.levels[-1].survivors
    assert np.array_equal(np.unique(kept.states), np.arange(model.num_states))
    assert np.all(np.diff(kept.states) >= 0)
    assert len(set(zip(kept.states.tolist(), kept.codes.tolist()))) == len(kept.states)
    assert np.all((kept.codes >= 0) & (kept.codes < model.num_actions**model.kappa))
    best = np.full(model.num_states, -np.inf)
    np.maximum.at(best, kept.states, kept.q_values)
    np.testing.assert_allclose(best, exact, rtol=0.0, atol=AGREEMENT * scale(exact))


@FAST
@given(model=tiny_psomdps())
def test_values_equal_brute_force_over_policies(model):
    P, r, g = ref.composite(model)
    exact = ref.brute_force_optimum(P, r, g)
    solution = solve(BranchAndBoundSolver(), model)
    check_solution(model, solution, exact)
    # Kept rows carry true optimal Q-values (Eq. (4) with U*).
    q = ref.q_from_values(P, r, g, exact)
    kept = solution.kept
    np.testing.assert_allclose(
        kept.q_values, q[kept.states, kept.codes], atol=AGREEMENT * scale(q)
    )


@THOROUGH
@given(model=small_psomdps(max_kappa=5))
def test_values_equal_the_naive_solver(model):
    exact = ref.optimal_psomdp_values(model)
    naive = solve(NaiveSolver(), model)
    solution = solve(BranchAndBoundSolver(), model)
    np.testing.assert_allclose(
        solution.values, naive.values, rtol=0.0, atol=AGREEMENT * scale(exact)
    )
    check_solution(model, solution, exact)


@FAST
@given(model=small_psomdps(max_kappa=7), lookahead=st.integers(1, 3))
def test_the_sparse_layout_on_small_models(model, lookahead):
    """Every model in the sparse layout (ties, short lookaheads: every level is pruned)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(operators, 'DENSE_STATE_LIMIT', 0)
        assert isinstance(belief_operators(model), SparseOperators)
        solution = solve(BranchAndBoundSolver(lookahead=lookahead), model)
        check_solution(model, solution, ref.optimal_psomdp_values(model))


@FAST
@given(model=psomdps(max_states=3, max_actions=2, min_kappa=5, max_kappa=7))
def test_long_periods_including_primes(model):
    exact = ref.optimal_psomdp_values(model)
    check_solution(model, solve(BranchAndBoundSolver(), model), exact)


@pytest.mark.parametrize('lookahead', [1, 2, 3])
@FAST
@given(model=small_psomdps(min_kappa=2, max_kappa=5))
def test_every_lookahead_is_exact(lookahead, model):
    exact = ref.optimal_psomdp_values(model)
    check_solution(model, solve(BranchAndBoundSolver(lookahead=lookahead), model), exact)


@FAST
@given(model=small_psomdps(noop=True, min_kappa=2))
def test_loose_tolerance_is_still_certified(model):
    exact = ref.optimal_psomdp_values(model)
    solution = solve(BranchAndBoundSolver(tolerance=1e-3), model)
    ref.assert_certified(solution, exact)
    margin = ref.REFERENCE_ERROR * scale(exact)
    assert np.all(
        ref.evaluate_plans(model, solution.plans) >= exact - 2 * solution.error_bound - margin
    )


def absorbing_goal_model(kappa: int, discount: float, goal_reward: float) -> PSOMDP:
    """Return a corridor 0 → 1 → 2 with an absorbing goal 2 where every action pays the same."""
    T = np.zeros((3, 3, 3))
    T[0] = [[0.1, 0.9, 0.0], [0.0, 0.1, 0.9], [0.0, 0.0, 1.0]]  # forward, slips
    T[1] = [[1.0, 0.0, 0.0], [0.9, 0.1, 0.0], [0.0, 0.0, 1.0]]  # back
    T[2] = np.eye(3)  # noop
    R = np.array([[-1.0, -1.0, 0.0], [-1.0, -1.0, 0.0], [goal_reward, goal_reward, 0.0]])
    noop = 2 if goal_reward == 0.0 else None
    return PSOMDP(T, R, kappa=kappa, discount=discount, noop=noop)


@pytest.mark.parametrize('kappa', [1, 2, 3, 4, 5])
@pytest.mark.parametrize('goal_reward', [0.0, 1.0, 100.0])
@pytest.mark.parametrize('discount', [0.0, 0.5, 0.95])
def test_every_sequence_tying_at_an_absorbing_goal(kappa, goal_reward, discount):
    model = absorbing_goal_model(kappa, discount, goal_reward)
    if goal_reward != 0.0:  # the noop pays 0 off the goal, so it is no PSOMDP no-op there
        model = PSOMDP(
            model.dense_transitions(),
            model.rewards * np.array([1, 1, 0]),
            kappa=kappa,
            discount=discount,
        )
    exact = ref.optimal_psomdp_values(model)
    solution = solve(BranchAndBoundSolver(), model)
    check_solution(model, solution, exact)


@pytest.mark.parametrize('kappa', [2, 3, 4])
def test_all_sequences_tie_everywhere(kappa):
    """Every action has the same dynamics and rewards, so nothing can be pruned apart."""
    T = np.array([[[0.5, 0.5], [0.25, 0.75]]] * 3)
    R = np.array([[1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]])
    model = PSOMDP(T, R, kappa=kappa, discount=0.9)
    check_solution(model, solve(BranchAndBoundSolver(), model), ref.optimal_psomdp_values(model))


def test_single_action_model():
    model = PSOMDP(
        np.array([[[0.2, 0.8], [0.6, 0.4]]]), np.array([[1.0], [2.0]]), kappa=3, discount=0.8
    )
    solution = solve(BranchAndBoundSolver(), model)
    check_solution(model, solution, ref.optimal_psomdp_values(model))
    assert all(level.survivors <= model.num_states for level in solution.levels)


@pytest.mark.parametrize(
    'arguments',
    [
        {'tolerance': -1.0},
        {'tolerance': 0.0},
        {'tolerance': float('nan')},
        {'tolerance': '1e-9'},
        {'lookahead': 0},
        {'lookahead': 1.5},
    ],
)
def test_invalid_configuration_raises_value_error(arguments):
    model = trivial_model(2)
    with pytest.raises(ValueError):
        solve(BranchAndBoundSolver(**arguments), model)


MAP_CASES = [('rover_4x7', kappa) for kappa in range(2, 7)] + [
    ('rover_6x11', kappa) for kappa in (2, 3, 4)
]


@pytest.mark.parametrize('name, kappa', MAP_CASES)
def test_maps_equal_the_naive_solver(name, kappa):
    model = map_model(name, kappa=kappa)
    naive = solve(NaiveSolver(), model)
    assert ref.certified_distance_to_optimum(model, naive.values) <= naive.error_bound + 1e-9
    solution = solve(BranchAndBoundSolver(), model)
    check_solution(model, solution, naive.values)
    np.testing.assert_allclose(
        solution.values, naive.values, rtol=0.0, atol=AGREEMENT * scale(naive.values)
    )


def test_a_discount_close_to_one_seeds_in_a_bounded_number_of_sweeps(monkeypatch):
    """
    At γ = 1 − 1e-10 the fully observable values take a bounded number of sweeps, not 10^10.

    The seeding's sweeps are counted, and stopped well past the bound (10 ×
    ``SWEEP_HORIZON_LIMIT`` sweeps, then a few policy-iteration rounds) rather than left to
    run; both solvers then agree within their error bounds.
    """
    model = map_model('rover_4x7', kappa=6, discount=1.0 - 1e-10)
    fully_observable = map_model('rover_4x7', kappa=1, discount=1.0 - 1e-10)
    sweeps = []
    all_backups = seeding.AtomicActions.all_backups

    def counted(self, values):
        sweeps.append(None)
        assert len(sweeps) <= 10 * seeding.SWEEP_HORIZON_LIMIT + 100, 'unbounded sweeps'
        return all_backups(self, values)

    exact_fully_observable = solve(NaiveSolver(), fully_observable)
    monkeypatch.setattr(seeding.AtomicActions, 'all_backups', counted)
    seeded = seeding.fully_observable_values(model)
    sweeps.clear()
    margin = exact_fully_observable.error_bound + AGREEMENT * scale(seeded)
    np.testing.assert_allclose(seeded, exact_fully_observable.values, rtol=0.0, atol=margin)
    naive = solve(NaiveSolver(), model)
    solution = solve(BranchAndBoundSolver(), model)
    difference = np.max(np.abs(solution.values - naive.values))
    assert difference <= solution.error_bound + naive.error_bound


def test_counterexample_map_rewards_the_longer_period():
    """Fig. 2: from the starred cell, checking in every 3 ticks beats every 2 ticks."""
    world = map_world('counterexample')
    values = {}
    for kappa in (2, 3):
        model = world.model.with_kappa(kappa)
        solution = solve(BranchAndBoundSolver(), model)
        assert ref.certified_distance_to_optimum(model, solution.values) <= AGREEMENT * scale(
            solution.values
        )
        values[kappa] = solution.values
    start = world.start_state
    assert values[3][start] > values[2][start] + 1.0, (values[3][start], values[2][start])


@pytest.mark.parametrize('kappa', [2, 3])
def test_large_sparse_model_equals_the_naive_solver(kappa):
    model = large_sparse_model(kappa=kappa)
    naive = solve(NaiveSolver(), model)
    assert ref.certified_distance_to_optimum(model, naive.values) <= naive.error_bound + 1e-9
    check_solution(model, solve(BranchAndBoundSolver(), model), naive.values)


@FAST
@given(model=small_psomdps(), data=st.data())
def test_relabelling_states_and_actions_permutes_the_solution(model, data):
    """Grouping rows by state and coding sequences by action must not depend on labels."""
    states = np.array(data.draw(st.permutations(range(model.num_states)), label='state order'))
    actions = np.array(data.draw(st.permutations(range(model.num_actions)), label='action order'))
    T = model.dense_transitions()[actions][:, states][:, :, states]
    R = np.asarray(model.rewards)[states][:, actions]
    relabelled = PSOMDP(T, R, kappa=model.kappa, discount=model.discount)
    original = solve(BranchAndBoundSolver(), model)
    permuted = solve(BranchAndBoundSolver(), relabelled)
    tolerance = AGREEMENT * scale(original.values)
    np.testing.assert_allclose(permuted.values, original.values[states], rtol=0.0, atol=tolerance)
    check_solution(relabelled, permuted, ref.optimal_psomdp_values(relabelled))


def test_a_period_of_forty_is_solved_by_pruning():
    """2^40 sequences per state: only the prefix search can look at them."""
    solution = solve(BranchAndBoundSolver(), two_state_model(40))
    np.testing.assert_allclose(solution.values, 10.0, rtol=0.0, atol=1e-9)
    assert solution.error_bound <= 1e-8
    assert solution.plans[0, 0] == 0 and np.all(solution.plans[1] == 1)
    assert max(level.survivors for level in solution.levels) <= 2 * 4


def test_periods_beyond_64_bit_sequence_codes_are_rejected():
    with pytest.raises(ValueError, match='64-bit codes'):
        solve(BranchAndBoundSolver(), two_state_model(64))


# ----------------------------------------------------------------------------------------
# Models large enough for the sparse layout: exact against brute force


@pytest.mark.parametrize('kappa, seed_round_states', [(3, None), (6, None), (6, 0)])
def test_sparse_grid_map_is_exact(tmp_path, kappa, seed_round_states):
    """Also with the seed's rollout-improvement round, which only larger maps get."""
    world = load_map(write_random_grid_map(tmp_path / 'grid.yaml', 15, seed=1, kappa=kappa))
    assert isinstance(belief_operators(world.model), SparseOperators)
    with pytest.MonkeyPatch.context() as patch:
        if seed_round_states is not None:
            patch.setattr(seeding, 'SEED_ROUND_STATES', seed_round_states)
        solution = solve(BranchAndBoundSolver(), world.model)
    sampled = np.random.default_rng(kappa).choice(world.model.num_states, size=40, replace=False)
    ref.assert_exact_plan_values(world.model, solution, np.append(sampled, world.start_state))
    check_levels(world.model, solution.levels)


@pytest.fixture
def seeded_grid(tmp_path):
    """Yield a grid map at κ = 6, its first rollout plans, a patch, a seeding with a round."""
    world = load_map(write_random_grid_map(tmp_path / 'grid.yaml', 15, seed=1, kappa=6))
    model = world.model
    first = seeding.rollout_plans(model, seeding.fully_observable_values(model), 4, 6)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(seeding, 'SEED_ROUND_STATES', 0)
        yield model, first, patch, lambda: seeding.seed_plans(model, 4, 1e-10)


def test_the_seed_round_keeps_every_plans_composition_bit_for_bit(seeded_grid):
    """It composes only the rollout plans that differ; the switched states get theirs."""
    model, first, _, seed = seeded_grid
    seeded = seed()
    assert np.any(seeded.plans[0] != first)  # the seed round switched some states
    beliefs, rewards = compose_rows(model, np.arange(model.num_states), seeded.plans[0])
    np.testing.assert_array_equal(seeded.rewards[0], rewards)
    operators = belief_operators(model)
    np.testing.assert_array_equal(
        operators.to_array(seeded.beliefs[0]), operators.to_array(beliefs)
    )


def test_a_seed_round_whose_rollout_repeats_every_plan_switches_none(seeded_grid):
    _, first, patch, seed = seeded_grid
    patch.setattr(seeding, 'rollout_plans', lambda *arguments: first.copy())
    np.testing.assert_array_equal(seed().plans[0], first)


@pytest.mark.parametrize('solver, kappa', [(BranchAndBoundSolver(), 6), (NaiveSolver(), 4)])
def test_sparse_model_archive_is_exact(tmp_path, solver, kappa):
    """Both solvers on a .npz model (the naive one is the baseline of this file too)."""
    archive = write_local_sparse_archive(tmp_path / 'model.npz', 300, 3, kappa=kappa, seed=2)
    problem = load_problem(archive)
    assert isinstance(belief_operators(problem.model), SparseOperators)
    solution = solve(solver, problem.model)
    sampled = np.random.default_rng(0).choice(problem.model.num_states, size=40, replace=False)
    ref.assert_exact_plan_values(problem.model, solution, sampled)


def test_a_search_that_cannot_fit_in_memory_is_refused_before_it_starts():
    model = large_sparse_model(num_actions=8, kappa=12)
    refusal = r'branch and bound on 300 states with kappa 12 needs about .* GiB'
    with pytest.raises(ValueError, match=refusal):
        solve(BranchAndBoundSolver(lookahead=12), model)
