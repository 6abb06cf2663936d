"""The prefix search (Algorithm 1's levels) as an improvement step, against brute force."""

from __future__ import annotations

from example_models import large_sparse_model, map_model, write_random_grid_map
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solvers import prefix_search
from psomdp_core.solvers.composition import backup_all_sequences
from psomdp_core.solvers.prefix_search import PrefixSearch, SearchTables
from psomdp_core.solvers.sequence_mdp import evaluate_plans
from psomdp_core.solvers.sequences import encode_sequences
import pytest
from strategies import FAST, small_psomdps

SLACK = 1e-9


def random_plans(model, seed: int) -> np.ndarray:
    """Return a seeded random plan per state: a search must not depend on good plans."""
    rng = np.random.default_rng(seed)
    return rng.integers(0, model.num_actions, size=(model.num_states, model.kappa))


def check_against_brute_force(model, plans, values, result) -> None:
    """Best backups, plans' backups and both rival bounds against every sequence's backup."""
    backups = backup_all_sequences(model, model.kappa, values)[result.states]
    scale = SLACK * (np.abs(backups).max() + 1.0)
    best = backups.max(axis=1)
    assert np.all(result.best_values <= best + scale)
    assert np.all(result.best_values >= best - 2 * SLACK - scale)
    rows = np.arange(result.states.shape[0])
    best_codes = encode_sequences(result.best_plans, model.num_actions)
    np.testing.assert_allclose(backups[rows, best_codes], result.best_values, atol=scale)
    plan_codes = encode_sequences(plans[result.states], model.num_actions)
    np.testing.assert_allclose(backups[rows, plan_codes], result.plan_q_values, atol=scale)
    for codes, rivals in ((best_codes, result.best_rivals), (plan_codes, result.plan_rivals)):
        others = backups.copy()
        others[rows, codes] = -np.inf
        assert np.all(others.max(axis=1) <= rivals + scale)


@FAST
@given(model=small_psomdps(max_kappa=5), seed=st.integers(0, 3), lookahead=st.integers(1, 4))
def test_a_search_finds_the_best_backup_and_bounds_every_rival(model, seed, lookahead):
    plans = random_plans(model, seed)
    values = evaluate_plans(model, plans)
    tables = SearchTables(model, plans, values, lookahead)
    check_against_brute_force(model, plans, values, PrefixSearch(tables, SLACK).run())


def split_results_equal_the_whole(model, plans, values, lookahead, blocks) -> None:
    """Search blocks of states one by one: each state finds what the whole search finds."""
    tables = SearchTables(model, plans, values, lookahead)
    whole = PrefixSearch(tables, SLACK).run()
    for block in blocks:
        part = PrefixSearch(tables, SLACK).run(block)
        for name in ('best_values', 'best_plans', 'plan_q_values', 'best_rivals', 'plan_rivals'):
            np.testing.assert_array_equal(getattr(part, name), getattr(whole, name)[block])
        kept = np.isin(whole.kept.states, block)
        np.testing.assert_array_equal(part.kept.codes, whole.kept.codes[kept])
        np.testing.assert_array_equal(part.kept.q_values, whole.kept.q_values[kept])


@pytest.mark.parametrize('seed', [0, 1])
def test_blocks_of_states_are_searched_bit_for_bit_as_all_of_them_on_a_grid(tmp_path, seed):
    world = load_map(write_random_grid_map(tmp_path / 'grid.yaml', 15, seed=seed, kappa=6))
    model = world.model.with_kappa(6)
    plans = random_plans(model, seed)
    values = evaluate_plans(model, plans)
    states = np.random.default_rng(seed).permutation(model.num_states)
    blocks = [np.sort(states[:17]), np.sort(states[17:100]), np.sort(states[100:])]
    with pytest.MonkeyPatch.context() as patch:
        # A small limit makes states finish at different prefix lengths.
        patch.setattr(prefix_search, 'ENUMERATION_LIMIT', 40 * model.num_states)
        split_results_equal_the_whole(model, plans, values, 3, blocks)
    check_against_brute_force(
        model, plans, values, PrefixSearch(SearchTables(model, plans, values, 3), SLACK).run()
    )


def test_blocks_of_states_are_searched_bit_for_bit_on_dense_and_sparse_models():
    for model in (map_model('rover_4x7', kappa=5), large_sparse_model(kappa=4)):
        plans = random_plans(model, 2)
        values = evaluate_plans(model, plans)
        halves = np.array_split(np.arange(model.num_states), 2)
        split_results_equal_the_whole(model, plans, values, 2, halves)


def test_a_level_extended_one_parent_row_at_a_time_finds_the_best_backups():
    """
    Blocks of one parent row, walked to the last level: many blocks keep none of their children.

    Such a block once crashed the dense layout's step of its (no) survivors (counterexample at
    κ = 13 and rover_6x11 at κ = 22 with the default limits).
    """
    for model in (map_model('rover_4x7', kappa=5), large_sparse_model(kappa=4)):
        plans = random_plans(model, 4)
        values = evaluate_plans(model, plans)
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(prefix_search, 'LEVEL_BLOCK_BYTES', 1)
            patch.setattr(prefix_search, 'ENUMERATION_LIMIT', 1)
            result = PrefixSearch(SearchTables(model, plans, values, 3), SLACK).run()
        assert [level.prefix_length for level in result.levels] == [*range(1, model.kappa + 1)]
        check_against_brute_force(model, plans, values, result)


def test_states_finish_at_their_own_prefix_length(tmp_path):
    """Each state leaves the levels when its completions are scored; the last level is L."""
    world = load_map(write_random_grid_map(tmp_path / 'grid.yaml', 15, seed=3, kappa=7))
    model = world.model
    plans = random_plans(model, 3)
    values = evaluate_plans(model, plans)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(prefix_search, 'ENUMERATION_LIMIT', 100 * model.num_states)
        result = PrefixSearch(SearchTables(model, plans, values, 4), SLACK).run()
    walked = [np.asarray(level.survivors_per_state) for level in result.levels[:-1]]
    assert [level.prefix_length for level in result.levels] == [
        *range(1, len(walked) + 1),
        model.kappa,
    ]
    searched = np.flatnonzero(walked[0])
    assert searched.shape[0] == model.num_states
    for earlier, later in zip(walked, walked[1:]):
        assert np.all(later[earlier == 0] == 0)
    depths = np.array([sum(1 for level in walked if level[state]) for state in searched])
    assert depths.min() < depths.max() and depths.min() >= model.kappa - 4
    assert result.levels[-1].survivors == result.kept.states.shape[0]


def test_groups_of_sorted_rows_come_from_their_boundaries():
    for groups, first_rows, row_groups in (
        ([], [], []),
        ([4], [0], [0]),
        ([1, 1, 3, 7, 7, 7], [0, 2, 3], [0, 0, 1, 2, 2, 2]),
    ):
        groups = np.array(groups, dtype=np.int64)
        found = prefix_search._group_firsts(groups)
        np.testing.assert_array_equal(found, first_rows)
        rows = prefix_search._row_groups(found, groups.shape[0])
        np.testing.assert_array_equal(rows, row_groups)


def test_a_search_refuses_states_that_are_not_sorted_and_distinct():
    model = map_model('rover_4x7', kappa=3)
    plans = np.zeros((model.num_states, 3), dtype=np.int64)
    tables = SearchTables(model, plans, evaluate_plans(model, plans), 2)
    for states in ([3, 1], [2, 2, 5]):
        with pytest.raises(ValueError, match='sorted and distinct'):
            PrefixSearch(tables, 1e-9).run(np.array(states))
