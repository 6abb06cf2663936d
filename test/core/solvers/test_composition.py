"""compose_sequences against Definitions 2–3 transcribed literally (every state path)."""

from __future__ import annotations

from example_models import large_sparse_model, map_model
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core.model import PSOMDP
from psomdp_core.solvers.composition import compose_sequences
import pytest
import reference as ref
from strategies import FAST, psomdps, tiny_psomdps

ATOL = 1e-12


# ----------------------------------------------------------------------------------------
# The reference itself: the two composite constructions and the three U* solvers agree.


@FAST
@given(tiny_psomdps(), st.integers(0, 3))
def test_reference_paths_equal_propagation(model, length):
    T, R, gamma, _ = ref.model_arrays(model)
    P_paths, r_paths = ref.composite_by_paths(T, R, gamma, length)
    P_prop, r_prop = ref.composite_by_propagation(T, R, gamma, length)
    np.testing.assert_allclose(P_paths, P_prop, atol=ATOL)
    np.testing.assert_allclose(r_paths, r_prop, atol=ATOL)
    values = np.linspace(-1.0, 1.0, model.num_states)
    np.testing.assert_allclose(
        ref.sequence_backups(T, R, gamma, length, values),
        ref.q_from_values(P_prop, r_prop, gamma**length, values),
        atol=1e-12,
    )


@FAST
@given(tiny_psomdps())
def test_reference_solvers_agree(model):
    P, r, g = ref.composite(model)
    brute = ref.brute_force_optimum(P, r, g)
    scale = 1.0 + np.abs(brute).max()
    np.testing.assert_allclose(ref.policy_iteration(P, r, g), brute, atol=1e-10 * scale)
    np.testing.assert_allclose(ref.value_iteration(P, r, g), brute, atol=1e-10 * scale)
    assert ref.bellman_residual(P, r, g, brute) <= 1e-10 * scale


def test_reference_composition_by_hand():
    """Two states, a move that succeeds w.p. 0.8: T^2 and R^{2,γ} worked out on paper."""
    T = np.array([[[0.2, 0.8], [0.0, 1.0]]])
    R = np.array([[1.0], [3.0]])
    belief, reward = ref.composition_by_paths(T, R, 0.5, 0, (0, 0))
    np.testing.assert_allclose(belief, [0.04, 0.96], atol=ATOL)
    assert reward == pytest.approx(1.0 + 0.5 * (0.2 * 1.0 + 0.8 * 3.0))


# ----------------------------------------------------------------------------------------
# compose_sequences


def every_row(model, length):
    """All (state, sequence) pairs of ``length`` for ``model``."""
    sequences = ref.all_sequences(model.num_actions, length)
    states = np.repeat(np.arange(model.num_states), len(sequences))
    rows = np.array(sequences * model.num_states, dtype=np.int64).reshape(len(states), length)
    return states, rows


@FAST
@given(tiny_psomdps(max_kappa=4), st.integers(1, 4))
def test_compose_matches_path_enumeration(model, length):
    T, R, gamma, _ = ref.model_arrays(model)
    states, rows = every_row(model, length)
    beliefs, rewards = compose_sequences(model, states, rows)
    assert beliefs.shape == (len(states), model.num_states)
    assert rewards.shape == (len(states),)
    for i, (s, row) in enumerate(zip(states, rows)):
        expected_belief, expected_reward = ref.composition_by_paths(
            T, R, gamma, int(s), tuple(row)
        )
        np.testing.assert_allclose(beliefs[i], expected_belief, atol=ATOL)
        assert rewards[i] == pytest.approx(expected_reward, abs=ATOL)


@FAST
@given(psomdps(max_states=4, max_actions=3), st.data())
def test_compose_arbitrary_rows(model, data):
    """Rows in any order, repeated, with mixed start states and lengths beyond κ."""
    T, R, gamma, _ = ref.model_arrays(model)
    length = data.draw(st.integers(1, 5), label='length')
    count = data.draw(st.integers(1, 12), label='count')
    states = np.array(
        data.draw(st.lists(st.integers(0, model.num_states - 1), min_size=count, max_size=count))
    )
    rows = np.array(
        data.draw(
            st.lists(
                st.lists(st.integers(0, model.num_actions - 1), min_size=length, max_size=length),
                min_size=count,
                max_size=count,
            )
        )
    )
    states_before, rows_before = states.copy(), rows.copy()
    beliefs, rewards = compose_sequences(model, states, rows)
    np.testing.assert_array_equal(states, states_before)
    np.testing.assert_array_equal(rows, rows_before)
    for i in range(count):
        expected_belief, expected_reward = ref.sequence_outcome(
            T, R, gamma, int(states[i]), rows[i]
        )
        np.testing.assert_allclose(beliefs[i], expected_belief, atol=ATOL)
        assert rewards[i] == pytest.approx(expected_reward, abs=ATOL)
    assert np.all(beliefs >= 0.0)
    np.testing.assert_allclose(beliefs.sum(axis=1), 1.0, atol=1e-12)


