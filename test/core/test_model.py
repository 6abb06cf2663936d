"""PSOMDP: how it recognises a no-op, and its fingerprint."""

from __future__ import annotations

import hashlib

from example_models import map_model
import numpy as np
from psomdp_core import BranchAndBoundSolver, model as model_module, NaiveSolver, solve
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


def test_a_model_holds_copies_of_the_callers_sparse_matrices():
    """It kept them: validation edited the caller's, the caller's edits changed the model."""
    mine = sp.csr_matrix(
        (np.array([1.0, 0.0, 1.0]), np.array([1, 0, 0]), np.array([0, 2, 3])), shape=(2, 2)
    )  # an explicit zero in row 0
    model = PSOMDP([mine, sp.identity(2, format='csr')], np.zeros((2, 2)), kappa=2, discount=0.9)
    fingerprint = model.fingerprint()
    assert mine.nnz == 3  # not edited by the validation
    mine.data[:] = 7.0  # the caller reuses its matrix
    assert model.fingerprint() == fingerprint
    np.testing.assert_array_equal(model.transitions[0].toarray(), [[0.0, 1.0], [1.0, 0.0]])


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


def test_a_schedule_model_has_phases_but_no_single_kappa():
    periodic = map_model('rover_4x7', kappa=6)
    scheduled = periodic.with_schedule([4, 8, 6])
    assert (scheduled.schedule, scheduled.num_phases, scheduled.max_gap) == ((4, 8, 6), 3, 8)
    assert scheduled.period_label() == 'checkin_schedule [4, 8, 6]'
    assert periodic.period_label() == 'kappa 6' and periodic.schedule == (6,)
    assert 'schedule=[4, 8, 6]' in repr(scheduled)
    with pytest.raises(ValueError, match=r'pass schedule \[4, 8, 6\], not one check-in period'):
        scheduled.kappa
    assert scheduled.with_kappa(3).schedule == (3,)


def test_the_fingerprint_includes_a_schedule_of_several_gaps_only():
    periodic = map_model('rover_4x7', kappa=6)
    assert periodic.with_schedule([6]).fingerprint() == periodic.fingerprint()
    assert periodic.with_kappa(4).fingerprint() == periodic.fingerprint()
    fingerprints = {
        periodic.with_schedule(schedule).fingerprint()
        for schedule in ([4, 8, 6], [8, 6, 4], [4, 8], [6, 6])
    }
    assert len(fingerprints) == 4 and periodic.fingerprint() not in fingerprints


@pytest.mark.parametrize(
    'arguments, message',
    [
        ({'kappa': 2, 'schedule': [2, 3]}, 'give kappa or checkin_schedule, not both'),
        ({}, 'a check-in period is needed'),
        ({'schedule': [2, 0]}, r'checkin_schedule must .* got \[2, 0\]: 0 is not one'),
    ],
)
def test_a_model_takes_exactly_one_good_period(arguments, message):
    with pytest.raises(ValueError, match=message):
        PSOMDP(np.array([np.eye(2)]), np.zeros((2, 1)), discount=0.5, **arguments)


SWAP = np.array([[[0.0, 1.0], [1.0, 0.0]]])


@pytest.mark.parametrize(
    'arguments, message',
    [
        ({'transitions': None}, 'transitions must be an .* sequence of A .* got NoneType'),
        ({'transitions': {0: SWAP[0]}}, 'transitions must be an .* got dict'),
        ({'transitions': SWAP + 0.5j}, r'transitions\[0\] must hold real numbers, .* complex128'),
        ({'transitions': [[['a', 'b']]]}, r'transitions\[0\] must hold real numbers'),
        ({'transitions': [SWAP]}, r'transitions\[0\] must be square \(S, S\), got shape'),
        ({'transitions': [[[1.0], [0.5, 0.5]]]}, r'transitions\[0\] must be an array of real'),
        ({'transitions': np.zeros((1, 0, 0))}, r'transitions\[0\] must have at least one state'),
        (
            {'transitions': np.array([[[0.0, 1.0], [np.nan, 1.0]]])},
            r'^transitions\[0\]\[1, 0\] is not finite: nan$',  # the row, column and value
        ),
        ({'rewards': np.zeros((2, 1)) + 1j}, 'rewards must hold real numbers, .* complex128'),
        ({'rewards': np.array([[10**400], [0]], dtype=object)}, r'rewards\[0, 0\] is not finite'),
        ({'rewards': np.array([['a'], [0]], dtype=object)}, 'rewards must hold real numbers'),
        ({'rewards': [[0.0], [1.0, 2.0]]}, 'rewards must be an array of real numbers'),
        ({'kappa': 2**63}, r'kappa must be at most 2\^63 - 1 ticks'),
        ({'noop': True}, r'noop must be an action index in \[0, 1\), got True'),
        ({'state_names': 'ab'}, "state_names must be a sequence of 2 names, got 'ab'"),
        ({'state_names': 5}, 'state_names must be a sequence of 2 names, got 5'),
    ],
)
def test_bad_model_arguments_are_refused_naming_them(arguments, message):
    """Complex values lost their imaginary part; None, a dict or 0 states failed deep inside."""
    given = {'transitions': SWAP, 'rewards': np.zeros((2, 1)), 'kappa': 2, **arguments}
    with pytest.raises(ValueError, match=message):
        PSOMDP(given.pop('transitions'), given.pop('rewards'), discount=0.5, **given)


def test_iterables_of_matrices_and_real_numbers_of_any_python_type_are_taken():
    """The validation refused what had worked: a generator of T_a, Python ints beyond 64 bits."""
    from fractions import Fraction

    rewards = np.array([[Fraction(1, 3)], [10**30]], dtype=object)
    model = PSOMDP((matrix for matrix in SWAP), rewards, kappa=2, discount=0.5)
    np.testing.assert_array_equal(model.rewards, [[1 / 3], [1e30]])


@pytest.mark.parametrize('discount', [0.0, 0.95, 1.0 - 1e-10])
def test_rewards_whose_values_could_overflow_are_refused_by_index(discount):
    largest = model_module.VALUE_LIMIT * (1.0 - discount)
    rewards = np.array([[1.0], [-np.nextafter(largest, np.inf)]])
    with pytest.raises(ValueError, match=r'rewards\[1, 0\] = .* is too large for discount'):
        PSOMDP(np.array([np.eye(2)]), rewards, kappa=2, discount=discount)


@pytest.mark.parametrize('solver', [BranchAndBoundSolver(), NaiveSolver()])
def test_the_largest_rewards_allowed_give_finite_values_and_bounds(solver):
    model = map_model('rover_4x7').with_discount(0.999)
    limit = model_module.VALUE_LIMIT * (1.0 - model.discount)
    scaled = PSOMDP(
        model.transitions,
        model.rewards * (limit / np.abs(model.rewards).max()),
        kappa=3,
        discount=model.discount,
        noop=model.noop,
    )
    solution = solve(solver, scaled)
    assert np.all(np.isfinite(solution.values))
    assert np.isfinite(solution.error_bound)
