"""PSOMDP: how it recognises a no-op."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from psomdp_core.model import PSOMDP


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
