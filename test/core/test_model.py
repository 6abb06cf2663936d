"""PSOMDP: how it recognises a no-op, and its fingerprint."""

from __future__ import annotations

import hashlib

from example_models import map_model
import numpy as np
from psomdp_core import model as model_module
from psomdp_core.model import PSOMDP
import pytest
import scipy.sparse as sp


def two_state_model(noop_matrix) -> PSOMDP:
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])
    return PSOMDP(
        [sp.csr_matrix(swap), noop_matrix], np.zeros((2, 2)), kappa=2, discount=0.9, noop=1
    )


def test_a_noop_stored_with_duplicate_entries_is_a_noop():
    halves = sp.csr_matrix(
        (np.full(4, 0.5), np.array([0, 0, 1, 1]), np.array([0, 2, 4])), shape=(2, 2)
    )
    assert not halves.has_canonical_format
    assert two_state_model(halves).noop == 1


def test_a_noop_within_the_row_sum_tolerance_is_a_noop():
    leaking = np.array([[1.0 - 1e-12, 1e-12], [0.0, 1.0]])
    assert two_state_model(sp.csr_matrix(leaking)).noop == 1


@pytest.mark.parametrize('matrix', [[[0.0, 1.0], [1.0, 0.0]], [[0.5, 0.5], [0.0, 1.0]]])
def test_an_action_that_moves_is_not_a_noop(matrix):
    with pytest.raises(ValueError, match='must keep every state in place'):
        two_state_model(sp.csr_matrix(np.array(matrix)))


def dense_fingerprint(model: PSOMDP) -> str:
    """Return the fingerprint policy files have always recorded: the dense T, R and γ."""
    digest = hashlib.sha256()
    digest.update(np.asarray([model.num_states, model.num_actions], dtype=np.int64).tobytes())
    digest.update(np.ascontiguousarray(model.dense_transitions(), dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(model.rewards, dtype=np.float64).tobytes())
    digest.update(np.float64(model.discount).tobytes())
    return digest.hexdigest()


def test_fingerprints_of_files_already_written_are_unchanged():
    model = map_model('rover_6x11', kappa=8)
    assert model.fingerprint() == dense_fingerprint(model)


def ring_model(num_states: int, stay: float) -> PSOMDP:
    """Return a ring too large for the dense fingerprint: one action, move on or stay."""
    states = np.arange(num_states)
    step = sp.csr_matrix(
        (
            np.r_[np.full(num_states, 1.0 - stay), np.full(num_states, stay)],
            (np.r_[states, states], np.r_[(states + 1) % num_states, states]),
        ),
        shape=(num_states, num_states),
    )
    return PSOMDP([step], np.zeros((num_states, 1)), kappa=2, discount=0.9)


def test_large_models_are_fingerprinted_by_their_sparse_transitions():
    size = model_module.DENSE_FINGERPRINT_STATES + 1
    model = ring_model(size, stay=0.25)
    assert model.fingerprint() == ring_model(size, stay=0.25).fingerprint()
    assert model.fingerprint() != ring_model(size, stay=0.5).fingerprint()
    assert model.fingerprint() != model.with_discount(0.8).fingerprint()
