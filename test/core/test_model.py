"""PSOMDP: its products over every action at once, and how it recognises a no-op."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given

from psomdp_core.model import PSOMDP
from psomdp_core.tail_bounds import tail_upper_bounds
from strategies import FAST, large_sparse_model, psomdps

ATOL = 1e-12


def check_every_action_products(model: PSOMDP, rng: np.random.Generator) -> None:
    """Each product against ``T[a]`` applied one action at a time, as dense arrays."""
    T = model.dense_transitions()
    rows = rng.random((7, model.num_states))
    columns = rng.random((model.num_states, 3))
    stepped = model.step_beliefs_every_action(rows)
    successor_rows = model.expected_successor_rows(rows)
    successor_columns = model.expected_successor_values(columns)
    successor_vector = model.expected_successor_values(columns[:, 0])
    for action in range(model.num_actions):
        np.testing.assert_allclose(stepped[:, action], rows @ T[action], atol=ATOL)
        np.testing.assert_allclose(successor_rows[:, action], rows @ T[action].T, atol=ATOL)
        np.testing.assert_allclose(successor_columns[:, action], T[action] @ columns, atol=ATOL)
        np.testing.assert_allclose(successor_vector[:, action], T[action] @ columns[:, 0], atol=ATOL)
        np.testing.assert_allclose(model.step_beliefs(rows, action), rows @ T[action], atol=ATOL)


@FAST
@given(psomdps(max_states=5, max_actions=3))
def test_every_action_products_on_dense_models(model):
    check_every_action_products(model, np.random.default_rng(0))


def test_every_action_products_on_a_large_sparse_model():
    model = large_sparse_model()
    assert not model.dense
    check_every_action_products(model, np.random.default_rng(1))


def two_state_model(noop_matrix) -> PSOMDP:
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])
    return PSOMDP([sp.csr_matrix(swap), noop_matrix], np.zeros((2, 2)), kappa=2, discount=0.9, noop=1)


def test_a_noop_stored_with_duplicate_entries_is_a_noop():
    halves = sp.csr_matrix((np.full(4, 0.5), np.array([0, 0, 1, 1]), np.array([0, 2, 4])), shape=(2, 2))
    assert not halves.has_canonical_format
    assert two_state_model(halves).noop == 1


def test_a_noop_within_the_row_sum_tolerance_is_a_noop():
    leaking = np.array([[1.0 - 1e-12, 1e-12], [0.0, 1.0]])
    assert two_state_model(sp.csr_matrix(leaking)).noop == 1


@pytest.mark.parametrize("matrix", [[[0.0, 1.0], [1.0, 0.0]], [[0.5, 0.5], [0.0, 1.0]]])
def test_an_action_that_moves_is_not_a_noop(matrix):
    with pytest.raises(ValueError, match="must keep every state in place"):
        two_state_model(sp.csr_matrix(np.array(matrix)))


def test_tail_bounds_refuse_a_wrong_number_of_exact_rows():
    model = two_state_model(sp.identity(2, format="csr"))
    with pytest.raises(ValueError, match="exact must hold min"):
        tail_upper_bounds(model, np.zeros(2), horizon=3, chunk=2, exact=[np.zeros(2)])
