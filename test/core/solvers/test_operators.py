"""Belief and value operators, both layouts, against T applied one action at a time."""

from __future__ import annotations

import gc

from example_models import large_sparse_model
from hypothesis import given
import numpy as np
from psomdp_core.model import PSOMDP
from psomdp_core.solvers import composition, operators as operators_module
from psomdp_core.solvers.composition import (
    backup_all_sequences,
    best_prepended_backups,
    prepend_every_action,
)
from psomdp_core.solvers.operators import belief_operators, DenseOperators, SparseOperators
from psomdp_core.solvers.sequences import decode_sequences
import pytest
import scipy.sparse as sp
from strategies import FAST, psomdps

ATOL = 1e-12
CHUNK_SIZES = (1, 300, 1000, operators_module.CHUNK_ENTRIES)
"""Chunk sizes of the best prepended backups of 40 states and 3 actions: one state (sparse) or
one first action (dense) at a time, chunks of a few states (sparse), everything at once."""


def check_every_action_products(model: PSOMDP, operators, rng: np.random.Generator) -> None:
    """Each product against ``T[a]`` applied one action at a time, as dense arrays."""
    T = model.dense_transitions()
    rows = rng.random((7, model.num_states))
    beliefs = rows if isinstance(operators, DenseOperators) else sp.csr_matrix(rows)
    columns = rng.random((model.num_states, 3))
    expanded = operators.to_array(operators.expand(beliefs)).reshape(7, model.num_actions, -1)
    successor_columns = operators.successor_values(columns)
    successor_vector = operators.successor_values(columns[:, 0])
    actions = rng.integers(0, model.num_actions, size=7)
    stepped = operators.to_array(operators.step(beliefs, actions))
    for action in range(model.num_actions):
        np.testing.assert_allclose(expanded[:, action], rows @ T[action], atol=ATOL)
        np.testing.assert_allclose(successor_columns[:, action], T[action] @ columns, atol=ATOL)
        vector = T[action] @ columns[:, 0]
        np.testing.assert_allclose(successor_vector[:, action], vector, atol=ATOL)
        by_action = operators.action_successor_values(action, columns)
        np.testing.assert_allclose(by_action, T[action] @ columns, atol=ATOL)
    np.testing.assert_allclose(stepped, np.einsum('ns,nst->nt', rows, T[actions]), atol=ATOL)
    expected_rewards = np.einsum('ns,ns->n', rows, model.rewards.T[actions])
    step_rewards = operators.step_rewards(beliefs, actions)
    np.testing.assert_allclose(step_rewards, expected_rewards, atol=ATOL)


def check_suffix_value_tables(model: PSOMDP, operators, rng: np.random.Generator) -> None:
    """
    Table m at (s, s').

    The last m actions of plan[s] from s', then V — on every s' a belief from s reaches in κ −
    m steps, computed here one state path at a time.
    """
    T = model.dense_transitions()
    kappa, num_actions = model.kappa, model.num_actions
    plans = rng.integers(0, num_actions, size=(model.num_states, kappa))
    values = rng.normal(size=model.num_states)
    completions = [values.reshape(-1, 1)]
    for length in range(1, min(2, kappa - 1) + 1):
        suffixes = decode_sequences(np.arange(num_actions**length), length, num_actions)
        backups = [suffix_value(T, model, suffix, values) for suffix in suffixes]
        completions.append(np.stack(backups, axis=1))
    tables = operators.suffix_value_tables(plans, completions)
    assert sorted(tables) == list(range(1, kappa))
    states = np.arange(model.num_states)
    for remaining, table in tables.items():
        reach = np.linalg.matrix_power((T.sum(axis=0) > 0).astype(float), kappa - remaining) > 0
        for state in rng.choice(model.num_states, size=min(6, model.num_states), replace=False):
            expected = suffix_value(T, model, plans[state, kappa - remaining:], values)
            belief = rng.random(model.num_states) * reach[state]
            dense = isinstance(operators, DenseOperators)
            beliefs = belief[None] if dense else sp.csr_matrix(belief[None])
            dot = operators.row_dots(beliefs, states[[state]], table)
            np.testing.assert_allclose(dot, [belief @ expected], atol=1e-9)
    # A block of start states gets the rows of those states, and only the tables asked for.
    block = np.sort(rng.choice(model.num_states, size=min(3, model.num_states), replace=False))
    shortest = max(1, kappa - 2)
    rows = operators.suffix_value_tables(plans, completions, block, shortest)
    assert sorted(rows) == list(range(shortest, kappa))
    for remaining, table in rows.items():
        full, part = tables[remaining][block], table
        if not isinstance(operators, DenseOperators):
            full, part = full.toarray(), part.toarray()
        np.testing.assert_array_equal(part, full)