@FAST
@given(psomdps(max_states=4, max_actions=3), st.integers(1, 3), st.integers(1, 3), st.data())
def test_compose_splits_at_any_point(model, first, second, data):
    """Eq. (9) and T^{τ+m} = T^τ T^m, checked on compose_sequences alone."""
    s = data.draw(st.integers(0, model.num_states - 1), label='state')
    head = data.draw(
        st.lists(st.integers(0, model.num_actions - 1), min_size=first, max_size=first)
    )
    tail = data.draw(
        st.lists(st.integers(0, model.num_actions - 1), min_size=second, max_size=second)
    )
    whole_belief, whole_reward = compose_sequences(model, np.array([s]), np.array([head + tail]))
    head_belief, head_reward = compose_sequences(model, np.array([s]), np.array([head]))
    states = np.arange(model.num_states)
    tail_beliefs, tail_rewards = compose_sequences(
        model, states, np.array([tail] * model.num_states)
    )
    np.testing.assert_allclose(whole_belief[0], head_belief[0] @ tail_beliefs, atol=ATOL)
    expected = head_reward[0] + model.discount**first * head_belief[0] @ tail_rewards
    assert whole_reward[0] == pytest.approx(expected, abs=1e-12)


def test_compose_zero_length_is_identity():
    model = PSOMDP(
        np.array([[[0.5, 0.5], [0.0, 1.0]]]), np.array([[1.0], [2.0]]), kappa=2, discount=0.9
    )
    beliefs, rewards = compose_sequences(model, np.array([1, 0]), np.zeros((2, 0), dtype=np.int64))
    np.testing.assert_array_equal(beliefs, [[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_array_equal(rewards, [0.0, 0.0])


@pytest.mark.parametrize('layout', ['dense', 'sparse'])
def test_compose_no_rows_gives_no_beliefs(layout):
    model = map_model('rover_4x7') if layout == 'dense' else large_sparse_model()
    nothing = np.zeros(0, dtype=int)
    beliefs, rewards = compose_sequences(model, nothing, np.zeros((0, 3), dtype=int))
    assert beliefs.shape == (0, model.num_states)
    assert rewards.shape == (0,)


@pytest.mark.parametrize('shape', [(3,), (2, 3), (1, 3, 1)])
def test_compose_refuses_sequences_that_are_not_one_row_per_start_state(shape):
    with pytest.raises(ValueError, match=r'sequences must be \(n, L\) for the n = 1 start'):
        compose_sequences(map_model('rover_4x7'), np.array([0]), np.zeros(shape, dtype=int))


@pytest.mark.parametrize(
    'states, sequences, message',
    [
        ([-1], [[1]], r'start state must lie in \[0, 24\), got -1'),
        ([24], [[1]], r'start state must lie in \[0, 24\), got 24'),
        ([0], [[-1]], r'sequence action must lie in \[0, 5\), got -1'),
        ([0], [[1.9]], 'sequence action must be an integer index, got float64'),
    ],
)
def test_compose_refuses_states_and_actions_that_are_not_the_models(states, sequences, message):
    """A negative index was read from the end, a float truncated, 24 an IndexError."""
    with pytest.raises(ValueError, match=message):
        compose_sequences(map_model('rover_4x7'), np.array(states), np.array(sequences))


def test_compose_discount_zero_keeps_first_reward_only():
    model = PSOMDP(
        np.array([[[0.0, 1.0], [1.0, 0.0]]]), np.array([[1.0], [5.0]]), kappa=3, discount=0.0
    )
    beliefs, rewards = compose_sequences(model, np.array([0, 1]), np.zeros((2, 3), dtype=np.int64))
    np.testing.assert_array_equal(rewards, [1.0, 5.0])
    np.testing.assert_array_equal(beliefs, [[0.0, 1.0], [1.0, 0.0]])


MODEL_FACTORIES = {
    'rover_4x7': lambda: map_model('rover_4x7'),
    'counterexample': lambda: map_model('counterexample'),
    'large_sparse': lambda: large_sparse_model(kappa=3),
}


@pytest.mark.parametrize('name', sorted(MODEL_FACTORIES))
def test_compose_on_maps_and_a_large_sparse_model(name):
    model = MODEL_FACTORIES[name]()
    T, R, gamma, _ = ref.model_arrays(model)
    rng = np.random.default_rng(7)
    states = rng.integers(0, model.num_states, size=40)
    rows = rng.integers(0, model.num_actions, size=(40, 5))
    beliefs, rewards = compose_sequences(model, states, rows)
    for i in range(len(states)):
        expected_belief, expected_reward = ref.sequence_outcome(
            T, R, gamma, int(states[i]), rows[i]
        )
        np.testing.assert_allclose(beliefs[i], expected_belief, atol=1e-12)
        assert rewards[i] == pytest.approx(expected_reward, abs=1e-9)


def test_reference_inputs_round_trip():
    """The reference reads T and R back from the model: they must be what went in."""
    rng = np.random.default_rng(3)
    T = rng.random((2, 3, 3))
    T /= T.sum(axis=2, keepdims=True)
    R = rng.normal(size=(3, 2))
    model = PSOMDP(T, R, kappa=2, discount=0.7)
    arrays = ref.model_arrays(model)
    np.testing.assert_array_equal(arrays[0], T)
    np.testing.assert_array_equal(arrays[1], R)
    assert arrays[2:] == (0.7, 2)


def test_compose_takes_empty_lists():
    """np.asarray([]) is float64: empty lists were refused as non-integer indices."""
    model = map_model('rover_4x7')
    assert compose_sequences(model, [0, 1], [[], []])[1].tolist() == [0.0, 0.0]
    assert compose_sequences(model, [], np.zeros((0, 2), dtype=int))[1].shape == (0,)