def suffix_value(
    T: np.ndarray, model: PSOMDP, suffix: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """``R^{m,γ}(s', u) + γ^m T^m(·, u, s') V`` for every s', backwards over ``suffix``."""
    result = values
    for action in suffix[::-1]:
        result = model.rewards[:, action] + model.discount * T[action] @ result
    return result


@FAST
@given(psomdps(max_states=5, max_actions=3))
def test_every_action_products_on_dense_models(model):
    operators = belief_operators(model)
    assert isinstance(operators, DenseOperators)
    check_every_action_products(model, operators, np.random.default_rng(0))
    check_suffix_value_tables(model, operators, np.random.default_rng(1))


def test_every_action_products_on_a_large_sparse_model():
    assert isinstance(belief_operators(large_sparse_model(kappa=2)), SparseOperators)
    model = large_sparse_model(kappa=4)
    operators = SparseOperators(model)
    check_every_action_products(model, operators, np.random.default_rng(1))
    check_suffix_value_tables(model, operators, np.random.default_rng(2))


@pytest.mark.parametrize('shortest, tabulated', [(1, 1), (2, 2), (3, 2), (1, 3), (4, 3)])
def test_prepared_suffix_value_tables_build_no_reach_pattern(shortest, tabulated, monkeypatch):
    """What the preparation builds is all the tables read of the model, whatever the lengths."""
    model = large_sparse_model(kappa=5)
    operators = SparseOperators(model)
    rng = np.random.default_rng(6)
    plans = rng.integers(0, model.num_actions, size=(model.num_states, model.kappa))
    completions = list(
        composition.backups_by_length(model, tabulated, rng.normal(size=model.num_states))
    )
    completions.insert(0, np.zeros((model.num_states, 1)))
    operators.prepare_suffix_value_tables(model.kappa, shortest, tabulated)
    monkeypatch.setattr(operators_module, '_pattern', None)  # building one would fail
    tables = operators.suffix_value_tables(plans, completions, np.arange(3), shortest)
    assert sorted(tables) == list(range(shortest, model.kappa))


def test_both_layouts_agree_on_a_small_model():
    model = large_sparse_model(num_states=40, kappa=4)
    for operators in (DenseOperators(model), SparseOperators(model)):
        check_every_action_products(model, operators, np.random.default_rng(3))
        check_suffix_value_tables(model, operators, np.random.default_rng(4))


def test_policy_values_solve_the_linear_system():
    model = large_sparse_model(kappa=2)
    rng = np.random.default_rng(5)
    choices = rng.integers(0, model.num_actions, size=model.num_states)
    rewards = rng.normal(size=model.num_states)
    for operators in (DenseOperators(model), SparseOperators(model)):
        transitions = operators.policy_transitions(choices)
        values = operators.policy_values(transitions, rewards, 0.9)
        dense = operators.to_array(transitions)
        np.testing.assert_allclose(values, rewards + 0.9 * dense @ values, atol=1e-10)


def test_the_operators_live_as_long_as_their_model():
    model = large_sparse_model(kappa=2)
    belief_operators(model)
    assert model in operators_module._CACHE
    del model
    gc.collect()
    assert not any(key.num_states == 300 and key.kappa == 2 for key in operators_module._CACHE)


def test_reachable_maxima_in_both_layouts_are_the_maxima_over_the_reach():
    """The largest value where each state can be after exactly m steps, for m = 0 … 9."""
    model = large_sparse_model(num_states=40, kappa=4)
    one_step = (model.dense_transitions().sum(axis=0) > 0).astype(float)
    values = np.random.default_rng(6).normal(size=model.num_states)
    for steps in range(10):
        reach = np.linalg.matrix_power(one_step, steps) > 0
        expected = np.where(reach, values, -np.inf).max(axis=1)
        for operators in (DenseOperators(model), SparseOperators(model)):
            np.testing.assert_array_equal(operators.reachable_maxima(values, steps), expected)


@pytest.mark.parametrize('layout', [DenseOperators, SparseOperators])
def test_a_slice_of_states_gets_the_rows_of_every_state(layout):
    """Successor values, prepended backups and their best, bit for bit, on any run of states."""
    model = large_sparse_model(num_states=40, kappa=4)
    operators = layout(model)
    values = np.random.default_rng(7).normal(size=(model.num_states, 4))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(composition, 'belief_operators', lambda _: operators)
        shorter = backup_all_sequences(model, 2, values[:, 0])
        every_successor = operators.successor_values(values)
        every_prepended = prepend_every_action(model, shorter)
        every_best = (every_prepended.max(axis=1), every_prepended.argmax(axis=1))
        every_state = (slice(0, 40), slice(0, None), slice(None, 99))
        for states in (slice(0, 13), slice(13, 40), slice(20, 20), *every_state):
            rows = np.arange(model.num_states)[states]
            np.testing.assert_array_equal(
                operators.successor_values(values, states), every_successor[rows]
            )
            for action in range(model.num_actions):
                np.testing.assert_array_equal(
                    operators.action_successor_values(action, values, states),
                    operators.action_successor_values(action, values)[rows],
                )
            np.testing.assert_array_equal(
                prepend_every_action(model, shorter, states), every_prepended[rows]
            )
            for entries in CHUNK_SIZES:
                patch.setattr(operators_module, 'CHUNK_ENTRIES', entries)
                patch.setattr(operators_module, 'DENSE_PRODUCT_ENTRIES', entries)
                best, codes = best_prepended_backups(model, shorter, states)
                np.testing.assert_array_equal(best, every_best[0][rows])
                np.testing.assert_array_equal(codes, every_best[1][rows])
    with pytest.raises(ValueError, match='consecutive states'):
        operators.successor_values(values, slice(0, 40, 2))
    with pytest.raises(ValueError, match='consecutive states'):
        best_prepended_backups(model, shorter, slice(0, 40, 2))


@pytest.mark.parametrize('layout', [DenseOperators, SparseOperators])
def test_the_best_prepended_backup_in_chunks_is_the_first_maximiser_among_ties(layout):
    """Chunks of rows or columns, merged, pick the code argmax picks in the whole table."""
    # Actions 0 and 2 alike, no rewards and rounded values: many sequences tie for the best
    # backup, within a first action and across first actions.
    transitions = large_sparse_model(num_states=40, kappa=4).transitions
    same = [transitions[0], transitions[1], transitions[0]]
    model = PSOMDP(same, np.zeros((40, 3)), kappa=4, discount=0.9)
    operators = layout(model)
    shorter = np.round(np.random.default_rng(9).normal(size=(model.num_states, 25)))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(composition, 'belief_operators', lambda _: operators)
        whole = prepend_every_action(model, shorter)
        for entries in CHUNK_SIZES:
            patch.setattr(operators_module, 'CHUNK_ENTRIES', entries)
            patch.setattr(operators_module, 'DENSE_PRODUCT_ENTRIES', entries)
            best, codes = best_prepended_backups(model, shorter)
            np.testing.assert_array_equal(codes, whole.argmax(axis=1))
            np.testing.assert_array_equal(best, whole.max(axis=1))


@pytest.mark.parametrize('layout', [DenseOperators, SparseOperators])
def test_no_belief_rows_step_expand_and_score_to_no_rows(layout):
    """A level block whose children all get pruned has no rows: step and score them to none."""
    model = large_sparse_model(num_states=40, kappa=4)
    operators = layout(model)
    none = operators.point_masses(np.arange(0))
    no_actions = np.arange(0)
    table = np.ones((model.num_states, 7))
    assert operators.to_array(operators.step(none, no_actions)).shape == (0, model.num_states)
    assert operators.to_array(operators.expand(none)).shape == (0, model.num_states)
    assert operators.to_array(operators.select(none, no_actions)).shape == (0, model.num_states)
    assert operators.step_rewards(none, no_actions).shape == (0,)
    assert operators.expected(none, table).shape == (0, 7)
    assert operators.column_dots(none, table, np.zeros((0, 2), dtype=np.int64)).shape == (0, 2)


@pytest.mark.parametrize('layout', [DenseOperators, SparseOperators])
def test_the_expectation_under_certainty_is_the_states_row(layout):
    """
    What a search scored at the check-in gathers instead of multiplying point masses.

    Bit for bit but for the sign of zero: the product adds +0.0 to a −0.0 entry, the gather
    keeps it; the two compare equal.
    """
    model = large_sparse_model(num_states=40, kappa=4)
    operators = layout(model)
    table = np.random.default_rng(8).normal(size=(model.num_states, 25))
    table[3, 4] = -0.0
    states = np.array([0, 3, 17, 39])
    expected = operators.expected(operators.point_masses(states), table)
    np.testing.assert_array_equal(expected, table[states])
    same_bits = expected.view(np.uint64) == table[states].view(np.uint64)
    assert np.all(same_bits | (expected == 0.0))


def test_the_krylov_tolerance_keyword_follows_the_scipy_installed():
    """Ubuntu 24.04's SciPy 1.11 has no rtol: every evaluation raised TypeError there."""
    from scipy.sparse.linalg import bicgstab

    def bicgstab_of_scipy_1_11(A, b, x0=None, tol=1e-05, maxiter=None, M=None, callback=None,
                               atol=None):
        """Stand in for scipy.sparse.linalg.bicgstab of SciPy 1.11: its signature."""

    assert operators_module._relative_tolerance_keyword(bicgstab_of_scipy_1_11) == 'tol'
    assert operators_module._relative_tolerance_keyword(bicgstab) == 'rtol'  # SciPy >= 1.12
